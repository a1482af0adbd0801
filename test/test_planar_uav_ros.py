"""The planar-UAV nodes over real DDS (own domain id, localhost): odom → cmd_wrench, lockstep.

* Sim + controller + recorder as three processes in lockstep from config/planar_uav.yaml, started
  by ``fblin run``, the sim on the figure-eight's flat state 0.5 m off: the bag, read back with rosbags, holds
  every topic with the counts of metadata.yaml, and the loop it recorded is the sampled loop of
  sim.py step for step (same states, errors and commands).
* The controller as a process, driven by odometry this test publishes: NaN, a zero quaternion and
  a stale odom give the hover command and an ERROR diagnostic; a nav_msgs/Path becomes a
  minimum-snap reference that ends at its last pose; a Path with NaN is rejected with a reason.
* The sim as a process, driven by wrenches this test publishes: a hover wrench holds it, a
  wrench in another frame is rejected, the twist is reported in base_link.
* Bad parameters: an infeasible reference, non-Hurwitz gains: the controller refuses to start.
"""
from __future__ import annotations

import math
from functools import partial
import time

import numpy as np
import pytest

pytest.importorskip("rclpy")

from conftest import CONFIG, script  # noqa: E402
import rosutil  # noqa: E402
from rosutil import (diagnostics_of, level, lockstep_bag, odometry_states,  # noqa: E402
                     rows_by_stamp, stamp_sec as stamp, wrench_controller)

pytestmark = pytest.mark.ros

M, G = 1.0, 9.81


def odom_msg(t: float, x):
    from fblin_ros.ros.planar_uav_node import odometry_message

    return odometry_message(t, np.asarray(x, dtype=float))


