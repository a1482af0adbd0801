"""Computed torque: law evaluation, headless simulation, and the DDS round trip at 1 kHz.

Targets: the 7-DOF law ≤ 6 µs; the headless 7-DOF sim ≥ 30× real time; the controller's
round trip ≤ 1.10× a bare rclpy echo measured in the same run (one process and two). The
law with joint damping cancelled ≤ 1.1× the law without, on the same 7-DOF arm. The
control cycle with the predictive hold within a tenth of the 1 ms period (the predictor's cost
per cycle stated), the round trip with the zoh hold beside it.
"""
from __future__ import annotations

import os
import subprocess
import sys
import time

import numpy as np

from benchmarks import Row, hold_rows, time_call
from fblin_ros.paths import package_config_dir

CONFIG = package_config_dir()
ARMS = {
    "2-link": (CONFIG / "robots/two_link.urdf", np.array([0.3, 0.4])),
    "7-DOF": (CONFIG / "robots/panda_arm.urdf", np.array([0.0, 0.2, 0.0, -1.5, 0.0, 1.8, 0.7])),
}


def _controller(arm, hold: str = "predictive"):
    from fblin_ros.laws.computed_torque import ComputedTorqueController, joint_gains
    from fblin_ros.plants.manipulator import ManipulatorModel
    from fblin_ros.references.joint import JointSinusoid

    urdf, offset = ARMS[arm]
    model = ManipulatorModel.from_urdf(urdf)
    ref = JointSinusoid(offset=offset, amplitude=0.3, frequency=0.4)
    return model, ComputedTorqueController(model, ref, joint_gains(n=model.n, kp=100.0, kd=20.0),
                                           hold=hold)


def law_rows() -> list[Row]:
    import pinocchio as pin

    from fblin_ros.laws.computed_torque import computed_torque

    rows = []
    for arm in ARMS:
        model, ctl = _controller(arm)
        n = model.n
        q, v = ARMS[arm][1] + 0.05, np.full(n, 0.1)
        x = np.concatenate([q, v])
        ref = ctl.reference.derivatives(0.3)
        a = np.zeros(n)
        t_rnea = time_call(lambda: pin.rnea(model.model, model.data, q, v, a))
        t_law = time_call(lambda: computed_torque(model, q, v, ref, ctl.gains))
        t_eval = time_call(lambda: ctl.evaluate(0.3, x, np.zeros(0)))
        rows.append(Row(f"{arm}: pinocchio rnea (baseline)", t_rnea * 1e6, "µs"))
        rows.append(Row(f"{arm}: computed-torque law (7),(10)", t_law * 1e6, "µs",
                        target=6.0 if arm == "7-DOF" else None))
        rows.append(Row(f"{arm}: controller.evaluate (reference + law + saturation)",
                        t_eval * 1e6, "µs"))
    return rows


