"""The quadrotor nodes over real DDS (own domain id, localhost): odom → cmd_wrench, lockstep.

* Sim + controller + recorder as three processes in lockstep from config/quadrotor.yaml, started
  by ``fblin run``, the sim on the figure-eight's flat state 1 m off and turned 30°: the bag, read
  back with rosbags, holds the loop that sim.py's sampled loop computes, step for step to 1e-9
  (states, commands, errors, ξ), and ``fblin analyze`` on it fits ``expm(A t) z0`` per output.
* The controller as a process, driven by odometry this test publishes: NaN, a zero quaternion and
  a stale odom give the hover command (m g, 0, 0, 0) and an ERROR diagnostic; a Path becomes a
  minimum-snap of (x, y, z, yaw) ending at its last pose, heading included.
* An infeasible reference (negative thrust) is refused at start with the time and the reason.
"""
from __future__ import annotations

import math
from functools import partial

import numpy as np
import pytest

pytest.importorskip("rclpy")

from conftest import script  # noqa: E402
from rosutil import (diagnostics_of, level, lockstep_bag, odometry_states,  # noqa: E402
                     rows_by_stamp, stamp_sec as stamp, wrench_controller)

pytestmark = pytest.mark.ros

M, G = 1.0, 9.81


def odom_msg(t: float, x):
    from fblin_ros.ros.quadrotor_node import odometry_message

    return odometry_message(t, np.asarray(x, dtype=float))


def test_lockstep_loop_over_dds_is_the_sampled_loop_of_sim_py_and_analyze_fits_expm(
        procs, ros_env, tmp_path):
    from fblin_ros.ros.analyze_cli import run_analysis
    from fblin_ros.params.quadrotor import (quadrotor_from_params, quadrotor_initial_state,
                                            quadrotor_plant_from_params)
    from fblin_ros.plants.quadrotor import odometry_to_state
    from fblin_ros.sim import simulate

    duration = 2.0
    cfg, bag, (msgs, counts, meta_counts) = lockstep_bag(procs, ros_env, tmp_path, "quadrotor",
                                                         duration)
    topics = {"/odom", "/cmd_wrench", "/quadrotor_controller/reference",
              "/quadrotor_controller/error", "/quadrotor_controller/xi", "/clock"}
    assert topics <= set(msgs), sorted(msgs)
    assert counts == meta_counts
    n_steps = int(round(duration / 0.002)) + 1
    print("recorded:", {t: f"{len(msgs[t])}/{n_steps}" for t in sorted(topics)})
    for topic in topics:
        assert n_steps // 10 <= len(msgs[topic]) <= n_steps + 10, (topic, len(msgs[topic]))

    sim_p = cfg["quadrotor_sim"]["ros__parameters"]
    ctl_model = quadrotor_from_params(cfg["quadrotor_controller"]["ros__parameters"])
    x0 = quadrotor_initial_state(sim_p)
    run = simulate(plant=quadrotor_plant_from_params(sim_p), controller=ctl_model, x0=x0,
                   t_final=duration, dt=1e-3, mode="sampled", control_period=0.002,
                   record_every=2)
    assert run.ok and len(run.t) == n_steps

    at = partial(rows_by_stamp, msgs, period=0.002)  # a topic's messages, their rows in the run

    odom, k = at("/odom")
    assert odom[0].header.frame_id == "odom" and odom[0].child_frame_id == "base_link"
    x_bag = odometry_states(odom, odometry_to_state)
    q_run = run.x[k, 6:10] / np.linalg.norm(run.x[k, 6:10], axis=1)[:, None]
    np.testing.assert_allclose(x_bag[:, :6], run.x[k, :6], atol=1e-9)
    np.testing.assert_allclose(x_bag[:, 6:10], q_run, atol=1e-9)
    np.testing.assert_allclose(x_bag[:, 10:], run.x[k, 10:], atol=1e-9)

    answers = [m for m in msgs["/cmd_wrench"] if stamp(m) <= duration + 1e-9]
    msgs["/cmd_wrench"] = answers          # (later: the watchdog's hover, node-clock stamps)
    cmd, k = at("/cmd_wrench")
    assert cmd[0].header.frame_id == "base_link"
    u_bag = np.array([(m.wrench.force.z, m.wrench.torque.x, m.wrench.torque.y,
                       m.wrench.torque.z) for m in cmd])
    dev_u = np.abs(u_bag - run.u[k]).max()
    np.testing.assert_allclose(u_bag, run.u[k], atol=1e-9)

    err, k = at("/quadrotor_controller/error")
    assert list(err[0].name) == ["x", "y", "z", "yaw", "x_ddot", "y_ddot", "z_ddot"]
    z_bag = np.array([(*e.position[:4], *e.velocity[:4], *e.position[4:], *e.velocity[4:])
                      for e in err])
    np.testing.assert_allclose(z_bag, run.error[k], atol=1e-9)
    xi, k = at("/quadrotor_controller/xi")
    np.testing.assert_allclose([list(m.position) for m in xi], run.xi[k], atol=1e-9)
    print(f"ROS lockstep vs sim.py sampled loop: max |u_bag − u_sim| = {dev_u:.1e}; "
          f"|e(0)| = {np.abs(run.error[0, :3]).max():.2f} m, e_yaw(0) = "
          f"{math.degrees(run.error[0, 3]):.1f}°")

    # fblin analyze: the bag alone (its params.yaml) → the quadrotor loop, expm(A t) z0 per output
    analysis, _ = run_analysis(bag)
    assert analysis.loop == "quadrotor" and analysis.controller == "quadrotor_controller"
    assert [o.name for o in analysis.outputs] == ["x", "y", "z", "yaw"]
    assert [i.name for i in analysis.inputs] == ["force.z (u1)", "torque.x", "torque.y",
                                                 "torque.z"]
    fits = {o.name: o.prediction_max_deviation for o in analysis.outputs}
    print("analyze: max |e − expm(A t) z0| per output:", {k: f"{v:.1e}" for k, v in fits.items()})
    assert analysis.outputs[0].initial_error == pytest.approx(1.0, abs=1e-9)
    assert analysis.outputs[3].initial_error == pytest.approx(math.radians(30), abs=1e-9)
    assert all(v < 2e-3 for v in fits.values())      # the sampled loop's O(dt) at 500 Hz

    # the run summary speaks of outputs in their units, not of joints in rad
    import contextlib
    import io

    from fblin_ros.ros.summary import print_tracking_summary

    out = io.StringIO()
    with contextlib.redirect_stdout(out):
        print_tracking_summary(bag)
    text = out.getvalue()
    assert "| output | unit | RMS error |" in text and "[rad]" not in text, text
    assert "| x | m |" in text and "| yaw | rad |" in text and "| x_ddot | m/s² |" in text
    from fblin_ros.bag.report import markdown

    report = markdown(analysis)  # and so does fblin analyze, its inputs too
    assert "| x | m |" in report and "| yaw | rad |" in report
    assert "| force.z (u1) | N |" in report and "| torque.x | N·m |" in report


