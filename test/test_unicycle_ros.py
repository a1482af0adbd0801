"""The unicycle nodes over real DDS (own domain id, localhost): odom → cmd_vel, lockstep.

* The controller as a process, driven by odometry this test publishes: NaN, a zero quaternion
  and a stale odom give a zero Twist and an ERROR on /diagnostics; Twist vs TwistStamped; bad
  parameters refuse to start; a gain change that is not Hurwitz is rejected with the reason.
* The sim as a process, driven by commands this test publishes: odom follows the exact arc of
  (42), the twist is reported in base_link, acceleration limits ramp the speeds.
* Sim + controller + recorder brought up by ``fblin run config/unicycle.yaml`` in lockstep: the
  bag, read back with rosbags, holds every topic with the counts of metadata.yaml, and the loop it
  recorded is the sampled loop of sim.py step for step.
"""
from __future__ import annotations

import math
import time
from pathlib import Path

import numpy as np
import pytest
import yaml

pytest.importorskip("rclpy")

from conftest import CONFIG, script  # noqa: E402
import rosutil  # noqa: E402
from rosutil import diagnostics_of, level, publish_until, stamp_sec  # noqa: E402

pytestmark = pytest.mark.ros


def odometry(t: float, x: float, y: float, yaw: float, speed: float = 0.0):
    from nav_msgs.msg import Odometry

    from fblin_ros.plants.unicycle import quaternion_from_yaw
    from fblin_ros.ros.conversions import sec_to_stamp

    msg = Odometry()
    msg.header.stamp = sec_to_stamp(t)
    msg.header.frame_id = "odom"
    msg.child_frame_id = "base_link"
    msg.pose.pose.position.x, msg.pose.pose.position.y = x, y
    q = msg.pose.pose.orientation
    q.x, q.y, q.z, q.w = quaternion_from_yaw(yaw)
    msg.twist.twist.linear.x = speed
    return msg


def wait_connected(peer, pub, sub_topic_count=1, timeout=15.0, readers=()):
    """Until the node's reader of ``pub`` is matched, and each of our ``readers`` has its writer
    (telemetry is volatile: a reader matched late misses the first messages; on a loaded machine
    it once matched after the whole exchange)."""
    peer.spin_until(lambda: pub.get_subscription_count() >= sub_topic_count
                    and all(r.get_publisher_count() >= 1 for r in readers), timeout,
                    "the node to subscribe and publish")


# ------------------------------------------------------------------------------------------
# the controller node, driven by this test
# ------------------------------------------------------------------------------------------
@pytest.mark.parametrize("stamped", [False, True], ids=["Twist", "TwistStamped"])
def test_controller_bad_and_stale_odom_give_zero_twist_and_a_diagnostic(procs, ros_env, peer,
                                                                         stamped):
    from diagnostic_msgs.msg import DiagnosticArray
    from geometry_msgs.msg import Twist, TwistStamped
    from nav_msgs.msg import Odometry

    ctl = procs([script("unicycle_controller"), "--ros-args",
                 "-p", "reference.type:=circle", "-p", "reference.radius:=2.0",
                 "-p", "reference.omega:=0.25", "-p", "state_timeout:=1.0",
                 "-p", "diagnostics_period:=0.05",
                 "-p", f"use_stamped_cmd_vel:={'true' if stamped else 'false'}"],
                ros_env, "controller")
    cmd_type = TwistStamped if stamped else Twist
    peer.subscribe(cmd_type, "cmd_vel")
    peer.subscribe(DiagnosticArray, "/diagnostics", qos=10)
    odom = peer.publisher(Odometry, "odom")
    wait_connected(peer, odom)
    cmds = peer.received["cmd_vel"]

    def twist(m):
        return m.twist if stamped else m

    def send_and_wait(msg, what):
        n = len(cmds)
        publish_until(peer, odom, msg, lambda: len(cmds) > n, what)
        return cmds[-1]

    # valid odometry on the circle (at (2, 0) heading +y): the DFL command u1 = ξ = R ω = 0.5
    for k in range(5):
        t = 100.0 + 0.02 * k
        c = send_and_wait(odometry(t, 2.0, 0.0, math.pi / 2), "a command for valid odom")
        if k == 0:  # exactly on the reference: the feedforward (u1d, u2d) = (R ω, ω)
            assert twist(c).linear.x == pytest.approx(0.5, abs=1e-12)
            assert twist(c).angular.z == pytest.approx(0.25, abs=1e-12)
        assert 0.4 < twist(c).linear.x < 0.6
        if stamped:
            assert c.header.frame_id == "base_link"
            assert c.header.stamp.sec == 100  # stamped like the odometry it answers

    bad = [odometry(100.2, float("nan"), 0.0, math.pi / 2), odometry(100.22, 2.0, 0.0, 0.0)]
    bad[1].pose.pose.orientation.z = bad[1].pose.pose.orientation.w = 0.0  # zero quaternion
    bad.append(odometry(100.24, 2.0, 0.0, 0.0))
    bad[2].pose.pose.position.y = float("inf")
    for msg, why in zip(bad, ("NaN", "quaternion", "NaN or inf")):
        c = send_and_wait(msg, f"the safe command for a {why} odom")
        assert (twist(c).linear.x, twist(c).angular.z) == (0.0, 0.0)
        peer.spin_until(lambda: any(level(s) == 2 and why in s.message
                                    for s in diagnostics_of(peer, "unicycle_controller")),
                        5.0, f"an ERROR diagnostic naming the {why}")

    # one more valid state, then silence: the watchdog sends zero Twists and a stale ERROR
    c = send_and_wait(odometry(100.26, 2.0, 0.0, math.pi / 2), "a command after recovery")
    assert twist(c).linear.x > 0.4
    n = len(cmds)
    peer.spin_until(lambda: any(level(s) == 2 and "stale" in s.message
                                for s in diagnostics_of(peer, "unicycle_controller")),
                    5.0, "a stale-state diagnostic")
    assert len(cmds) > n
    assert all(twist(m).linear.x == 0.0 and twist(m).angular.z == 0.0 for m in cmds[n:])
    assert ctl.p.poll() is None, ctl.output()  # still running: nothing crashed


