"""Bag figures: writer and reader throughput, the recorder at 1 kHz on four topics, and the
analysis of a bag of more than a million messages (throughput, peak memory).

Baselines measured in the same run: the bare ``mcap`` Writer (``add_message``) for our writer,
``mcap``'s own reader (``make_reader().iter_messages()``) for our raw reader, mcap's reader with
mcap-ros2-support's ``DecoderFactory`` for our decoding from the bag's schema, and for the
analysis's peak memory the same analysis of a bag ten times shorter (it must not grow with the
length). ``fblin bag reindex`` of a cut bag is set against a raw read of the same file.
"""
from __future__ import annotations

import json
import os
import random
import subprocess
import sys
import tempfile
import time
import types
from pathlib import Path

import numpy as np

from benchmarks import Row
from fblin_ros.topics import JOINT_STATE_TYPE, JOINT_STATES

STATE_TOPIC = "/" + JOINT_STATES

N_WRITE = 200_000
RECORD_SECONDS = 4.0
RATE_HZ = 1000.0
N_TOPICS = 4

# Publishes N_TOPICS Float64MultiArray topics at RATE_HZ; data[0] = tick index. Prints the count.
_PUBLISHER = r"""
import signal, sys, time
import rclpy
from rclpy.node import Node
from std_msgs.msg import Float64MultiArray
n_topics, rate, seconds = int(sys.argv[1]), float(sys.argv[2]), float(sys.argv[3])
rclpy.init()
node = Node("bench_publisher")
pubs = [node.create_publisher(Float64MultiArray, f"bench_{i}", 10) for i in range(n_topics)]
msg = Float64MultiArray(data=[0.0] * 7)
time.sleep(1.5)  # let the recorder discover and subscribe
k = 0
period = 1.0 / rate
t0 = t_next = time.monotonic()
while time.monotonic() - t0 < seconds:
    msg.data[0] = float(k)
    for p in pubs:
        p.publish(msg)
    k += 1
    t_next += period
    while time.monotonic() < t_next:
        pass
print(k, time.monotonic() - t0, flush=True)
node.destroy_node()
rclpy.try_shutdown()
"""


def _payload() -> bytes:
    from sensor_msgs.msg import JointState

    from fblin_ros.ros.bag_io import serialize

    return serialize(JointState(name=[f"j{i}" for i in range(7)], position=[0.1] * 7,
                                velocity=[0.2] * 7, effort=[0.3] * 7))


def _write_rows(tmp: Path) -> list[Row]:
    from mcap.writer import CompressionType, Writer

    from fblin_ros.bag.writer import BagWriter

    data = _payload()
    t0 = time.perf_counter()
    with open(tmp / "bare.mcap", "wb") as fh:
        w = Writer(fh, compression=CompressionType.ZSTD)
        w.start("ros2", "bench")
        sid = w.register_schema(JOINT_STATE_TYPE, "ros2msg", b"")
        cid = w.register_channel(STATE_TOPIC, "cdr", sid)
        for k in range(N_WRITE):
            w.add_message(cid, k, data, k)
        w.finish()
    bare = N_WRITE / (time.perf_counter() - t0)

    t0 = time.perf_counter()
    with BagWriter(tmp / "ours") as bag:
        bag.add_topic(STATE_TOPIC, JOINT_STATE_TYPE)
        write = bag.write
        for k in range(N_WRITE):
            write(STATE_TOPIC, data, k)
    ours = N_WRITE / (time.perf_counter() - t0)
    return [
        Row("bag writer: JointState(7 joints) messages/s", ours, "msg/s", target=20_000,
            better="higher", note=f"bare mcap Writer {bare:,.0f} msg/s"),
    ]


def _timed(fn) -> tuple[int, float]:
    t0 = time.perf_counter()
    n = fn()
    return n, time.perf_counter() - t0