def test_controller_bad_and_stale_odom_give_hover_and_a_diagnostic_and_paths_are_followed(
        procs, ros_env, peer):
    from geometry_msgs.msg import PoseStamped
    from nav_msgs.msg import Path as PathMsg

    from fblin_ros.ros.conversions import sec_to_stamp

    ctl = procs([script("quadrotor_controller"), "--ros-args", "-p", "reference.type:=hover",
                 "-p", "reference.center:=[0.0, 0.0, 1.0]", "-p", "state_timeout:=0.4",
                 "-p", "diagnostics_period:=0.05"], ros_env, "controller")
    cmds, send, path = wrench_controller(peer, "quadrotor_controller")

    def wrench(c):
        return (c.wrench.force.z, c.wrench.torque.x, c.wrench.torque.y, c.wrench.torque.z)

    hover_state = [0, 0, 1.0, 0, 0, 0, 0, 0, 0, 1.0, 0, 0, 0]
    for k in range(5):                      # at rest on the hover point: u = (m g, 0, 0, 0)
        c = send(odom_msg(50.0 + 0.01 * k, hover_state), "a command for valid odom")
        assert c.header.frame_id == "base_link" and c.header.stamp.sec == 50
        np.testing.assert_allclose(wrench(c), [M * G, 0, 0, 0], atol=1e-9)

    nan = odom_msg(50.1, hover_state)
    nan.twist.twist.angular.z = float("nan")
    zero_q = odom_msg(50.11, hover_state)
    zero_q.pose.pose.orientation.w = 0.0
    for msg, why in ((nan, "finite"), (zero_q, "quaternion")):
        c = send(msg, f"the safe command for a bad ({why}) odom")
        assert wrench(c) == (pytest.approx(M * G), 0.0, 0.0, 0.0)
        peer.spin_until(lambda: any(level(s) == 2 and why in s.message
                                    for s in diagnostics_of(peer, "quadrotor_controller")),
                        5.0, f"an ERROR diagnostic naming the {why}")

    # a Path to (1, 1, 2) heading 90°, then (2, 0, 1.5) heading 180°, stamped
    msg = PathMsg()
    msg.header.frame_id = "odom"
    for (x, y, z, yaw), ts in (((1.0, 1.0, 2.0, math.pi / 2), 52.0),
                               ((2.0, 0.0, 1.5, math.pi), 54.0)):
        ps = PoseStamped()
        ps.header.stamp = sec_to_stamp(ts)
        ps.pose.position.x, ps.pose.position.y, ps.pose.position.z = x, y, z
        ps.pose.orientation.z, ps.pose.orientation.w = math.sin(yaw / 2), math.cos(yaw / 2)
        msg.poses.append(ps)
    peer.spin_until(lambda: path.get_subscription_count() >= 1, 5.0, "the Path subscription")
    path.publish(msg)
    peer.spin_until(lambda: "following 2 waypoint(s)" in ctl.output(), 5.0,
                    "the controller to take the Path")
    refs = peer.received["/quadrotor_controller/reference"]
    for t, expected in ((52.0, (1.0, 1.0, 2.0, math.pi / 2)), (55.0, (2.0, 0.0, 1.5, math.pi))):
        n = len(refs)
        send(odom_msg(t, hover_state), f"a command at t = {t}")
        peer.spin_until(lambda: len(refs) > n, 5.0, "the reference telemetry")
        np.testing.assert_allclose(refs[-1].points[0].positions, expected, atol=1e-9)

    # silence: the watchdog sends the hover command and a stale ERROR
    n = len(cmds)
    peer.spin_until(lambda: any(level(s) == 2 and "stale" in s.message
                                for s in diagnostics_of(peer, "quadrotor_controller")),
                    5.0, "a stale-state diagnostic")
    peer.spin_until(lambda: len(cmds) > n, 5.0, "the watchdog's hover command")
    assert all(wrench(m) == (pytest.approx(M * G), 0.0, 0.0, 0.0) for m in cmds[n:])
    assert ctl.p.poll() is None, ctl.output()