def test_controller_reports_the_xi_bound_and_standstill(procs, ros_env, peer):
    """A robot on a reference at rest ('hold'): standing still (OK, zero Twist), ξ at ξ_min."""
    from diagnostic_msgs.msg import DiagnosticArray
    from geometry_msgs.msg import Twist
    from nav_msgs.msg import Odometry
    from sensor_msgs.msg import JointState

    procs([script("unicycle_controller"), "--ros-args", "-p", "reference.type:=hold",
           "-p", "diagnostics_period:=0.0", "-p", "state_timeout:=5.0"], ros_env, "controller")
    peer.subscribe(Twist, "cmd_vel")
    peer.subscribe(DiagnosticArray, "/diagnostics", qos=10)
    xi_sub = peer.subscribe(JointState, "/unicycle_controller/xi", qos=10)
    odom = peer.publisher(Odometry, "odom")
    wait_connected(peer, odom, readers=(xi_sub,))
    for k in range(5):
        n = len(peer.received["cmd_vel"])
        publish_until(peer, odom, odometry(3.0 + 0.1 * k, 1.0, 2.0, 0.3),
                      lambda: len(peer.received["cmd_vel"]) > n, "a command")
    c = peer.received["cmd_vel"][-1]
    assert (c.linear.x, c.angular.z) == (0.0, 0.0)
    peer.spin_until(lambda: any("standing still" in s.message and level(s) == 0
                                for s in diagnostics_of(peer, "unicycle_controller")),
                    5.0, "a standstill diagnostic: got " + str(
                        [s.message for s in diagnostics_of(peer, "unicycle_controller")]))
    peer.spin_until(lambda: len(peer.received["/unicycle_controller/xi"]) >= 5, 5.0, "ξ")
    assert peer.received["/unicycle_controller/xi"][-1].position[0] == pytest.approx(0.05)


