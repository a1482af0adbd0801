"""The computed-torque node's compiled steady state (``compiled_callback``,
:mod:`fblin_ros.ros.command_lane`) against its Python path: two nodes, one with the lane and one
without, take the same CDR bytes state by state; every command, reference, error and state-age
message they publish is the same byte for byte, and so is what they keep for the next state (the
hold's correction, period and last state, the controller's last evaluation, the stamp
statistics, the counters) — through noise, jittered stamps, duplicates, late and reset stamps,
gaps, NaNs, new layouts, saturation, gain and reference changes and deferred work left for the
next state. The lane must be what ran (its step count), and each state it handed back is
counted by reason."""
from __future__ import annotations

import math

import numpy as np
import pytest
from rclpy.serialization import deserialize_message, serialize_message

from conftest import CONFIG
from fblin_ros.bag.cdr import exact_cdr
from rosutil import overrides

PANDA = [f"panda_joint{i}" for i in range(1, 8)]
OFFSET = [0.0, 0.2, 0.0, -1.5, 0.0, 1.8, 0.7]
SINUSOID = dict(reference__type="sinusoid", reference__offset=OFFSET,
                reference__amplitude=[0.3], reference__frequency=[0.4])
SETPOINT = dict(reference__type="setpoint", reference__offset=OFFSET)


class Twins:
    """Two computed-torque nodes on the Panda, ``compiled_callback`` true and false, every
    publish recorded (bytes) instead of sent."""

    def __init__(self, peer, **params) -> None:
        from fblin_ros.ros.computed_torque_node import ComputedTorqueNode

        base = dict(urdf=str(CONFIG / "robots/panda_arm.urdf"), kp=[100.0], kd=[20.0],
                    state_timeout=1000.0, first_command_wait=0.0, diagnostics_period=0.0,
                    **SINUSOID)
        base.update(params)
        self.nodes, self.sent = [], []
        for lane in (True, False):
            node = peer.add(ComputedTorqueNode(
                context=peer.context, namespace=f"/lane_{str(lane).lower()}",
                parameter_overrides=overrides(compiled_callback=lane, **base)))
            box: dict[str, list] = {}
            pubs = {"cmd": node.cmd_pub, "age": node.age_pub,
                    "ref": node.telemetry.ref_pub, "err": node.telemetry.err_pub}
            for name, pub in pubs.items():
                pub.publish = box.setdefault(name, []).append
            self.nodes.append(node)
            self.sent.append(box)
        self.lane, self.python = self.nodes
        assert self.lane._lane is not None and self.python._lane is None
        self.ref = self.lane.controller.reference

    def state(self, k: int, noise: float = 1e-4, rng=None, jitter_ns: int = 0) -> bytes:
        """State k (1 kHz) of an arm tracking the reference 1 mrad off, with noise."""
        rng = rng or np.random.default_rng(k)
        qv = self.ref.derivatives(k * 1e-3)[:2] + 1e-3 + noise * rng.standard_normal((2, 7))
        from sensor_msgs.msg import JointState

        msg = JointState(name=PANDA, position=qv[0].tolist(), velocity=qv[1].tolist())
        msg.header.stamp.sec, msg.header.stamp.nanosec = divmod(
            k * 1_000_000 + jitter_ns, 1_000_000_000)
        return exact_cdr(serialize_message(msg), JointState)  # the wire's bytes

    def feed(self, buf: bytes, defer: bool = False) -> None:
        """Both nodes take ``buf``; their deferred work runs now unless ``defer`` (then the next
        state runs it first, as when it arrives before the executor gets to it)."""
        for node in self.nodes:
            node._on_state(buf)
            if not defer:
                node.run_after_command()
        self.assert_same(kept=not defer)  # the lane's bookkeeping waits for the deferred work

    def assert_same(self, kept: bool = True) -> None:
        a, b = self.sent
        assert a.keys() == b.keys()
        for name in a:
            if name == "age":  # time_ref is each node's own receive time: the stamps agree
                assert [m[:12] for m in a[name]] == [m[:12] for m in b[name]]
            else:
                assert a[name] == b[name], name
        if not kept:
            return
        kept = [self.kept(node) for node in self.nodes]
        for key in kept[0]:
            np.testing.assert_array_equal(kept[0][key], kept[1][key], err_msg=key)

    @staticmethod
    def kept(node) -> dict:
        ctl = node.controller
        hold = ctl._hold
        out = {"t_last": np.nan if ctl.t_last is None else ctl.t_last,
               "n_updates": node.n_updates, "n_rejected": node.n_rejected,
               "newest": np.nan if node.stamps.newest is None else node.stamps.newest,
               "gap": np.nan if node.stamps.gap is None else node.stamps.gap,
               "counts": list(node.stamps.counts.values()), "t0": node.t0 or 0.0,
               "last_u": [] if node._last_u is None else node._last_u,
               "x_last": [] if ctl.x_last is None else ctl.x_last}
        if ctl.last is not None:
            ev = ctl.last
            out.update(u=ev.u, error=ev.error, reference=ev.reference,
                       status=repr(sorted(ev.status.items())))
        if hold is not None:
            out.update(d=[] if hold.disturbance is None else hold.disturbance,
                       period=[np.nan if hold.period.value is None else hold.period.value],
                       intervals=list(hold.period._intervals),
                       x_prev=[] if hold._x_prev is None else hold._x_prev,
                       rate=[] if hold._rate_mid is None else hold._rate_mid,
                       rate_args=repr(hold._rate_args))
        return out

    @property
    def steps(self) -> int:
        return self.lane._lane.steps


