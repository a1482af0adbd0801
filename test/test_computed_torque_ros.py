"""The computed-torque loop over real DDS: bringup, bag read back by rosbags, bad input."""
from __future__ import annotations

import math
import signal
import subprocess
import sys
import threading
import time

import numpy as np
import pytest
import yaml

from conftest import CONFIG
from rosutil import (commands, joint_loop, joint_state, overrides, read_bag, stamps,
                     two_link_sampled_run)

pytestmark = pytest.mark.ros

TWO_LINK = str(CONFIG / "robots/two_link.urdf")


def two_link_params(tmp_path, duration=3.0, **ct):
    doc = yaml.safe_load((CONFIG / "two_link_computed_torque.yaml").read_text())
    doc["manipulator_sim"]["ros__parameters"]["duration"] = duration
    doc["computed_torque"]["ros__parameters"].update(ct)
    path = tmp_path / "params.yaml"
    path.write_text(yaml.safe_dump(doc))
    return path, doc


@pytest.mark.slow
def test_lockstep_over_dds_records_a_bag_that_matches_the_sampled_sim(tmp_path, ros_env):
    params, doc = two_link_params(tmp_path)
    bag = tmp_path / "bag"
    proc = subprocess.run([sys.executable, "-m", "fblin_ros.cli", "run", str(params), "--bag",
                           str(bag), "--timeout", "120", "-q"], env=ros_env,
                          capture_output=True, text=True, timeout=180)
    assert proc.returncode == 0, proc.stdout + proc.stderr
    meta = yaml.safe_load((bag / "metadata.yaml").read_text())["rosbag2_bagfile_information"]
    meta_counts = {t["topic_metadata"]["name"]: t["message_count"]
                   for t in meta["topics_with_message_count"]}
    msgs, counts, _ = read_bag(bag)
    recorded = set(doc["recorder"]["ros__parameters"]["topics"]) | {"/clock", "/diagnostics"}
    assert recorded <= set(msgs), f"missing topics: {recorded - set(msgs)}"
    for topic, n in meta_counts.items():
        assert len(msgs[topic]) == n == counts[topic], topic
    steps = int(round(3.0 / 0.001)) + 1
    assert len(msgs["/joint_states"]) == steps
    assert len(msgs["/computed_torque/error"]) == steps
    assert sum(m.data.tolist() != [] for m in msgs["/effort_controller/commands"]) >= steps

    err = np.array([m.position for m in msgs["/computed_torque/error"]])
    t_err = stamps(msgs["/computed_torque/error"])
    assert np.max(np.abs(err[-1])) < 1e-3, err[-1]

    # lockstep is deterministic: the bag's errors are those of sim.py's sampled loop
    _, _, run = two_link_sampled_run(doc, 3.0)
    np.testing.assert_allclose(t_err, run.t, atol=1e-9)
    np.testing.assert_allclose(err, run.error[:, :2], atol=1e-9)


# -- bad input, in process --------------------------------------------------------------------
def make_controller(h, **params):
    from fblin_ros.ros.computed_torque_node import ComputedTorqueNode

    base = dict(urdf=TWO_LINK, kp=[25.0], kd=[10.0], reference__type="setpoint",
                reference__offset=[0.2, 0.1], state_timeout=0.3, diagnostics_period=0.0)
    base.update(params)
    return ComputedTorqueNode(context=h.context, parameter_overrides=overrides(**base))


def setup_loop(h, **params):
    node = make_controller(h, **params)
    return node, joint_loop(h, node)


def diagnostics(h):
    return [(s.level, s.message) for m in h.received["/diagnostics"] for s in m.status]


def test_a_valid_state_gives_the_closed_form_computed_torque(harness):
    from fblin_ros.plants.two_link import TwoLinkModel

    node, pub = setup_loop(harness)
    q, v = np.array([0.5, -0.3]), np.array([0.2, 0.1])
    # extra joints and any order: mapped by name
    pub.publish(joint_state(["gripper", "joint2", "joint1"], [9.0, q[1], q[0]], [9.0, v[1], v[0]]))
    assert harness.spin_until(lambda: commands(harness))
    m = TwoLinkModel()
    vv = -10.0 * v - 25.0 * (q - np.array([0.2, 0.1]))
    expected = m.mass_matrix(q) @ vv + m.coriolis(q, v) + m.gravity(q)
    np.testing.assert_allclose(commands(harness)[0], expected, atol=1e-9)