def test_controller_reports_xi_held_at_its_bound_as_a_warning(procs, ros_env, peer):
    """A robot 2 m ahead of a circle's reference: the law wants to stop (ξ → 0); ξ is held at
    ξ_min with the sign of travel, the command stays finite, /diagnostics says WARN
    xi_at_bound, and ~/xi shows ξ = ξ_min."""
    from diagnostic_msgs.msg import DiagnosticArray
    from geometry_msgs.msg import Twist
    from nav_msgs.msg import Odometry
    from sensor_msgs.msg import JointState

    procs([script("unicycle_controller"), "--ros-args", "-p", "reference.type:=circle",
           "-p", "reference.radius:=2.0", "-p", "reference.omega:=0.25", "-p", "xi_min:=0.08",
           "-p", "diagnostics_period:=0.0", "-p", "state_timeout:=5.0"], ros_env, "controller")
    peer.subscribe(Twist, "cmd_vel")
    peer.subscribe(DiagnosticArray, "/diagnostics", qos=10)
    xi_sub = peer.subscribe(JointState, "/unicycle_controller/xi", qos=10)
    odom = peer.publisher(Odometry, "odom")
    wait_connected(peer, odom, readers=(xi_sub,))
    th = 1.0  # 2 m ahead along the circle, heading along its tangent
    pose = (2.0 * math.cos(th), 2.0 * math.sin(th), th + math.pi / 2)
    cmds = peer.received["cmd_vel"]
    for k in range(40):
        n = len(cmds)
        publish_until(peer, odom, odometry(0.02 * k, *pose), lambda: len(cmds) > n, "a command")
    assert all(math.isfinite(c.linear.x) and math.isfinite(c.angular.z) for c in cmds)
    assert min(c.linear.x for c in cmds) == pytest.approx(0.08)  # held there, never below
    assert max(abs(c.angular.z) for c in cmds) <= 2.0
    peer.spin_until(lambda: any(level(s) == 1 and "xi_at_bound" in s.message
                                for s in diagnostics_of(peer, "unicycle_controller")),
                    5.0, "a WARN xi_at_bound diagnostic")
    peer.spin_until(lambda: len(peer.received["/unicycle_controller/xi"]) >= 40, 5.0, "ξ")
    xi = [m.position[0] for m in peer.received["/unicycle_controller/xi"]]
    assert xi[0] == pytest.approx(0.5) and min(xi) == pytest.approx(0.08)
    values = {kv.key: kv.value for s in diagnostics_of(peer, "unicycle_controller")
              if "xi_at_bound" in s.message for kv in s.values}
    assert float(values["xi"]) == pytest.approx(0.08) and values["xi_at_bound"] == "True"


def test_controller_refuses_bad_parameters(procs, ros_env):
    cases = [
        (["-p", "kp:=[-1.0, 1.0]", "-p", "kd:=[2.0, 2.0]"], "Hurwitz"),
        (["-p", "kp:=[1.0, 1.0]"], "kp and kd together"),
        (["-p", "poles:=[0.5, -1.0]"], "negative real part"),
        (["-p", "reference.type:=spiral"], "reference.type"),
        (["-p", "xi_min:=0.0"], "xi_min"),
        (["-p", "max_speed:=0.01"], "exceed"),
        (["-p", "reference.radius:=-1.0"], "reference.radius"),
    ]
    started = [(procs([script("unicycle_controller"), "--ros-args", *args], ros_env, "bad"), why)
               for args, why in cases]
    started.append((procs([script("unicycle_sim"), "--ros-args", "-p",
                           "initial_pose:=[0.0, 1.0]"], ros_env, "badsim"), "initial_pose"))
    for proc, why in started:
        assert proc.wait(20) == 2, proc.output()
        out = proc.output()
        assert "[fatal]" in out and why in out, out
        assert "Traceback" not in out, out


def test_controller_rejects_a_gain_change_that_is_not_hurwitz(procs, ros_env, peer):

    procs([script("unicycle_controller"), "--ros-args"], ros_env, "controller")
    set_array = rosutil.parameter_setter(peer, "unicycle_controller")

    def set_poles(values):
        return set_array("poles", values)

    bad = set_poles([0.5, -2.0])
    assert not bad.successful and "negative real part" in bad.reason
    good = set_poles([-2.0, -3.0])
    assert good.successful, good.reason


# ------------------------------------------------------------------------------------------
# the sim node, driven by this test
# ------------------------------------------------------------------------------------------
@pytest.mark.parametrize("stamped", [False, True], ids=["Twist", "TwistStamped"])
def test_sim_integrates_cmd_vel_into_odom_in_lockstep(procs, ros_env, peer, stamped):
    from geometry_msgs.msg import Twist, TwistStamped
    from nav_msgs.msg import Odometry

    from fblin_ros.plants.unicycle import Unicycle, yaw_from_quaternion
    from fblin_ros.ros.conversions import stamp_to_sec

    procs([script("unicycle_sim"), "--ros-args", "-p", "initial_pose:=[1.0, -1.0, 0.5]",
           "-p", "publish_period:=0.02", "-p", "dt:=0.002", "-p", "duration:=1.0",
           "-p", f"use_stamped_cmd_vel:={'true' if stamped else 'false'}",
           "-p", "odom_frame:=odom", "-p", "base_frame:=base_link"], ros_env, "sim")
    states = []
    cmd = peer.publisher(TwistStamped if stamped else Twist, "cmd_vel")

    def answer(msg):  # the controller's part in lockstep: a constant command
        states.append(msg)
        c = TwistStamped() if stamped else Twist()
        tw = c.twist if stamped else c
        tw.linear.x, tw.angular.z = 0.8, -0.6
        tw.linear.y = 5.0  # ignored: a unicycle cannot move sideways
        cmd.publish(c)

    from fblin_ros.ros.qos import CONTROL_QOS
    peer.node.create_subscription(Odometry, "odom", answer, CONTROL_QOS)
    peer.spin_until(lambda: len(states) >= 51, 20.0, "51 odometry messages (1 s)")
    first, last = states[0], states[50]
    assert stamp_to_sec(first.header.stamp) == 0.0
    assert stamp_to_sec(last.header.stamp) == pytest.approx(1.0)
    assert last.header.frame_id == "odom" and last.child_frame_id == "base_link"
    # lockstep: every step runs with the command that answered the state before it
    x = Unicycle.exact_step(np.array([1.0, -1.0, 0.5]), np.array([0.8, -0.6]), 1.0)
    p, q = last.pose.pose.position, last.pose.pose.orientation
    np.testing.assert_allclose([p.x, p.y, yaw_from_quaternion(q.x, q.y, q.z, q.w)], x,
                               atol=1e-9)
    assert last.twist.twist.linear.x == 0.8 and last.twist.twist.angular.z == -0.6
    assert last.twist.twist.linear.y == 0.0


