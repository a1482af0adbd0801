"""Real robots' own URDFs (example-robot-data): every fixed-base arm loads — continuous joints,
joint damping, mimic joints — its computed-torque loop with damping on is the designed linear one
(``expm(A t) z0``), and its inverse dynamics with damping equal an independent computation (the
closed form of the damped two-link; pinocchio's ``rnea`` on the model built without mimic support
plus ``D q̇`` read from the URDF by a separate parser). Refusals, wrap, limits and friction."""
from __future__ import annotations

import xml.etree.ElementTree as ET
from math import pi

import numpy as np
import pinocchio as pin
import pytest

from conftest import CONFIG, needs_erd
from fblin_ros.laws.computed_torque import ComputedTorqueController, joint_gains
from fblin_ros.paths import EXAMPLE_ARMS, example_arm
from fblin_ros.plants.manipulator import ManipulatorModel, ManipulatorPlant, ModelError
from fblin_ros.references.joint import JointSinusoid, QuinticPointToPoint, Setpoint
from fblin_ros.sim import linear_error_prediction, simulate

ARMS = sorted(EXAMPLE_ARMS)


def reference_for(model: ManipulatorModel, frequency: float = 0.4) -> JointSinusoid:
    """A sinusoid inside the limits around the start pose `fblin config` picks."""
    from fblin_ros.params.generate import reference_amplitude, start_pose

    q0 = start_pose(model)
    return JointSinusoid(offset=q0, amplitude=reference_amplitude(model, q0),
                         frequency=frequency)


# -- an independent reading of the URDF --------------------------------------------------------
def urdf_dynamics(path) -> dict[str, dict]:
    """Per joint of the URDF (xml.etree, not pinocchio): type, damping, friction, mimic."""
    out = {}
    for j in ET.parse(path).getroot().findall("joint"):  # not <transmission>s
        dyn, mimic = j.find("dynamics"), j.find("mimic")
        out[j.get("name")] = {
            "type": j.get("type"),
            "damping": float(dyn.get("damping", 0.0)) if dyn is not None else 0.0,
            "friction": float(dyn.get("friction", 0.0)) if dyn is not None else 0.0,
            "mimic": None if mimic is None else (mimic.get("joint"),
                                                 float(mimic.get("multiplier", 1.0)),
                                                 float(mimic.get("offset", 0.0))),
        }
    return out


def independent_inverse_dynamics(path, names, q, v, a):
    """``τ = Gᵀ (rnea(q_f, G q̇, G q̈) + D_f G q̇)`` on pinocchio's model built *without* mimic
    support (every URDF joint its own coordinate), ``q_f = G q + offset``, ``D_f`` from the XML,
    continuous joints given their (cos, sin) configuration by hand."""
    xml = urdf_dynamics(path)
    full = pin.buildModelFromUrdf(str(path))
    full.gravity.linear = np.array([0.0, 0.0, -9.81])
    data = full.createData()
    nf = full.nv
    col = {n: i for i, n in enumerate(names)}
    G = np.zeros((nf, len(names)))
    off = np.zeros(nf)
    qf = pin.neutral(full)
    D = np.zeros(nf)
    for jid in range(1, full.njoints):
        name, joint = full.names[jid], full.joints[jid]
        info = xml[name]
        if info["mimic"]:
            followed, k, o = info["mimic"]
            G[joint.idx_v, col[followed]] = k
            off[joint.idx_v] = o
        else:
            G[joint.idx_v, col[name]] = 1.0
        D[joint.idx_v] = info["damping"]
    angle = G @ q + off
    for jid in range(1, full.njoints):
        joint = full.joints[jid]
        th = angle[joint.idx_v]
        if xml[full.names[jid]]["type"] == "continuous":
            qf[joint.idx_q], qf[joint.idx_q + 1] = np.cos(th), np.sin(th)
        else:
            qf[joint.idx_q] = th
    vf, af = G @ v, G @ a
    return G.T @ (pin.rnea(full, data, qf, vf, af) + D * vf)


