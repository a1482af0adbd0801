"""Every gain checked against the sampled loop that runs, over DDS: a live change through the
parameter service is refused with the spectral radius and the largest gains that would hold (a
fine one accepted and acted on), a params file with gains the loop cannot hold stops the node at
start-up, and a command saturated for saturation_timeout is an ERROR followed by the safe
command."""
from __future__ import annotations

import subprocess
import sys

import numpy as np
import pytest
import yaml

from conftest import CONFIG
from rosutil import commands, joint_loop, joint_state, overrides, parameter_setter

pytestmark = pytest.mark.ros

TWO_LINK = str(CONFIG / "robots/two_link.urdf")
NAMES = ["joint1", "joint2"]


def make_controller(h, **params):
    from fblin_ros.ros.computed_torque_node import ComputedTorqueNode

    base = dict(urdf=TWO_LINK, natural_frequency=[20.0], damping=[1.0],
                reference__type="setpoint", reference__offset=[0.2, 0.1], state_timeout=0.5,
                diagnostics_period=0.0, first_command_wait=0.0)
    base.update(params)
    return ComputedTorqueNode(context=h.context, parameter_overrides=overrides(**base))


def diagnostics(h):
    return [(s.level, s.message) for m in h.received["/diagnostics"] for s in m.status]


def feed(h, pub, n, t0=0.0, q=(0.4, 0.2), period=1e-3):
    """``n`` states at ``period`` from ``t0``, each answered before the next."""
    for k in range(n):
        before = len(commands(h))
        pub.publish(joint_state(NAMES, list(q), [0.0, 0.0], t0 + k * period))
        assert h.spin_until(lambda: len(commands(h)) > before, 5.0, f"the command for state {k}")


@pytest.mark.parametrize("hold, radius", [("predictive", "9.6866"), ("zoh", "8.5584")])
def test_a_live_gain_the_sampled_loop_cannot_hold_is_refused_over_dds_and_a_fine_one_taken(
        harness, hold, radius):
    from fblin_ros.plants.two_link import TwoLinkModel

    node = make_controller(harness, hold=hold)
    pub = joint_loop(harness, node)
    q = (0.2, 0.1)  # at the setpoint: no feedback torque, no saturation at any gain tried
    feed(harness, pub, 20, q=q)  # the measured period is 1 ms
    set_array = parameter_setter(harness, "computed_torque")

    res = set_array("natural_frequency", [3000.0])
    assert not res.successful
    # the radius of the sampled error map at 1 kHz (zoh: the textbook held-PD figure)
    assert f"spectral radius {radius} ≥ 1 at T = 1 ms" in res.reason, res.reason
    # the largest that would hold, in the parameter's own words — and it does hold
    largest = float(res.reason.split("natural_frequency [")[1].split(",")[0].split("]")[0])
    assert 500.0 < largest < 3000.0
    np.testing.assert_allclose(node.controller.gains.kp, 400.0)  # unchanged
    # 20 rad/s at the measured 1 ms: no ERROR from the running check
    assert not any("measured period" in text for _, text in diagnostics(harness))
    assert set_array("natural_frequency", [1.05 * largest]).successful is False
    assert set_array("natural_frequency", [0.98 * largest]).successful

    res = set_array("natural_frequency", [30.0])
    assert res.successful, res.reason
    np.testing.assert_allclose(node.controller.gains.kp, 900.0)
    if hold != "zoh":
        return
    # and the next command is the new gains' computed torque (zoh: the law at the state)
    q = (0.21, 0.11)
    feed(harness, pub, 1, t0=0.020, q=q)
    m = TwoLinkModel()
    qa, v = np.array(q), np.zeros(2)
    vv = -900.0 * (qa - np.array([0.2, 0.1])) - 60.0 * v
    expected = m.mass_matrix(qa) @ vv + m.coriolis(qa, v) + m.gravity(qa)
    np.testing.assert_allclose(commands(harness)[-1], expected, rtol=1e-9)


def test_a_params_file_with_gains_the_loop_cannot_hold_stops_the_node(tmp_path, ros_env):
    doc = yaml.safe_load((CONFIG / "two_link_computed_torque.yaml").read_text())
    body = doc["computed_torque"]["ros__parameters"]
    body["natural_frequency"] = [3000.0]
    path = tmp_path / "fast.yaml"
    path.write_text(yaml.safe_dump(doc))
    proc = subprocess.run([sys.executable, "-m", "fblin_ros.ros.computed_torque_node",
                           "--ros-args", "--params-file", str(path)], env=ros_env,
                          capture_output=True, text=True, timeout=60)
    assert proc.returncode == 2, proc.stdout + proc.stderr
    assert "spectral radius" in proc.stderr and "natural_frequency [" in proc.stderr
    assert "Traceback" not in proc.stderr