def _message(names, position, velocity, k, frame="", effort=()):
    from sensor_msgs.msg import JointState

    msg = JointState(name=list(names), position=list(position), velocity=list(velocity),
                     effort=list(effort))
    msg.header.frame_id = frame
    msg.header.stamp.sec, msg.header.stamp.nanosec = divmod(k * 1_000_000, 1_000_000_000)
    return exact_cdr(serialize_message(msg), JointState)


@pytest.mark.parametrize("params", [
    pytest.param({}, id="sinusoid-predictive"),
    pytest.param(SETPOINT, id="setpoint-predictive"),
    pytest.param({"hold": "zoh"}, id="sinusoid-zoh"),
    pytest.param({"hold_refine": False}, id="predictive-unrefined"),
    pytest.param({"hold_correction": 0.0}, id="predictive-no-correction"),
    pytest.param({"joints": [PANDA[i] for i in (6, 0, 5, 1, 4, 2, 3)]}, id="command-order"),
])
def test_the_lane_sends_and_keeps_what_the_python_path_does(peer, params):
    twins = Twins(peer, **params)
    rng = np.random.default_rng(1)
    n = 300
    for k in range(1, n + 1):
        twins.feed(twins.state(k, rng=rng), defer=k % 7 == 0)
    # the first states (no period, no flow yet) are the Python path's; then the lane's
    assert twins.steps >= n - 20, twins.lane._lane.handed_back
    assert len(twins.sent[0]["cmd"]) == n


def test_jittered_stamps_move_the_period_and_the_lane_hands_those_states_back(peer):
    twins = Twins(peer)
    rng = np.random.default_rng(2)
    for k in range(1, 400):
        jitter = int(rng.integers(-100_000, 100_000)) if k % 3 == 0 else 0
        twins.feed(twins.state(k, rng=rng, jitter_ns=jitter))
    back = twins.lane._lane.handed_back
    assert back["period moved"] > 0 and twins.steps > 100, back