# -- every arm loads, and its loop is the designed one ------------------------------------------
@needs_erd
@pytest.mark.parametrize("arm", ARMS)
def test_every_example_arm_loads_with_its_damping_and_joint_kinds(arm):
    path = example_arm(arm)
    model = ManipulatorModel.from_urdf(path)
    xml = urdf_dynamics(path)
    movable = [n for n, j in xml.items() if j["type"] not in ("fixed",) and not j["mimic"]]
    assert list(model.joint_names) == [n for n in model.model.names[1:] if n in movable]
    for i, name in enumerate(model.joint_names):
        assert model.kinds[i] == {"revolute": "revolute", "continuous": "continuous",
                                  "prismatic": "prismatic"}[xml[name]["type"]]
        reflected = sum(j["mimic"][1] ** 2 * j["damping"] for j in xml.values()
                        if j["mimic"] and j["mimic"][0] == name)
        assert model.damping[i] == pytest.approx(xml[name]["damping"] + reflected)
        if model.kinds[i] == "continuous":
            assert np.isinf(model.limits.position_lower[i])
    expected_continuous = {"kinova": 3, "double_pendulum_continuous": 2}.get(arm, 0)
    assert model.continuous.size == expected_continuous
    if arm == "panda":
        assert model.mimic_joints == {"panda_finger_joint2": ("panda_finger_joint1", 1.0, 0.0)}


@needs_erd
@pytest.mark.parametrize("arm", ARMS)
def test_inverse_dynamics_with_damping_equal_an_independent_computation(arm):
    path = example_arm(arm)
    model = ManipulatorModel.from_urdf(path)
    rng = np.random.default_rng(1)
    for _ in range(3):
        q = reference_for(model).derivatives(0.7)[0] + 0.3 * rng.normal(size=model.n)
        v, a = rng.normal(size=model.n), rng.normal(size=model.n)
        tau = model.inverse_dynamics(q, v, a).copy()
        expected = independent_inverse_dynamics(path, model.joint_names, q, v, a)
        scale = max(1.0, np.max(np.abs(expected)))
        np.testing.assert_allclose(tau, expected, atol=1e-9 * scale, rtol=0)
        # the model is consistent with itself: forward(inverse) = a, bias = inverse at a = 0
        np.testing.assert_allclose(model.forward_dynamics(q, v, tau), a, atol=1e-8)
        np.testing.assert_allclose(model.bias(q, v), model.inverse_dynamics(q, v, 0 * a),
                                   atol=1e-9 * scale)
    if np.any(model.damping):  # the damping is really in: without it the torque differs by D q̇
        bare = ManipulatorModel(model.model, damping=np.zeros(model.n))
        np.testing.assert_allclose(tau - bare.inverse_dynamics(q, v, a), model.damping * v,
                                   atol=1e-9 * scale)


def test_the_damped_two_link_equals_its_closed_form(tmp_path):
    """Example 1 (36)–(37) plus ``D q̇``: the closed form against the URDF with <dynamics>."""
    from fblin_ros.plants.two_link import TwoLinkModel

    text = (CONFIG / "robots/two_link.urdf").read_text()
    d = [0.7, 0.3]
    for k, name in enumerate(("joint1", "joint2")):
        text = text.replace(f'<joint name="{name}" type="revolute">',
                            f'<joint name="{name}" type="revolute">\n    '
                            f'<dynamics damping="{d[k]}" friction="0.0"/>')
    urdf = tmp_path / "damped.urdf"
    urdf.write_text(text)
    model, closed = ManipulatorModel.from_urdf(urdf), TwoLinkModel()
    np.testing.assert_allclose(model.damping, d)
    rng = np.random.default_rng(2)
    for _ in range(5):
        q, v, a = rng.normal(size=2), rng.normal(size=2), rng.normal(size=2)
        expected = closed.inverse_dynamics(q, v, a) + np.array(d) * v
        np.testing.assert_allclose(model.inverse_dynamics(q, v, a), expected, atol=1e-9)


