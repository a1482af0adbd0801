"""The sim side of a real link: a realtime sim holds its initial state until the first
command (``wait_for_command``), and its watchdog (``command_timeout``) applies the sim's safe
action — brake, zero, zero twist, hover — reported on /diagnostics, until commands return.
The brake's math is checked ROS-free against the arm it holds."""
from __future__ import annotations

import time

import numpy as np
import pytest

from conftest import CONFIG
from rosutil import diagnostics_of, level, overrides

TWO_LINK = str(CONFIG / "robots/two_link.urdf")


# -- the brake, ROS-free ----------------------------------------------------------------------
def _two_link_plant():
    from fblin_ros.params.manipulator import manipulator_plant_from_params

    return manipulator_plant_from_params({"urdf": TWO_LINK})


def _run(plant, law, x0, seconds, dt=1e-3):
    from fblin_ros.integrate import held_input_stepper

    step = held_input_stepper(plant)
    x = np.array(x0, dtype=float)
    for k in range(int(round(seconds / dt))):
        x = step(k * dt, x, plant.clip_input(law(x)), dt)
    return x


def test_the_brake_is_the_stated_pd_and_stops_a_moving_arm_where_it_engaged():
    """u = −M_ii (ω_b² (q − q_b) + 2 ζ_b ω_b q̇) per joint; from 1 rad/s on both joints the
    arm stops (|q̇| < 1e-3 rad/s after 2 s) within the PD's gravity sag of where it engaged, while
    zero torque lets it fall away."""
    from fblin_ros.plants.safe_action import JointBrake, constant_input

    plant = _two_link_plant()
    model = plant.model
    x0 = np.array([0.5, 0.6, 1.0, -1.0])
    wb, zb = 20.0, 1.0
    brake = JointBrake.engage(model, plant.actuated, x0, wb, zb)
    m = np.diag(model.mass_matrix(x0[:2]))
    x = np.array([0.52, 0.55, 0.3, 0.2])
    expected = -m * (wb ** 2 * (x[:2] - x0[:2]) + 2 * zb * wb * x[2:])
    np.testing.assert_allclose(brake(x), expected, rtol=1e-12)

    held = _run(plant, brake, x0, 2.0)
    sag = np.abs(model.gravity(x0[:2])) / brake.kp
    # coasting while the PD builds up: ~ q̇0 / (ζ ω_b)-ish, here a few centi-radians
    assert np.abs(held[2:]).max() < 1e-3, held
    assert np.abs(held[:2] - x0[:2]).max() < sag.max() + 2 * 1.0 / wb, (held, sag)
    fallen = _run(plant, lambda x: constant_input(np.zeros(2)), x0, 2.0)
    assert np.abs(fallen[:2] - x0[:2]).max() > 0.5
    with pytest.raises(ValueError, match="must be > 0"):
        JointBrake.engage(model, plant.actuated, x0, 0.0, 1.0)


# -- over DDS, in process -----------------------------------------------------------------------
def _arm_sim(harness, **params):
    from fblin_ros.ros.manipulator_sim_node import ManipulatorSimNode

    base = dict(urdf=TWO_LINK, mode="realtime", publish_period=0.005,
                initial_positions=[0.5, 0.6])
    base.update(params)
    return harness.add(ManipulatorSimNode(context=harness.context,
                                          parameter_overrides=overrides(**base)))


def _listen_arm(harness):
    from diagnostic_msgs.msg import DiagnosticArray
    from sensor_msgs.msg import JointState
    from std_msgs.msg import Float64MultiArray

    harness.listen(JointState, "joint_states", 1000)
    harness.listen(DiagnosticArray, "/diagnostics", 100)
    return harness.publisher(Float64MultiArray, "effort_controller/commands")


def _state(m):
    return m.header.stamp.sec + m.header.stamp.nanosec * 1e-9, np.array(m.position), np.array(
        m.velocity)


