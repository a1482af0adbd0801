"""The held command over real DDS, in lockstep: the demos' bags (read back by rosbags) are
sim.py's sampled loop with the same hold, state for state — so test_hold.py's figures are the ROS
loop's — and show the predictive hold's steady error next to the zero-order hold's; a state after
a gap holds the plain law with a WARN on /diagnostics; ``fblin analyze`` predicts a sampled bag
with the sampled loop's own matrix at the bag's period."""
from __future__ import annotations

import subprocess
import sys

import numpy as np
import pytest
import yaml

from conftest import CONFIG
from rosutil import diagnostics_of, joint_loop, joint_state, level, overrides, read_bag, stamps
from test_hold import run_demo, transient_free

pytestmark = [pytest.mark.ros, pytest.mark.slow]


def bag_of(tmp_path, ros_env, name: str, label: str, *, controller=None, sim=None):
    """``fblin run`` of demo ``name`` with overrides of its controller and sim sections; returns
    the bag's messages by topic and the params document."""
    doc = yaml.safe_load((CONFIG / f"{name}.yaml").read_text())
    node = next(k for k in doc if k in ("computed_torque", "pfl_controller",
                                        "planar_uav_controller"))
    sim_node = next(k for k in doc if k.endswith("_sim"))
    doc[node]["ros__parameters"].update(controller or {})
    doc[sim_node]["ros__parameters"].update(sim or {})
    params = tmp_path / f"{label}.yaml"
    params.write_text(yaml.safe_dump(doc))
    bag = tmp_path / label
    proc = subprocess.run([sys.executable, "-m", "fblin_ros.cli", "run", str(params), "--bag",
                           str(bag), "--timeout", "180", "-q"], env=ros_env,
                          capture_output=True, text=True, timeout=240)
    assert proc.returncode == 0, proc.stdout + proc.stderr
    return read_bag(bag)[0], bag, f"/{node}/error"


def bag_errors(msgs, topic: str, p: int):
    """``(t, e)``: stamps and output errors (the first ``p`` positions) of the error telemetry."""
    err = msgs[topic]
    return stamps(err), np.array([list(m.position)[:p] for m in err])


def equal_to_sim_py(t, e, run, p: int) -> None:
    """The bag's states are sim.py's sampled loop's (lockstep is deterministic)."""
    # compared stamp by stamp: the last state may go unanswered when the sim exits, and on a
    # loaded machine a first telemetry sample or two can leave before the recorder has matched
    # the controller's writer (the DDS discovery race; counts are checked there)
    rows = np.searchsorted(run.t, t - 1e-9)
    assert len(t) >= len(run.t) - 3
    np.testing.assert_allclose(t, run.t[rows], atol=1e-9)
    np.testing.assert_allclose(e, run.error[rows, :p], atol=1e-9)


def last_second(t, e) -> float:
    return float(np.abs(e[t >= t[-1] - 1.0 - 1e-9]).max())