@needs_erd
@pytest.mark.parametrize("arm", ARMS)
def test_continuous_ct_loop_with_damping_equals_expm(arm):
    """The law cancels the damping the plant has: the error is exactly ``expm(A t) z0``."""
    path = example_arm(arm)
    model = ManipulatorModel.from_urdf(path)
    ref = reference_for(model)
    ctl = ComputedTorqueController(model, ref, joint_gains(n=model.n, kp=100.0, kd=20.0),
                                   effort_limit=np.inf)
    plant = ManipulatorPlant(ManipulatorModel.from_urdf(path), effort_limit=False)
    assert np.array_equal(plant.model.damping, model.damping)
    z0_q = 0.05 * np.where(np.array(model.kinds) == "prismatic", 0.1, 1.0)
    x0 = np.concatenate([ref.derivatives(0)[0] + z0_q, np.zeros(model.n)])
    run = simulate(plant=plant, controller=ctl, x0=x0, t_final=2.0, dt=1e-3, mode="continuous",
                   record_every=10)
    assert run.ok, run.message
    predicted = linear_error_prediction(ctl.closed_loop_matrix, run.error[0], run.t)
    z0 = np.linalg.norm(run.error[0])
    gap = np.max(np.abs(run.error - predicted)) / z0
    print(f"{arm}: |z - expm(A t) z0| / |z0| = {gap:.2e} (damping {model.damping.tolist()})")
    assert gap <= 1e-9


@needs_erd
def test_without_the_damping_in_the_law_the_loop_is_not_the_designed_one():
    """What the issue found: a law that ignores the xArm7's damping (10, 10, 5, … N·m·s/rad) is
    off by ``D q̇`` — the error leaves ``expm(A t) z0`` by far more than integrator precision."""
    path = example_arm("xarm7")
    model = ManipulatorModel.from_urdf(path)
    blind = ManipulatorModel(model.model, damping=np.zeros(model.n), coulomb=model.coulomb)
    ref = reference_for(model)
    ctl = ComputedTorqueController(blind, ref, joint_gains(n=model.n, kp=100.0, kd=20.0),
                                   effort_limit=np.inf)
    plant = ManipulatorPlant(model, effort_limit=False)
    x0 = np.concatenate([ref.derivatives(0)[0] + 0.05, np.zeros(model.n)])
    run = simulate(plant=plant, controller=ctl, x0=x0, t_final=1.0, dt=1e-4, record_every=100)
    predicted = linear_error_prediction(ctl.closed_loop_matrix, run.error[0], run.t)
    assert np.max(np.abs(run.error - predicted)) / np.linalg.norm(run.error[0]) > 1e-2


# -- continuous joints --------------------------------------------------------------------------
@needs_erd
def test_a_continuous_joint_tracks_several_turns_without_a_command_jump():
    """Kinova joint 1 (continuous) follows 0 → 4π (two turns) in the sampled 1 kHz loop; the angle
    stays unwrapped (4π at the end), the wrapped error stays small, and the command is smooth —
    also when the robot reports its angle wrapped to (−π, π] (the same commands to 1e-9)."""
    path = example_arm("kinova")
    model = ManipulatorModel.from_urdf(path)
    j = model.joint_names.index("j2s6s200_joint_1")
    assert model.kinds[j] == "continuous"
    start = reference_for(model).derivatives(0)[0]
    goal = start.copy()
    goal[j] += 4 * pi
    ref = QuinticPointToPoint(start=start, goal=goal, duration=4.0)

    def run_with(measure):
        ctl = ComputedTorqueController(ManipulatorModel.from_urdf(path), ref,
                                       joint_gains(n=model.n, kp=100.0, kd=20.0))
        plant = ManipulatorPlant(ManipulatorModel.from_urdf(path))
        x0 = np.concatenate([start, np.zeros(model.n)])
        return simulate(plant=plant, controller=ctl, x0=x0, t_final=5.0, dt=1e-3,
                        mode="sampled", measure=measure)

    run = run_with(None)
    assert run.ok, run.message
    assert run.x[-1, j] == pytest.approx(start[j] + 4 * pi, abs=1e-3)  # unwrapped: two turns
    assert np.max(np.abs(run.error[:, j])) < 5e-3
    du = np.abs(np.diff(run.u, axis=0))
    jump = np.max(du) / np.max(np.abs(run.u))
    print(f"largest command step over 4π: {np.max(du):.3g} N·m ({jump:.2%} of max |u|)")
    assert jump < 0.01

    def wrapped(t, x):
        y = x.copy()
        y[j] = (y[j] + pi) % (2 * pi) - pi
        return y

    rerun = run_with(wrapped)
    np.testing.assert_allclose(rerun.u, run.u, atol=1e-9)