def test_sim_acceleration_limit_ramps_the_applied_speed(procs, ros_env, peer):
    from geometry_msgs.msg import Twist
    from nav_msgs.msg import Odometry

    from fblin_ros.ros.qos import CONTROL_QOS

    procs([script("unicycle_sim"), "--ros-args", "-p", "publish_period:=0.01",
           "-p", "max_accel:=0.5", "-p", "max_speed:=1.0", "-p", "max_angular_accel:=2.0",
           "-p", "duration:=3.0"], ros_env, "sim")
    cmd = peer.publisher(Twist, "cmd_vel")
    states = []

    def answer(msg):
        states.append(msg)
        c = Twist()
        c.linear.x, c.angular.z = 3.0, 1.0
        cmd.publish(c)

    peer.node.create_subscription(Odometry, "odom", answer, CONTROL_QOS)
    peer.spin_until(lambda: len(states) >= 301, 30.0, "3 s of odometry")
    v = np.array([s.twist.twist.linear.x for s in states])
    w = np.array([s.twist.twist.angular.z for s in states])
    t = np.arange(len(v)) * 0.01
    # ramps at 0.5 m/s² and 2 rad/s² from the first answered step, capped by max_speed
    np.testing.assert_allclose(v[1:301], np.minimum(0.5 * t[:300] + 0.005, 1.0), atol=1e-9)
    np.testing.assert_allclose(w[1:301], np.minimum(2.0 * t[:300] + 0.02, 1.0), atol=1e-9)


# ------------------------------------------------------------------------------------------
# sim + controller + recorder, lockstep, from config/unicycle.yaml
# ------------------------------------------------------------------------------------------
def read_checked_bag(bag_dir: Path):
    """The bag through rosbags, its counts checked against metadata.yaml."""
    msgs, reader_counts, counts = rosutil.read_bag(bag_dir)
    assert reader_counts == counts
    assert {k: len(v) for k, v in msgs.items()} == counts
    meta = yaml.safe_load((bag_dir / "metadata.yaml").read_text())["rosbag2_bagfile_information"]
    assert meta["message_count"] == sum(counts.values())
    return counts, msgs