# ------------------------------------------------------------------------------------------
# the whole loop: three processes, lockstep, bag read back by rosbags
# ------------------------------------------------------------------------------------------
def test_lockstep_loop_over_dds_is_the_sampled_loop_of_sim_py_and_the_bag_reads_back(
        procs, ros_env, tmp_path):
    from fblin_ros.params.planar_uav import (planar_uav_from_params, planar_uav_initial_state,
                                             planar_uav_plant_from_params)
    from fblin_ros.plants.planar_uav import odometry_to_state
    from fblin_ros.sim import linear_error_prediction, simulate

    duration = 3.0
    # the lead's bringup: recorder, controller, then sim, each its own process over DDS
    cfg, _, (msgs, counts, meta_counts) = lockstep_bag(procs, ros_env, tmp_path, "planar_uav",
                                                       duration)
    topics = {"/odom", "/cmd_wrench", "/planar_uav_controller/reference",
              "/planar_uav_controller/error", "/planar_uav_controller/xi", "/clock",
              "/diagnostics"}
    assert topics <= set(msgs), sorted(msgs)
    assert counts == meta_counts
    assert {t: len(v) for t, v in msgs.items()} == meta_counts
    n_steps = int(round(duration / 0.002)) + 1
    # Normally every message is in the bag (1501 per loop topic). Lockstep paces the sim by the
    # controller, not by the recorder: on a machine loaded by other test runs (load average 5 on
    # 2 cores) the recorder fell > 1000 samples behind the 1000-deep writer history and lost up
    # to half of a topic. What is recorded must still be exact (below).
    print("recorded:", {t: f"{len(msgs[t])}/{n_steps}" for t in sorted(topics - {"/diagnostics"})})
    for topic in topics - {"/diagnostics"}:
        assert n_steps // 10 <= len(msgs[topic]) <= n_steps + 10, (topic, len(msgs[topic]))

    # the same loop in-process: sim.py's sampled mode at the sim's publish period, with the
    # controller, plant and x0 the nodes build from the same sections
    sim_p = cfg["planar_uav_sim"]["ros__parameters"]
    ctl_model = planar_uav_from_params(cfg["planar_uav_controller"]["ros__parameters"])
    p = ctl_model.params
    x0 = planar_uav_initial_state(sim_p)
    np.testing.assert_allclose(x0, ctl_model.feedforward(0.0).x + [0.5, 0, 0, 0, 0, 0],
                               atol=1e-12)
    run = simulate(plant=planar_uav_plant_from_params(sim_p), controller=ctl_model, x0=x0,
                   t_final=duration, dt=1e-3, mode="sampled", control_period=0.002,
                   record_every=2)
    assert run.ok and len(run.t) == n_steps

    at = partial(rows_by_stamp, msgs, period=0.002)  # a topic's messages, their rows in the run

    odom, k = at("/odom")
    assert odom[0].header.frame_id == "odom" and odom[0].child_frame_id == "base_link"
    x_bag = odometry_states(odom, odometry_to_state)
    np.testing.assert_allclose(x_bag, run.x[k], atol=1e-9)

    # commands answering the states (sim-time stamps); after the sim has gone, the stale-state
    # watchdog's hover commands (node-clock stamps) may follow
    answers = [m for m in msgs["/cmd_wrench"] if stamp(m) <= duration + 1e-9]
    assert all((m.wrench.force.z, m.wrench.torque.x) == (pytest.approx(p.m * p.g), 0.0)
               for m in msgs["/cmd_wrench"] if stamp(m) > duration + 1e-9)
    msgs["/cmd_wrench"] = answers
    cmd, k = at("/cmd_wrench")
    assert cmd[0].header.frame_id == "base_link"
    u_bag = np.array([(m.wrench.force.z, m.wrench.torque.x) for m in cmd])
    np.testing.assert_allclose(u_bag, run.u[k], atol=1e-9)
    assert 0 < u_bag[:, 0].min() and u_bag[:, 0].max() < p.u1_max

    err, k = at("/planar_uav_controller/error")
    assert list(err[0].name) == ["y", "z", "y_ddot", "z_ddot"]
    z_bag = np.array([(e.position[0], e.position[1], e.velocity[0], e.velocity[1],
                       e.position[2], e.position[3], e.velocity[2], e.velocity[3]) for e in err])
    np.testing.assert_allclose(z_bag, run.error[k], atol=1e-9)
    xi, k = at("/planar_uav_controller/xi")
    np.testing.assert_allclose([list(m.position) for m in xi], run.xi[k], atol=1e-9)
    ref, k = at("/planar_uav_controller/reference")
    np.testing.assert_allclose([list(r.points[0].positions) for r in ref],
                               [ctl_model.reference.derivatives(t)[0] for t in run.t[k]],
                               atol=1e-9)

    # and the designed linear error dynamics, to the sampled loop's O(dt) (test_planar_uav.py)
    z_bag = run.error                      # equal to the bag's, shown above; complete
    pred = linear_error_prediction(ctl_model.closed_loop_matrix, z_bag[0], run.t)
    dev = np.abs(z_bag[:, :2] - pred[:, :2]).max()
    print(f"ROS lockstep loop: max |e − expm(A t) e0| = {dev:.2e} m, |e(3 s)| = "
          f"{np.abs(z_bag[-1, :2]).max():.3e} m from 0.5 m")
    assert dev < 1e-3                      # measured 3.6e-4 m at 500 Hz over 3 s
    assert np.abs(z_bag[-1, :2]).max() < 0.05   # measured 2.4e-2 m, from 0.5 m
    statuses = [s for arr in msgs["/diagnostics"] for s in arr.status
                if s.name.startswith("planar_uav_controller")]
    assert statuses and all(level(s) == 0 for s in statuses if "tracking" in s.message)