@pytest.mark.parametrize("bad, reason", [
    ({"position": [math.nan, 0.0]}, "NaN or inf"),
    ({"velocity": [0.0, math.inf]}, "NaN or inf"),
    ({"name": ["joint1", "shoulder"]}, "lacks joint"),
    ({"position": [0.1]}, "2 names but 1 positions"),
])
def test_a_bad_state_gives_the_safe_command_and_a_diagnostic(harness, bad, reason):
    from fblin_ros.plants.two_link import TwoLinkModel

    node, pub = setup_loop(harness, safe_mode="gravity")
    q = [0.4, 0.2]
    pub.publish(joint_state(["joint1", "joint2"], q, [0.0, 0.0], 0.0))
    assert harness.spin_until(lambda: len(commands(harness)) == 1)
    fields = {"name": ["joint1", "joint2"], "position": q, "velocity": [0.0, 0.0], **bad}
    pub.publish(joint_state(fields["name"], fields["position"], fields["velocity"], 0.001))
    assert harness.spin_until(lambda: len(commands(harness)) == 2)
    # safe_mode gravity: hold N(q) at the last valid configuration
    np.testing.assert_allclose(commands(harness)[1], TwoLinkModel().gravity(np.array(q)),
                               atol=1e-9)
    assert harness.spin_until(lambda: any(lvl == b"\x02" and reason in text
                                          for lvl, text in diagnostics(harness)))
    # the node survives and acts on the next good state
    pub.publish(joint_state(["joint1", "joint2"], q, [0.0, 0.0], 0.002))
    assert harness.spin_until(lambda: len(commands(harness)) == 3)
    assert node.n_rejected == 1


def test_a_stale_state_gives_the_safe_command_and_an_error_diagnostic(harness):
    node, pub = setup_loop(harness, safe_mode="zero")
    pub.publish(joint_state(["joint1", "joint2"], [0.1, 0.1], [0.0, 0.0]))
    assert harness.spin_until(lambda: len(commands(harness)) == 1)
    assert harness.spin_until(lambda: len(commands(harness)) >= 3, timeout=3.0)
    assert all(np.all(c == 0.0) for c in commands(harness)[1:])
    assert any(lvl == b"\x02" and "stale state" in text for lvl, text in diagnostics(harness))


def test_gain_changes_are_validated_at_run_time(harness):
    from rclpy.parameter import Parameter

    node, _ = setup_loop(harness)
    res = node.set_parameters([Parameter("kp", value=[-4.0])])[0]
    assert not res.successful and "not Hurwitz" in res.reason
    assert node.controller.gains.k[0, 0] == 25.0
    res = node.set_parameters([Parameter("kp", value=[49])])[0]  # an int list is accepted
    assert res.successful
    np.testing.assert_allclose(node.controller.gains.k[:, 0], 49.0)


def test_a_joint_trajectory_on_the_topic_is_followed(harness):
    from trajectory_msgs.msg import JointTrajectory, JointTrajectoryPoint

    from fblin_ros.ros.conversions import duration

    node, pub = setup_loop(harness)
    pub.publish(joint_state(["joint1", "joint2"], [0.2, 0.1], [0.0, 0.0], 0.0))
    assert harness.spin_until(lambda: commands(harness))
    traj = JointTrajectory()
    traj.joint_names = ["joint2", "joint1"]  # mapped by name
    for t, (a, b) in [(1.0, (0.5, 1.0)), (2.0, (0.0, 0.0))]:
        traj.points.append(JointTrajectoryPoint(positions=[a, b], time_from_start=duration(t)))
    tp = harness.publisher(JointTrajectory, "joint_trajectory")
    assert harness.wait_matched(tp)
    tp.publish(traj)
    assert harness.spin_until(lambda: node.controller.reference.__class__.__name__
                              == "JointTrajectoryReference")
    np.testing.assert_allclose(node.controller.reference.derivatives(1.0)[0], [1.0, 0.5])
    np.testing.assert_allclose(node.controller.reference.derivatives(0.0)[0], [0.2, 0.1])