def _read_rows(tmp: Path) -> list[Row]:
    """Our reader's raw and decoding paths against mcap's reader, each the best of 3,
    interleaved (a loaded machine slows all alike)."""
    from mcap.reader import make_reader
    from mcap_ros2.decoder import DecoderFactory

    from fblin_ros.bag.reader import BagReader
    from fblin_ros.ros.bag_io import ROS_TYPES

    path = tmp / "ours" / "ours_0.mcap"

    def mcap_raw():
        with open(path, "rb") as fh:
            return sum(1 for _ in make_reader(fh).iter_messages())

    def mcap_file_order():
        with open(path, "rb") as fh:
            return sum(1 for _ in make_reader(fh).iter_messages(log_time_order=False))

    def mcap_decoded():
        with open(path, "rb") as fh:
            return sum(1 for _ in make_reader(fh, decoder_factories=[DecoderFactory()])
                       .iter_decoded_messages())

    paths = {
        "mcap raw": mcap_raw,
        "mcap file order": mcap_file_order,
        "raw": lambda: sum(1 for _ in BagReader(path).messages(decode=False)),
        "iter_raw": lambda: sum(1 for _ in BagReader(path).iter_raw()),
        "installed": lambda: sum(1 for _ in BagReader(path, installed=ROS_TYPES)
                                 .messages()),
        "schema": lambda: sum(1 for _ in BagReader(path).messages(decoder="schema")),
        "mcap decoded": mcap_decoded,
    }
    best = dict.fromkeys(paths, float("inf"))
    for _ in range(3):
        for name, fn in paths.items():
            n, dt = _timed(fn)
            assert n == N_WRITE, (name, n)
            best[name] = min(best[name], dt)
    rate = {k: N_WRITE / v for k, v in best.items()}
    return [
        Row("bag reader: raw CDR messages/s (messages(decode=False))", rate["raw"], "msg/s",
            target=100_000, better="higher",
            note=f"mcap make_reader {rate['mcap raw']:,.0f} msg/s; iter_raw "
                 f"{rate['iter_raw']:,.0f} msg/s"),
        Row("bag reader: raw speed / mcap's reader", rate["raw"] / rate["mcap raw"], "x",
            target=4.0, better="higher",
            note=f"/ mcap's reader in file order (log_time_order=False, "
                 f"{rate['mcap file order']:,.0f} msg/s): "
                 f"{rate['raw'] / rate['mcap file order']:.1f}x"),
        Row("bag reader: decoded, installed classes (rclpy)", rate["installed"], "msg/s",
            better="higher"),
        Row("bag reader: decoded from the bag's schema (mcap-ros2-support)", rate["schema"],
            "msg/s", better="higher",
            note=f"mcap make_reader + mcap_ros2 DecoderFactory {rate['mcap decoded']:,.0f} "
                 "msg/s"),
    ]


def _cpu_seconds(pid: int) -> float:
    with open(f"/proc/{pid}/stat") as fh:
        fields = fh.read().rsplit(")", 1)[1].split()
    return (int(fields[11]) + int(fields[12])) / os.sysconf("SC_CLK_TCK")


def _recorder_rows(tmp: Path, rate_hz: float = RATE_HZ, seconds: float = RECORD_SECONDS,
                   headroom: bool = False) -> list[Row]:
    from fblin_ros.bag.reader import BagReader

    env = dict(os.environ, ROS_DOMAIN_ID=str(random.randint(201, 230)),
               ROS_AUTOMATIC_DISCOVERY_RANGE="LOCALHOST", RMW_IMPLEMENTATION="rmw_fastrtps_cpp")
    bag_dir = tmp / f"rec_{rate_hz:.0f}"
    topics = ", ".join(f"bench_{i}" for i in range(N_TOPICS))
    recorder = Path(sys.executable).parent / "recorder"
    rec = subprocess.Popen([str(recorder), "--ros-args", "-p", f"topics:=[{topics}]",
                            "-p", f"bag_dir:={bag_dir}"], env=env, stdout=subprocess.DEVNULL,
                           stderr=subprocess.DEVNULL)
    try:
        pub = subprocess.run([sys.executable, "-c", _PUBLISHER, str(N_TOPICS), str(rate_hz),
                              str(seconds)], env=env, capture_output=True, text=True,
                             timeout=60)
        cpu = _cpu_seconds(rec.pid)
        published, elapsed = pub.stdout.split()
        time.sleep(0.3)
    finally:
        rec.send_signal(2)
        rec.wait(15)
    ticks = {f"/bench_{i}": [] for i in range(N_TOPICS)}
    for m in BagReader(bag_dir).messages():
        ticks[m.topic].append(int(m.msg.data[0]))
    published = int(published)
    received = sum(len(v) for v in ticks.values())
    lost = sum(len(set(range(published)) - set(v)) for v in ticks.values())
    rate = received / N_TOPICS / float(elapsed)
    label = f"recorder: {N_TOPICS} topics x {rate_hz:.0f} Hz"
    loss = Row(f"{label}, messages lost", 100.0 * lost / (published * N_TOPICS), "%",
               target=None if headroom else 0.1,
               note=f"{received} recorded of {published * N_TOPICS} published")
    cpu_row = Row(f"{label}, CPU (incl. start-up)", 100.0 * cpu / (float(elapsed) + 1.5),
                  "% core", target=None if headroom else 60.0)
    if headroom:  # how far above the required load it still keeps up (no target)
        return [loss, cpu_row]
    return [loss, Row(f"{label}, achieved rate per topic", rate, "Hz",
                      target=0.99 * rate_hz, better="higher"), cpu_row]


ANALYSIS_SAMPLES = 200_000  # ~5.1 messages per sample: > 1 M messages