# ------------------------------------------------------------------------------------------
# the controller node alone, driven by this test
# ------------------------------------------------------------------------------------------
def test_controller_bad_and_stale_odom_give_hover_and_a_diagnostic_and_paths_are_followed(
        procs, ros_env, peer):
    from geometry_msgs.msg import PoseStamped
    from nav_msgs.msg import Path as PathMsg

    from fblin_ros.ros.conversions import sec_to_stamp

    ctl = procs([script("planar_uav_controller"), "--ros-args", "-p", "reference.type:=hover",
                 "-p", "reference.center:=[0.0, 1.0]", "-p", "state_timeout:=0.4",
                 "-p", "diagnostics_period:=0.05"], ros_env, "controller")
    cmds, send, path = wrench_controller(peer, "planar_uav_controller")

    hover_state = [0.0, 1.0, 0.0, 0.0, 0.0, 0.0]
    for k in range(5):                      # at rest on the hover point: u = (m g, 0)
        c = send(odom_msg(50.0 + 0.01 * k, hover_state), "a command for valid odom")
        assert c.header.frame_id == "base_link" and c.header.stamp.sec == 50
        assert c.wrench.force.z == pytest.approx(M * G, abs=1e-9)
        assert c.wrench.torque.x == pytest.approx(0.0, abs=1e-9)

    # a gain change: rejected with the Routh–Hurwitz reason, or accepted

    set_array = rosutil.parameter_setter(peer, "planar_uav_controller")

    bad = set_array("k", [1.0, 5.0, 1.0, 1.0])
    assert not bad.successful and "k3·k2 > k1" in bad.reason, bad.reason
    bad = set_array("poles", [-1.0, 0.5, -2.0, -3.0])
    assert not bad.successful and "negative real part" in bad.reason, bad.reason
    good = set_array("poles", [-1.0, -2.0, -3.0, -4.0])
    assert good.successful, good.reason
    peer.spin_until(lambda: "new gains" in ctl.output(), 5.0, "the new gains to be logged")

    nan = odom_msg(50.1, hover_state)
    nan.twist.twist.linear.y = float("nan")
    zero_q = odom_msg(50.11, hover_state)
    zero_q.pose.pose.orientation.w = 0.0
    for msg, why in ((nan, "finite"), (zero_q, "quaternion")):
        c = send(msg, f"the safe command for a bad ({why}) odom")
        assert (c.wrench.force.z, c.wrench.torque.x) == (pytest.approx(M * G), 0.0)
        peer.spin_until(lambda: any(level(s) == 2 and why in s.message
                                    for s in diagnostics_of(peer, "planar_uav_controller")),
                        5.0, f"an ERROR diagnostic naming the {why}")

    # a Path to (1, 2) then (2, 1.5), stamped: a minimum-snap from the hover point through both
    msg = PathMsg()
    msg.header.frame_id = "odom"
    for (y, z), ts in (((1.0, 2.0), 52.0), ((2.0, 1.5), 54.0)):
        ps = PoseStamped()
        ps.header.stamp = sec_to_stamp(ts)
        ps.pose.position.y, ps.pose.position.z = y, z
        msg.poses.append(ps)
    peer.spin_until(lambda: path.get_subscription_count() >= 1, 5.0, "the Path subscription")
    path.publish(msg)
    peer.spin_until(lambda: "following 2 waypoint(s)" in ctl.output(), 5.0,
                    "the controller to take the Path")
    refs = peer.received["/planar_uav_controller/reference"]
    for t, expected in ((52.0, (1.0, 2.0)), (54.0, (2.0, 1.5)), (55.0, (2.0, 1.5))):
        n = len(refs)
        send(odom_msg(t, hover_state), f"a command at t = {t}")
        peer.spin_until(lambda: len(refs) > n, 5.0, "the reference telemetry")
        np.testing.assert_allclose(refs[-1].points[0].positions, expected, atol=1e-9)

    bad = PathMsg()
    ps = PoseStamped()
    ps.pose.position.z = float("nan")
    bad.poses.append(ps)
    path.publish(bad)
    peer.spin_until(lambda: any("waypoints rejected" in s.message
                                for s in diagnostics_of(peer, "planar_uav_controller")),
                    5.0, "a diagnostic rejecting the NaN Path")

    # silence: the watchdog sends the hover command and a stale ERROR
    n = len(cmds)
    peer.spin_until(lambda: any(level(s) == 2 and "stale" in s.message
                                for s in diagnostics_of(peer, "planar_uav_controller")),
                    5.0, "a stale-state diagnostic")
    assert len(cmds) > n
    assert all(m.wrench.force.z == pytest.approx(M * G) and m.wrench.torque.x == 0.0
               for m in cmds[n:])
    assert ctl.p.poll() is None, ctl.output()