def test_continuous_configuration_is_pinocchios_cos_sin_and_difference_wraps(tmp_path):
    urdf = tmp_path / "wheel.urdf"
    urdf.write_text((CONFIG / "robots/two_link.urdf").read_text().replace(
        '<joint name="joint2" type="revolute">', '<joint name="joint2" type="continuous">'))
    m = ManipulatorModel.from_urdf(urdf)
    assert m.kinds == ("revolute", "continuous") and m.model.nq == 3
    q = np.array([0.3, 7.0])  # more than a turn
    np.testing.assert_allclose(m.configuration(q), [0.3, np.cos(7.0), np.sin(7.0)])
    np.testing.assert_allclose(m.angles(m.configuration(q)), [0.3, 7.0 - 2 * pi])
    d = m.difference(np.array([0.0, 3.0]), np.array([0.5, -3.0]))  # -3 is 2π - 6 past 3
    np.testing.assert_allclose(d, [0.5, 2 * pi - 6.0])
    np.testing.assert_allclose(m.integrate(q, np.array([0.1, 0.2])), [0.4, 7.2])
    # the dynamics of the continuous joint equal those of the same joint as a revolute one
    revolute = ManipulatorModel.from_urdf(CONFIG / "robots/two_link.urdf")
    v, a = np.array([0.4, -1.0]), np.array([1.0, 2.0])
    np.testing.assert_allclose(m.inverse_dynamics(q, v, a), revolute.inverse_dynamics(q, v, a),
                               atol=1e-12)
    assert m.difference(np.zeros(2), np.array([0.0, pi]))[1] == pytest.approx(pi)
    # wrap on a prismatic joint is refused
    from fblin_ros.laws.computed_torque import joint_wrap

    np.testing.assert_array_equal(joint_wrap(m), [False, True])
    cart = ManipulatorModel.from_urdf(CONFIG / "robots/cart_pole.urdf")
    with pytest.raises(ModelError, match="prismatic: a linear position error cannot wrap"):
        joint_wrap(cart, [True])


# -- refusals -----------------------------------------------------------------------------------
@pytest.mark.parametrize("kind, words", [("floating", "is floating (6 DoF"),
                                         ("planar", "is planar (3 DoF)")])
def test_floating_and_planar_joints_are_refused_naming_the_joint(tmp_path, kind, words):
    urdf = tmp_path / f"{kind}.urdf"
    urdf.write_text((CONFIG / "robots/two_link.urdf").read_text().replace(
        '<joint name="joint2" type="revolute">', f'<joint name="joint2" type="{kind}">'))
    with pytest.raises(ModelError) as err:
        ManipulatorModel.from_urdf(urdf)
    msg = str(err.value)
    assert "joint 'joint2'" in msg and words in msg and msg.count(". ") == 0


@needs_erd
def test_mimic_joints_give_the_constrained_mass_matrix_and_are_named_when_misused():
    """The Panda's second finger mimics the first: ``M`` is ``Gᵀ M_full G`` of the model built
    without mimic support — never the 9-joint ``M`` of independent fingers."""
    path = example_arm("panda")
    model = ManipulatorModel.from_urdf(path)
    assert model.n == 8
    full = pin.buildModelFromUrdf(str(path))
    G = np.zeros((9, 8))
    G[:8, :8] = np.eye(8)
    G[8, 7] = 1.0
    q = reference_for(model).derivatives(0.3)[0]
    Mf = pin.crba(full, full.createData(), G @ q)
    Mf = np.triu(Mf) + np.triu(Mf, 1).T
    np.testing.assert_allclose(model.mass_matrix(q), G.T @ Mf @ G, atol=1e-12)
    with pytest.raises(ModelError, match="mimics 'panda_finger_joint1'"):
        model.joint_indices(["panda_finger_joint2"])