def test_the_two_link_demo_over_dds_tracks_to_1e_6_with_the_predictive_hold(tmp_path, ros_env):
    """1 kHz lockstep, three processes: the predictive hold's steady error ≤ 1e-6 rad, the
    zero-order hold's ~1e-4; each bag is sim.py's loop with that hold; ``fblin analyze`` of the
    zoh bag predicts with the zoh-sampled loop at the bag's 1 ms and fits better than
    ``expm(A t) z0``."""
    from fblin_ros.ros.analyze_cli import run_analysis

    found = {}
    for hold in ("predictive", "zoh"):
        msgs, bag, topic = bag_of(tmp_path, ros_env, "two_link_computed_torque", hold,
                                  controller={"hold": hold}, sim={"duration": 4.0})
        t, e = bag_errors(msgs, topic, 2)
        run, p, _ = run_demo("two_link_computed_torque", hold, t_final=4.0)
        equal_to_sim_py(t, e, run, p)
        found[hold] = (last_second(t, e), bag)
    print(f"two-link over DDS, steady error: predictive {found['predictive'][0]:.2e} rad, zoh "
          f"{found['zoh'][0]:.2e} rad")
    assert found["predictive"][0] <= 1e-6
    assert found["zoh"][0] >= 200 * found["predictive"][0]

    from fblin_ros.bag.analysis import analyze_bag
    from fblin_ros.params import closed_loop_from_params

    zoh_bag = found["zoh"][1]
    analysis, _ = run_analysis(zoh_bag)  # the bag's params.yaml names the hold
    assert analysis.hold == "zoh" and analysis.sample_period == pytest.approx(1e-3, rel=1e-6)
    assert len(analysis.sampled_eigenvalues) == len(analysis.designed_eigenvalues) == 4
    assert "sampled with the zoh hold at T = 0.001 s" in analysis.markdown()
    doc = yaml.safe_load((zoh_bag / "params.yaml").read_text())
    continuous = analyze_bag(zoh_bag, A=closed_loop_from_params(
        "computed_torque", doc["computed_torque"]["ros__parameters"], 2))
    for sampled, cont in zip(analysis.outputs, continuous.outputs):
        print(f"{sampled.name}: prediction RMS deviation, sampled loop "
              f"{sampled.prediction_rms_deviation:.2e}, expm(A t) z0 "
              f"{cont.prediction_rms_deviation:.2e}")
        assert sampled.prediction_rms_deviation < cont.prediction_rms_deviation


@pytest.mark.long  # sim.py's loop of the same set-up is in test_hold.py (make test)
def test_ten_sim_steps_per_state_and_a_heavier_robot_over_dds_are_sim_pys_loop(tmp_path,
                                                                                 ros_env):
    """The sim integrates at 0.1 ms and publishes every 1 ms, its links 5 % heavier than the
    controller's model: the bag is sim.py's loop of the same set-up (so test_hold.py's 584× of
    that set-up is the ROS loop's), and the hold's share of the error — the deviation from the
    continuous loop on the same robot — stays below 1e-6 rad (zoh: 8e-5)."""
    msgs, _, topic = bag_of(tmp_path, ros_env, "two_link_computed_torque", "heavy",
                            sim={"duration": 3.0, "dt": 1e-4, "publish_period": 1e-3,
                                 "mass_scale": [1.05]})
    t, e = bag_errors(msgs, topic, 2)
    run, p, _ = run_demo("two_link_computed_torque", substeps=10, mass=1.05, t_final=3.0)
    equal_to_sim_py(t, e, run, p)
    cont, _, _ = run_demo("two_link_computed_torque", mode="continuous", mass=1.05, t_final=3.0)
    k = len(t)
    m = t >= t[-1] - 1.0 - 1e-9
    dev = float(np.abs(e[m] - cont.error[:k, :2][m]).max())
    print(f"10 sub-steps, 5 % heavier, over DDS: the mismatch's error {last_second(t, e):.2e} rad,"
          f" the hold's {dev:.2e} rad")
    assert dev <= 1e-6 and last_second(t, e) > 1e-3


def test_the_node_cancels_a_30_percent_heavier_arms_error_over_dds(tmp_path, ros_env):
    """``hold_cancel`` in the controller's params, the sim's links 30 % heavier than its model:
    the bag is sim.py's loop with the cancellation, state for state (the node's ``finish()``
    after publishing is the same numbers), and its last-second error is 3.2e-5 rad where the
    predictive hold alone leaves the mismatch's 7.7e-2."""
    from test_hold import CANCEL

    msgs, _, topic = bag_of(tmp_path, ros_env, "two_link_computed_torque", "cancel",
                            controller=CANCEL, sim={"duration": 3.0, "mass_scale": [1.3]})
    t, e = bag_errors(msgs, topic, 2)
    run, p, _ = run_demo("two_link_computed_torque", mass=1.3, t_final=3.0, **CANCEL)
    equal_to_sim_py(t, e, run, p)
    plain, _, _ = run_demo("two_link_computed_torque", mass=1.3, t_final=3.0)
    print(f"30 % heavier over DDS: cancelled {last_second(t, e):.2e} rad, the predictive hold "
          f"alone {last_second(plain.t, plain.error[:, :2]):.2e}")
    assert last_second(t, e) <= 1e-3 * last_second(plain.t, plain.error[:, :2])