# Runs in a fresh interpreter; VmHWM (peak RSS of this address space) is the analysis's own
# peak — ru_maxrss would include the forked copy of the parent before exec.
_ANALYZE = r"""
import json, sys, time
from fblin_ros.bag.analysis import analyze_bag
t0 = time.perf_counter()
a = analyze_bag(sys.argv[1])
dt = time.perf_counter() - t0
hwm = next(int(l.split()[1]) for l in open("/proc/self/status") if l.startswith("VmHWM"))
print(json.dumps({"messages": a.read.messages, "seconds": dt, "outputs": len(a.outputs),
                  "maxrss_kib": hwm}))
"""


def synthetic_run(n: int):
    """A Run-like record of ``n`` samples at 1 kHz of a two-joint arm: decaying errors, a
    sinusoidal reference, a saturation flag 2 % of the time."""
    t = np.arange(n) * 1e-3
    e = np.column_stack([0.3 * np.exp(-4 * t) * np.cos(4 * t),
                         -0.3 * np.exp(-8 * t) * (1 + 8 * t)])
    ed = np.gradient(e, t, axis=0)
    q = 0.2 * np.sin(np.outer(t, [1.0, 1.4])) + e
    x = np.hstack([q, np.gradient(q, t, axis=0)])
    u = np.column_stack([10 + 2 * np.sin(t), 3 * np.cos(t)])
    flags = [{"saturated": k % 5000 < 100} for k in range(n)]
    return types.SimpleNamespace(t=t, x=x, u=u, error=np.hstack([e, ed]), flags=flags)


def _analysis_rows(tmp: Path) -> list[Row]:
    from fblin_ros.bag.runbag import write_manipulator_run

    results = {}
    for label, n in (("short", ANALYSIS_SAMPLES // 10), ("long", ANALYSIS_SAMPLES)):
        bag = write_manipulator_run(synthetic_run(n), tmp / f"analysis_{label}",
                                    joint_names=["joint1", "joint2"])
        out = subprocess.run([sys.executable, "-c", _ANALYZE, str(bag)], capture_output=True,
                             text=True, timeout=600, check=True)
        results[label] = json.loads(out.stdout.strip().splitlines()[-1])
    long, short = results["long"], results["short"]
    rate = long["messages"] / long["seconds"]
    return [
        Row(f"analysis: messages/s on a {long['messages'] / 1e6:.2f} M-message bag", rate,
            "msg/s", target=500_000, better="higher"),
        Row("analysis: peak memory, long bag", long["maxrss_kib"] / 1024, "MiB",
            note=f"{short['messages'] / 1e3:.0f} k-message bag: "
                 f"{short['maxrss_kib'] / 1024:.1f} MiB"),
        Row("analysis: peak memory growth, 10x longer bag", long["maxrss_kib"] /
            short["maxrss_kib"], "x", target=1.1),
    ]


def _reindex_rows(tmp: Path) -> list[Row]:
    """``fblin bag reindex`` of the long analysis bag cut at 90 % (a recorder killed): the walk
    and the repair, against a raw read of the same cut file; ``fblin bag info`` of the result
    (its summary)."""
    import shutil

    from fblin_ros.bag.info import bag_info
    from fblin_ros.bag.reader import BagReader
    from fblin_ros.bag.reindex import reindex

    src = tmp / "analysis_long"
    bag = tmp / "reindexed"
    shutil.copytree(src, bag)
    mcap = next(bag.glob("*.mcap"))
    with open(mcap, "r+b") as fh:
        fh.truncate(int(mcap.stat().st_size * 0.9))
    n_raw, t_raw = _timed(lambda: sum(1 for _ in BagReader(mcap).iter_raw()))
    report, t_reindex = _timed(lambda: reindex(bag))
    info, t_info = _timed(lambda: bag_info(bag))
    assert report.message_count == n_raw == info.message_count
    return [
        Row(f"bag reindex: a cut {n_raw / 1e6:.2f} M-message bag (walk + repair)",
            n_raw / t_reindex, "msg/s", better="higher",
            note=f"{t_reindex:.2f} s; raw read of the cut file {n_raw / t_raw:,.0f} msg/s"),
        Row("bag info of the repaired bag (from its summary)", t_info * 1e3, "ms"),
    ]


def run() -> list[Row]:
    with tempfile.TemporaryDirectory() as d:
        tmp = Path(d)
        rows = _write_rows(tmp)
        rows += _read_rows(tmp)
        rows += _analysis_rows(tmp)
        rows += _reindex_rows(tmp)
        try:
            rows += _recorder_rows(tmp)
            rows += _recorder_rows(tmp, rate_hz=4 * RATE_HZ, seconds=3.0, headroom=True)
        except (ImportError, FileNotFoundError, subprocess.SubprocessError, ValueError) as exc:
            rows.append(Row(f"recorder benchmark skipped ({exc})", float("nan"), ""))
    return rows


if __name__ == "__main__":
    for r in run():
        print(r.line())