def test_lockstep_loop_over_dds_is_the_sampled_loop_of_sim_py(procs, ros_env, tmp_path):
    """``fblin run`` on config/unicycle.yaml (8 s of sim time): recorder, controller and sim as
    three processes; the bag read back with rosbags is sim.py's sampled loop to 1e-9."""
    pytest.importorskip("rosbags")
    from fblin_ros.params.unicycle import (unicycle_from_params, unicycle_initial_state,
                                           unicycle_plant_from_params)
    from fblin_ros.plants.unicycle import yaw_from_quaternion
    from fblin_ros.sim import simulate

    cfg = yaml.safe_load((CONFIG / "unicycle.yaml").read_text())
    duration = 8.0
    cfg["unicycle_sim"]["ros__parameters"]["duration"] = duration
    params = tmp_path / "unicycle.yaml"
    params.write_text(yaml.safe_dump(cfg))
    sim_p = cfg["unicycle_sim"]["ros__parameters"]
    ctl_p = cfg["unicycle_controller"]["ros__parameters"]
    bag_dir = tmp_path / "unicycle_run"
    run_all = procs([script("fblin"), "run", params, "--bag", bag_dir, "--timeout", "90"],
                    ros_env, "fblin-run")
    assert run_all.wait(100) == 0, run_all.output()
    assert "Traceback" not in run_all.output(), run_all.output()

    counts, msgs = read_checked_bag(bag_dir)
    period = sim_p["publish_period"]
    n_states = int(round(duration / period)) + 1
    expected = {"/odom", "/cmd_vel", "/unicycle_controller/reference",
                "/unicycle_controller/error", "/unicycle_controller/xi", "/clock", "/diagnostics"}
    # fblin run records /parameter_events too; its channel exists once a node declared or
    # changed a parameter after the recorder subscribed (a start-up race: either way)
    assert set(counts) - {"/parameter_events"} == expected
    # the sim waited for the recorder: every state (the final one, published as the sim exits,
    # may be lost with its DDS writer) and every answer to it
    assert counts["/odom"] in (n_states - 1, n_states)
    for topic in expected - {"/odom", "/clock", "/diagnostics"}:
        assert counts[topic] >= counts["/odom"] - 1, (topic, counts)

    # the same loop in sim.py: sampled at publish_period, RK4 at dt, the same limits and gains
    # (the controller, plant and x0 the nodes build, from the same sections)
    controller = unicycle_from_params(ctl_p)
    ref = controller.reference
    plant = unicycle_plant_from_params(sim_p)
    run = simulate(plant=plant, controller=controller, x0=unicycle_initial_state(sim_p),
                   t_final=duration, dt=sim_p["dt"], mode="sampled", control_period=period,
                   record_every=int(round(period / sim_p["dt"])))
    assert run.ok and len(run.t) == n_states

    odom = msgs["/odom"]
    assert odom[0].header.frame_id == "odom" and odom[0].child_frame_id == "base_link"
    np.testing.assert_allclose([stamp_sec(m.header.stamp) for m in odom],
                               run.t[:len(odom)], atol=1e-9)
    pose = np.array([(m.pose.pose.position.x, m.pose.pose.position.y,
                      yaw_from_quaternion(m.pose.pose.orientation.x, m.pose.pose.orientation.y,
                                          m.pose.pose.orientation.z, m.pose.pose.orientation.w))
                     for m in odom])
    np.testing.assert_allclose(pose[:, :2], run.x[:len(odom), :2], atol=1e-9)
    np.testing.assert_allclose(np.cos(pose[:, 2] - run.x[:len(odom), 2]), 1.0, atol=1e-12)
    # the twist in base_link is the command the drive applied over the step before
    np.testing.assert_allclose([m.twist.twist.linear.x for m in odom[1:]],
                               run.u[:len(odom) - 1, 0], atol=1e-9)

    def at(topic):  # a topic's messages and their rows in the run, by stamp
        ms = msgs[topic]
        k = np.array([int(round(stamp_sec(m.header.stamp) / period)) for m in ms])
        return ms, k

    err, k = at("/unicycle_controller/error")
    assert list(err[0].name) == ["x", "y"]
    np.testing.assert_allclose([(*m.position, *m.velocity) for m in err], run.error[k],
                               atol=1e-9)
    np.testing.assert_allclose([tuple(m.effort) for m in err], run.u[k], atol=1e-9)
    xi, k = at("/unicycle_controller/xi")
    np.testing.assert_allclose([m.position[0] for m in xi], run.xi[k, 0], atol=1e-9)
    refs, k = at("/unicycle_controller/reference")
    np.testing.assert_allclose([list(m.points[0].positions) for m in refs],
                               [ref.derivatives(t)[0] for t in run.t[k]], atol=1e-12)
    # cmd_vel (an unstamped Twist) is the same sequence of commands, in order
    bag_u = np.array([(m.linear.x, m.angular.z) for m in msgs["/cmd_vel"]])
    while len(bag_u) and not bag_u[-1].any():
        bag_u = bag_u[:-1]  # zero Twists the watchdog may send once the sim has stopped
    np.testing.assert_allclose(bag_u, run.u[:len(bag_u)], atol=1e-9)

    # and it tracks: 0.5 m off at the start, within the sampled loop's lag at the end
    assert np.hypot(*run.error[0, :2]) == pytest.approx(0.5, abs=1e-9)
    e_end = np.hypot(*err[-1].position)
    print(f"ROS lockstep unicycle: |e(0)| = 0.5 m, |e({duration:g} s)| = {e_end:.2e} m")
    assert e_end < 0.15 * period + 1e-3
    # the bag alone reproduces the run: its odometry replayed offline through the controller
    # of the same params file gives the recorded commands and telemetry (fblin replay)
    from fblin_ros.ros.replay import replay

    report = replay(bag_dir, params)
    assert report.ok, report.markdown()
    assert report.states == counts["/odom"]

    # during the run (stamped in sim time, like the states; the watchdog's waiting/stale
    # reports before and after it carry the wall clock) the controller reported OK throughout
    diag = [s for arr in msgs["/diagnostics"] for s in arr.status
            if s.name.startswith("unicycle_controller") and stamp_sec(arr.header.stamp) <= duration]
    assert diag and all(level(s) == 0 for s in diag), [s.message for s in diag]