# ------------------------------------------------------------------------------------------
# the sim node alone, driven by this test
# ------------------------------------------------------------------------------------------
def test_sim_integrates_wrenches_and_rejects_a_wrench_in_another_frame(procs, ros_env, peer):
    from diagnostic_msgs.msg import DiagnosticArray
    from geometry_msgs.msg import WrenchStamped
    from nav_msgs.msg import Odometry

    from fblin_ros.ros.planar_uav_node import read_odometry

    sim = procs([script("planar_uav_sim"), "--ros-args", "-p", "wait_for_subscribers:=1",
                 "-p", "initial_state:=[0.0, 2.0, 0.3, 0.0, 0.0, 0.0]", "-p", "duration:=0.1",
                 "-p", "publish_period:=0.01"], ros_env, "sim")
    peer.subscribe(Odometry, "odom")
    peer.subscribe(DiagnosticArray, "/diagnostics", qos=10)
    cmd = peer.publisher(WrenchStamped, "cmd_wrench")
    states = peer.received["odom"]

    def wrench(thrust, torque, frame="base_link"):
        w = WrenchStamped()
        w.header.frame_id = frame
        w.wrench.force.z, w.wrench.torque.x = thrust, torque
        return w

    answered = 0
    deadline = time.monotonic() + 30.0
    while time.monotonic() < deadline and sim.p.poll() is None:
        peer.executor.spin_once(timeout_sec=0.02)
        if len(states) > answered:
            # first a wrench in the wrong frame (rejected: the initial hover thrust m g is held),
            # then the thrust that hovers at a roll of 0.3 rad: u1 = m g / cos(0.3) keeps z̈ = 0
            cmd.publish(wrench(5.0, 0.0, frame="world") if answered == 0 else
                        wrench(M * G / math.cos(0.3), 0.0))
            answered += 1
    # the state published right before the sim exits may be lost with its DDS writer: not needed
    peer.spin_until(lambda: len(states) >= 10, 5.0, "ten odometry messages")
    assert sim.wait(10) == 0, sim.output()
    assert any("command rejected" in s.message and "frame" in s.message
               for s in diagnostics_of(peer, "planar_uav_sim"))
    t, x = zip(*[read_odometry(m) for m in states])
    t, x = np.array(t), np.array(x)
    assert states[0].child_frame_id == "base_link"
    np.testing.assert_allclose(np.diff(t), 0.01, atol=1e-9)
    # first 10 ms: m g held along the roll (z̈ = (cos 0.3 − 1) g, ÿ = −sin 0.3 g); then the
    # wrench that keeps z̈ = 0: ÿ = −tan(0.3) g
    assert x[1, 4] == pytest.approx((math.cos(0.3) - 1) * G * 0.01, rel=1e-9)
    vz = x[:, 4]
    np.testing.assert_allclose(vz[1:], vz[1], atol=1e-9)
    vy_expected = -math.sin(0.3) * G * 0.01 - math.tan(0.3) * G * (t - 0.01)
    vy_expected[0] = 0.0
    np.testing.assert_allclose(x[:, 3], vy_expected, atol=1e-9)
    # REP-105: the twist was published in base_link, rotated by the roll
    s, c = math.sin(0.3), math.cos(0.3)
    lin = states[-1].twist.twist.linear
    assert lin.y == pytest.approx(c * x[-1, 3] + s * x[-1, 4])
    assert lin.z == pytest.approx(-s * x[-1, 3] + c * x[-1, 4])
    assert len(t) in (10, 11)


