"""The acrobot swing-up as a node: ``fblin run acrobot_swingup`` (sim, swingup_controller,
recorder; lockstep over DDS) swings Spong's acrobot up from hanging and holds it, within the
torque limit; the bag equals sim.py's sampled loop of the same sections; bad input is handled."""
from __future__ import annotations

import subprocess
import sys
from math import pi

import numpy as np
import pytest
import yaml

from conftest import CONFIG
from rosutil import commands, joint_loop, joint_state, overrides, read_bag, stamps

#: Drake's AcrobotSpongController on Spong's parameters, measured on this machine: first within
#: 0.05 of the upright at 11.8 s from x0 = [0.1, 0, 0, 0] with |u| <= 20 N·m
DRAKE_FIRST_UPRIGHT = 11.8
ACROBOT = str(CONFIG / "robots/acrobot.urdf")


def sampled_twin(doc, t_final):
    """sim.py's sampled loop of the params file's sim and controller sections (the builders the
    nodes call): what a lockstep run reproduces."""
    from fblin_ros.params.common import SIM_NODE_PARAMS
    from fblin_ros.params.manipulator import manipulator_initial_state, manipulator_plant_from_params
    from fblin_ros.params.spec import resolve
    from fblin_ros.params.swingup import swingup_from_params
    from fblin_ros.sim import simulate

    sp = doc["manipulator_sim"]["ros__parameters"]
    s = resolve(SIM_NODE_PARAMS, sp)
    ctl = swingup_from_params(doc["swingup_controller"]["ros__parameters"])
    plant = manipulator_plant_from_params(sp)
    return simulate(plant=plant, controller=ctl, x0=manipulator_initial_state(sp, plant),
                    t_final=t_final, dt=s["dt"], mode="sampled",
                    control_period=s["publish_period"],
                    record_every=int(round(s["publish_period"] / s["dt"])))


def first_within(t, err, tol=0.05):
    near = np.linalg.norm(err, axis=1) < tol
    return float(t[np.argmax(near)]) if near.any() else None


@pytest.mark.ros
@pytest.mark.slow
def test_the_swingup_node_reaches_the_upright_from_hanging_and_holds_it(tmp_path, ros_env):
    doc = yaml.safe_load((CONFIG / "acrobot_swingup.yaml").read_text())
    params = tmp_path / "params.yaml"
    params.write_text(yaml.safe_dump(doc))
    bag = tmp_path / "bag"
    proc = subprocess.run([sys.executable, "-m", "fblin_ros.cli", "run", str(params), "--bag",
                           str(bag), "--timeout", "400", "-q"], env=ros_env,
                          capture_output=True, text=True, timeout=450)
    assert proc.returncode == 0, proc.stdout[-3000:] + proc.stderr[-3000:]
    msgs, counts, meta = read_bag(bag)
    duration = doc["manipulator_sim"]["ros__parameters"]["duration"]
    err_msgs = msgs["/swingup_controller/error"]
    t = stamps(err_msgs)
    err = np.array([np.r_[m.position, m.velocity] for m in err_msgs])
    assert len(msgs["/joint_states"]) == len(t) == int(round(duration / 0.002)) + 1
    u = np.array([m.data[0] for m in msgs["/effort_controller/commands"] if len(m.data)])
    assert np.max(np.abs(u)) <= 20.0 + 1e-12
    q0 = np.array(msgs["/joint_states"][0].position)
    np.testing.assert_allclose(q0, [0.1, 0.0])  # from (near) hanging, at rest
    first = first_within(t, err)
    print(f"\nswing-up node (lockstep, 500 Hz, |u| <= 20 N·m, from [0.1, 0, 0, 0]): first within "
          f"0.05 of upright at {first} s; Drake's AcrobotSpongController, same parameters and "
          f"start: {DRAKE_FIRST_UPRIGHT} s")
    assert first is not None and first < duration - 3.0
    held = t >= first + 1.0
    assert np.max(np.linalg.norm(err[held], axis=1)) < 0.05  # held, not passed through
    assert np.linalg.norm(err[-1]) < 1e-4
    phases = [s.message for a in msgs["/diagnostics"] for s in a.status  # ("stale state" once
              if s.name.startswith("swingup_controller")                 # the sim has stopped)
              and s.message.startswith(("swing:", "balance:"))]
    assert phases[0].startswith("swing:") and phases[-1] == "balance: LQR"
    # lockstep is deterministic: the bag is sim.py's sampled loop of the same sections
    run = sampled_twin(doc, duration)
    np.testing.assert_allclose(t, run.t, atol=1e-9)
    np.testing.assert_allclose(err, run.error, atol=1e-9)


def test_the_urdf_acrobot_is_the_closed_form_spong_acrobot():
    """config/robots/acrobot.urdf (Drake's angles: hanging at 0) against plants.acrobot.SPONG
    (angles from the horizontal): q_h = q_u-shifted by (−π/2, 0); the same M, bias and energy."""
    from fblin_ros.plants.acrobot import SPONG, TwoLinkUnderactuated
    from fblin_ros.plants.manipulator import ManipulatorModel

    urdf, closed = ManipulatorModel.from_urdf(ACROBOT), TwoLinkUnderactuated(SPONG)
    assert urdf.kinds == ("continuous", "continuous")
    rng = np.random.default_rng(3)
    for _ in range(5):
        q, v, a = rng.normal(size=2) * 3, rng.normal(size=2), rng.normal(size=2)
        qc = q + np.array([-pi / 2, 0.0])
        np.testing.assert_allclose(urdf.mass_matrix(q), closed.mass_matrix(qc), atol=1e-9)
        np.testing.assert_allclose(urdf.inverse_dynamics(q, v, a), closed.inverse_dynamics(qc, v, a),
                                   atol=1e-9)
        assert urdf.energy(q, v) == pytest.approx(closed.energy(qc, v), abs=1e-9)


