"""The controller node under a faulty link, in process over real DDS: the stale-state watchdog's
bound, the hold safe command, duplicates and out-of-order stamps, a stamp that jumps back, the
state's age and the delay compensation."""
from __future__ import annotations

import time

import numpy as np
import pytest

from conftest import CONFIG
from rosutil import commands, diagnostics_of, joint_loop, joint_state, level, overrides

pytestmark = pytest.mark.ros

TWO_LINK = str(CONFIG / "robots/two_link.urdf")
NAMES = ["joint1", "joint2"]


def make_controller(h, **params):
    from fblin_ros.ros.computed_torque_node import ComputedTorqueNode

    base = dict(urdf=TWO_LINK, kp=[25.0], kd=[10.0], reference__type="setpoint",
                reference__offset=[0.2, 0.1], state_timeout=0.3, diagnostics_period=0.0)
    base.update(params)
    return ComputedTorqueNode(context=h.context, parameter_overrides=overrides(**base))


def timed_commands(h):
    """Listen to the commands with their (monotonic) arrival times."""
    from std_msgs.msg import Float64MultiArray

    from fblin_ros import topics
    from fblin_ros.ros.qos import CONTROL_QOS

    box: list[tuple[float, np.ndarray]] = []
    h.node.create_subscription(Float64MultiArray, topics.EFFORT_COMMANDS,
                               lambda m: box.append((time.monotonic(), np.array(m.data))),
                               CONTROL_QOS)
    return box


def values_of(status) -> dict[str, str]:
    return {kv.key: kv.value for kv in status.values}


def test_the_watchdog_acts_within_state_timeout_plus_one_tick_and_holds(harness):
    """state_timeout 0.3 s: the first safe command follows the last state after 0.3 s and
    within one 2 ms watchdog tick more (+10 ms for this loaded machine's scheduling; the former
    timer at state_timeout/2 gave 0.30–0.45 s). While stale (safe_period 2 ms) the hold command
    brakes the model toward rest (the commands converge on gravity at the stop); a valid state
    resumes the law. By default the safe command is repeated every state_timeout/2 only."""
    assert make_controller(harness).safe_refresh == pytest.approx(0.15)  # the default
    node = make_controller(harness, safe_period=0.002)
    assert node.watchdog_tick == pytest.approx(0.002) and node.safe_refresh == 0.002
    box = timed_commands(harness)
    pub = joint_loop(harness, node)
    delays, after = [], []
    u_law = None
    for k in range(4):
        n0 = len(box)
        pub.publish(joint_state(NAMES, [0.3, 0.2], [0.4, -0.3], 1.0 * k))
        t_pub = time.monotonic()
        harness.spin_until(lambda: node.n_updates == k + 1, 5.0, "the state acted on")
        harness.spin_for(0.6)  # stale: the hold command at every tick
        if u_law is None:
            u_law = box[0][1]  # the same state, a setpoint, each 1 s apart (a gap): one command
        i = max(j for j in range(n0, len(box)) if np.allclose(box[j][1], u_law, atol=1e-12))
        delays.append(box[i + 1][0] - t_pub)
        after.append(node.stale_after)
        stale = [u for _, u in box[i + 1:]]
        assert len(stale) >= 2, len(stale)  # (a command every 2 ms; this harness, loaded, fewer)
        assert node.stale
        u_rest = node.controller.safe_command("hold", elapsed=1e3, start=node.safe_timing()[1])
        assert (np.abs(stale[-1] - u_rest).max() < 0.2 * np.abs(stale[0] - u_rest).max())
    # in the node: from the last valid state to the first safe command (+10 ms for the timer's
    # latency in this executor); end to end, as the robot sees it, through this harness
    assert 0.3 <= min(after) and max(after) <= 0.3 + node.watchdog_tick + 0.01, after
    assert 0.3 <= min(delays) and max(delays) <= 0.3 + node.watchdog_tick + 0.05, delays
    errs = [s for s in diagnostics_of(harness, "computed_torque") if "stale state" in s.message]
    assert errs and errs[-1].level == b"\x02"
    # a valid state resumes the law and its report comes at once
    n0 = len(box)
    pub.publish(joint_state(NAMES, [0.2, 0.1], [0.0, 0.0], 10.0))
    harness.spin_until(lambda: not node.stale and len(box) > n0, 5.0, "the law again")
    harness.spin_until(lambda: "stale" not in diagnostics_of(harness, "computed_torque")[-1]
                       .message, 5.0, "a report of the law (hold_fallback: after a 7 s gap)")