def test_a_trajectory_outside_the_position_limits_is_clipped_and_reported(harness):
    """two_link.urdf's joints stop at ±12.566 rad: a trajectory to 20 rad is followed up to the
    limit, and /diagnostics says WARN reference_clipped."""
    from trajectory_msgs.msg import JointTrajectory, JointTrajectoryPoint

    from fblin_ros.ros.conversions import duration

    node, pub = setup_loop(harness)
    pub.publish(joint_state(["joint1", "joint2"], [0.2, 0.1], [0.0, 0.0], 0.0))
    assert harness.spin_until(lambda: commands(harness))
    traj = JointTrajectory(joint_names=["joint1", "joint2"], points=[JointTrajectoryPoint(
        positions=[20.0, 0.1], time_from_start=duration(0.001))])
    tp = harness.publisher(JointTrajectory, "joint_trajectory")
    assert harness.wait_matched(tp)
    tp.publish(traj)
    assert harness.spin_until(lambda: node.controller.reference.__class__.__name__
                              == "JointTrajectoryReference")
    pub.publish(joint_state(["joint1", "joint2"], [0.2, 0.1], [0.0, 0.0], 0.5))
    assert harness.spin_until(lambda: len(commands(harness)) >= 2)
    ev = node.controller.last
    assert ev.reference[0, 0] == pytest.approx(12.566) and ev.status["clipped_joints"] == [0]
    assert harness.spin_until(lambda: any(lvl == b"\x01" and "reference_clipped" in text
                                          for lvl, text in diagnostics(harness)))


def test_the_sim_rejects_a_command_of_the_wrong_length_and_holds_the_last(harness):
    from diagnostic_msgs.msg import DiagnosticArray
    from sensor_msgs.msg import JointState
    from std_msgs.msg import Float64MultiArray

    from fblin_ros.ros.qos import CONTROL_QOS
    from fblin_ros.ros.manipulator_sim_node import ManipulatorSimNode

    sim = harness.add(ManipulatorSimNode(context=harness.context, parameter_overrides=overrides(
        urdf=TWO_LINK, mode="lockstep", start_delay=0.0, initial_positions=[0.0, 0.0])))
    harness.listen(JointState, "joint_states")
    harness.listen(DiagnosticArray, "/diagnostics")
    cmd = harness.publisher(Float64MultiArray, "effort_controller/commands", CONTROL_QOS)
    assert harness.spin_until(lambda: len(harness.received["joint_states"]) == 1)
    cmd.publish(Float64MultiArray(data=[1.0, 2.0]))
    assert harness.spin_until(lambda: len(harness.received["joint_states"]) == 2)
    cmd.publish(Float64MultiArray(data=[1.0, 2.0, 3.0]))  # wrong length
    assert harness.spin_until(lambda: len(harness.received["joint_states"]) == 3)
    assert harness.received["joint_states"][-1].effort.tolist() == [1.0, 2.0]
    assert sim.n_bad_commands == 1
    assert harness.spin_until(lambda: any("has 3 values, expected 2" in s.message
                                          for m in harness.received["/diagnostics"]
                                          for s in m.status))


# -- refusing to start -------------------------------------------------------------------------
@pytest.mark.parametrize("node, edit, message", [
    ("computed_torque", {"kp": [-5.0, 10.0], "kd": [5.0]}, "not Hurwitz"),
    ("computed_torque", {"joints": ["joint1", "wrist"]}, "unknown joint(s) ['wrist']"),
    ("computed_torque", {"urdf": "robots/no_such_arm.urdf"}, "URDF not found"),
    ("computed_torque", {"kp": "fast"}, "parameter 'kp' must be double array"),
    ("computed_torque", {"reference": {"type": "spiral"}}, "must be one of"),
    ("manipulator_sim", {"initial_positions": [0.1, 0.2, 0.3]}, "needs 2 values"),
    ("manipulator_sim", {"mode": "turbo"}, "must be one of"),
    ("manipulator_sim", {"urdf": "/nonexistent/robot.urdf"}, "URDF not found"),
])
def test_a_bad_params_file_stops_the_node_with_the_reason(tmp_path, ros_env, node, edit,
                                                          message):
    doc = yaml.safe_load((CONFIG / "two_link_computed_torque.yaml").read_text())
    body = doc[node]["ros__parameters"]
    if "reference" in edit:
        body["reference"].update(edit.pop("reference"))
    if "kp" in edit:
        body.pop("natural_frequency", None)
        body.pop("damping", None)
    body.update(edit)
    path = tmp_path / "bad.yaml"
    path.write_text(yaml.safe_dump(doc))
    module = {"computed_torque": "computed_torque_node",
              "manipulator_sim": "manipulator_sim_node"}[node]
    proc = subprocess.run([sys.executable, "-m", f"fblin_ros.ros.{module}", "--ros-args",
                           "--params-file", str(path)], env=ros_env, capture_output=True,
                          text=True, timeout=60)
    assert proc.returncode == 2, proc.stdout + proc.stderr
    assert message in proc.stderr
    assert "Traceback" not in proc.stderr