def test_the_builder_takes_the_urdf_limit_and_refuses_a_bad_joint():
    from fblin_ros.params.swingup import swingup_from_params

    ctl = swingup_from_params({"urdf": ACROBOT, "passive": "shoulder", "upright": [pi, 0.0],
                               "hanging": [0.0, 0.0], "torque_limit": 50.0})
    assert ctl.params.torque_limit == 20.0  # the URDF's elbow effort limit is lower
    assert ctl.target_energy == pytest.approx(-ctl.hanging_energy)
    with pytest.raises(ValueError, match="unknown joint 'wrist'"):
        swingup_from_params({"urdf": ACROBOT, "passive": "wrist"})
    with pytest.raises(ValueError, match="two-joint acrobot"):
        swingup_from_params({"urdf": str(CONFIG / "robots/panda_arm.urdf"),
                             "passive": "panda_joint1"})


@pytest.mark.ros
def test_the_node_answers_a_state_with_the_law_and_a_bad_one_with_zero(harness):
    from fblin_ros.params.swingup import swingup_from_params
    from fblin_ros.ros.swingup_node import SwingUpNode

    values = dict(urdf=ACROBOT, passive="shoulder", upright=[pi, 0.0], hanging=[0.0, 0.0],
                  state_timeout=5.0, diagnostics_period=0.0)
    node = SwingUpNode(context=harness.context, parameter_overrides=overrides(**values))
    pub = joint_loop(harness, node)
    x = np.array([0.4, 0.3, 1.0, -0.5])
    pub.publish(joint_state(["elbow", "shoulder"], [x[1], x[0]], [x[3], x[2]], 0.0))
    harness.spin_until(lambda: len(commands(harness)) == 1, 10.0, "the first command")
    expected = swingup_from_params(values).evaluate(0.0, x, np.zeros(0)).u
    np.testing.assert_allclose(commands(harness)[0], expected, atol=1e-12)
    pub.publish(joint_state(["elbow", "shoulder"], [np.nan, 0.0], [0.0, 0.0], 0.002))
    harness.spin_until(lambda: len(commands(harness)) == 2, 10.0, "the safe command")
    assert commands(harness)[1].tolist() == [0.0]
    harness.spin_until(lambda: any("swing: pumping energy" in s.message
                                   for a in harness.received["/diagnostics"] for s in a.status),
                       10.0, "the phase on /diagnostics")


# -- the double pendulum of example-robot-data ---------------------------------------------------
#: what it takes on the double pendulum (0.27 kg and ~0.1 kg links, M ≈ 0.015 kg·m²): Spong's
#: structure with its own gains — a pump 100× softer, R = 100, the LQR taken over at a cost of 30
#: (its catch region within 2 N·m), |u| ≤ 2 N·m (the URDF gives no effort limit)
DOUBLE_PENDULUM_GAINS = dict(torque_limit=2.0, k_e=0.05, energy_clip=0.5, kick_energy=0.005,
                             r_weight=100.0, balance_threshold=30.0)


def double_pendulum_run(damping, t_final):
    from fblin_ros.laws.swingup import SwingUpController, SwingUpParams
    from fblin_ros.paths import example_arm
    from fblin_ros.plants.manipulator import ManipulatorModel, ManipulatorPlant
    from fblin_ros.sim import simulate

    base = ManipulatorModel.from_urdf(example_arm("double_pendulum_continuous"))
    model = ManipulatorModel(base.model, damping=np.asarray(damping, dtype=float))
    ctl = SwingUpController(model, SwingUpParams(**DOUBLE_PENDULUM_GAINS), passive="joint1",
                            upright=[0.0, 0.0], hanging=[pi, 0.0])  # its q = 0 is the upright
    plant = ManipulatorPlant(ManipulatorModel(base.model, damping=np.asarray(damping, float)),
                             ["joint2"], effort_limit=False)
    plant.u_max = np.full(1, 2.0)
    run = simulate(plant=plant, controller=ctl, x0=np.array([pi + 0.1, 0.0, 0.0, 0.0]),
                   t_final=t_final, dt=1e-3, mode="sampled", record_every=10)
    return run


def _needs_erd():
    from fblin_ros.paths import example_robot_data_dir

    return pytest.mark.skipif(example_robot_data_dir() is None,
                              reason="example-robot-data is not installed (the test extra has it)")


@_needs_erd()
@pytest.mark.slow
def test_the_double_pendulum_swings_up_with_its_own_gains_without_joint_damping():
    run = double_pendulum_run([0.0, 0.0], 6.0)
    assert run.ok and np.max(np.abs(run.u)) <= 2.0
    first = first_within(run.t, run.error)
    print(f"\ndouble pendulum without its URDF damping: first within 0.05 at {first} s, |u| <= 2")
    assert first is not None and first < 4.0
    assert np.max(np.linalg.norm(run.error[run.t >= first + 0.5], axis=1)) < 0.05


@_needs_erd()
@pytest.mark.slow
@pytest.mark.xfail(strict=True, reason="with the URDF's joint damping (0.05 N·m·s/rad on the "
                   "passive joint: D/M ≈ 3.3 1/s) the energy-pumping premise Ė = u q̇2 fails: the "
                   "pendulum reaches E* but loses it before it coasts into the LQR's basin; not "
                   "caught with |u| ≤ 2 N·m (nor 10 N·m) in 30 s of trials")
def test_the_double_pendulum_with_its_urdf_damping_is_not_swung_up():
    run = double_pendulum_run([0.05, 0.05], 10.0)
    assert first_within(run.t, run.error) is not None