def damping_rows(rounds: int = 300) -> list[Row]:
    """The 7-DOF law (7), (10) with the URDF joint damping cancelled (``D q̇`` in the RNEA
    result) against the same law on the same arm without damping; target ≤ 1.1×. The damping is
    the xArm7's (10, 10, 5, 5, 5, 2, 2 N·m·s/rad) put on the Panda arm of the 7-DOF rows; the
    two are timed interleaved, ``rounds`` times; each figure is the best of its rounds (on a
    shared machine the least disturbed one), the ratio that of the best figures."""
    from fblin_ros.laws.computed_torque import computed_torque
    from fblin_ros.plants.manipulator import ManipulatorModel

    _, ctl = _controller("7-DOF")
    base = ctl.model
    damped = ManipulatorModel(base.model, damping=np.array([10, 10, 5, 5, 5, 2, 2.0]))
    bare = ManipulatorModel(base.model, damping=np.zeros(7))
    q, v = ARMS["7-DOF"][1] + 0.05, np.full(7, 0.1)
    ref = ctl.reference.derivatives(0.3)
    calls = {"law": lambda: computed_torque(damped, q, v, ref, ctl.gains),
             "law_bare": lambda: computed_torque(bare, q, v, ref, ctl.gains),
             "before": lambda: _law_before_damping(bare, q, v, ref, ctl.gains)}
    best = {k: np.inf for k in calls}
    for _ in range(rounds):  # short alternating batches: the best is the least disturbed
        for k, fn in calls.items():
            t0 = time.perf_counter()
            for _ in range(200):
                fn()
            best[k] = min(best[k], (time.perf_counter() - t0) / 200)
    ratio = best["law"] / best["law_bare"]
    return [Row("7-DOF: computed-torque law without damping (baseline)",
                best["law_bare"] * 1e6, "µs"),
            Row("7-DOF: computed-torque law with joint damping D q̇ cancelled",
                best["law"] * 1e6, "µs"),
            Row("7-DOF: law with damping / without", ratio, "×", target=1.1,
                note=f"best of {rounds} alternating batches of 200 calls each"),
            Row("7-DOF: law with damping / the law before damping support", best["law"]
                / best["before"], "×", note="the law without a damping term, same batches")]


def _law_before_damping(model, q, qd, ref, gains):
    """The computed-torque law as it was before joint damping, a baseline only."""
    z = np.concatenate([q, qd])
    z -= ref[:2].reshape(-1)
    v = ref[2] - gains.kd * z[q.size:] - gains.kp * z[: q.size]
    return model.rigid_inverse_dynamics(q, qd, v), z


def sim_rows() -> list[Row]:
    from fblin_ros.integrate import held_input_stepper
    from fblin_ros.plants.manipulator import ManipulatorModel, ManipulatorPlant
    from fblin_ros.sim import simulate

    rows = []
    for arm in ARMS:
        model, ctl = _controller(arm)
        plant = ManipulatorPlant(ManipulatorModel.from_urdf(ARMS[arm][0]))
        x0 = np.concatenate([ARMS[arm][1], np.zeros(model.n)])
        t_final = 5.0
        # the sim node's own work: RK4 at 1 kHz with the command held (what manipulator_sim does)
        step, x, u = held_input_stepper(plant), x0.copy(), model.gravity(ARMS[arm][1])
        t0 = time.perf_counter()
        for k in range(int(t_final * 1000)):
            x = step(k * 1e-3, x, u, 1e-3)
        wall = time.perf_counter() - t0
        rows.append(Row(f"{arm}: headless sim, RK4 at 1 kHz (plant only)", t_final / wall,
                        "× real time", target=30.0 if arm == "7-DOF" else None, better="higher",
                        note=f"{int(t_final * 1000) / wall:.0f} steps/s"))
        t0 = time.perf_counter()
        run = simulate(plant=plant, controller=ctl, x0=x0, t_final=t_final, dt=1e-3,
                       mode="sampled")
        wall = time.perf_counter() - t0
        assert run.ok, run.message
        rows.append(Row(f"{arm}: closed loop in sim.py (sampled, plant + controller + record)",
                        t_final / wall, "× real time", better="higher",
                        note=f"{int(t_final * 1000) / wall:.0f} steps/s, predictive hold"))
        rows += hold_rows(arm, lambda hold, arm=arm: _controller(arm, hold)[1],
                          run.t[:1000], run.x[:1000], budget=100.0)
    return rows


# -- DDS round trip ---------------------------------------------------------------------------
#: the Panda's setpoint in the round-trip benchmark; the ping's states sit on it (a tracking
#: controller, not one saturated by a constant 1.7 rad error, is what is timed)
PANDA_SETPOINT = [0.0, 0.2, 0.0, -1.5, 0.0, 1.8, 0.7]