# ------------------------------------------------------------------------------------------
# nav_msgs/Path → spline arrays (no DDS needed), and a Path followed over DDS
# ------------------------------------------------------------------------------------------
def make_path(points, stamps=None, header_stamp=0.0):
    from geometry_msgs.msg import PoseStamped
    from nav_msgs.msg import Path

    from fblin_ros.ros.conversions import sec_to_stamp

    msg = Path()
    msg.header.frame_id = "odom"
    msg.header.stamp = sec_to_stamp(header_stamp)
    for k, (x, y) in enumerate(points):
        ps = PoseStamped()
        ps.header.frame_id = "odom"
        if stamps is not None:
            ps.header.stamp = sec_to_stamp(stamps[k])
        ps.pose.position.x, ps.pose.position.y = float(x), float(y)
        ps.pose.orientation.w = 1.0
        msg.poses.append(ps)
    return msg


def test_path_arrays_from_stamped_and_unstamped_paths():
    from fblin_ros.ros.unicycle_node import path_arrays

    # stamped poses keep their stamps, in controller time (stamp − t0)
    t, x, y = path_arrays(make_path([(0, 0), (1, 0), (1, 1)], stamps=[10.0, 12.0, 15.0]),
                          t0=9.0, t_now=0.5, speed=1.0)
    np.testing.assert_allclose(t, [1.0, 3.0, 6.0])
    np.testing.assert_allclose(np.c_[x, y], [[0, 0], [1, 0], [1, 1]])
    # unstamped: the current reference position first, repeats dropped, timed at `speed`
    t, x, y = path_arrays(make_path([(1, 0), (1, 0), (1, 2)]), t0=0.0, t_now=4.0, speed=0.5,
                          current=np.array([0.0, 0.0]))
    np.testing.assert_allclose(t, [4.0, 6.0, 10.0])
    np.testing.assert_allclose(np.c_[x, y], [[0, 0], [1, 0], [1, 2]])
    # a header stamp, and no current position: timed from the header
    t, _, _ = path_arrays(make_path([(0, 0), (3, 4)], header_stamp=20.0), t0=10.0, t_now=1.0,
                          speed=5.0)
    np.testing.assert_allclose(t, [10.0, 11.0])
    for msg, why in ((make_path([]), "no poses"),
                     (make_path([(0, 0), (float("nan"), 1)]), "NaN"),
                     (make_path([(0, 0), (0, 0)]), "two distinct")):
        with pytest.raises(ValueError, match=why):
            path_arrays(msg, t0=0.0, t_now=0.0, speed=1.0, current=np.zeros(2))


def test_a_path_on_the_topic_is_followed_to_its_end(procs, ros_env, peer):
    """A Path sent before the first odometry (re-sent until the controller says it has it, as
    a publisher cannot know when a new reader has matched it) is followed from the first one."""
    from nav_msgs.msg import Odometry, Path

    ctl = procs([script("unicycle_controller"), "--ros-args", "-p", "reference.type:=hold",
                 "-p", "path.speed:=0.5", "-p", "path.kind:=rest", "-p", "state_timeout:=5.0"],
                ros_env, "controller")
    path_pub = peer.node.create_publisher(Path, "path", 10)
    peer.spin_until(lambda: path_pub.get_subscription_count() >= 1, 15.0, "the path subscriber")
    deadline = time.monotonic() + 10.0
    while "received before any odometry" not in ctl.output() and time.monotonic() < deadline:
        path_pub.publish(make_path([(0, 0), (1, 0), (2, 1), (2, 2)]))
        peer.spin_for(0.3)
    assert "received before any odometry" in ctl.output(), ctl.output()
    sim = procs([script("unicycle_sim"), "--ros-args", "-p", "publish_period:=0.02",
                 "-p", "duration:=12.0", "-p", "wait_for_subscribers:=2"], ros_env, "sim")
    peer.subscribe(Odometry, "odom")
    states = peer.received["odom"]
    assert sim.wait(60) == 0, sim.output() + ctl.output()
    # the peer did not spin while the sim ran: take every queued odometry, to the final one
    peer.spin_until(lambda: states and stamp_sec(states[-1]) >= 12.0 - 1e-6, 20.0,
                    "the odometry up to the end of the run")
    assert "following a path of 4 pose(s) from t = 0.000 s" in ctl.output(), ctl.output()
    last = states[-1]
    p = last.pose.pose.position
    assert math.hypot(p.x - 2.0, p.y - 2.0) < 0.05  # arrived (stop_radius)
    assert last.twist.twist.linear.x == 0.0  # and standing still
    xs = np.array([(s.pose.pose.position.x, s.pose.pose.position.y) for s in states])
    assert xs[:, 0].max() < 2.1 and xs[:, 1].min() > -0.1  # no wild excursion on the way
    ctl.signal(__import__("signal").SIGTERM)
    assert ctl.wait(10) == 0, ctl.output()


