"""The manipulator loop's ROS-free builders (:mod:`fblin_ros.params.manipulator`): what they refuse,
the one default of each parameter, and — over rclpy, from the shipped params files — that the
``computed_torque``, ``pfl_controller`` and ``manipulator_sim`` nodes run exactly what the builders
build offline (the same gains, reference, limits: the same ``u`` to 1e-12 at any state)."""
from __future__ import annotations

import numpy as np
import pytest
import yaml

from conftest import CONFIG, needs_erd
from fblin_ros.params.manipulator import (MANIPULATOR_SIM_PARAMS, PFL_PARAMS,
                                          computed_torque_from_params, manipulator_initial_state,
                                          manipulator_plant_from_params, pfl_from_params)
from fblin_ros.reports.zero_dynamics import DEMOS, load_demo

CT_CONFIGS = ("two_link_computed_torque", "panda_computed_torque")
TIMES = (0.0, 0.37, 1.2, 4.9)


def section(config: str, node: str) -> dict:
    doc = yaml.safe_load((CONFIG / f"{config}.yaml").read_text())
    return doc[node]["ros__parameters"]


def acrobot_section(**edit) -> dict:
    body = section("acrobot_collocated", "pfl_controller")
    body.update(edit)
    return body


def states(n: int, k: int = 4, seed: int = 3):
    """``k`` states ``(q, q̇)`` away from any special configuration."""
    rng = np.random.default_rng(seed)
    return [np.concatenate([rng.uniform(-1.0, 1.0, n), rng.normal(size=n)]) for _ in range(k)]


def assert_same_controller(a, b) -> None:
    """Same type, gains, limits and reference, and the same command at several states."""
    assert type(a) is type(b)
    np.testing.assert_array_equal(a.gains.k, b.gains.k)
    np.testing.assert_array_equal(a.effort_limit, b.effort_limit)
    for t, x in zip(TIMES, states(a.model.n)):
        np.testing.assert_array_equal(a.reference.derivatives(t), b.reference.derivatives(t))
        ea, eb = a.evaluate(t, x, a.xi), b.evaluate(t, x, b.xi)
        np.testing.assert_allclose(ea.u, eb.u, rtol=0.0, atol=1e-12)
        np.testing.assert_allclose(ea.error, eb.error, rtol=0.0, atol=1e-12)


# -- without ROS ----------------------------------------------------------------------------------
def test_the_pfl_reference_default_is_the_specs_for_node_and_report_alike(tmp_path):
    """The node and ``load_demo`` disagreed (sinusoid vs setpoint); now both take the spec's."""
    from fblin_ros.references.joint import JointSinusoid

    default = {s.name: s.default for s in PFL_PARAMS}["reference.type"]
    assert default == "sinusoid"
    doc = yaml.safe_load((CONFIG / "acrobot_collocated.yaml").read_text())
    del doc["pfl_controller"]["ros__parameters"]["reference"]["type"]
    path = tmp_path / "acrobot_untyped.yaml"
    path.write_text(yaml.safe_dump(doc))
    demo = load_demo(path)
    assert isinstance(demo.controller.reference, JointSinusoid)
    assert_same_controller(demo.controller,
                           pfl_from_params(doc["pfl_controller"]["ros__parameters"]))


@pytest.mark.parametrize("name", DEMOS)
def test_load_demo_is_the_builders(name):
    demo = load_demo(name)
    assert_same_controller(demo.controller, pfl_from_params(section(name, "pfl_controller")))
    sim = section(name, "manipulator_sim")
    plant = manipulator_plant_from_params(sim)
    np.testing.assert_array_equal(demo.x0, manipulator_initial_state(sim, plant))
    assert demo.plant.actuated_names == plant.actuated_names
    np.testing.assert_array_equal(demo.plant.u_max, plant.u_max)


@pytest.mark.parametrize("values, message", [
    ({}, "parameter 'urdf' is required"),
    ({"urdf": "robots/two_link.urdf", "kp": [25.0], "kd": [10.0]}, "give 'passive' or 'actuated'"),
    ({"urdf": "robots/no_such.urdf", "passive": ["joint1"]}, "URDF not found"),
    ({"urdf": "robots/two_link.urdf", "passive": ["elbow"]}, "unknown passive joint(s) ['elbow']"),
    ({"coupling_threshold": 1.5}, "coupling_threshold"),
    ({"mode": "sideways"}, "must be one of"),
    ({"kp": [-1.0]}, "not Hurwitz"),
    ({"reference": {"amplitude": [0.1, 0.2, 0.3]}}, "amplitude needs 1 values"),
])
def test_pfl_from_params_refuses_with_the_reason(values, message):
    body = values if not values or "urdf" in values else acrobot_section(**values)
    with pytest.raises((ValueError, FileNotFoundError)) as info:  # a missing file: not a value
        pfl_from_params(body)
    assert message in str(info.value)


def test_the_sim_builders_defaults_and_checks():
    plant = manipulator_plant_from_params({"urdf": "robots/two_link.urdf"})
    assert plant.actuated_names == ("joint1", "joint2") and np.all(np.isfinite(plant.u_max))
    np.testing.assert_array_equal(manipulator_initial_state({}, plant), np.zeros(4))
    assert {s.name for s in MANIPULATOR_SIM_PARAMS} >= {"urdf", "initial_positions", "mass_scale"}
    with pytest.raises(ValueError, match=r"'initial_positions' needs 2 values"):
        manipulator_initial_state({"initial_positions": [0.1, 0.2, 0.3]}, plant)
    free = manipulator_plant_from_params({"urdf": "robots/two_link.urdf", "effort_limit": False,
                                          "actuated": ["joint2"], "mass_scale": [1.2, 0.8]})
    assert free.actuated_names == ("joint2",) and np.all(np.isinf(free.u_max))
    x, u = np.array([0.3, -0.2, 0.1, 0.4]), np.array([0.7])
    assert not np.allclose(free.dynamics(0.0, x, u),
                           manipulator_plant_from_params({"urdf": "robots/two_link.urdf",
                                                          "actuated": ["joint2"]}
                                                         ).dynamics(0.0, x, u))