def _ping(context, n_joints: int, names, duration: float, executor_nodes=(),
          position=None):
    """Publish joint_states on a 1 kHz grid; time each command's arrival after its state.

    One state is outstanding at a time: the next goes out at the first tick after the answer
    (a tick that finds the state still unanswered is counted late and skipped). A command is
    then always the answer to the state it is timed against — at 1 kHz without this, a
    responder slower than the period answers state k after k+1 went out and its round trip
    reads short. Returns ``(round trips [s], late ticks, states sent)``.
    """
    import rclpy
    from rclpy.experimental.events_executor import EventsExecutor
    from sensor_msgs.msg import JointState
    from std_msgs.msg import Float64MultiArray

    from fblin_ros import topics
    from fblin_ros.ros.conversions import sec_to_stamp
    from fblin_ros.ros.qos import CONTROL_QOS, LATEST_QOS

    node = rclpy.create_node("ping", context=context)
    pub = node.create_publisher(JointState, topics.JOINT_STATES, CONTROL_QOS)
    rtts: list[float] = []
    state = {"sent": None, "k": 0, "missed": 0}

    def on_cmd(_msg):
        if state["sent"] is not None:
            rtts.append(time.perf_counter() - state["sent"])
            state["sent"] = None

    node.create_subscription(Float64MultiArray, topics.EFFORT_COMMANDS, on_cmd, LATEST_QOS)
    msg = JointState()
    msg.name = list(names)
    msg.position = [0.1] * n_joints if position is None else [float(v) for v in position]
    msg.velocity = [0.0] * n_joints
    ex = EventsExecutor(context=context)
    ex.add_node(node)
    for other in executor_nodes:
        ex.add_node(other)
    t_end = time.monotonic() + 20
    while pub.get_subscription_count() < 1 and time.monotonic() < t_end:
        ex.spin_once(timeout_sec=0.01)
    # warm up, then 1 kHz: a state every millisecond (a tick whose answer is late is missed)
    period = 1e-3
    t_next = time.perf_counter() + 0.5
    t_stop = t_next + duration
    warm_end = t_next
    while time.perf_counter() < t_stop:
        now = time.perf_counter()
        if now >= t_next:
            t_next += period
            if now - t_next > 0.01:  # fell far behind (a stall): skip ahead
                t_next = now + period
            if state["sent"] is not None:
                if now > warm_end:
                    state["missed"] += 1
                if now - state["sent"] < 0.5:  # still waiting for this state's answer
                    ex.spin_once(timeout_sec=max(0.0, min(period, t_next - now)))
                    continue
            state["k"] += 1
            msg.header.stamp = sec_to_stamp(state["k"] * period)
            state["sent"] = time.perf_counter()
            pub.publish(msg)
        ex.spin_once(timeout_sec=max(0.0, min(period, t_next - time.perf_counter())))
    ex.shutdown()
    node.destroy_node()
    if state["k"] > 0 and rtts:
        rtts = rtts[len(rtts) // 10:]  # drop the warm-up tenth
    return np.array(rtts), state["missed"], state["k"]


def _round_trip(kind: str, where: str, duration: float = 3.0, extra: tuple[str, ...] = (),
                realtime_priority: int = 0, cpus: tuple[int, int] | None = None):
    """Round trips of ``kind`` (controller or echo) ``where`` (one or two processes); with
    ``realtime_priority`` the responder and this process (the ping and its DDS threads) run at
    SCHED_FIFO, as a robot's loop; with ``cpus`` (two processes) the ping and its DDS threads
    run on ``cpus[0]``, the responder on ``cpus[1]`` (each process on its own core)."""
    import rclpy
    from rclpy.context import Context

    from fblin_ros.ros.runner import normal_scheduling, set_realtime_priority

    dom = 150 + (os.getpid() % 50)
    env = dict(os.environ, ROS_DOMAIN_ID=str(dom), ROS_AUTOMATIC_DISCOVERY_RANGE="LOCALHOST")
    os.environ.update(ROS_DOMAIN_ID=str(dom), ROS_AUTOMATIC_DISCOVERY_RANGE="LOCALHOST")
    names = [f"panda_joint{i}" for i in range(1, 8)]
    params = ["-p", f"urdf:={CONFIG / 'robots/panda_arm.urdf'}", "-p", "kp:=[100.0]",
              "-p", "kd:=[20.0]", "-p", "reference.type:=setpoint", "-p",
              f"reference.offset:={PANDA_SETPOINT}", "-p",
              "diagnostics_period:=0.5", "-p", "state_timeout:=5.0", "-p",
              f"realtime_priority:={realtime_priority}", *extra]
    module = ("fblin_ros.ros.computed_torque_node" if kind == "controller"
              else "benchmarks._echo")
    ctx = Context()
    proc = None
    if where == "two processes":
        affinity = os.sched_getaffinity(0)
        if cpus is not None:  # before init: the context's DDS threads inherit it
            os.sched_setaffinity(0, {cpus[0]})
        rclpy.init(context=ctx, domain_id=dom)
        pin = ("taskset", "-c", str(cpus[1])) if cpus is not None else ()
        proc = subprocess.Popen([*pin, sys.executable, "-m", module, "--ros-args", *params],
                                env=env, stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)
        try:
            if realtime_priority:
                set_realtime_priority(realtime_priority)
            rtts, missed, sent = _ping(ctx, 7, names, duration, position=PANDA_SETPOINT)
        finally:
            normal_scheduling()
            proc.send_signal(2)
            proc.wait(10)
            rclpy.try_shutdown(context=ctx)
            os.sched_setaffinity(0, affinity)
    else:
        rclpy.init(context=ctx, domain_id=dom, args=["bench", "--ros-args", *params])
        if kind == "controller":
            from fblin_ros.ros.computed_torque_node import ComputedTorqueNode

            node = ComputedTorqueNode(context=ctx)
        else:
            from benchmarks._echo import EchoNode

            node = EchoNode(context=ctx)
        try:
            if realtime_priority:
                set_realtime_priority(realtime_priority)
            rtts, missed, sent = _ping(ctx, 7, names, duration, executor_nodes=(node,),
                                       position=PANDA_SETPOINT)
        finally:
            normal_scheduling()
            node.destroy_node()
            rclpy.try_shutdown(context=ctx)
    return rtts, missed, sent


def dds_rows(rounds: int = 5, duration: float = 1.5) -> list[Row]:
    """Echo, controller and controller without telemetry, interleaved over ``rounds`` short runs
    (a shared machine's speed drifts between runs); each figure is the median of its rounds
    (5: the unpinned two-process p99 ratio spans 0.75-1.40x between rounds, and a median of
    3 read 1.11x, 1.235x and 1.345x in three runs of one day)."""
    import gc

    kinds = (("echo", "echo", ()), ("controller", "controller", ()),
             ("raw echo", "echo", ("-p", "raw:=true")),
             ("rclpy io", "controller", ("-p", "message_io:=rclpy")),
             ("zoh hold", "controller", ("-p", "hold:=zoh")),
             ("no telemetry", "controller", ("-p", "telemetry_every:=0")))
    # one process: the executor runs a callback's work after its publish before the ping's
    # answer unless it is deferred (the controller nodes' run_after_command)
    probes = (("echo, 30 µs after, in the callback", "echo", ("-p", "after_us:=30.0")),
              ("echo, 30 µs after, deferred", "echo", ("-p", "after_us:=30.0", "-p",
                                                       "defer_after:=true")))
    rows = []
    for where in ("one process", "two processes"):
        these = kinds + probes if where == "one process" else kinds
        p50s: dict[str, list[float]] = {k: [] for k, _, _ in these}
        p99s: dict[str, list[float]] = {k: [] for k, _, _ in these}
        late: dict[str, list[int]] = {k: [] for k, _, _ in these}
        for _ in range(rounds):
            for name, kind, extra in these:
                gc.collect()
                gc.freeze()
                rtts, missed, sent = _round_trip(kind, where, duration, extra)
                gc.unfreeze()
                p50s[name].append(np.percentile(rtts, 50) * 1e6)
                p99s[name].append(np.percentile(rtts, 99) * 1e6)
                late[name].append(missed)
        med = {k: float(np.median(v)) for k, v in p50s.items()}
        p99 = {k: float(np.median(v)) for k, v in p99s.items()}
        ratio = float(np.median(np.array(p50s["controller"]) / np.array(p50s["echo"])))
        ratio_nt = float(np.median(np.array(p50s["no telemetry"]) / np.array(p50s["echo"])))
        ratio_raw = float(np.median(np.array(p50s["raw echo"]) / np.array(p50s["echo"])))
        r99 = np.array(p99s["controller"]) / np.array(p99s["echo"])
        ratio99 = float(np.median(r99))
        rows += [
            Row(f"DDS round trip, {where}: bare rclpy echo p50", med["echo"], "µs",
                note=f"p99 {p99['echo']:.0f} µs, {sum(late['echo'])} ticks late"),
            Row(f"DDS round trip, {where}: computed_torque p50", med["controller"], "µs",
                note=f"p99 {p99['controller']:.0f} µs, {sum(late['controller'])} ticks late, "
                     f"predictive hold"),
            Row(f"DDS round trip, {where}: computed_torque with rclpy messages p50",
                med["rclpy io"], "µs",
                note=f"p99 {p99['rclpy io']:.0f} µs, message_io rclpy (the default: cdr)"),
            Row(f"DDS round trip, {where}: computed_torque with the zoh hold p50",
                med["zoh hold"], "µs",
                note=f"p99 {p99['zoh hold']:.0f} µs, {sum(late['zoh hold'])} ticks late"),
            Row(f"DDS round trip, {where}: controller / echo (p50)", ratio, "×", target=1.10,
                note=f"median of {rounds} interleaved runs"),
            Row(f"DDS round trip, {where}: controller / echo (p99)", ratio99, "×", target=1.25,
                note=f"median of {rounds} interleaved runs' ratios (range "
                     f"{r99.min():.2f}-{r99.max():.2f})"),
            Row(f"DDS round trip, {where}: echo on CDR bytes / echo (p50)", ratio_raw, "×",
                note=f"the floor of a Python node (no message conversion): "
                     f"{med['raw echo']:.0f} µs"),
            Row(f"DDS round trip, {where}: controller without telemetry / echo (p50)",
                ratio_nt, "×", note="telemetry_every 0"),
        ]
        rows += [Row(f"DDS round trip, {where}: {name} p50", med[name], "µs",
                     note=f"the bare echo {med['echo']:.0f} µs, in the same rounds")
                 for name, _, _ in these if name.startswith("echo, ")]
    return rows + dds_pinned_rows(rounds, duration) + dds_fifo_rows(rounds, duration)


def dds_pinned_rows(rounds: int = 5, duration: float = 1.5) -> list[Row]:
    """Echo, controller and the zoh controller, two processes, the ping on one core and the
    responder on another (``taskset``), at normal priority: where the scheduler moves them the
    echo's own p50 moves by half between rounds (the ratios above span ±25 %); pinned, the
    rounds agree to a few per cent. None when this process has fewer than two CPUs."""
    import gc
    import shutil

    cpus = sorted(os.sched_getaffinity(0))
    if len(cpus) < 2 or shutil.which("taskset") is None:
        return [Row("DDS round trip, two processes on their own cores: not measured", 0.0, "",
                    note="fewer than two CPUs, or no taskset")]
    pair = (cpus[0], cpus[1])
    kinds = (("echo", "echo", ()), ("controller", "controller", ()),
             ("zoh hold", "controller", ("-p", "hold:=zoh")))
    p50s: dict[str, list[float]] = {k: [] for k, _, _ in kinds}
    p99s: dict[str, list[float]] = {k: [] for k, _, _ in kinds}
    for _ in range(rounds):
        for name, kind, extra in kinds:
            gc.collect()
            gc.freeze()
            rtts, _missed, _sent = _round_trip(kind, "two processes", duration, extra, cpus=pair)
            gc.unfreeze()
            p50s[name].append(np.percentile(rtts, 50) * 1e6)
            p99s[name].append(np.percentile(rtts, 99) * 1e6)
    e50, e99 = np.array(p50s["echo"]), np.array(p99s["echo"])
    r50 = np.array(p50s["controller"]) / e50
    rz = np.array(p50s["zoh hold"]) / e50
    r99 = np.array(p99s["controller"]) / e99
    where = f"two processes on cores {pair[0]} and {pair[1]}"
    return [
        Row(f"DDS round trip, {where}: controller / echo (p50)", float(np.median(r50)), "×",
            target=1.10, note=f"median of {rounds} interleaved rounds' ratios (range "
                              f"{r50.min():.2f}-{r50.max():.2f}); controller "
                              f"{np.median(p50s['controller']):.0f} µs, echo "
                              f"{np.median(e50):.0f} µs ({e50.min():.0f}-{e50.max():.0f})"),
        Row(f"DDS round trip, {where}: controller / echo (p99)", float(np.median(r99)), "×",
            target=1.25, note=f"controller {np.median(p99s['controller']):.0f} µs, echo "
                              f"{np.median(e99):.0f} µs"),
        Row(f"DDS round trip, {where}: zoh controller / echo (p50)", float(np.median(rz)), "×",
            note=f"range {rz.min():.2f}-{rz.max():.2f}"),
    ]


def dds_fifo_rows(rounds: int = 3, duration: float = 1.5, priority: int = 50) -> list[Row]:
    """Echo and controller, two processes, both (and the ping) at SCHED_FIFO ``priority`` — as a
    robot's loop runs (``realtime_priority``); none when this process may not use SCHED_FIFO."""
    import gc

    from fblin_ros.ros.runner import normal_scheduling, set_realtime_priority

    if set_realtime_priority(priority)[1] is not None:
        return [Row("DDS round trip at SCHED_FIFO: not measured", 0.0, "",
                    note="this process may not use SCHED_FIFO")]
    normal_scheduling()
    p50s: dict[str, list[float]] = {"echo": [], "controller": []}
    p99s: dict[str, list[float]] = {"echo": [], "controller": []}
    for _ in range(rounds):
        for kind in p50s:
            gc.collect()
            gc.freeze()
            rtts, _missed, _sent = _round_trip(kind, "two processes", duration,
                                               realtime_priority=priority)
            gc.unfreeze()
            p50s[kind].append(np.percentile(rtts, 50) * 1e6)
            p99s[kind].append(np.percentile(rtts, 99) * 1e6)
    med = {k: float(np.median(v)) for k, v in p50s.items()}
    p99 = {k: float(np.median(v)) for k, v in p99s.items()}
    r50 = float(np.median(np.array(p50s["controller"]) / np.array(p50s["echo"])))
    r99 = float(np.median(np.array(p99s["controller"]) / np.array(p99s["echo"])))
    where = f"two processes at SCHED_FIFO {priority}"
    return [
        Row(f"DDS round trip, {where}: computed_torque p50", med["controller"], "µs",
            note=f"echo {med['echo']:.0f} µs; p99 {p99['echo']:.0f} / {p99['controller']:.0f} µs"),
        Row(f"DDS round trip, {where}: controller / echo (p50)", r50, "×", target=1.10,
            note=f"median of {rounds} interleaved runs"),
        Row(f"DDS round trip, {where}: controller / echo (p99)", r99, "×", target=1.25),
    ]


def run() -> list[Row]:
    return law_rows() + damping_rows() + sim_rows() + dds_rows()
