"""``make soak``: the two-link computed-torque loop at 1 kHz in realtime, with recorder and
telemetry, for 10 minutes (``python -m benchmarks.soak --duration 600``), then a bare echo on the
same sim for comparison, in the same run.

Reported (not pass/fail, except a crash or an incomplete bag): the nodes' exit codes, each
process's RSS growth after the warm-up (sampled from ``/proc`` every 2 s), the sim's
:class:`~fblin_ros.ros.sim_node.LinkStats` (fraction of steps followed by a fresh command, round
trip p50/p99/p99.9, the worst interval between commands and between the sim's own ticks), the
time to the first controlled step, and the bag: rosbags' counts equal metadata.yaml's, and as
many messages read as counted. The echo (:mod:`benchmarks._echo`: joint_states in, a
command out, nothing else) runs on the same sim without recorder: the link's own floor on this
machine.
"""
from __future__ import annotations

import argparse
import os
import random
import subprocess
import sys
import threading
import time
from dataclasses import dataclass, field
from pathlib import Path

import yaml

from fblin_ros import paths
from fblin_ros.ros.runner import GC_MARK
from fblin_ros.ros.sim_node import FRESH_TARGET, LINK_MARK

CONFIG = "two_link_computed_torque"


@dataclass
class Phase:
    """One run: exit codes, RSS samples per process, the sim's link statistics."""

    name: str
    codes: dict[str, int] = field(default_factory=dict)
    rss: dict[str, list[tuple[float, int]]] = field(default_factory=dict)  # (s, kB)
    link: dict[str, float] = field(default_factory=dict)
    first_step: str = ""
    output: list[str] = field(default_factory=list)
    gc: list[str] = field(default_factory=list)  # each node's garbage collections in its loop

    def rss_growth(self, warmup: float) -> dict[str, tuple[float, float, float]]:
        """Per process ``(RSS at warm-up [MB], at the end [MB], growth [%])``."""
        out = {}
        for name, samples in self.rss.items():
            after = [kb for t, kb in samples if t >= warmup]
            if len(after) >= 2:
                out[name] = (after[0] / 1024, after[-1] / 1024,
                             100.0 * (after[-1] - after[0]) / after[0])
        return out


def _rss_kb(pid: int) -> int | None:
    try:
        for line in Path(f"/proc/{pid}/status").read_text().splitlines():
            if line.startswith("VmRSS:"):
                return int(line.split()[1])
    except OSError:
        return None
    return None


def _node_processes(roots: set[int]) -> dict[int, str]:
    """The ``python -m fblin_ros...`` processes among ``roots`` and their children: pid → the
    module's last name."""
    out = {}
    for d in Path("/proc").iterdir():
        if not d.name.isdigit():
            continue
        try:
            pid = int(d.name)
            ppid = int(next(ln.split()[1] for ln in (d / "status").read_text().splitlines()
                            if ln.startswith("PPid:")))
            if pid not in roots and ppid not in roots:
                continue
            text = [a.decode(errors="replace") for a in (d / "cmdline").read_bytes().split(b"\0")]
        except (OSError, StopIteration, ValueError):
            continue
        if "-m" in text and text.index("-m") + 1 < len(text):
            module = text[text.index("-m") + 1]
            if module.startswith("fblin_ros.ros.") or module.startswith("benchmarks"):
                out[pid] = module.rsplit(".", 1)[-1]
    return out


def _parse_link(line: str) -> dict[str, float]:
    body = line.split(LINK_MARK, 1)[1]
    return {k: float(v) for k, v in (kv.split("=") for kv in body.split())}


def _supervise(phase: Phase, procs: dict[str, subprocess.Popen], timeout: float) -> None:
    """Read every process's output, sample RSS every 2 s, wait until all have exited."""
    def pump(name, proc):
        for raw in iter(proc.stdout.readline, b""):
            line = raw.decode(errors="replace").rstrip()
            phase.output.append(f"[{name}] {line}")
            if LINK_MARK in line:
                phase.link = _parse_link(line)
            if GC_MARK in line:  # a node's collections in its loop (fblin_ros.ros.runner)
                phase.gc.append(f"{name}: {line.split(GC_MARK, 1)[1].strip()}")
            if "first controlled step" in line and not phase.first_step:
                phase.first_step = line.split("first controlled step", 1)[1].strip()

    threads = [threading.Thread(target=pump, args=item, daemon=True) for item in procs.items()]
    for t in threads:
        t.start()
    t0 = time.monotonic()
    roots = {p.pid for p in procs.values()}
    while any(p.poll() is None for p in procs.values()):
        now = time.monotonic() - t0
        for pid, name in _node_processes(roots).items():
            kb = _rss_kb(pid)
            if kb:
                phase.rss.setdefault(name, []).append((now, kb))
        if now > timeout:
            for p in procs.values():
                if p.poll() is None:
                    p.send_signal(2)
            break
        time.sleep(2.0)
    for name, p in procs.items():
        try:
            phase.codes[name] = p.wait(30)
        except subprocess.TimeoutExpired:
            p.kill()
            phase.codes[name] = p.wait(5)
    for t in threads:
        t.join(5)