@pytest.mark.parametrize("args, reason", [
    # z = 1.5 + 1.2 sin(...)? a vertical bob is not a preset: a min-snap dropping 3 m in 0.6 s
    (["-p", "reference.type:=min_snap", "-p",
      "reference.waypoints:=[0.0, 0.0, 4.0, 0.0, 0.0, 0.0, 1.0, 0.0]", "-p",
      "reference.times:=[0.0, 0.6]"], "needs thrust -"),
    (["-p", "reference.type:=circle", "-p", "reference.omega:=6.0"], "reference refused"),
    (["-p", "k:=[1.0, 5.0, 1.0, 1.0]"], "not Hurwitz"),
    (["-p", "inertia:=[1.0, 2.0]"], "inertia"),
])
def test_controller_refuses_infeasible_references_and_bad_parameters_with_the_reason(
        procs, ros_env, args, reason):
    p = procs([script("quadrotor_controller"), "--ros-args", *args], ros_env, "controller")
    assert p.wait(20) == 2, p.output()
    out = p.output()
    assert "[fatal]" in out and reason in out and "Traceback" not in out, out
    if reason == "needs thrust -":
        assert "t = " in out and "refuse_infeasible" in out


def test_an_observer_the_sampled_loop_cannot_hold_stops_the_node_at_start_up(tmp_path, ros_env):
    """The start-up check runs on the loop with the observer's errors
    (augmented_closed_loop_matrix), not the chain alone: observer poles −300…−400 at 100 Hz are
    refused with the spectral radius (the shipped −12…−18 fly: test_quadrotor_rotorpy_ros)."""
    import subprocess
    import sys

    import yaml

    from conftest import CONFIG

    doc = yaml.safe_load((CONFIG / "quadrotor_rotorpy_crazyflie.yaml").read_text())
    body = doc["quadrotor_controller"]["ros__parameters"]
    body["control_period"] = 0.01
    body["observer_poles"] = [-300.0, -350.0, -400.0]
    path = tmp_path / "fast_observer.yaml"
    path.write_text(yaml.safe_dump({"quadrotor_controller": doc["quadrotor_controller"]}))
    proc = subprocess.run([sys.executable, "-m", "fblin_ros.ros.quadrotor_node",
                           "--ros-args", "--params-file", str(path)], env=ros_env,
                          capture_output=True, text=True, timeout=60)
    assert proc.returncode == 2, proc.stdout + proc.stderr
    assert "spectral radius 3.0000 ≥ 1 at T = 10 ms" in proc.stderr, proc.stderr
    assert "Traceback" not in proc.stderr