def test_an_unparsable_params_file_is_a_clean_error(tmp_path, ros_env):
    path = tmp_path / "broken.yaml"
    path.write_text("computed_torque:\n  ros__parameters:\n    kp: [1, 2\n")
    proc = subprocess.run([sys.executable, "-m", "fblin_ros.ros.computed_torque_node",
                           "--ros-args", "--params-file", str(path)], env=ros_env,
                          capture_output=True, text=True, timeout=60)
    assert proc.returncode == 2
    assert "cannot start" in proc.stderr and "Traceback" not in proc.stderr


@pytest.mark.slow
@pytest.mark.parametrize("sig", [signal.SIGINT, signal.SIGTERM], ids=["Ctrl-C", "SIGTERM"])
def test_stopping_the_bringup_stops_every_node_and_leaves_a_complete_bag(tmp_path, ros_env, sig):
    """`fblin run` with a sim that would run forever (duration 0, real time): a signal to the
    bringup stops sim, controller and recorder, and the bag reads back whole."""
    params, doc = two_link_params(tmp_path, duration=0.0)
    doc["manipulator_sim"]["ros__parameters"]["mode"] = "realtime"
    params.write_text(yaml.safe_dump(doc))
    bag = tmp_path / "bag"
    proc = subprocess.Popen([sys.executable, "-m", "fblin_ros.cli", "run", str(params), "--bag",
                             str(bag)], env=ros_env, stdout=subprocess.PIPE,
                            stderr=subprocess.STDOUT, text=True)
    lines: list[str] = []
    reader = threading.Thread(target=lambda: lines.extend(proc.stdout), daemon=True)
    reader.start()
    try:
        deadline = time.monotonic() + 60
        while time.monotonic() < deadline and not any("recording /computed_torque/error" in ln
                                                       for ln in lines):
            time.sleep(0.1)  # the recorder hears the controller: the loop is closed
        time.sleep(3.0)  # a few seconds of real-time control
        assert proc.poll() is None, "".join(lines)
        proc.send_signal(sig)
        proc.wait(timeout=30)
        reader.join(5)
    finally:
        if proc.poll() is None:
            proc.kill()
    out = "".join(lines)
    assert proc.returncode == 0, out
    children = subprocess.run(["pgrep", "-f", str(params)], capture_output=True, text=True)
    assert children.stdout.strip() == "", "a node outlived the bringup"
    msgs, counts, meta_counts = read_bag(bag)
    assert counts == meta_counts == {t: len(m) for t, m in msgs.items()}
    assert len(msgs["/joint_states"]) > 500 and len(msgs["/computed_torque/error"]) > 500


def test_bringup_without_a_recorder_does_not_wait_for_one(tmp_path, ros_env):
    params, doc = two_link_params(tmp_path, duration=0.5)
    assert doc["manipulator_sim"]["ros__parameters"]["wait_for_recorder"]
    proc = subprocess.run([sys.executable, "-m", "fblin_ros.cli", "run", str(params),
                           "--no-record", "--timeout", "60", "-q"], env=ros_env,
                          capture_output=True, text=True, timeout=90)
    assert proc.returncode == 0, proc.stdout + proc.stderr
    assert "bag:" not in proc.stdout