def test_bad_and_unusual_states_are_the_python_paths_and_the_lane_resumes(peer):
    """Duplicates, a late stamp, a NaN, a gap, a stamp reset, reordered names, an extra joint, a
    new frame, velocities swapped for efforts at the same length, bytes cut short: each is
    answered as the Python path answers it, and the lane takes the steady states after."""
    from sensor_msgs.msg import JointState

    twins = Twins(peer, max_gap=0.01, safe_mode="gravity")  # hold: braked by wall time
    k = 1000

    def run(count):
        nonlocal k
        for _ in range(count):
            k += 1
            twins.feed(twins.state(k))

    run(60)
    steps = twins.steps
    assert steps > 30
    dup = twins.state(k)
    twins.feed(dup)  # a duplicate: the last command again
    twins.feed(twins.state(k - 3))  # late: dropped
    run(5)
    qv = twins.ref.derivatives(k * 1e-3)[:2] + 1e-3
    bad = qv.copy()
    bad[0, 2] = math.nan
    k += 1
    twins.feed(_message(PANDA, bad[0], bad[1], k))  # rejected: the safe command
    run(5)
    k += 30  # a gap of 31 ms > max_gap: the plain law, then the hold again
    run(30)
    order = [6, 0, 5, 1, 4, 2, 3]
    k += 1
    twins.feed(_message([PANDA[i] for i in order], qv[0][order], qv[1][order], k))
    run(30)  # the reader's new layout, then the old one again
    k += 1
    twins.feed(_message(PANDA + ["gripper"], [*qv[0], 0.01], [*qv[1], 0.0], k))
    k += 1
    twins.feed(_message(PANDA, qv[0], qv[1], k, frame="base"))
    k += 1  # velocity swapped for effort
    twins.feed(_message(PANDA, qv[0], [], k, effort=qv[1]))
    k += 1  # 6 positions and 8 velocities: the bytes' length of 7 and 7, rejected
    twins.feed(_message(PANDA, qv[0][:6], [*qv[1], 0.0], k))
    k += 1
    twins.feed(twins.state(k)[:-9])  # cut short
    k += 1  # rclpy's serialize_message pads the bytes: read, not cached
    twins.feed(serialize_message(deserialize_message(twins.state(k), JointState)))
    run(20)
    k -= 900  # the sender restarted: the reference clock restarts
    run(40)
    back = twins.lane._lane.handed_back
    assert twins.steps > steps + 60, back
    for reason in ("not newer", "not finite", "gap", "layout"):
        assert back[reason] > 0, back


def test_saturated_commands_are_the_python_paths(peer):
    twins = Twins(peer, effort_limits=[87.0, 87.0, 87.0, 87.0, 12.0, 1.75, 12.0])  # u_6 ~ 1.75
    for k in range(1, 200):
        twins.feed(twins.state(k, noise=1e-2))
    back = twins.lane._lane.handed_back
    assert back["saturated"] > 10 and twins.steps > 10, back


def test_gains_and_references_changed_between_states_are_followed(peer):
    """A gain change (a parameter) and a trajectory between two armed states: the kernel's
    setters disarm the lane, the Python path takes the next state, the lane the ones after."""
    from rclpy.parameter import Parameter
    from trajectory_msgs.msg import JointTrajectory, JointTrajectoryPoint

    twins = Twins(peer)
    for k in range(1, 80):
        twins.feed(twins.state(k))
    for node in twins.nodes:
        assert node.set_parameters([Parameter("kp", value=[64.0])])[0].successful
    for k in range(80, 160):
        twins.feed(twins.state(k))
    traj = JointTrajectory(joint_names=PANDA, points=[JointTrajectoryPoint(
        positions=OFFSET, velocities=[0.0] * 7, accelerations=[0.0] * 7)])
    traj.points[0].time_from_start.nanosec = 500_000_000
    for node in twins.nodes:
        node._on_trajectory(traj)  # a spline: the kernel is handed the reference
    for k in range(160, 260):
        twins.feed(twins.state(k))
    back = twins.lane._lane.handed_back
    assert back["unarmed"] > 2 and twins.steps > 100, back