def test_duplicates_and_out_of_order_states_are_dropped_and_counted(harness):
    node = make_controller(harness, state_timeout=5.0)
    pub = joint_loop(harness, node)
    got = lambda: commands(harness)  # noqa: E731
    pub.publish(joint_state(NAMES, [0.3, 0.2], [0.0, 0.0], 0.0))
    harness.spin_until(lambda: len(got()) == 1)
    pub.publish(joint_state(NAMES, [0.31, 0.2], [0.0, 0.0], 0.002))
    harness.spin_until(lambda: len(got()) == 2)
    # the same stamp again (a lockstep sim's republish, a frozen link): answered with the same
    # command, not acted on
    pub.publish(joint_state(NAMES, [0.5, 0.5], [0.0, 0.0], 0.002))
    harness.spin_until(lambda: len(got()) == 3)
    np.testing.assert_array_equal(got()[2], got()[1])
    # older: dropped, no command
    pub.publish(joint_state(NAMES, [0.5, 0.5], [0.0, 0.0], 0.001))
    harness.spin_for(0.3)
    assert len(got()) == 3
    pub.publish(joint_state(NAMES, [0.32, 0.2], [0.0, 0.0], 0.003))
    harness.spin_until(lambda: len(got()) == 4)
    assert node.n_updates == 3
    assert node.stamps.counts == {"duplicate": 1, "out_of_order": 1, "reset": 0}
    assert np.all(node.controller.x_last[:2] == [0.32, 0.2])
    harness.spin_until(lambda: values_of(diagnostics_of(harness, "computed_torque")[-1]).get(
        "updates") == "3")
    v = values_of(diagnostics_of(harness, "computed_torque")[-1])
    assert (v["duplicate_states"], v["out_of_order_states"]) == ("1", "1")
    assert float(v["stamp_gap_max"]) == pytest.approx(0.001, abs=1e-9)


def test_a_paused_lockstep_sim_gets_no_safe_command_and_its_repeated_state_its_answer(harness):
    """A lockstep sim on the graph (a publisher of ``topics.LOCKSTEP``) holds its state until it
    is answered: silent for longer than ``state_timeout`` it is paused (by its recorder, or a
    loaded machine) or gone. The controller reports the stale state (ERROR) but sends no safe
    command — a paused sim would take it for the answer to its next state: one step of the
    brake (the effort limit, 87 N·m, for one step in a Panda identification run) — and a state
    sent again is answered with its own command. Without the lockstep sim the same silence gets
    the safe command (the stale tests above)."""
    from std_msgs.msg import Empty

    from fblin_ros import topics

    harness.publisher(Empty, topics.LOCKSTEP)
    node = make_controller(harness, state_timeout=0.3)
    pub = joint_loop(harness, node)
    got = lambda: commands(harness)  # noqa: E731
    pub.publish(joint_state(NAMES, [0.3, 0.2], [0.5, -0.4], 0.0))
    harness.spin_until(lambda: len(got()) == 1, 5.0, "the first command")
    pub.publish(joint_state(NAMES, [0.3005, 0.1996], [0.5, -0.4], 0.001))
    harness.spin_until(lambda: len(got()) == 2 and node.lockstep_link, 5.0, "the lockstep link")
    harness.spin_until(lambda: node.stale, 2.0, "the stale state")
    harness.spin_for(0.5)  # three safe periods more
    assert len(got()) == 2, got()[2:]  # no safe command
    stale = [s for s in diagnostics_of(harness, "computed_torque") if "stale" in s.message]
    assert stale and level(stale[-1]) == 2
    assert "no safe command to a lockstep sim" in stale[-1].message
    pub.publish(joint_state(NAMES, [0.3005, 0.1996], [0.5, -0.4], 0.001))  # sent again
    harness.spin_until(lambda: len(got()) == 3, 5.0, "the answer to the repeated state")
    np.testing.assert_array_equal(got()[2], got()[1])
    pub.publish(joint_state(NAMES, [0.301, 0.1992], [0.5, -0.4], 0.002))  # resumed
    harness.spin_until(lambda: len(got()) == 4 and not node.stale, 5.0, "the law again")
    assert node.n_updates == 3


