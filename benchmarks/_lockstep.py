"""The lockstep-loop benchmark shared by the unicycle and planar-UAV figures.

A probe subscribes to the sim's odometry while ``<loop>_sim`` (lockstep, 1 kHz) runs against a
controller in another process; the wall-clock interval between consecutive odometry messages is one
sim → controller → sim round trip (and one RK4 step). The probe takes the odometry's bytes on an
EventsExecutor (~50 µs of CPU a step): on a 2-core machine the loop's three processes share the
cores, and a probe that deserializes every message on a SingleThreadedExecutor (~170 µs a step,
the probe until 2026-12-24) slows the loop it times, the controller's runs more than the echo's.
The baseline controller is a bare rclpy echo (:func:`echo_main`) that answers each odometry
message with a fixed command, spun like our nodes.
"""
from __future__ import annotations

import os
import random
import signal
import subprocess
import sys
import time
from contextlib import contextmanager
from pathlib import Path

import numpy as np

from fblin_ros import topics

BIN = Path(sys.executable).parent

#: loop → (command type, command topic, controller node name, extra sim parameters)
LOOPS = {
    "unicycle": ("geometry_msgs.msg:Twist", topics.CMD_VEL, "unicycle_controller", []),
    "planar_uav": ("geometry_msgs.msg:WrenchStamped", topics.CMD_WRENCH,
                   "planar_uav_controller",
                   ["-p", "initial_state:=[0.0, 1.5, 0.0, 0.0, 0.0, 0.0]"]),
}


def echo_command(loop: str, queue: str = "latest", out: Path | None = None) -> list[str]:
    """The command line of the bare echo for ``loop`` (timing its publish into ``out``)."""
    return [sys.executable, "-c", "from benchmarks._lockstep import echo_main; "
            f"echo_main({loop!r}, {queue!r}, {None if out is None else str(out)!r})"]


