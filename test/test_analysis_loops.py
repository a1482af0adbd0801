"""Analysis of the other loops' telemetry layouts (ROS-free, synthetic bags whose error is the
exact solution ``expm(A t) z0`` of the designed dynamics, so a wrong layout shows at once)."""
from __future__ import annotations

import numpy as np
import pytest
import scipy.linalg

from fblin_ros.bag import encoders
from fblin_ros.bag.analysis import analyze_bag
from fblin_ros.bag.contracts import array_layout, joint_state_layout
from fblin_ros.bag.writer import BagWriter
from fblin_ros.laws.gains import ChainGains

T0 = 1_800_000_000_000_000_000  # wall-clock ns of the recording
DT = 2_000_000  # 2 ms


def exact_errors(A, z0, n):
    F = scipy.linalg.expm(A * DT * 1e-9)
    z = np.empty((n, len(z0)))
    z[0] = z0
    for k in range(1, n):
        z[k] = F @ z[k - 1]
    return z


def test_planar_uav_error_layout_and_wrench_commands(tmp_path):
    """(y, z, y_ddot, z_ddot) JointState: position (e, ë), velocity (ė, e⃛) — the analysis
    reorders it to the lecture's z = (e, ė, ë, e⃛) and the prediction is exact."""
    gains = ChainGains.from_poles([-2.0, -2.5, -3.0, -3.5], 2)
    A = gains.closed_loop_matrix()  # 8x8, z[j*2 + i] = e_i^(j)
    z0 = np.array([0.5, 0.0, 0.1, 0.0, 0.0, -0.2, 0.0, 0.0])
    n = 1500
    z = exact_errors(A, z0, n)
    with BagWriter(tmp_path / "uav") as w:
        for name, ty in (("/odom", "nav_msgs/msg/Odometry"),
                         ("/cmd_wrench", "geometry_msgs/msg/WrenchStamped"),
                         ("/planar_uav_controller/error", "sensor_msgs/msg/JointState")):
            w.add_topic(name, ty)
        for k in range(n):
            stamp = k * DT
            zk = z[k]
            w.write("/planar_uav_controller/error", encoders.encode_joint_state(
                stamp, ["y", "z", "y_ddot", "z_ddot"], [zk[0], zk[1], zk[4], zk[5]],
                [zk[2], zk[3], zk[6], zk[7]]), T0 + 10 + k * 1000)
            w.write("/cmd_wrench", encoders.encode_stamped_six(
                stamp, [0, 0, 9.81 + 0.1 * zk[0], 0.01 * zk[1], 0, 0]), T0 + 11 + k * 1000)
        # the watchdog's hover command once the states stop: stamped with the wall clock
        w.write("/cmd_wrench", encoders.encode_stamped_six(T0 + 10**9, [0, 0, 9.81, 0, 0, 0]),
                T0 + 10**9)
    a = analyze_bag(tmp_path / "uav", A=A)
    assert a.loop == "planar_uav" and a.planar and [o.name for o in a.outputs] == ["y", "z"]
    for o in a.outputs:
        assert o.prediction_max_deviation < 1e-12
    assert a.outputs[0].initial_error == 0.5
    assert a.outputs[0].max_error == pytest.approx(np.max(np.abs(z[:, 0])))
    assert [i.name for i in a.inputs] == ["force.z (u1)", "torque.x (u2)"]
    u1 = 9.81 + 0.1 * z[:, 0]
    assert a.inputs[0].max_abs == pytest.approx(np.max(np.abs(u1)))
    assert a.inputs[0].integral_u2 == pytest.approx(np.sum(u1[:-1] ** 2) * DT * 1e-9)
    assert any("another clock" in note for note in a.notes)
    # one free decay of four close real modes per axis is numerically degenerate (Gram matrix
    # condition ~1e16): the analysis declines to identify rather than print noise
    assert a.identified is None