# -- position limits ----------------------------------------------------------------------------
@needs_erd
def test_a_reference_outside_the_limits_is_refused_at_start_and_a_trajectory_is_clipped():
    from fblin_ros.params.manipulator import computed_torque_from_params

    urdf = str(example_arm("z1"))
    with pytest.raises(ValueError, match=r"reference of joint 'joint2' spans .* outside its "
                                         r"position limits \[0, 2.967\]"):
        computed_torque_from_params({"urdf": urdf, "kp": [1.0], "kd": [1.0],
                                     "reference": {"type": "setpoint", "offset": [0.0, -0.5, 0.0,
                                                                                 -1.0, 0, 0, 0]}})
    model = ManipulatorModel.from_urdf(urdf)
    ctl = ComputedTorqueController(model, Setpoint(np.zeros(7)),
                                   joint_gains(n=7, kp=1.0, kd=1.0))
    q = np.zeros(7)
    q[1] = 0.5
    ctl.set_reference(Setpoint(np.array([0, -0.5, 0, -1.0, 0, 0, 0.0])), clip=True)
    ev = ctl.evaluate(0.0, np.concatenate([q, np.zeros(7)]), np.zeros(0))
    assert ev.status["reference_clipped"] and ev.status["clipped_joints"] == [1]
    assert ev.reference[0, 1] == 0.0 and ev.reference[0, 3] == -1.0


# -- Coulomb friction -------------------------------------------------------------------------
@needs_erd
def test_coulomb_friction_compensated_is_exact_and_uncompensated_is_not():
    """The Z1 with its URDF friction (1–2 N·m) modelled as ``F tanh(q̇/w)`` in the sim: the law
    that compensates the same smooth model keeps the loop linear; without compensation it is not
    (and stiction, a true sign at q̇ = 0, would not be cancelled exactly by either)."""
    path = example_arm("z1")
    errors = {}
    for comp in ("coulomb", "none"):
        model = ManipulatorModel.from_urdf(path, friction=comp, friction_width=0.2)
        ref = reference_for(model)
        ctl = ComputedTorqueController(model, ref, joint_gains(n=7, kp=100.0, kd=20.0),
                                       effort_limit=np.inf)
        plant = ManipulatorPlant(ManipulatorModel.from_urdf(path, friction="coulomb",
                                                            friction_width=0.2),
                                 effort_limit=False)
        x0 = np.concatenate([ref.derivatives(0)[0] + 0.05, np.zeros(7)])
        run = simulate(plant=plant, controller=ctl, x0=x0, t_final=1.0, dt=2.5e-4,
                       record_every=40)
        assert run.ok, run.message
        pred = linear_error_prediction(ctl.closed_loop_matrix, run.error[0], run.t)
        errors[comp] = np.max(np.abs(run.error - pred)) / np.linalg.norm(run.error[0])
    print(f"friction compensated: {errors['coulomb']:.2e}, not compensated: {errors['none']:.2e}")
    assert errors["coulomb"] <= 1e-9 and errors["none"] > 1e-2


@needs_erd
def test_a_sim_step_too_long_for_the_damping_is_refused_with_the_fix():
    from fblin_ros.params.manipulator import check_integration_step, stable_sim_step

    model = ManipulatorModel.from_urdf(example_arm("xarm7"))
    q = reference_for(model).derivatives(0)[0]
    with pytest.raises(ValueError, match=r"joint 'joint7'.* unstable .* use dt <= 0.000125 s"):
        check_integration_step(model, q, 1e-3)
    dt = stable_sim_step(model, q, 1e-3)
    check_integration_step(model, q, dt)
    assert dt == pytest.approx(1e-3 / 8)


def test_bool_array_parameters():
    from fblin_ros.params.spec import Param

    p = Param("wrap", None, "", kind="bool_array")
    assert p.coerce(True) == [True] and p.coerce([False, True]) == [False, True]
    with pytest.raises(ValueError, match="must be bool array"):
        p.coerce([1, 0])


def test_sampled_spectral_radius_matches_the_held_pd_bounds():
    from fblin_ros.laws.computed_torque import sampled_spectral_radius

    dt = 1e-3
    assert sampled_spectral_radius(100.0, 20.0, dt) < 1.0
    assert sampled_spectral_radius(100.0, 1990.0, dt) < 1.0 < sampled_spectral_radius(
        100.0, 2010.0, dt)  # k_d dt < 2
    assert sampled_spectral_radius(1.1e5, 60.0, dt) < 1.0 < sampled_spectral_radius(
        1.3e5, 60.0, dt)  # k_p dt < 2 k_d = 120
    # damping slows the held loop down (ρ closer to 1), never destabilizes it
    assert 0.99 < sampled_spectral_radius(100.0, 20.0, dt, rate=1.4e4) < 1.0