@pytest.mark.ros
def test_a_realtime_sim_holds_its_initial_state_until_the_first_command(harness):
    """Without a command the arm does not fall: the state stays x0 while its stamps run with the
    wall clock; the first valid command starts the plant (logged as the first controlled step)."""
    from std_msgs.msg import Float64MultiArray

    sim = _arm_sim(harness)
    cmd = _listen_arm(harness)
    states = harness.received["joint_states"]
    harness.spin_until(lambda: len(states) >= 100, 20.0, "100 held states")
    t, q, v = zip(*map(_state, states))
    np.testing.assert_array_equal(np.array(q), [[0.5, 0.6]] * len(q))
    assert np.all(np.array(v) == 0.0) and sim.t_control_start is None
    assert np.all(np.diff(t) > 0) and t[-1] - t[0] > 0.3  # the clock runs; 5 ms apart
    harness.spin_until(lambda: sim.cmd_sub.get_publisher_count() >= 1, 10.0, "the command match")
    n0 = len(states)
    for _ in range(20):  # a gravity-free push: the arm now moves
        cmd.publish(Float64MultiArray(data=[0.0, 0.0]))
        harness.spin_for(0.01)
        if sim.t_control_start is not None:
            break
    assert sim.t_control_start is not None and sim.t_control_start >= t[-1] - 1e-9
    harness.spin_until(lambda: len(states) > n0 + 60, 10.0, "controlled states")
    q_after = np.array([m.position for m in states[n0 + 20:]])
    assert np.abs(q_after - [0.5, 0.6]).max() > 1e-3  # zero torque: gravity acts


@pytest.mark.ros
def test_a_lockstep_sim_advertises_lockstep_and_a_realtime_one_does_not(harness):
    """The controllers send no fill-ins while the graph shows a publisher of topics.LOCKSTEP
    (test_controller_faults.py): a lockstep sim advertises it, a realtime sim does not."""
    from fblin_ros import topics

    _arm_sim(harness)
    harness.spin_for(0.2)
    assert harness.node.count_publishers(topics.LOCKSTEP) == 0
    _arm_sim(harness, mode="lockstep", wait_for_subscribers=0)
    assert harness.spin_until(lambda: harness.node.count_publishers(topics.LOCKSTEP) == 1, 10.0,
                              "the lockstep sim's lockstep topic")


@pytest.mark.ros
@pytest.mark.parametrize("action", ["brake", "zero"])
def test_the_arm_watchdog_brakes_after_command_timeout_and_resumes(harness, action):
    """Commands at 200 Hz, then silence: within command_timeout + one period the sim applies its
    safe action (ERROR on /diagnostics); ``brake`` stops the arm near where it engaged, ``zero``
    lets it fall. Commands again: resumed (OK), the command's torque applied."""
    from std_msgs.msg import Float64MultiArray

    timeout = 0.1
    sim = _arm_sim(harness, command_timeout=timeout, safe_action=action)
    cmd = _listen_arm(harness)
    states = harness.received["joint_states"]
    harness.spin_until(lambda: sim.cmd_sub.get_publisher_count() >= 1 and len(states) > 5, 20.0,
                       "the sim and the probe to match")
    push = Float64MultiArray(data=[30.0, 10.0])  # well above gravity: the arm swings up
    t_end = time.monotonic() + 0.4
    while time.monotonic() < t_end:
        cmd.publish(push)
        harness.spin_for(0.005)
    assert sim.t_control_start is not None and not sim.safe_active
    t_last_cmd = time.monotonic()
    harness.spin_until(lambda: sim.safe_active, 2.0, "the watchdog")
    reacted = time.monotonic() - t_last_cmd
    print(f"\n{action}: the watchdog acted {reacted * 1e3:.1f} ms after the last command "
          f"(command_timeout {timeout * 1e3:.0f} ms, period 5 ms)")
    n_brake = len(states)
    harness.spin_for(1.5)
    # within command_timeout + one publish period (+ this probe's own spin granularity)
    assert timeout < reacted + 0.01 and reacted < timeout + 0.005 + 0.1, reacted
    diags = diagnostics_of(harness, "manipulator_sim")
    safe = [s for s in diags if "command timeout" in s.message]
    assert safe and level(safe[0]) == 2 and action in safe[0].message
    after = np.array([_state(m)[1] for m in states[n_brake:]])
    vel = np.array([_state(m)[2] for m in states[n_brake:]])
    if action == "brake":
        assert np.abs(vel[-20:]).max() < 0.05, vel[-1]
        assert np.abs(after[-1] - after[0]).max() < 0.5
        assert np.array([m.effort for m in states[-5:]]).any()  # the brake's torque
    else:
        assert np.abs(np.array([m.effort for m in states[n_brake + 2:]])).max() == 0.0
    for _ in range(30):  # commands again, faster than command_timeout
        cmd.publish(Float64MultiArray(data=[1.0, 2.0]))
        harness.spin_for(0.01)
    assert not sim.safe_active
    assert states[-1].effort.tolist() == [1.0, 2.0]
    assert any(s.message == "commands resumed" and level(s) == 0
               for s in diagnostics_of(harness, "manipulator_sim"))
    assert sim.n_safe_actions == 1