def _params(out: Path, duration: float, controller: dict | None = None,
            realtime_priority: int = 0) -> Path:
    doc = yaml.safe_load(paths.resolve_params_file(CONFIG).read_text())
    for section in doc.values():
        p = section["ros__parameters"]
        if "urdf" in p:
            p["urdf"] = str(paths.resolve_path(p["urdf"], what="URDF"))
    sim = doc["manipulator_sim"]["ros__parameters"]
    sim.update(mode="realtime", duration=float(duration), realtime_priority=realtime_priority)
    ctl = doc["computed_torque"]["ros__parameters"]
    ctl.update(realtime_priority=realtime_priority)
    ctl.update(controller or {})
    path = out / "soak_params.yaml"
    path.write_text(yaml.safe_dump(doc))
    return path


def run_loop(out: Path, duration: float, env: dict[str, str],
             controller: dict | None = None, realtime_priority: int = 0) -> tuple[Phase, Path]:
    """``fblin run`` of the two-link CT loop in realtime for ``duration`` s of controlled time
    (``controller``: parameters that override the config's ``computed_torque`` section; sim and
    controller at ``realtime_priority``, the recorder at normal priority)."""
    params = _params(out, duration, controller, realtime_priority)
    bag = out / "bag"
    phase = Phase("computed_torque + recorder")
    proc = subprocess.Popen([sys.executable, "-m", "fblin_ros.cli", "run", str(params), "--bag",
                             str(bag), "--timeout", str(duration + 120), "--verbose"], env=env,
                            stdout=subprocess.PIPE, stderr=subprocess.STDOUT)
    _supervise(phase, {"fblin run": proc}, duration + 180)
    return phase, bag


def run_echo(out: Path, duration: float, env: dict[str, str], realtime_priority: int = 0
             ) -> Phase:
    """The same sim (realtime, 1 kHz) answered by the bare echo, no recorder (both at
    ``realtime_priority``)."""
    params = _params(out, duration, realtime_priority=realtime_priority)
    phase = Phase("bare echo")
    sim = subprocess.Popen([sys.executable, "-m", "fblin_ros.ros.manipulator_sim_node",
                            "--ros-args", "--params-file", str(params), "-p",
                            "wait_for_recorder:=''"], env=env, stdout=subprocess.PIPE,
                           stderr=subprocess.STDOUT)
    echo = subprocess.Popen([sys.executable, "-m", "benchmarks._echo", "--ros-args",
                             "-p", f"realtime_priority:={realtime_priority}"], env=env,
                            stdout=subprocess.PIPE, stderr=subprocess.STDOUT)
    procs = {"manipulator_sim": sim, "echo": echo}

    def stop_echo():  # the echo runs until the sim has finished
        sim.wait()
        time.sleep(0.5)
        if echo.poll() is None:
            echo.send_signal(2)

    threading.Thread(target=stop_echo, daemon=True).start()
    _supervise(phase, procs, duration + 120)
    return phase


def check_bag(bag: Path) -> tuple[bool, dict[str, int], str]:
    """``(complete, counts, note)``: rosbags' per-topic counts equal metadata.yaml's and as many
    messages are read as counted."""
    from rosbags.rosbag2 import Reader

    meta = yaml.safe_load((bag / "metadata.yaml").read_text())["rosbag2_bagfile_information"]
    meta_counts = {t["topic_metadata"]["name"]: t["message_count"]
                   for t in meta["topics_with_message_count"]}
    read: dict[str, int] = {}
    with Reader(bag) as reader:
        counts = {c.topic: c.msgcount for c in reader.connections}
        for conn, _t, _raw in reader.messages():
            read[conn.topic] = read.get(conn.topic, 0) + 1
    ok = counts == meta_counts == read
    note = "" if ok else f"rosbags {counts} / metadata {meta_counts} / read {read}"
    return ok, meta_counts, note