def test_a_stamp_that_jumps_back_restarts_the_reference_clock_with_a_warning(harness):
    from fblin_ros.references.joint import JointSinusoid

    node = make_controller(harness, state_timeout=5.0, reference__type="sinusoid",
                           reference__amplitude=[0.3], reference__frequency=[0.5],
                           reference__offset=[0.0])
    pub = joint_loop(harness, node)
    for k, t in enumerate((100.0, 100.001, 102.0)):
        pub.publish(joint_state(NAMES, [0.0, 0.0], [0.0, 0.0], t))
        harness.spin_until(lambda: len(commands(harness)) == k + 1)
    assert node.t0 == 100.0 and node.controller.t_last == pytest.approx(2.0)
    pub.publish(joint_state(NAMES, [0.0, 0.0], [0.0, 0.0], 3.0))  # the sim restarted
    harness.spin_until(lambda: len(commands(harness)) == 4)
    assert node.t0 == 3.0 and node.controller.t_last == 0.0
    assert node.stamps.counts["reset"] == 1
    ref = node.controller.last.reference
    np.testing.assert_allclose(ref[0], JointSinusoid(offset=[0.0] * 2, amplitude=[0.3] * 2,
                                                     frequency=[0.5] * 2).derivatives(0.0)[0])
    harness.spin_until(lambda: any("stamp jumped back" in s.message and s.level == b"\x01"
                                   for s in diagnostics_of(harness, "computed_torque")))


def test_the_state_age_is_measured_reported_and_predicted_away(harness):
    """States stamped 40 ms in the past (the node's clock is the system clock): the age is
    reported on ~/state_age (TimeReference) and /diagnostics; with delay_compensation predict
    the law acts on the state the model predicts 40 ms on under the command sent."""
    from sensor_msgs.msg import TimeReference

    from fblin_ros.integrate import held_input_stepper

    node = make_controller(harness, state_timeout=5.0, delay_compensation="predict")
    harness.listen(TimeReference, "/computed_torque/state_age")
    pub = joint_loop(harness, node)
    age = 0.04
    x = np.array([0.3, 0.2, 0.5, -0.4])
    u_sent = []
    for k in range(2):
        now = harness.node.get_clock().now().nanoseconds * 1e-9
        stamp = now - age
        if k == 0:
            t_first = stamp
        pub.publish(joint_state(NAMES, x[:2], x[2:], stamp))
        harness.spin_until(lambda: len(commands(harness)) == k + 1)
        u_sent.append(commands(harness)[-1])
    harness.spin_until(lambda: len(harness.received["/computed_torque/state_age"]) == 2)
    ages = [r.time_ref.sec + r.time_ref.nanosec * 1e-9 - (r.header.stamp.sec
            + r.header.stamp.nanosec * 1e-9)
            for r in harness.received["/computed_torque/state_age"]]
    assert all(age <= a < age + 0.05 for a in ages), ages
    harness.spin_until(lambda: values_of(diagnostics_of(harness, "computed_torque")[-1]).get(
        "updates") == "2")
    v = values_of(diagnostics_of(harness, "computed_torque")[-1])
    assert age <= float(v["state_age"]) < age + 0.05
    # the first state: no command sent yet, acted on as received; the second: predicted its
    # age on under the command sent (the first; the model stepped finely here)
    a2 = ages[1]
    t2 = stamp - t_first  # controller time of the second state
    step = held_input_stepper(node.controller.prediction_model())
    xp, t, n = x.copy(), t2, 400
    for _ in range(n):
        xp = step(t, xp, u_sent[0], a2 / n)
        t += a2 / n
    np.testing.assert_allclose(node.controller.x_last, xp, atol=1e-5)
    assert np.abs(node.controller.x_last - x).max() > 1e-3  # it did move
    assert node.controller.t_last == pytest.approx(t2 + a2, abs=1e-6)