def test_sim_in_realtime_holds_the_latest_command_and_stops_on_sigint(procs, ros_env, peer):
    import signal

    from geometry_msgs.msg import Twist
    from nav_msgs.msg import Odometry

    from fblin_ros.ros.conversions import stamp_to_sec

    sim = procs([script("unicycle_sim"), "--ros-args", "-p", "mode:=realtime",
                 "-p", "publish_period:=0.02", "-p", "initial_pose:=[0.0, 0.0, 0.0]",
                 "-p", "command_timeout:=0.0"],  # no watchdog: the command is held
                ros_env, "sim")
    peer.subscribe(Odometry, "odom")
    states = peer.received["odom"]
    cmd = peer.publisher(Twist, "cmd_vel")
    peer.spin_until(lambda: len(states) >= 5 and cmd.get_subscription_count() >= 1, 20.0,
                    "odometry in realtime")
    c = Twist()
    c.linear.x = 0.5  # one command, then silence: the sim holds it (zero-order hold)
    cmd.publish(c)
    peer.spin_until(lambda: states[-1].twist.twist.linear.x == 0.5, 5.0, "the command applied")
    n0, t_wall0 = len(states), time.monotonic()
    peer.spin_for(1.0)
    wall = time.monotonic() - t_wall0
    recent = states[n0 - 1:]
    stamps = np.array([stamp_to_sec(s.header.stamp) for s in recent])
    # stamps are whole RK4 steps (dt = 1 ms) of sim time, about publish_period apart
    np.testing.assert_allclose(stamps, np.round(stamps / 0.001) * 0.001, atol=1e-9)
    assert np.all(np.diff(stamps) > 0) and 0.014 < np.mean(np.diff(stamps)) < 0.03
    assert 0.3 * wall < stamps[-1] - stamps[0] < 1.5 * wall  # paced by the wall clock
    x = np.array([s.pose.pose.position.x for s in recent])
    np.testing.assert_allclose(np.diff(x), 0.5 * np.diff(stamps), atol=1e-9)  # held 0.5 m/s
    sim.signal(signal.SIGINT)
    assert sim.wait(10) == 0, sim.output()


def test_parameter_helpers_build_gains_and_references():
    from fblin_ros.laws.gains import GainError
    from fblin_ros.references.planar import Circle, FigureEight, StopAndRestart, StraightLine
    from fblin_ros.params.unicycle import unicycle_gains_from as gains_from
    from fblin_ros.params.unicycle import unicycle_reference_from as reference_from

    g = gains_from({"poles": [-1.5, -1.5]})
    np.testing.assert_allclose(g.kp, 2.25 * np.eye(2))
    g = gains_from({"poles": [-1.0, -2.0, -3.0, -4.0]})
    np.testing.assert_allclose(np.diag(g.kp), [2.0, 12.0])
    g = gains_from({"kp": [2.0], "kd": [3.0], "poles": [-9.0, -9.0]})  # kp, kd win over poles
    np.testing.assert_allclose(g.kd, 3.0 * np.eye(2))
    g = gains_from({"kp": [2.0, 0.5, -0.5, 2.0], "kd": [3.0, 3.0]})
    np.testing.assert_allclose(g.kp, [[2.0, 0.5], [-0.5, 2.0]])
    with pytest.raises(ValueError, match="1, 2 or 4"):
        gains_from({"kp": [1.0, 2.0, 3.0], "kd": [1.0]})
    with pytest.raises(ValueError, match="2 or 4"):
        gains_from({"poles": [-1.0]})
    with pytest.raises(GainError):
        gains_from({"kp": [1.0], "kd": [-1.0]})

    base = {"reference.center": [1.0, 2.0], "reference.radius": 1.5, "reference.omega": 0.4,
            "reference.phase": 0.1, "reference.a": 2.0, "reference.b": 1.0,
            "reference.start": [0.0, 1.0], "reference.velocity": [0.2, 0.1],
            "reference.heading": 0.3, "reference.speed": 0.4, "reference.ramp": 1.0,
            "reference.cruise": 2.0, "reference.dwell": 1.0, "reference.turn_radius": 0.0,
            "reference.cycles": 0}
    kinds = {"figure_eight": FigureEight, "circle": Circle, "line": StraightLine,
             "stop_and_restart": StopAndRestart, "hold": StraightLine}
    for kind, cls in kinds.items():
        ref = reference_from({**base, "reference.type": kind})
        assert isinstance(ref, cls)
    c = reference_from({**base, "reference.type": "circle"})
    np.testing.assert_allclose(c.derivatives(0.0)[0], [1.0 + 1.5 * math.cos(0.1),
                                                       2.0 + 1.5 * math.sin(0.1)])
    s = reference_from({**base, "reference.type": "stop_and_restart",
                        "reference.turn_radius": -2.0, "reference.cycles": 2})
    assert s.radius == -2.0 and s.cycles == 2
    assert math.isinf(reference_from({**base, "reference.type": "stop_and_restart"}).radius)