@pytest.mark.ros
def test_the_unicycle_watchdog_sets_a_zero_twist(harness):
    from geometry_msgs.msg import Twist
    from nav_msgs.msg import Odometry

    from fblin_ros.ros.unicycle_sim_node import UnicycleSimNode

    sim = harness.add(UnicycleSimNode(context=harness.context, parameter_overrides=overrides(
        mode="realtime", publish_period=0.01, command_timeout=0.1)))
    harness.listen(Odometry, "odom", 1000)
    odom = harness.received["odom"]
    cmd = harness.publisher(Twist, "cmd_vel")
    harness.spin_until(lambda: sim.cmd_sub.get_publisher_count() >= 1, 20.0, "the match")
    c = Twist()
    c.linear.x, c.angular.z = 0.5, 0.2
    for _ in range(30):
        cmd.publish(c)
        harness.spin_for(0.01)
    assert odom[-1].twist.twist.linear.x == 0.5
    harness.spin_until(lambda: sim.safe_active, 2.0, "the watchdog")
    harness.spin_for(0.1)
    assert odom[-1].twist.twist.linear.x == 0.0 and odom[-1].twist.twist.angular.z == 0.0
    x = [m.pose.pose.position.x for m in odom[-5:]]
    assert max(x) - min(x) < 1e-12  # standing still


@pytest.mark.ros
@pytest.mark.parametrize("action", ["hover", "zero"])
def test_the_uav_watchdog_hovers_or_cuts_the_rotors(harness, action):
    from geometry_msgs.msg import WrenchStamped
    from nav_msgs.msg import Odometry

    from fblin_ros.ros.planar_uav_sim_node import PlanarUAVSimNode

    sim = harness.add(PlanarUAVSimNode(context=harness.context, parameter_overrides=overrides(
        mode="realtime", publish_period=0.01, command_timeout=0.1, safe_action=action)))
    harness.listen(Odometry, "odom", 1000)
    cmd = harness.publisher(WrenchStamped, "cmd_wrench")
    harness.spin_until(lambda: sim.cmd_sub.get_publisher_count() >= 1, 20.0, "the match")
    w = WrenchStamped()
    w.wrench.force.z = 0.5 * sim.plant.params.hover_thrust  # sinking
    for _ in range(20):
        cmd.publish(w)
        harness.spin_for(0.01)
    harness.spin_until(lambda: sim.safe_active, 2.0, "the watchdog")
    hover = sim.plant.params.hover_thrust if action == "hover" else 0.0
    np.testing.assert_array_equal(sim.u, [hover, 0.0])


def test_link_stats_per_second_tell_the_start_up_a_stall_and_the_steady_state():
    """LinkStats' per-second fractions against a hand count: 3 s of 100 steps each — the first
    second answers 90, the second 100, the third loses 30 steps to a stall (never published)
    and answers the other 70."""
    from fblin_ros.ros.sim_node import LinkStats

    ls = LinkStats(window_steps=100)
    t = 0.0
    for second, answered, stalled in ((0, 90, 0), (1, 100, 0), (2, 70, 30)):
        for k in range(100 - stalled):
            ls.published(t)
            if k < answered:
                ls.command(t + 2e-4)  # answered within the period: fresh
            t += 1e-3
        if stalled:
            ls.skipped(stalled)
    ls.published(t)  # the fourth second's first step closes the third
    assert ls.windows == 3
    assert ls.first_window == pytest.approx(0.90)
    assert ls.worst_window == pytest.approx(0.70) and ls.worst_window_index == 2
    assert ls.windows_below == 2
    assert ls.unpublished == 30 and ls.fresh == 260
    fields = dict(kv.split("=") for kv in ls.summary().split() if "=" in kv)
    assert float(fields["worst_second_fraction"]) == pytest.approx(0.70)
    assert int(fields["seconds_below_target"]) == 2 and int(fields["worst_second"]) == 2