@pytest.mark.long  # sim.py's loop of the same demos is in test_hold.py (make test)
@pytest.mark.parametrize("name, duration", [("acrobot_collocated", 4.0), ("planar_uav", 6.0)])
def test_pfl_and_the_planar_uav_over_dds_cut_the_steady_error_50_times(tmp_path, ros_env, name,
                                                                      duration):
    """The acrobot (1 kHz) and the planar UAV (500 Hz) with the predictive hold over DDS: the bag
    is sim.py's loop, and its steady output error (the designed transient subtracted) is ≥ 50×
    below that of the same loop with the zero-order hold."""
    msgs, _, topic = bag_of(tmp_path, ros_env, name, "predictive",
                            sim={"duration": duration})
    run, p, ctl = run_demo(name, t_final=duration)
    t, e = bag_errors(msgs, topic, p)
    equal_to_sim_py(t, e, run, p)
    zoh, _, zctl = run_demo(name, "zoh", t_final=duration)
    e_pred, e_zoh = transient_free(run, p, ctl), transient_free(zoh, p, zctl)
    print(f"{name} over DDS: steady output error predictive {e_pred:.2e}, zoh {e_zoh:.2e} "
          f"({e_zoh / e_pred:.0f}×)")
    assert e_zoh >= 50 * e_pred


def test_a_gap_in_the_states_holds_the_plain_law_with_a_warning(harness):
    """A state more than max_gap after the last: the command is the plain law (zoh), the node
    says hold_fallback in a WARN and in its log; the next state is predicted again (OK)."""
    from fblin_ros.plants.two_link import TwoLinkModel
    from fblin_ros.ros.computed_torque_node import ComputedTorqueNode
    from rosutil import commands

    node = ComputedTorqueNode(context=harness.context, parameter_overrides=overrides(
        urdf=str(CONFIG / "robots/two_link.urdf"), kp=[25.0], kd=[10.0],
        reference__type="setpoint", reference__offset=[0.2, 0.1], max_gap=0.1,
        state_timeout=5.0, diagnostics_period=0.0))
    pub = joint_loop(harness, node)
    q, v = [0.4, 0.2], [0.0, 0.0]
    for k, t in enumerate([0.0, 0.001, 0.002, 0.003, 0.5, 0.501]):
        pub.publish(joint_state(["joint1", "joint2"], q, v, t))
        harness.spin_until(lambda: len(commands(harness)) == k + 1, 5.0, f"command {k}")
    cmds = commands(harness)
    m = TwoLinkModel()
    plain = m.mass_matrix(np.array(q)) @ (-25.0 * (np.array(q) - [0.2, 0.1])) + m.gravity(
        np.array(q))
    np.testing.assert_allclose(cmds[4], plain, atol=1e-9)  # after the gap: the plain law
    assert not np.allclose(cmds[3], plain, atol=1e-6)  # before it: predicted half a period on
    assert not np.allclose(cmds[5], plain, atol=1e-6)  # and after it again
    harness.spin_until(lambda: any(level(s) == 1 and "hold_fallback" in s.message
                                   for s in diagnostics_of(harness, "computed_torque")),
                       5.0, "a WARN naming hold_fallback")
    statuses = diagnostics_of(harness, "computed_torque")
    warn = next(i for i, s in enumerate(statuses) if "hold_fallback" in s.message)
    harness.spin_until(lambda: any(level(s) == 0 for s in
                                   diagnostics_of(harness, "computed_torque")[warn + 1:]),
                       5.0, "the OK that follows")