def test_model_controller_array_layout(tmp_path):
    """The model controller's [t, y1^(0), y1^(1), y2^(0), y2^(1)] (output-major, its A's order)."""
    k = np.array([[4.0, 4.0], [9.0, 6.0]])
    A = np.zeros((4, 4))  # output-major: (e1, ė1, e2, ė2)
    A[0, 1] = A[2, 3] = 1.0
    A[1, :2] = -k[0]
    A[3, 2:] = -k[1]
    z = exact_errors(A, np.array([0.3, 0.0, -0.2, 0.1]), 800)
    label = "t,y1^(0),y1^(1),y2^(0),y2^(1)"
    with BagWriter(tmp_path / "model") as w:
        for name in ("/state", "/input", "/model_controller/error"):
            w.add_topic(name, "std_msgs/msg/Float64MultiArray")
        for i in range(len(z)):
            t = i * DT * 1e-9
            w.write("/model_controller/error",
                    encoders.encode_float64_multi_array_labeled(label, [t, *z[i]]), T0 + i * 1000)
            w.write("/input", encoders.encode_float64_multi_array([z[i, 0], -z[i, 2]]),
                    T0 + i * 1000 + 1)
    a = analyze_bag(tmp_path / "model", A=A)
    assert a.loop == "model" and [o.name for o in a.outputs] == ["y1", "y2"]
    assert all(o.prediction_max_deviation < 1e-12 for o in a.outputs)
    assert a.outputs[1].initial_error == -0.2
    assert [i.name for i in a.inputs] == ["u0", "u1"]
    assert a.inputs[1].max_abs == pytest.approx(0.2)


def test_unicycle_detection_and_effort_from_error(tmp_path):
    A = ChainGains.from_poles([-1.5, -1.5], 2).closed_loop_matrix()
    z = exact_errors(A, np.array([0.2, -0.1, 0.0, 0.0]), 600)
    with BagWriter(tmp_path / "uni") as w:
        w.add_topic("/odom", "nav_msgs/msg/Odometry")
        w.add_topic("/cmd_vel", "geometry_msgs/msg/Twist")
        w.add_topic("/unicycle_controller/error", "sensor_msgs/msg/JointState")
        for i in range(len(z)):
            w.write("/unicycle_controller/error", encoders.encode_joint_state(
                i * DT, ["x", "y"], z[i, :2].tolist(), z[i, 2:].tolist(), [0.5, 0.1]),
                T0 + i * 1000)
    a = analyze_bag(tmp_path / "uni", A=A)
    assert a.loop == "unicycle" and a.planar is False
    assert [i.name for i in a.inputs] == ["linear.x", "angular.z"]
    assert a.inputs[0].rms == pytest.approx(0.5)
    assert all(o.prediction_fit > 1 - 1e-9 for o in a.outputs)
    assert "/cmd_vel" in " ".join(a.notes)  # declared, nothing recorded


def test_layout_errors_are_reasons():
    assert isinstance(joint_state_layout(["a", "b"], 2, 1, 0), str)
    assert isinstance(joint_state_layout(["a", "b_ddot", "c"], 3, 3, 0), str)
    lay = joint_state_layout(["y", "z", "y_ddot", "z_ddot"], 4, 4, 0)
    assert lay.n_z == 8 and lay.names == ["y", "z"]
    assert lay.row((1, 2, 5, 6), (3, 4, 7, 8), ()) == (1, 2, 3, 4, 5, 6, 7, 8)
    assert isinstance(array_layout("x,y", 2), str)
    assert isinstance(array_layout("t,a,b", 3), str)
    lay = array_layout("t,q^(0),q^(1),r^(0)", 4)
    assert lay.names == ["q", "r"] and lay.out_cols == [0, 2] and lay.rate_cols == [1, None]


def test_diagnostic_flags_and_values():
    """Flag time with a zero-order hold between messages of one status; numeric values' range
    (a singularity margin such as PFL's coupling or the UAV's thrust); counters ignored; an
    interval between two clocks (a wall-stamped watchdog message in a sim-time run) skipped."""
    from fblin_ros.bag.streams import FlagTimes

    f = FlagTimes()
    s = 10**9
    f.add(0, [(0, "pfl: controller", "tracking", "", {"singular": "False", "coupling": "0.3",
                                                       "updates": "1"})])
    f.add(s, [(1, "pfl: controller", "active: singular", "", {"singular": "True",
                                                              "coupling": "0.01"})])
    f.add(3 * s, [(0, "pfl: controller", "tracking", "", {"singular": "False",
                                                          "coupling": "0.2"})])
    f.add(T0, [(2, "pfl: controller", "stale", "", {"singular": "False"})])  # wall clock
    f.finish(4 * s)
    assert f.seconds["pfl: controller: singular"] == pytest.approx(2.0)
    assert f.activations["pfl: controller: singular"] == 1
    assert f.value_range == {"pfl: controller: coupling": [0.01, 0.3]}
    assert f.level_seconds["pfl: controller: WARN"] == pytest.approx(2.0)
    assert f.level_seconds["pfl: controller: OK"] == pytest.approx(1.0)