# ------------------------------------------------------------------------------------------
# parameters that refuse to start
# ------------------------------------------------------------------------------------------
@pytest.mark.parametrize("args, reason", [
    (["-p", "reference.type:=circle", "-p", "reference.omega:=4.0"], "reference refused"),
    (["-p", "k:=[1.0, 5.0, 1.0, 1.0]"], "not Hurwitz"),
    (["-p", "poles:=[-1.0, -2.0, 0.5, -3.0]"], "negative real part"),
    (["-p", "thrust_max:=5.0"], "cannot even hover"),
    (["-p", "reference.type:=min_snap", "-p", "reference.waypoints:=[0.0, 1.0, 2.0]"],
     "pairs"),
])
def test_controller_refuses_bad_parameters_with_the_reason(procs, ros_env, args, reason):
    p = procs([script("planar_uav_controller"), "--ros-args", *args], ros_env, "controller")
    assert p.wait(20) == 2, p.output()
    out = p.output()
    assert "[fatal]" in out and reason in out and "Traceback" not in out, out


def test_thrust_guard_is_reported_on_diagnostics_and_the_command_stays_finite(procs, ros_env,
                                                                               peer):
    """20 m above a hover point, held at rest (no sim): the law wants ë = −(k0/k2)·20 m/s² < −g,
    i.e. negative thrust; ξ1 stops at thrust_min, the command stays finite and /diagnostics says
    thrust_guard (WARN). The plain law is held (hold: zoh): a vehicle held still under a thrust
    below m g is what a predicted hold's model correction reads as an upward push of ~g."""
    from diagnostic_msgs.msg import DiagnosticArray
    from geometry_msgs.msg import WrenchStamped
    from nav_msgs.msg import Odometry
    from sensor_msgs.msg import JointState

    procs([script("planar_uav_controller"), "--ros-args", "-p", "reference.type:=hover",
           "-p", "reference.center:=[0.0, 1.5]", "-p", "thrust_min:=0.5",
           "-p", "diagnostics_period:=0.0", "-p", "state_timeout:=5.0", "-p", "hold:=zoh"],
          ros_env, "controller")
    peer.subscribe(WrenchStamped, "cmd_wrench")
    xi_sub = peer.subscribe(JointState, "/planar_uav_controller/xi", qos=100)
    peer.subscribe(DiagnosticArray, "/diagnostics", qos=100)
    odom = peer.publisher(Odometry, "odom")
    # the telemetry is volatile: its reader matched before the first state (a loaded machine
    # matched it after the 60 states once)
    peer.spin_until(lambda: odom.get_subscription_count() >= 1
                    and xi_sub.get_publisher_count() >= 1, 15.0, "the controller")
    cmds = peer.received["cmd_wrench"]
    for k in range(60):
        n = len(cmds)
        msg = odom_msg(10.0 + 0.02 * k, [0.0, 21.5, 0.0, 0.0, 0.0, 0.0])
        if k == 0:  # the controller's reader may not have matched us yet: resend until heard
            rosutil.publish_until(peer, odom, msg, lambda: len(cmds) > n, "a first command")
        else:
            odom.publish(msg)
            peer.spin_until(lambda: len(cmds) > n, 5.0, "a command")
    thrust = np.array([c.wrench.force.z for c in cmds])
    assert np.all(np.isfinite(thrust)) and np.all(np.isfinite([c.wrench.torque.x for c in cmds]))
    assert thrust[0] == pytest.approx(M * G)
    assert thrust[-1] == pytest.approx(0.5)                 # at the guard, not below
    assert thrust.min() >= 0.5 - 1e-12
    peer.spin_until(lambda: any(level(s) == 1 and "thrust_guard" in s.message
                                for s in diagnostics_of(peer, "planar_uav_controller")),
                    5.0, "a WARN diagnostic naming thrust_guard")
    xi = peer.received["/planar_uav_controller/xi"]
    peer.spin_until(lambda: len(xi) >= 60, 5.0, "the xi telemetry")
    assert xi[-1].position[0] == pytest.approx(0.5) and xi[-1].position[1] >= 0.0