@needs_erd
def test_a_per_joint_mass_scale_on_an_arm_with_a_mimic_joint():
    """The Panda's second finger mimics the first: 8 joints of the model, 9 of pinocchio's.
    ``mass_scale`` takes one factor, 8 (the mimic finger's link takes its leader's) or 9; any
    other count is refused naming the joints (it was numpy's broadcast error)."""
    from fblin_ros.paths import example_arm
    from fblin_ros.plants.manipulator import ManipulatorModel, ModelError

    path = example_arm("panda")
    masses = lambda m: [I.mass for I in m.model.inertias[1:]]  # noqa: E731 (not the world)
    nominal = masses(ManipulatorModel.from_urdf(path))
    for scale in (1.3, [1.3] * 8, [1.3] * 9):
        np.testing.assert_allclose(masses(ManipulatorModel.from_urdf(path, mass_scale=scale)),
                                   1.3 * np.array(nominal))
    fingers = masses(ManipulatorModel.from_urdf(path, mass_scale=[1.0] * 7 + [2.0]))
    np.testing.assert_allclose(fingers[:-2], nominal[:-2])
    np.testing.assert_allclose(fingers[-2:], 2.0 * np.array(nominal[-2:]))  # both fingers
    with pytest.raises(ModelError, match=r"mass_scale needs 1 factor, 8 \(one per joint: "
                                         r"\['panda_joint1'.*or 9 .*got 5"):
        ManipulatorModel.from_urdf(path, mass_scale=[1.0] * 5)
    with pytest.raises(ValueError, match="mass_scale needs 1 factor"):
        manipulator_plant_from_params({"urdf": str(path), "mass_scale": [1.1, 1.2]})


def test_the_pfl_controller_validates_a_new_reference_and_has_one_safe_command():
    from fblin_ros.references.joint import JointSinusoid, Setpoint

    ctl = pfl_from_params(acrobot_section())
    before = ctl.reference
    with pytest.raises(ValueError, match="reference has dimension 2"):
        ctl.set_reference(Setpoint([0.1, 0.2]))
    with pytest.raises(ValueError, match="order ≥ 2"):
        ctl.set_reference(JointSinusoid([0.0], [0.1], [0.5], order=1))
    assert ctl.reference is before
    ctl.set_reference(Setpoint([0.3]))
    assert ctl.reference.derivatives(1.0)[0].tolist() == [0.3]
    assert ctl.safe_command("zero").tolist() == [0.0]
    with pytest.raises(ValueError, match="safe mode"):
        ctl.safe_command("gravity")


# -- the nodes build what the builders build ----------------------------------------------------
@pytest.mark.ros
@pytest.mark.parametrize("config", CT_CONFIGS)
def test_the_computed_torque_node_runs_the_offline_controller(config, params_context):
    from fblin_ros.ros.computed_torque_node import ComputedTorqueNode

    node = ComputedTorqueNode(context=params_context(CONFIG / f"{config}.yaml"))
    try:
        offline = computed_torque_from_params(section(config, "computed_torque"))
        assert_same_controller(node.controller, offline)
        assert node.controller.law is offline.law
        x = states(offline.model.n, 1)[0]
        node.controller.update(0.0, x)
        offline.update(0.0, x)
        np.testing.assert_array_equal(node.controller.safe_command("gravity"),
                                      offline.safe_command("gravity"))
    finally:
        node.destroy_node()


@pytest.mark.ros
@pytest.mark.parametrize("config", DEMOS)
def test_the_pfl_node_runs_the_offline_controller(config, params_context):
    from fblin_ros.ros.pfl_node import PFLNode

    node = PFLNode(context=params_context(CONFIG / f"{config}.yaml"))
    try:
        offline = pfl_from_params(section(config, "pfl_controller"))
        online = node.controller
        assert_same_controller(online, offline)
        assert (online.mode, online.coupling_threshold) == (offline.mode,
                                                            offline.coupling_threshold)
        assert online.split.passive_names == offline.split.passive_names
        assert online.split.actuated_names == offline.split.actuated_names
        np.testing.assert_array_equal(online.safe_command(), offline.safe_command())
    finally:
        node.destroy_node()


@pytest.mark.ros
@pytest.mark.parametrize("config", CT_CONFIGS + DEMOS)
def test_the_manipulator_sim_node_integrates_the_offline_plant(config, params_context):
    from fblin_ros.ros.manipulator_sim_node import ManipulatorSimNode

    node = ManipulatorSimNode(context=params_context(CONFIG / f"{config}.yaml"))
    try:
        sim = section(config, "manipulator_sim")
        plant = manipulator_plant_from_params(sim)
        assert node.plant.actuated_names == plant.actuated_names
        np.testing.assert_array_equal(node.plant.u_max, plant.u_max)
        np.testing.assert_array_equal(node.x, manipulator_initial_state(sim, plant))
        from fblin_ros.integrate import held_input_stepper

        rng = np.random.default_rng(5)
        mine, theirs = held_input_stepper(node.plant), held_input_stepper(plant)
        for x in states(plant.model.n):
            u = rng.normal(size=plant.n_u)
            np.testing.assert_allclose(mine(0.0, x, u, 1e-3), theirs(0.0, x, u, 1e-3),
                                       rtol=0.0, atol=1e-12)
    finally:
        node.destroy_node()