def soak(duration: float = 600.0, echo_duration: float = 45.0, out: Path | None = None,
         warmup: float | None = None, realtime_priority: int = 0) -> dict:
    """Run both phases; returns the figures (printed by :func:`main`). ``realtime_priority``:
    SCHED_FIFO for the loop's nodes (sim and controller; sim and echo), 0: normal."""
    out = Path(out or Path("bags") / time.strftime("soak_%Y-%m-%d_%H-%M-%S"))
    out.mkdir(parents=True, exist_ok=True)
    env = dict(os.environ, PYTHONUNBUFFERED="1", FBLIN_GC_REPORT="1")  # the nodes' [gc] lines
    env.setdefault("ROS_AUTOMATIC_DISCOVERY_RANGE", "LOCALHOST")
    env.setdefault("ROS_DOMAIN_ID", str(random.randint(100, 200)))
    warmup = warmup if warmup is not None else min(60.0, duration / 3)
    from fblin_ros.ros.bringup import discovery_environment

    env = discovery_environment(env)
    (out / "loop").mkdir()
    loop, bag = run_loop(out / "loop", duration, env, realtime_priority=realtime_priority)
    (out / "loop" / "output.log").write_text("\n".join(loop.output) + "\n")
    (out / "loop" / "rss.csv").write_text("process,t_s,rss_kB\n" + "".join(
        f"{name},{t:.1f},{kb}\n" for name, samples in loop.rss.items() for t, kb in samples))
    complete, counts, note = check_bag(bag) if bag.is_dir() else (False, {}, "no bag")
    (out / "echo").mkdir()
    echo = run_echo(out / "echo", echo_duration, env, realtime_priority)
    (out / "echo" / "output.log").write_text("\n".join(echo.output) + "\n")
    return {"loop": loop, "echo": echo, "bag": bag, "bag_complete": complete,
            "bag_counts": counts, "bag_note": note, "warmup": warmup, "duration": duration,
            "echo_duration": echo_duration, "realtime_priority": realtime_priority}


def report(res: dict) -> str:
    prio = res.get("realtime_priority", 0)
    lines = [f"== scheduling: sim, controller and echo at "
             + (f"SCHED_FIFO {prio} (the recorder at normal priority)" if prio else
                "normal priority")]
    for key in ("loop", "echo"):
        ph: Phase = res[key]
        d = res["duration"] if key == "loop" else res["echo_duration"]
        lines.append(f"== {ph.name}: {d:.0f} s at 1 kHz, exit codes {ph.codes}")
        if ph.first_step:
            lines.append(f"   first controlled step {ph.first_step}")
        lk = ph.link
        if lk:
            lines.append(f"   steps {lk['steps']:.0f}, fresh command after "
                         f"{100 * lk['fresh_fraction']:.2f} % (target >= "
                         f"{100 * FRESH_TARGET:g} %), round trip "
                         f"p50/p99/p99.9 {lk['rtt_p50_ms']:.3f}/{lk['rtt_p99_ms']:.3f}/"
                         f"{lk['rtt_p999_ms']:.3f} ms, worst gap between commands "
                         f"{lk['worst_command_gap_ms']:.1f} ms, worst sim tick gap "
                         f"{lk['worst_tick_gap_ms']:.1f} ms")
            if lk.get("seconds"):
                lines.append(f"   per second: first {100 * lk['first_second_fraction']:.2f} %, "
                             f"worst {100 * lk['worst_second_fraction']:.2f} % (second "
                             f"{lk['worst_second']:.0f}), {lk['seconds_below_target']:.0f} of "
                             f"{lk['seconds']:.0f} below {100 * FRESH_TARGET:g} %; "
                             f"{lk['unpublished']:.0f} steps "
                             "never published (the sim's own stalls)")
        else:
            lines.append("   no link statistics (the sim did not report)")
        for line in ph.gc:
            lines.append(f"   garbage collections {line}")
        for name, (a, b, g) in sorted(ph.rss_growth(res["warmup"]).items()):
            lines.append(f"   RSS {name}: {a:.1f} -> {b:.1f} MB after warm-up ({g:+.2f} %, "
                         "target <= 5 %)")
    total = sum(res["bag_counts"].values())
    lines.append(f"== bag {res['bag']}: {total} messages, "
                 + ("complete (rosbags counts = metadata = messages read)" if res["bag_complete"]
                    else f"INCOMPLETE: {res['bag_note']}"))
    return "\n".join(lines)


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(prog="python -m benchmarks.soak", description=__doc__.split(
        "\n\n")[0])
    ap.add_argument("--duration", type=float, default=600.0, help="controlled time [s]")
    ap.add_argument("--echo", type=float, default=45.0, help="the bare echo's run [s]")
    ap.add_argument("--out", help="output directory (default bags/soak_<time>)")
    ap.add_argument("--realtime-priority", type=int, default=50, metavar="N",
                    help="SCHED_FIFO priority of the loop's nodes, as a robot's control loop "
                         "runs (ros2_control's default 50); 0: normal priority (default 50)")
    args = ap.parse_args(argv)
    res = soak(args.duration, args.echo, args.out, realtime_priority=args.realtime_priority)
    print(report(res), flush=True)
    crashed = any(c != 0 for ph in (res["loop"], res["echo"]) for c in ph.codes.values())
    return 1 if crashed or not res["bag_complete"] else 0


if __name__ == "__main__":
    raise SystemExit(main())