def test_predict_needs_a_controller_model_to_predict_with(harness):
    from fblin_ros.ros.swingup_node import SwingUpNode

    with pytest.raises(ValueError, match="delay_compensation predict"):
        SwingUpNode(context=harness.context, parameter_overrides=overrides(
            urdf=str(CONFIG / "robots/acrobot.urdf"), passive="shoulder",
            upright=[np.pi, 0.0], hanging=[0.0, 0.0], delay_compensation="predict"))


def test_a_start_far_from_the_reference_blends_onto_it_without_a_command_jump(harness):
    """resume_blend 1 s: the first state 0.8 rad off the reference gives the command C q̇ + N
    (+ D q̇) of the measured state — a blend from it, not the 100+ N·m of the plain law — and a
    stamp that jumps back (a restarted sim) blends again from the state then."""
    from fblin_ros.references.joint import ResumeBlend

    # recovery_speed 0: the blend at once, whatever the speed (the brake first, for an arm
    # faster than recovery_speed: test_recovery_ros.py)
    node = make_controller(harness, state_timeout=5.0, resume_blend=1.0, recovery_speed=0.0)
    pub = joint_loop(harness, node)
    model = node.controller.model
    q, v = np.array([1.0, -0.3]), np.array([2.0, -1.0])
    pub.publish(joint_state(NAMES, q, v, 10.0))
    harness.spin_until(lambda: len(commands(harness)) == 1)
    np.testing.assert_allclose(commands(harness)[0], model.inverse_dynamics(q, v, np.zeros(2)),
                               atol=1e-9)
    plain = make_controller(harness, state_timeout=5.0).controller  # the same law unblended
    plain.reset(0.0, np.concatenate([q, v]))
    assert np.abs(plain.update(0.0, np.concatenate([q, v])).u).max() > 5 * np.abs(
        commands(harness)[0]).max()
    assert isinstance(node.controller.reference, ResumeBlend)
    pub.publish(joint_state(NAMES, [0.2, 0.1], [0.0, 0.0], 2.0))  # the sim restarted
    harness.spin_until(lambda: len(commands(harness)) == 2)
    assert node.t0 == 2.0 and node.stamps.counts["reset"] == 1
    # on the setpoint already (within resume_threshold): no blend this time
    assert not isinstance(node.controller.reference, ResumeBlend)


def test_fill_in_answers_a_lost_state_with_the_law_on_its_prediction(harness):
    """fill_in 2: states on a 20 ms grid (a 50 Hz link, so this harness's timing is not what is
    measured), then none — the node sends 2 dead-reckoned commands, 1.1 and 2.1 periods after the
    last state, each the law on the state the model predicts one period on under the command
    held (checked against an independent prediction: the controller's plant model integrated
    with scipy), and then nothing until the watchdog; a real state after that is acted on as
    ever. Given explicitly, the fill-in needs no realtime link (the zoh hold here)."""
    from scipy.integrate import solve_ivp

    node = make_controller(harness, fill_in=2, state_timeout=0.5, hold="zoh")
    box = timed_commands(harness)
    pub = joint_loop(harness, node)
    T = 0.02
    x = np.array([0.3, 0.2, 0.4, -0.3])
    t_grid = time.monotonic()
    for k in range(5):  # on a fixed grid: a state late by 0.1 period would be filled
        while time.monotonic() < t_grid + k * T:
            harness.executor.spin_once(timeout_sec=0.001)
        pub.publish(joint_state(NAMES, x[:2].tolist(), x[2:].tolist(), T * k))
        t_last = time.monotonic()
        harness.spin_until(lambda: node.n_updates == k + 1, 5.0, "the state acted on")
    u_held = node._last_u.copy()  # the answer to the last state
    total0 = node._fill.total
    harness.spin_for(0.2)  # no state: two fill-ins, then silence (stale at 0.5 s)
    filled = [(t, u) for t, u in box if t > t_last + 0.5 * T]
    assert len(filled) == 2, [round(t - t_last, 4) for t, _ in filled]
    assert node._fill.total - total0 == 2 and node._fill.count == 2 and not node.stale
    assert filled[0][0] - t_last >= 1.1 * T  # not before the state is missing
    # the first fill-in: the law at t = 5T on x(5T) predicted from the last state under its
    # command, the model integrated independently
    ctl = node.controller
    plant = ctl.prediction_model()
    sol = solve_ivp(lambda t, y: plant.dynamics(t, y, u_held), (4 * T, 5 * T), x, rtol=1e-12,
                    atol=1e-12, method="DOP853")
    u_expected = ctl.evaluate(5 * T, sol.y[:, -1], ctl.xi).u
    assert np.abs(filled[0][1] - u_expected).max() < 1e-6 * max(1.0, np.abs(u_expected).max())
    # a real state afterwards is acted on
    pub.publish(joint_state(NAMES, x[:2].tolist(), x[2:].tolist(), T * 7))
    harness.spin_until(lambda: node.n_updates == 6, 5.0, "the state after the fill-ins")