def echo_main(loop: str, queue: str = "latest", out: str | None = None) -> int:
    """odom → a fixed command (a zero Twist, or the hover wrench), no law: the baseline.

    ``queue="latest"`` subscribes with the controllers' own QoS (``LATEST_QOS``, newest only),
    ``"deep"`` with the publishers' deep history (``CONTROL_QOS``). With ``out``, the median
    time of its publish call [µs] is written there (JSON) at exit."""
    import importlib

    from nav_msgs.msg import Odometry
    from rclpy.node import Node

    from fblin_ros.plants.planar_uav import PlanarUAVParams
    from fblin_ros.ros.qos import CONTROL_QOS, LATEST_QOS
    from fblin_ros.ros.runner import run

    type_path, topic, name, _ = LOOPS[loop]
    module, cls = type_path.split(":")
    cmd_type = getattr(importlib.import_module(module), cls)
    sub_qos = LATEST_QOS if queue == "latest" else CONTROL_QOS

    class Echo(Node):
        def __init__(self) -> None:
            super().__init__(name)
            self.pub = self.create_publisher(cmd_type, topic, CONTROL_QOS)
            self.msg = cmd_type()
            if loop == "planar_uav":  # the hover wrench of the default vehicle
                self.msg.header.frame_id = "base_link"
                self.msg.wrench.force.z = PlanarUAVParams().hover_thrust
            self.create_subscription(Odometry, topics.ODOM, self.on_odom, sub_qos)

        def on_odom(self, _msg) -> None:
            if out is None:
                self.pub.publish(self.msg)
                return
            t0 = time.perf_counter()
            self.pub.publish(self.msg)
            spent.append(time.perf_counter() - t0)

    spent: list[float] = []
    code = run(Echo, ["echo"])
    if out is not None and len(spent) > 10:
        import json

        Path(out).write_text(json.dumps(
            {"publish the command": float(np.median(spent[len(spent) // 10:]) * 1e6)}))
    return code


@contextmanager
def private_domain():
    """A random ROS_DOMAIN_ID and localhost discovery for this process and its children."""
    keys = ("ROS_DOMAIN_ID", "ROS_AUTOMATIC_DISCOVERY_RANGE")
    saved = {k: os.environ.get(k) for k in keys}
    os.environ.update(ROS_DOMAIN_ID=str(random.randint(101, 199)),
                      ROS_AUTOMATIC_DISCOVERY_RANGE="LOCALHOST")
    try:
        yield dict(os.environ, PYTHONUNBUFFERED="1")
    finally:
        for k, v in saved.items():
            if v is None:
                os.environ.pop(k, None)
            else:
                os.environ[k] = v


#: the probes :func:`lockstep_intervals` can watch the loop with: ``events-raw`` (the default)
#: takes each odometry's bytes on an EventsExecutor, as our nodes spin; ``single`` deserializes
#: it on a SingleThreadedExecutor (the probe before 2026-12-24: ~170 µs of CPU per step on this
#: 2-core VM, three times what the loop's controller spends, so it slowed the loop it timed)
PROBES = ("events-raw", "single")


def lockstep_intervals(loop: str, controller_cmd: list[str], steps: int, env: dict,
                       sim_prefix: tuple[str, ...] = (), probe: str = PROBES[0],
                       cpu: list[float] | None = None) -> np.ndarray:
    """Wall-clock intervals [s] between consecutive odometry messages of a ``steps``-step
    lockstep run of ``<loop>_sim`` at 1 kHz against ``controller_cmd``, warm-up tenth dropped,
    as ``probe`` (:data:`PROBES`) sees them; ``cpu`` gets the probe process's CPU time per step
    [µs] appended. ``sim_prefix`` goes before the sim's command (``chrt -f 50``)."""
    import rclpy
    from nav_msgs.msg import Odometry
    from rclpy.context import Context
    from rclpy.executors import SingleThreadedExecutor
    from rclpy.experimental.events_executor import EventsExecutor

    from fblin_ros.ros.qos import CONTROL_QOS

    if probe not in PROBES:
        raise ValueError(f"probe must be one of {list(PROBES)}, got {probe!r}")
    sim_cmd = [*sim_prefix, str(BIN / f"{loop}_sim"), "--ros-args", "-p", "publish_period:=0.001",
               "-p", "dt:=0.001", "-p", f"duration:={steps / 1000.0}",
               "-p", "wait_for_subscribers:=2", *LOOPS[loop][3]]
    ctx = Context()
    rclpy.init(context=ctx)
    node = rclpy.create_node(f"{loop}_bench_probe", context=ctx)
    raw = probe == "events-raw"
    ex = (EventsExecutor if raw else SingleThreadedExecutor)(context=ctx)
    ex.add_node(node)
    arrivals: list[float] = []
    node.create_subscription(Odometry, topics.ODOM,
                             lambda m: arrivals.append(time.perf_counter()), CONTROL_QOS,
                             raw=raw)
    cpu0 = time.process_time()
    children = [subprocess.Popen(cmd, env=env, stdout=subprocess.DEVNULL,
                                 stderr=subprocess.DEVNULL) for cmd in (controller_cmd, sim_cmd)]
    try:
        deadline = time.monotonic() + 120.0
        while children[1].poll() is None and time.monotonic() < deadline:
            ex.spin_once(timeout_sec=0.01)
        if cpu is not None:
            cpu.append((time.process_time() - cpu0) / max(1, len(arrivals)) * 1e6)
        t_end = time.monotonic() + 0.5
        while time.monotonic() < t_end:
            ex.spin_once(timeout_sec=0.01)
    finally:
        for c in children:
            if c.poll() is None:
                c.send_signal(signal.SIGINT)
                try:
                    c.wait(5)
                except subprocess.TimeoutExpired:
                    c.kill()
                    c.wait(5)
        ex.shutdown()
        node.destroy_node()
        rclpy.shutdown(context=ctx)
    a = np.array(arrivals)
    return np.diff(a[len(a) // 10:])


#: loop → the controller node class, "module:Class"
NODES = {"unicycle": "fblin_ros.ros.unicycle_node:UnicycleControllerNode",
         "planar_uav": "fblin_ros.ros.planar_uav_node:PlanarUAVNode"}
#: the in-loop stages :func:`timed_main` times, in the order of the state callback
STAGES = ("parse (odometry → state)", "checks (stamp, age)", "controller.update (law + hold)",
          "to the publish", "publish the command", "after the command, in the callback "
          "(watchdog, bookkeeping)", "between callbacks (idle, executor, take, the deferred work)",
          "after the command, deferred (the hold's rate, telemetry, age, diagnostics)")


def timed_command(loop: str, out: Path, args: list[str]) -> list[str]:
    """The command line of the controller of ``loop`` with per-stage timers (:func:`timed_main`)
    writing their per-state medians to ``out`` (JSON) at exit."""
    return [sys.executable, "-c", "import sys; from benchmarks._lockstep import "
            f"timed_main; sys.exit(timed_main({loop!r}, {str(out)!r}, sys.argv[1:]))",
            "--ros-args", *args]


def timed_main(loop: str, out: str, args: list[str]) -> int:
    """Run the controller node of ``loop`` (``runner.run``, as its executable does) with
    ``time.perf_counter`` stamps at the callback's stage boundaries: what each stage costs in
    the running loop, where caches are cold between states (the hot figures of
    ``benchmarks.cycle`` are 2-4x smaller). The timers add ~1 µs per state."""
    import importlib
    import json

    from fblin_ros.ros.runner import run

    module, cls = NODES[loop].split(":")
    base = getattr(importlib.import_module(module), cls)
    pc = time.perf_counter
    rows: list[list[float]] = []
    deferred: list[float] = []

    class Timed(base):
        def __init__(self, *a, **kw) -> None:
            super().__init__(*a, **kw)
            self._marks: list[float] = []
            update = self.controller.update

            def timed_update(t, x):
                self._marks.append(pc())
                ev = update(t, x)
                self._marks.append(pc())
                return ev
            self.controller.update = timed_update

        def _on_state(self, msg) -> None:
            self._marks = [pc()]
            super()._on_state(msg)
            self._marks.append(pc())
            rows.append(self._marks)

        def run_after_command(self) -> None:
            t0 = pc()
            pending = self._after is not None
            super().run_after_command()
            if pending:
                deferred.append(pc() - t0)

        def parse_state_cdr(self, buf):
            r = super().parse_state_cdr(buf)
            self._marks.append(pc())
            return r

        def parse_state(self, msg):  # message_io rclpy: rclpy deserialized it before the call
            r = super().parse_state(msg)
            self._marks.append(pc())
            return r

        def publish_command(self, u, *stamp) -> None:  # the mobile nodes' take a stamp
            self._marks.append(pc())
            super().publish_command(u, *stamp)
            self._marks.append(pc())

    code = run(Timed, args)
    a = np.array([r for r in rows if len(r) == 7])
    a = a[len(a) // 10:]
    if len(a) > 10:
        stages = [np.diff(a, axis=1)[:, i] for i in range(6)]
        stages.append(a[1:, 0] - a[:-1, -1])
        stages.append(np.array(deferred[len(deferred) // 10:] or [np.nan]))
        Path(out).write_text(json.dumps({s: float(np.median(v) * 1e6)
                                         for s, v in zip(STAGES, stages)}))
    return code


def _ratio_rounds(loop: str, ctl_cmd: list[str], steps: int, env: dict, rounds: int,
                  prefix: tuple[str, ...] = (), probe: str = PROBES[0]
                  ) -> dict[str, np.ndarray] | None:
    """p50 and p99 [µs] of ``rounds`` interleaved echo / controller runs (None if one did not
    run), every process of the loop (sim, echo or controller) started with ``prefix``, and the
    probe's CPU per step [µs] (``cpu``)."""
    out: dict[str, list[float]] = {"echo50": [], "ctl50": [], "echo99": [], "ctl99": [],
                                   "cpu": []}
    for _ in range(rounds):
        for k, cmd in (("echo", echo_command(loop, "latest")), ("ctl", ctl_cmd)):
            iv = lockstep_intervals(loop, [*prefix, *cmd], steps, env, sim_prefix=prefix,
                                    probe=probe, cpu=out["cpu"])
            if len(iv) < 100:
                return None
            a, b = np.percentile(iv, [50, 99]) * 1e6
            out[f"{k}50"].append(a)
            out[f"{k}99"].append(b)
    return {k: np.array(v) for k, v in out.items()}


def lockstep_rows(loop: str, label: str, args: list[str], steps: int = 3000,
                  rounds: int = 5, priority: int = 50) -> list:
    """The lockstep figures of ``loop`` against the bare echo: ``rounds`` interleaved runs of
    each (the machine's load moves the echo itself by ±15 % between runs), the p50 ratio
    taken within each round and its median reported; three rounds more with the earlier probe
    (:data:`PROBES`) for comparison; then one run of the controller with stage timers
    (:func:`timed_main`) for the in-loop breakdown. Where this process may use SCHED_FIFO the
    rounds are repeated with sim, echo, controller and probe at ``priority``."""
    import json
    import tempfile

    from benchmarks import Row
    from fblin_ros.ros.runner import normal_scheduling, set_realtime_priority

    ctl_cmd = [str(BIN / f"{LOOPS[loop][2]}"), "--ros-args", *args]
    fifo = set_realtime_priority(priority)[1] is None
    normal_scheduling()
    chrt = ("chrt", "-f", str(priority))
    with private_domain() as env:
        r = _ratio_rounds(loop, ctl_cmd, steps, env, rounds)
        if r is None:
            return [Row(f"{label} lockstep over DDS", float("nan"), "steps/s",
                        note="the loop did not run")]
        # the probe before 2026-12-24, for comparison: the figures of earlier README tables
        r_single = _ratio_rounds(loop, ctl_cmd, steps, env, 3, probe="single")
        rf = None
        if fifo:  # the probe too: at normal priority it is starved and sees bursts
            set_realtime_priority(priority)
            try:
                rf = _ratio_rounds(loop, ctl_cmd, steps, env, rounds, chrt)
            finally:
                normal_scheduling()
        with tempfile.TemporaryDirectory() as tmp:
            out = Path(tmp) / "stages.json"
            lockstep_intervals(loop, timed_command(loop, out, args), steps, env)
            stages = json.loads(out.read_text()) if out.exists() else {}
            echo_out = Path(tmp) / "echo.json"
            lockstep_intervals(loop, echo_command(loop, "latest", echo_out), steps, env)
            echo_stages = json.loads(echo_out.read_text()) if echo_out.exists() else {}
    rows = []
    for where, x in (("", r), (f" at SCHED_FIFO {priority}", rf)):
        if x is None:
            rows.append(Row(f"{label} lockstep at SCHED_FIFO: not measured", 0.0, "",
                            note="this process may not use SCHED_FIFO"))
            continue
        if not where and r_single is not None:
            rows.append(Row(
                f"{label} lockstep p50, controller / echo, the earlier probe (deserializing on "
                "a SingleThreadedExecutor)",
                float(np.median(r_single["ctl50"] / r_single["echo50"])), "×",
                note=f"its CPU {np.median(r_single['cpu']):.0f} µs per step, the probe's now "
                     f"{np.median(x['cpu']):.0f} µs; controller "
                     f"{np.median(r_single['ctl50']):.0f} µs, echo "
                     f"{np.median(r_single['echo50']):.0f} µs"))
        r50 = float(np.median(x["ctl50"] / x["echo50"]))
        r99 = float(np.median(x["ctl99"] / x["echo99"]))
        e50 = x["echo50"]
        rows += [
            Row(f"{label} lockstep step round trip p50{where}, controller / echo", r50, "×",
                1.10, note=f"median of {rounds} interleaved rounds' ratios; controller "
                           f"{np.median(x['ctl50']):.0f} µs, echo {np.median(e50):.0f} µs "
                           f"(echo {e50.min():.0f}-{e50.max():.0f} µs over the rounds)"
                           + (", sim, echo, controller and probe at SCHED_FIFO" if where else "")),
            Row(f"{label} lockstep step round trip p99{where}, controller / echo", r99, "×",
                1.25, note=f"controller {np.median(x['ctl99']):.0f} µs, echo "
                           f"{np.median(x['echo99']):.0f} µs"),
        ]
    rows += [Row(f"{label} in the loop: {name}", us, "µs",
                 note="median per state, controller with stage timers"
                 + (f"; the echo's: {echo_stages[name]:.1f} µs" if name in echo_stages else ""))
             for name, us in stages.items()]
    return rows