def test_realtime_mode_holds_a_hover_at_the_wall_clock_rate(procs, ros_env, peer):
    """Realtime sim (wall-clock steps, zero-order hold) + controller: the sim holds the hover
    thrust until the controller answers (DDS discovery may take seconds on a loaded machine),
    its clock follows the wall clock, and the vehicle stays put; SIGINT stops it cleanly."""
    import signal

    from geometry_msgs.msg import WrenchStamped
    from nav_msgs.msg import Odometry

    from fblin_ros.ros.planar_uav_node import read_odometry

    arrivals: list[tuple[float, object]] = []
    peer.node.create_subscription(Odometry, "odom",
                                  lambda m: arrivals.append((time.monotonic(), m)), 1000)
    peer.subscribe(WrenchStamped, "cmd_wrench", qos=100)
    sim = procs([script("planar_uav_sim"), "--ros-args", "-p", "mode:=realtime",
                 "-p", "duration:=0.0", "-p", "publish_period:=0.005",
                 "-p", "initial_state:=[0.0, 1.5, 0.0, 0.0, 0.0, 0.0]"], ros_env, "sim")
    ctl = procs([script("planar_uav_controller"), "--ros-args", "-p", "reference.type:=hover",
                 "-p", "reference.center:=[0.0, 1.5]", "-p", "reference_time:=absolute"],
                ros_env, "controller")
    cmds = peer.received["cmd_wrench"]
    # discovery may take seconds on a loaded machine: wait until both the controller and this
    # probe are in the loop
    peer.spin_until(lambda: len(cmds) >= 200 and len(arrivals) >= 200, 30.0,
                    "200 commands and 200 odometry messages")
    sim.signal(signal.SIGINT)
    peer.spin_until(lambda: sim.p.poll() is not None, 10.0, "the sim to stop on SIGINT")
    assert sim.wait(1) == 0, sim.output()
    assert ctl.p.poll() is None, ctl.output()
    wall = np.array([a[0] for a in arrivals])
    states = [read_odometry(a[1]) for a in arrivals]
    t = np.array([s[0] for s in states])
    x = np.array([s[1] for s in states])
    assert np.median(np.diff(t)) == pytest.approx(0.005, abs=1e-9)
    # sim time against the wall clock of arrival: slope 1 (realtime), not as fast as possible
    slope = np.polyfit(wall - wall[0], t - t[0], 1)[0]
    assert slope == pytest.approx(1.0, abs=0.25)     # lockstep here runs ~7x faster
    assert np.abs(x[:, :2] - [0.0, 1.5]).max() < 1e-6
    assert np.abs(x[:, 2:]).max() < 1e-6


# ------------------------------------------------------------------------------------------
# the node module's message helpers and the parameter helpers (no DDS needed)
# ------------------------------------------------------------------------------------------
def test_odometry_message_round_trip_through_cdr():
    """state → Odometry → CDR bytes (what DDS carries) → Odometry → state, exactly."""
    from nav_msgs.msg import Odometry
    from rclpy.serialization import deserialize_message, serialize_message

    from fblin_ros.ros.conversions import StateError
    from fblin_ros.ros.planar_uav_node import odometry_message, read_odometry

    rng = np.random.default_rng(11)
    for _ in range(20):
        x = rng.normal(size=6) * (2, 2, 1.5, 1, 1, 3)
        t = float(rng.uniform(0, 100))
        msg = deserialize_message(serialize_message(odometry_message(t, x)), Odometry)
        assert (msg.header.frame_id, msg.child_frame_id) == ("odom", "base_link")
        t_back, x_back = read_odometry(msg)
        assert t_back == pytest.approx(t, abs=1e-9)
        np.testing.assert_allclose(x_back, x, atol=1e-12)
    msg = odometry_message(0.0, np.zeros(6))
    msg.pose.pose.orientation.w = 0.0
    with pytest.raises(StateError, match="quaternion"):
        read_odometry(msg)