@pytest.mark.parametrize("every, expected", [(0, 0), (2, 2)])
def test_telemetry_can_be_decimated_without_touching_the_commands(harness, every, expected):
    node, pub = setup_loop(harness, telemetry_every=every)
    from sensor_msgs.msg import JointState

    harness.listen(JointState, "computed_torque/error")
    for k in range(4):
        pub.publish(joint_state(["joint1", "joint2"], [0.1, 0.1], [0.0, 0.0], 0.001 * k))
        harness.spin_until(lambda: len(commands(harness)) == k + 1)
    harness.spin_for(0.3)
    assert len(commands(harness)) == 4
    assert len(harness.received["computed_torque/error"]) == expected


def test_a_lockstep_sim_pauses_for_a_lagging_recorder_then_runs_on_without_a_silent_one(harness):
    """With wait_for_recorder the sim waits while the recorder lags more than recorder_max_lag
    states; a recorder that stops reporting is given up on after RECORDER_SILENCE seconds."""
    from diagnostic_msgs.msg import DiagnosticStatus, KeyValue
    from sensor_msgs.msg import JointState
    from std_msgs.msg import Float64MultiArray

    from fblin_ros.ros.sim_node import RECORDER_SILENCE
    from fblin_ros.ros.manipulator_sim_node import ManipulatorSimNode

    harness.add(ManipulatorSimNode(context=harness.context, parameter_overrides=overrides(
        urdf=TWO_LINK, wait_for_recorder="/recorder/status", recorder_max_lag=3,
        start_delay=0.0)))
    states = harness.received["joint_states"]
    cmd = harness.publisher(Float64MultiArray, "effort_controller/commands")
    harness.node.create_subscription(  # a controller that answers every state at once
        JointState, "joint_states",
        lambda m: (states.append(m), cmd.publish(Float64MultiArray(data=[0.0, 0.0]))), 100)
    status = harness.publisher(DiagnosticStatus, "/recorder/status")
    ready = DiagnosticStatus(level=b"\x00", values=[KeyValue(key="/joint_states", value="0")])
    harness.node.create_timer(0.05, lambda: status.publish(ready) if not states else None)
    harness.spin_until(lambda: len(states) >= 1, 10.0, "the first state")
    harness.spin_for(1.0)
    paused_at = len(states)
    assert paused_at <= 3 + 2, "the sim ran ahead of a recorder that reported nothing recorded"
    harness.spin_for(RECORDER_SILENCE + 1.5)
    assert len(states) > paused_at + 100, "the sim stayed paused for a silent recorder"


def test_the_work_after_the_command_runs_in_order_even_without_the_executor(harness):
    """The telemetry of a state is deferred to a zero-period timer (run_after_command). Driven
    by hand, without that timer ever firing, a second state first runs the first state's part,
    and destroy_node runs the last one's: every state's ~/error arrives, in order. With the
    executor spinning, the timer runs it."""
    from sensor_msgs.msg import JointState

    node = make_controller(harness, message_io="rclpy", telemetry_every=1)
    sub = harness.listen(JointState, "/computed_torque/error")
    received = harness.received["/computed_torque/error"]
    # matched before anything is sent (volatile: a message before the match is lost)
    assert harness.spin_until(lambda: sub.get_publisher_count() >= 1)
    q, v = [0.2, 0.1], [0.0, 0.0]
    node._on_state(joint_state(["joint1", "joint2"], q, v, 0.000))
    assert node._after is not None  # deferred: nothing of the telemetry out yet
    node._on_state(joint_state(["joint1", "joint2"], q, v, 0.001))
    node._on_state(joint_state(["joint1", "joint2"], q, v, 0.002))
    assert harness.spin_until(lambda: len(received) == 2)
    np.testing.assert_allclose(stamps(received), [0.000, 0.001], atol=1e-9)
    harness.add(node)  # now the executor spins it: the timer runs the third state's part
    assert harness.spin_until(lambda: len(received) == 3)
    assert node._after is None
    node._on_state(joint_state(["joint1", "joint2"], q, v, 0.003))
    harness.executor.remove_node(node)
    node.destroy_node()  # runs what is left
    harness.nodes.remove(node)
    assert harness.spin_until(lambda: len(received) == 4)
    np.testing.assert_allclose(stamps(received), [0.000, 0.001, 0.002, 0.003], atol=1e-9)