def test_unstamped_telemetry_falls_back_to_receive_times(tmp_path):
    A = np.array([[0.0, 1.0], [-4.0, -4.0]])
    z = exact_errors(A, np.array([0.1, 0.0]), 200)
    with BagWriter(tmp_path / "nostamp") as w:
        w.add_topic("/c/error", "sensor_msgs/msg/JointState")
        for k in range(len(z)):
            w.write("/c/error", encoders.encode_joint_state(0, ["a"], [z[k, 0]], [z[k, 1]]),
                    T0 + k * DT)
    a = analyze_bag(tmp_path / "nostamp", A=A)
    assert any("do not advance" in n for n in a.notes)
    assert a.duration == pytest.approx((len(z) - 1) * DT * 1e-9)
    assert a.outputs[0].prediction_max_deviation < 1e-12


def test_quadrotor_error_layout_detection_and_full_wrench_commands(tmp_path):
    """(x, y, z, yaw, x_ddot, y_ddot, z_ddot) JointState: position (e, ë), velocity (ė, e⃛) with
    ë, e⃛ of the position only (the heading's chain has order 2) — reordered to the law's
    z = (e, ė, ë_xyz, e⃛_xyz), 14 entries; the loop is told from the planar UAV's (same topics)
    by its controller; the commands are the full wrench (force.z, torque.x/y/z)."""
    from fblin_ros.laws.quadrotor import Z_INDEX, quadrotor_gains

    A = quadrotor_gains().closed_loop_matrix()
    z0 = np.zeros(14)
    z0[Z_INDEX[(0, 0)]], z0[Z_INDEX[(3, 0)]], z0[Z_INDEX[(2, 1)]] = 1.0, 0.5, -0.2
    n = 1200
    z = exact_errors(A, z0, n)
    pos = [Z_INDEX[(i, 0)] for i in range(4)] + [Z_INDEX[(i, 2)] for i in range(3)]
    vel = [Z_INDEX[(i, 1)] for i in range(4)] + [Z_INDEX[(i, 3)] for i in range(3)]
    with BagWriter(tmp_path / "quad") as w:
        for name, ty in (("/odom", "nav_msgs/msg/Odometry"),
                         ("/cmd_wrench", "geometry_msgs/msg/WrenchStamped"),
                         ("/quadrotor_controller/error", "sensor_msgs/msg/JointState")):
            w.add_topic(name, ty)
        for k in range(n):
            w.write("/quadrotor_controller/error", encoders.encode_joint_state(
                k * DT, ["x", "y", "z", "yaw", "x_ddot", "y_ddot", "z_ddot"],
                z[k, pos].tolist(), z[k, vel].tolist()), T0 + 10 + k * 1000)
            w.write("/cmd_wrench", encoders.encode_stamped_six(
                k * DT, [0, 0, 9.81, 0.1 * z[k, 0], -0.2, 0.3 * z[k, 3]]), T0 + 11 + k * 1000)
    a = analyze_bag(tmp_path / "quad", A=A)
    assert a.loop == "quadrotor" and a.controller == "quadrotor_controller"
    assert [o.name for o in a.outputs] == ["x", "y", "z", "yaw"]
    assert all(o.prediction_max_deviation < 1e-12 for o in a.outputs)
    assert a.outputs[3].initial_error == 0.5
    assert [i.name for i in a.inputs] == ["force.z (u1)", "torque.x", "torque.y", "torque.z"]
    assert a.inputs[2].max_abs == pytest.approx(0.2)
    assert a.inputs[3].max_abs == pytest.approx(0.3 * 0.5)
    lay = joint_state_layout(["x", "y", "z", "yaw", "x_ddot", "y_ddot", "z_ddot"], 7, 7, 0)
    assert lay.n_z == 14 and lay.names == ["x", "y", "z", "yaw"]