def test_path_points_and_parameter_helpers():
    from geometry_msgs.msg import PoseStamped
    from nav_msgs.msg import Path as PathMsg

    from fblin_ros.laws.gains import GainError
    from fblin_ros.references.minsnap import MinimumSnap
    from fblin_ros.ros.conversions import sec_to_stamp
    from fblin_ros.params.planar_uav import planar_uav_gains_from as gains_from
    from fblin_ros.params.planar_uav import planar_uav_reference_from as reference_from
    from fblin_ros.ros.planar_uav_node import path_points

    msg = PathMsg()
    for k, (y, z) in enumerate(((1.0, 2.0), (2.0, 1.0))):
        ps = PoseStamped()
        ps.header.stamp = sec_to_stamp(3.0 + k)
        ps.pose.position.x, ps.pose.position.y, ps.pose.position.z = 9.0, y, z   # x ignored
        msg.poses.append(ps)
    pts, stamps = path_points(msg)
    np.testing.assert_array_equal(pts, [[1, 2], [2, 1]])
    np.testing.assert_allclose(stamps, [3.0, 4.0])
    msg.poses[1].header.stamp = sec_to_stamp(0.0)             # not all stamped: by speed
    assert path_points(msg)[1] is None
    with pytest.raises(ValueError, match="no poses"):
        path_points(PathMsg())

    base = {"k": None, "poles": [-1.0, -2.0, -3.0, -4.0], "poles_imag": None}
    assert gains_from(base).k.shape == (2, 4)
    g = gains_from({**base, "poles": [-1.0, -1.0, -3.0, -4.0], "poles_imag": [1.0, -1.0, 0, 0]})
    assert np.allclose(np.sort(np.abs(np.linalg.eigvals(g.closed_loop_matrix()).imag))[-1], 1.0)
    g = gains_from({**base, "k": [24, 50, 35, 10, 120, 154, 71, 14]})
    np.testing.assert_array_equal(g.k[1], [120, 154, 71, 14])
    with pytest.raises(ValueError, match="4 values"):
        gains_from({**base, "k": [1.0, 2.0, 3.0]})
    with pytest.raises(GainError, match="conjugate"):
        gains_from({**base, "poles_imag": [1.0, 0, 0, 0]})

    values = {"reference.type": "min_snap", "reference.center": [0.0, 1.5],
              "reference.waypoints": [0.0, 1.0, 1.0, 2.0, 2.0, 1.0], "reference.times": None,
              "reference.average_speed": 1.0}
    ref, horizon = reference_from(values)
    assert isinstance(ref, MinimumSnap) and horizon == ref.t_end
    ref, horizon = reference_from({**values, "reference.times": [0.0, 1.0, 3.0]})
    assert horizon == 3.0
    with pytest.raises(ValueError, match="nonzero"):
        reference_from({**values, "reference.type": "circle", "reference.omega": 0.0,
                        "reference.radius": 1.0, "reference.phase": 0.0})


@pytest.mark.parametrize("args, reason", [
    (["-p", "initial_state:=[0.0, 1.0]"], "initial_state"),
    (["-p", "mass:=-1.0"], "mass"),
    (["-p", "start_on_reference:=true", "-p", "initial_offset:=[1.0]"], "initial_offset"),
    (["-p", "initial_command:=full"], "initial_command"),
])
def test_sim_refuses_bad_parameters_with_the_reason(procs, ros_env, args, reason):
    p = procs([script("planar_uav_sim"), "--ros-args", *args], ros_env, "sim")
    assert p.wait(20) == 2, p.output()
    out = p.output()
    assert "[fatal]" in out and reason in out and "Traceback" not in out, out