def test_a_persistently_saturated_command_is_an_error_and_gives_the_safe_command(harness):
    # the arm upright at the setpoint: no gravity torque there, so the reference fits limits
    # of 2 N·m (the start-up check), and a state far from it saturates the law
    node = make_controller(harness, effort_limits=[2.0, 2.0], saturation_timeout=0.05,
                           safe_mode="zero", reference__offset=[np.pi / 2, 0.0])
    pub = joint_loop(harness, node)
    q = (0.9, -0.5)  # far from the setpoint: the command saturates from the first state
    feed(harness, pub, 80, q=q)
    cmds = commands(harness)
    assert np.abs(cmds[0]).max() == 2.0
    safe = np.zeros(2)
    # the law's saturated command until 50 ms of state time, the safe one after
    assert not np.allclose(cmds[10], safe)
    assert len(cmds) == 80
    for c in cmds[52:]:
        np.testing.assert_allclose(c, safe, atol=1e-12)
    assert node.saturation_safe
    assert harness.spin_until(lambda: any(lvl == b"\x02" and "persistent saturation" in text
                                          for lvl, text in diagnostics(harness)))
    # new gains end it: the law again
    from rclpy.parameter import Parameter

    assert node.set_parameters([Parameter("natural_frequency", value=[10.0])])[0].successful
    assert not node.saturation_safe


def test_a_live_gain_that_would_saturate_the_command_is_refused_with_the_largest_that_would_not(
        harness):
    node = make_controller(harness, hold="zoh")
    pub = joint_loop(harness, node)
    feed(harness, pub, 5, q=(0.21, 0.11))  # 0.01 rad off the setpoint
    set_array = parameter_setter(harness, "computed_torque")
    # 200 rad/s holds at 1 kHz (radius < 1) but asks k_p e = 400 rad/s² here: over 200 N·m
    res = set_array("natural_frequency", [200.0])
    assert not res.successful and "effort limits" in res.reason, res.reason
    largest = float(res.reason.split("natural_frequency [")[1].split(",")[0].split("]")[0])
    assert 20.0 < largest < 200.0
    assert not set_array("natural_frequency", [1.05 * largest]).successful
    assert set_array("natural_frequency", [0.95 * largest]).successful
    feed(harness, pub, 1, t0=0.005, q=(0.21, 0.11))
    assert np.abs(commands(harness)[-1]).max() < 200.0  # not saturated


def test_a_reference_beyond_the_effort_limits_stops_the_node_at_start_up(harness):
    # the demo's sinusoid needs 23.7 N·m on joint1
    with pytest.raises(ValueError, match=r"the reference needs 2\d\.\d N·m on joint 'joint1'"):
        make_controller(harness, effort_limits=[5.0, 5.0], reference__type="sinusoid",
                        reference__offset=[0.3, 0.4], reference__amplitude=[0.4, 0.3],
                        reference__frequency=[0.25, 0.4])


def test_the_start_up_timing_probe_says_when_the_machine_cannot_hold_the_period(harness, capfd):
    """Before the first state a steady timer at control_period measures the node's wake-ups:
    at 20 µs (one executor cycle costs more, on any machine) most ticks are late, and the node
    says at start-up that the machine cannot hold that loop."""
    node = make_controller(harness, control_period=2e-5, timing_probe=0.05, hold="zoh",
                           natural_frequency=[5.0])
    harness.add(node)
    harness.spin_until(lambda: node.timing is not None, 10.0, "the timing probe's verdict")
    late, worst, ticks = node.timing
    assert ticks >= 10 and late > 0.5, node.timing
    assert "cannot hold the loop" in capfd.readouterr().err


@pytest.mark.parametrize("late_ticks, verdict", [(0, "the machine holds the loop"),
                                                 (1, "the machine holds the loop"),
                                                 (2, "cannot hold the loop")])
def test_the_timing_probe_verdict_is_the_late_fraction_against_half_a_percent(
        harness, capfd, late_ticks, verdict):
    """The verdict on given tick times (the machine's own are its business): 400 intervals of
    1 ms, none, one (0.25 %) or three (0.75 %) of them 1.6 ms: the first two hold."""
    node = make_controller(harness, timing_probe=10.0)  # no verdict of its own meanwhile
    gaps = np.full(400, 1e-3)
    gaps[:late_ticks + (1 if late_ticks == 2 else 0)] = 1.6e-3
    node._probe_ticks = list(np.concatenate([[0.0], np.cumsum(gaps)]))
    node._finish_probe()
    late, worst, ticks = node.timing
    assert ticks == 400 and worst == pytest.approx(0.6e-3 if late_ticks else 0.0, abs=1e-9)
    assert verdict in capfd.readouterr().err


def test_gains_the_loop_cannot_hold_at_the_measured_period_are_an_error(harness):
    """Checked at start-up at control_period (1 ms: 1200 rad/s holds), the gains are checked
    again at the period the states come at: every 2 ms they do not hold — an ERROR."""
    node = make_controller(harness, natural_frequency=[1200.0], hold="predictive")
    pub = joint_loop(harness, node)
    feed(harness, pub, 20, q=(0.2, 0.1), period=2e-3)
    assert node.controller.hold_period == pytest.approx(2e-3)
    assert harness.spin_until(lambda: any(
        lvl == b"\x02" and "cannot hold the gains at the measured period" in text
        for lvl, text in diagnostics(harness)))