def test_realtime_loop_over_dds_converges(procs, ros_env, peer):
    """Sim (wall clock, 100 Hz odom, command held) and controller as processes. The sim does
    not wait for anyone: the controller's reference clock starts at the first odometry it gets
    (after discovery), the robot 0.5 m off; the error then falls as designed despite the DDS
    latency (poles −3, −3: 2.3 mm after 2.5 s)."""
    from sensor_msgs.msg import JointState

    from fblin_ros.ros.conversions import stamp_to_sec

    ctl = procs([script("unicycle_controller"), "--ros-args", "-p", "poles:=[-3.0, -3.0]"],
                ros_env, "controller")
    peer.subscribe(JointState, "/unicycle_controller/error", qos=100)
    errors = peer.received["/unicycle_controller/error"]
    peer.spin_until(lambda: peer.node.count_publishers("/unicycle_controller/error") >= 1, 15.0,
                    "the controller")
    sim = procs([script("unicycle_sim"), "--ros-args", "-p", "mode:=realtime",
                 "-p", "publish_period:=0.01", "-p", "duration:=8.0",
                 "-p", "initial_pose:=[0.0, 0.5, 0.8]"], ros_env, "sim")
    peer.spin_until(lambda: sim.p.poll() is not None, 30.0, "the sim to finish its 8 s")
    assert sim.wait(5) == 0, sim.output()
    peer.spin_for(0.3)
    assert errors, "no error telemetry"
    t = np.array([stamp_to_sec(m.header.stamp) for m in errors])
    e = np.array([math.hypot(*m.position[:2]) for m in errors])
    assert np.all(np.isfinite(e))
    assert e[0] == pytest.approx(0.5, abs=0.01)  # the robot waited at its initial pose
    assert t[-1] - t[0] > 3.0, f"discovery took {t[0]:.1f} s of the sim's 8 s"
    late = t >= t[0] + 2.5
    assert late.sum() > 20 and e[late].max() < 0.02
    assert ctl.p.poll() is None, ctl.output()


# ------------------------------------------------------------------------------------------
# the node and the offline builder: one controller
# ------------------------------------------------------------------------------------------
def test_node_and_offline_builder_build_the_same_controller_from_the_params_file():
    """``unicycle_controller`` built from config/unicycle.yaml (as ``ros2 run`` builds it, cut off
    from the graph) and ``unicycle_from_params`` on the file's section: the same law."""
    from fblin_ros.ros.replay import offline_node
    from fblin_ros.params.unicycle import unicycle_from_params

    params = CONFIG / "unicycle.yaml"
    offline = unicycle_from_params(yaml.safe_load(params.read_text())["unicycle_controller"]
                                   ["ros__parameters"])
    with offline_node(params) as (section, node):
        assert section == "unicycle_controller"
        online = node.controller
        np.testing.assert_array_equal(online.closed_loop_matrix, offline.closed_loop_matrix)
        assert online.limits == offline.limits
        assert (online.hold_config, online.absolute_time) == (
            offline.hold_config, offline.absolute_time)
        rng = np.random.default_rng(5)
        x0 = np.array([0.0, 0.5, 0.8])
        for ctl in (online, offline):
            ctl.reset(0.0, x0)
        for k in range(1, 6):
            x = x0 + rng.normal(scale=0.2, size=3)
            a, b = online.update(0.01 * k, x), offline.update(0.01 * k, x)
            np.testing.assert_allclose(a.u, b.u, rtol=0, atol=1e-12)
            np.testing.assert_allclose(a.xi_dot, b.xi_dot, rtol=0, atol=1e-12)
            np.testing.assert_allclose(a.error, b.error, rtol=0, atol=1e-12)