# ------------------------------------------------------------------------------------------
# the node and the offline builder: one controller
# ------------------------------------------------------------------------------------------
def test_node_and_offline_builder_build_the_same_controller_from_the_params_file():
    """``planar_uav_controller`` built from config/planar_uav.yaml (as ``ros2 run`` builds it, cut
    off from the graph) and ``planar_uav_from_params`` on the file's section: the same law, the
    same reference, the same start-up feasibility check."""
    from fblin_ros.ros.replay import offline_node
    from fblin_ros.params.planar_uav import planar_uav_from_params

    params = CONFIG / "planar_uav.yaml"
    offline = planar_uav_from_params(
        rosutil.config("planar_uav")["planar_uav_controller"]["ros__parameters"])
    with offline_node(params) as (section, node):
        assert section == "planar_uav_controller"
        online = node.controller
        assert online.params == offline.params and online.thrust_min == offline.thrust_min
        np.testing.assert_array_equal(online.gains.k, offline.gains.k)
        assert online.reference_report == offline.reference_report and offline.reference_report.ok
        rng = np.random.default_rng(6)
        x0 = offline.feedforward(0.0).x
        for ctl in (online, offline):
            ctl.reset(0.0, x0)
        for k in range(1, 6):
            x = x0 + rng.normal(scale=0.1, size=6)
            a, b = online.update(0.002 * k, x), offline.update(0.002 * k, x)
            np.testing.assert_allclose(a.u, b.u, rtol=0, atol=1e-12)
            np.testing.assert_allclose(a.xi_dot, b.xi_dot, rtol=0, atol=1e-12)
            np.testing.assert_allclose(a.reference, b.reference, rtol=0, atol=1e-12)


def test_a_start_far_off_the_reference_enters_it_through_the_blend_over_dds(ros_env, tmp_path):
    """`fblin run planar_uav` started 3 m off its hover reference with poles −6…−9, whose
    designed transient from there would saturate (entry: direct gives 3 m of error, 20 m/s²,
    fit 0.95): the controller logs the entry and flies the blend with zero error — every
    recorded position error ≤ 1e-5, no saturation flag, and the vehicle on the hover point at the end."""
    import subprocess
    import sys

    bag = tmp_path / "bag"
    proc = subprocess.run(
        [sys.executable, "-m", "fblin_ros.cli", "run", "planar_uav", "--bag", str(bag),
         "--no-progress", "-p", "planar_uav_sim.initial_offset:=[3.0,0.0,0.0,0.0,0.0,0.0]",
         "-p", "planar_uav_controller.poles:=[-6.0,-7.0,-8.0,-9.0]",
         "-p", "planar_uav_sim.duration:=4.0"],
        env=ros_env, capture_output=True, text=True, timeout=240)
    out = proc.stdout + proc.stderr
    assert proc.returncode == 0, out[-3000:]
    assert "starting 3 m from the reference: entering it over" in out, out[-3000:]
    msgs, _, _ = rosutil.read_bag(bag)
    err = np.array([list(m.position) for m in msgs["/planar_uav_controller/error"]])
    assert np.abs(err[:, :2]).max() <= 1e-5 and np.abs(err).max() <= 1e-4, np.abs(err).max(0)
    flags = [(v.key, v.value) for m in msgs["/diagnostics"] for s in m.status for v in s.values
             if v.key in ("thrust_saturated", "torque_saturated")]
    assert flags and all(value == "False" for _, value in flags), set(flags)
    last = msgs["/odom"][-1].pose.pose.position
    ref = msgs["/planar_uav_controller/reference"][-1].points[0].positions
    assert abs(last.y - ref[0]) <= 1e-5 and abs(last.z - ref[1]) <= 1e-5