@pytest.mark.parametrize("params,why", [
    ({"compiled_callback": False}, "compiled_callback: false"),
    ({"message_io": "rclpy"}, "message_io: rclpy"),
    ({"compiled_law": False}, "no kernel"),
    ({"delay_compensation": "predict"}, "delay_compensation"),
    ({"fill_in": 3}, "fill_in"),
    ({"hold": "midpoint"}, "hold: midpoint"),
])
def test_configurations_the_lane_does_not_run_say_why(peer, params, why):
    from fblin_ros.ros.command_lane import CommandLane
    from fblin_ros.ros.computed_torque_node import ComputedTorqueNode

    node = peer.add(ComputedTorqueNode(context=peer.context, parameter_overrides=overrides(
        urdf=str(CONFIG / "robots/panda_arm.urdf"), kp=[100.0], kd=[20.0], **SINUSOID,
        **params)))
    assert node._lane is None
    lane, reason = CommandLane.for_node(node)
    assert lane is None and why in reason


def test_the_kernels_lane_refuses_bad_calls():
    from fblin_ros.laws.compiled import kernel_for
    from fblin_ros.plants.manipulator import ManipulatorModel

    kernel, _ = kernel_for(ManipulatorModel.from_urdf(CONFIG / "robots/two_link.urdf"))
    with pytest.raises(RuntimeError, match="lane_setup"):
        kernel.lane_arm(np.zeros(100))
    assert kernel.lane_step(b"\x00\x01") == 1  # not set up: unarmed
    with pytest.raises(TypeError):
        kernel.lane_setup("not bytes", [0, 1], [])
    with pytest.raises(ValueError, match="order"):
        kernel.lane_setup(b"\x00\x01\x00\x00", [0, 5], [])
    with pytest.raises(ValueError, match="angles"):
        kernel.lane_setup(b"\x00\x01\x00\x00", [0, 1], [9])
    kernel.lane_setup(b"\x00\x01\x00\x00", [0, 1], [])
    with pytest.raises(RuntimeError, match="layout"):
        kernel.lane_arm(np.zeros(47 + 12))
    with pytest.raises(ValueError, match="layout"):
        kernel.lane_layout(b"", 40, [12, 16, 20], [2, 1, 0], 24, 40, [0, 1])
    with pytest.raises(ValueError, match="layout"):  # a length word past the end
        kernel.lane_layout(b"", 80, [20, 40, 78], [2, 2, 0], 24, 48, [0, 1])
    kernel.lane_layout(b"", 80, [20, 40, 72], [2, 2, 0], 24, 48, [0, 1])
    with pytest.raises(ValueError, match="expected"):
        kernel.lane_arm(np.zeros(10))
    block = np.zeros(47 + 12)
    with pytest.raises(ValueError, match="window"):
        kernel.lane_arm(block)  # a window of 0 intervals
    block[14] = 1.0
    kernel.lane_arm(block)  # zoh, armed
    assert kernel.lane_step("not bytes") == 2
    assert kernel.lane_step(b"\x00" * 80) == 2  # not little-endian CDR
    kernel.set_gains([1.0, 1.0], [1.0, 1.0])
    assert kernel.lane_step(b"\x00\x01" + b"\x00" * 78) == 1  # a setter since the arming


def test_the_decoder_cache_reads_the_sequence_lengths_too():
    """Six positions and eight velocities have the bytes' length and names of seven and seven:
    another layout (the cache compared only the frame and names, and split them 7/7)."""
    from fblin_ros.bag.cdr import JointStateDecoder

    dec = JointStateDecoder()
    a = _message(PANDA, np.arange(7.0), np.arange(7.0) + 10, 1)
    b = _message(PANDA, np.arange(6.0), np.arange(8.0) + 20, 2)
    assert len(a) == len(b)
    dec(a)
    _, _, pos, vel, _ = dec(b)
    assert list(pos) == list(np.arange(6.0)) and list(vel) == list(np.arange(8.0) + 20)
    _, _, pos, vel, _ = dec(a)
    assert list(pos) == list(np.arange(7.0)) and list(vel) == list(np.arange(7.0) + 10)
    assert dec.decode_batch([b]) is None  # the cache is a's
    assert dec.decode_batch([a])[1].tolist() == [[*range(7), *range(10, 17)]]