def _grid_states(harness, node, pub, n: int, T: float, stamp_period: float) -> float:
    """``n`` states published every ``T`` s of wall time, stamped ``stamp_period`` apart, each
    acted on; the wall time of the last."""
    x = np.array([0.3, 0.2, 0.4, -0.3])
    t_grid = time.monotonic()
    for k in range(n):
        while time.monotonic() < t_grid + k * T:
            harness.executor.spin_once(timeout_sec=0.001)
        pub.publish(joint_state(NAMES, x[:2].tolist(), x[2:].tolist(), stamp_period * k))
        t_last = time.monotonic()
        harness.spin_until(lambda: node.n_updates == k + 1, 5.0, "the state acted on")
    return t_last


def test_fill_in_is_on_by_default_on_a_realtime_link(harness):
    """Not given, fill_in is 1 where the hold predicts (the default predictive hold): states on
    a 20 ms grid stamped 20 ms apart are a realtime link, and when they stop one fill-in goes
    out, 1.1 periods after the last state."""
    node = make_controller(harness, state_timeout=0.5)
    assert node.params["fill_in"] == 1 and node.controller.hold_predictor is not None
    box = timed_commands(harness)
    pub = joint_loop(harness, node)
    T = 0.02
    t_last = _grid_states(harness, node, pub, 16, T, T)
    assert node._fill.realtime_link
    harness.spin_for(0.2)
    filled = [t - t_last for t, _ in box if t > t_last + 0.5 * T]
    assert len(filled) == 1 and filled[0] >= 1.1 * T, filled
    assert node._fill.total == 1


def test_fill_in_by_default_skips_states_off_the_wall_clock_and_a_zoh_hold(harness):
    """States stamped 1 ms apart but sent every 20 ms (by hand, or a lockstep sim stepping at
    its own pace) are not a realtime link: the default fills in nothing, and a zoh hold has no
    fill-in unless fill_in is given."""
    node = make_controller(harness, state_timeout=0.5)
    pub = joint_loop(harness, node)
    _grid_states(harness, node, pub, 16, 0.02, 0.001)
    harness.spin_for(0.1)
    assert not node._fill.realtime_link and node._fill.total == 0
    assert make_controller(harness, hold="zoh")._fill is None


def test_no_fill_in_while_a_lockstep_sim_is_on_the_graph(harness):
    """A lockstep sim advertises topics.LOCKSTEP; while the graph shows a publisher of it the
    node sends no fill-ins, even with fill_in given, on a realtime-looking link."""
    from std_msgs.msg import Empty

    from fblin_ros import topics

    harness.node.create_publisher(Empty, topics.LOCKSTEP, 1)
    node = make_controller(harness, fill_in=2, state_timeout=0.5)
    box = timed_commands(harness)
    pub = joint_loop(harness, node)
    T = 0.02
    t_last = _grid_states(harness, node, pub, 16, T, T)
    harness.spin_for(0.2)
    assert node.lockstep_link and node._fill.realtime_link
    assert not [t for t, _ in box if t > t_last + 0.5 * T] and node._fill.total == 0
