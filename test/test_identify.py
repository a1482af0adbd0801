"""Identification of an arm's dynamic parameters (fblin_ros.identify) and its pieces: the
regressor against pinocchio's dynamics, the pseudo-inertia, the payload, the excitation, the
identified base parameters against the true plant's (UR5 and Panda of example-robot-data, links
+30 % and a 1 kg payload the nominal model does not know), the computed-torque loop on the
identified URDF, and every refusal writing nothing."""
from __future__ import annotations

import functools

import numpy as np
import pinocchio as pin
import pytest

from conftest import needs_erd
from fblin_ros.bag import encoders
from fblin_ros.bag.writer import BagWriter
from fblin_ros.cli import main as fblin
from fblin_ros.identify.core import (IdentificationError, Samples, base_of, base_parameters,
                                     identify, prepare, samples_of)
from fblin_ros.identify.urdf import identified_urdf
from fblin_ros.laws.computed_torque import ComputedTorqueController, joint_gains
from fblin_ros.laws.hold import HoldConfig
from fblin_ros.paths import example_arm
from fblin_ros.plants.inertial import (TorqueRegressor, consistency_margin,
                                       from_pseudo_inertia, project_consistent, pseudo_inertia)
from fblin_ros.plants.manipulator import ManipulatorModel, ManipulatorPlant, ModelError, Payload
from fblin_ros.references.joint import Excitation, JointSinusoid
from fblin_ros.sim import simulate
from fblin_ros.topics import JOINT_STATE_TYPE

pytestmark = needs_erd

#: the payload the controller does not know, on the last link
PAYLOAD_LINK = {"ur5": "tool0", "panda": "panda_hand"}
PAYLOAD = dict(mass=1.0, com=(0.0, 0.01, 0.05), inertia=(1e-3, 0.0, 1e-3, 0.0, 0.0, 1e-3))


def true_model(arm: str) -> ManipulatorModel:
    """The plant: every link 30 % heavier (mass and inertia) and a 1 kg payload."""
    return ManipulatorModel.from_urdf(example_arm(arm), mass_scale=1.3,
                                      payload=Payload(PAYLOAD_LINK[arm], **PAYLOAD))


#: the excitation seed of each arm's identification run: within the velocity and (on the true,
#: heavier arm) effort limits (test_each_arms_excitation_is_within_its_limits)
EXCITATION_SEED = {"ur5": 1, "panda": 4}


def excitation_for(model: ManipulatorModel, seed: int = 1) -> Excitation:
    """A 0.1 Hz, 5-harmonic excitation over 70 % of each joint's range (at most ±1.2 rad)."""
    lo, hi = model.limits.position_lower, model.limits.position_upper
    lo, hi = np.where(np.isfinite(lo), lo, -np.pi), np.where(np.isfinite(hi), hi, np.pi)
    return Excitation.random(center=0.5 * (lo + hi), half_span=np.minimum(0.35 * (hi - lo), 1.2),
                             base_frequency=0.1, harmonics=5, seed=seed)


def run_loop(plant_model, controller_model, reference, t_final, *, hold="zoh", wn=20.0,
             zeta=0.9):
    ctl = ComputedTorqueController(controller_model, reference,
                                   joint_gains(n=controller_model.n, natural_frequency=wn,
                                               damping=zeta),
                                   effort_limit=np.full(controller_model.n, np.inf), hold=hold)
    d0 = reference.derivatives(0.0)
    run = simulate(plant=ManipulatorPlant(plant_model, effort_limit=False), controller=ctl,
                   x0=np.concatenate([d0[0], d0[1]]), t_final=t_final, dt=1e-3,
                   mode="sampled", control_period=1e-3)
    assert run.ok, run.message
    return run


@functools.lru_cache(maxsize=None)
def excitation_run(arm: str):
    """A 20 s excitation run at 1 kHz of the wrong-model CT loop on the true plant (once per
    arm for the whole module)."""
    nominal = ManipulatorModel.from_urdf(example_arm(arm))
    true = true_model(arm)
    return nominal, true, run_loop(true, nominal,
                                   excitation_for(nominal, EXCITATION_SEED[arm]), 20.0)


@pytest.fixture(scope="module", params=["ur5", pytest.param("panda", marks=pytest.mark.long)])
def recorded(request):
    arm = request.param
    return (arm, *excitation_run(arm))


# -- the regressor ---------------------------------------------------------------------------
@pytest.mark.parametrize("arm", ["ur5", "panda"])
def test_regressor_times_parameters_is_the_inverse_dynamics(arm):
    """``Y(q, q̇, q̈) π = rnea + D q̇`` (the Panda has a mimic finger: the regressor is built on
    the model without mimic joints and mapped back), and Slotine–Li's ``Y(q, q̇, q̇_r, q̈_r) π``
    is ``M q̈_r + C q̇_r + N + D q̇_r`` with pinocchio's Christoffel ``C``."""
    model = true_model(arm)
    reg = TorqueRegressor(model, friction="viscous")
    pi = reg.parameters()
    rng = np.random.default_rng(3)
    for _ in range(5):
        q, v, a, vr = (rng.uniform(-1, 1, model.n) for _ in range(4))
        q[-1] = 0.02 if arm == "panda" else q[-1]
        assert np.allclose(reg(q, v, a) @ pi, model.inverse_dynamics(q, v, a), atol=1e-10)
        if not model.mimic_joints:
            C = pin.computeCoriolisMatrix(model.model, model.model.createData(), q, v)
            expected = model.mass_matrix(q) @ a + C @ vr + model.gravity(q) + model.damping * vr
            assert np.allclose(reg.passivity(q, v, vr, a) @ pi, expected, atol=1e-10)


def test_pseudo_inertia_round_trip_and_projection():
    rng = np.random.default_rng(0)
    inertia = pin.Inertia.Random()
    p = inertia.toDynamicParameters()
    assert np.allclose(from_pseudo_inertia(pseudo_inertia(p)), p)
    assert consistency_margin(p, 1)[0] > 0  # a real rigid body
    bad = p.copy()
    bad[0] = -0.1  # negative mass
    assert consistency_margin(bad, 1)[0] < 0
    fixed = project_consistent(bad, 1)
    assert consistency_margin(fixed, 1)[0] >= 1e-8 * 0.999
    assert fixed[0] > 0
    assert np.allclose(project_consistent(p, 1), p)  # consistent: unchanged
    assert rng is not None


def test_payload_adds_its_gravity_torque():
    """The payload's gravity torque is ``J_frameᵀ m g`` at its centre of mass (pinocchio's
    frame Jacobian, a computation independent of the inertia bookkeeping)."""
    path = example_arm("ur5")
    nominal = ManipulatorModel.from_urdf(path)
    loaded = ManipulatorModel.from_urdf(path, payload=Payload("tool0", 2.0, (0.0, 0.0, 0.1)))
    q = np.array([0.3, -1.0, 1.2, -0.4, 0.8, 0.1])
    m = nominal.model.copy()
    fid = m.getFrameId("tool0")
    frame = m.frames[fid]
    m.addFrame(pin.Frame("payload_com", frame.parentJoint, fid,
                         frame.placement * pin.SE3(np.eye(3), np.array([0.0, 0.0, 0.1])),
                         pin.FrameType.OP_FRAME))
    d = m.createData()
    pin.computeJointJacobians(m, d, q)
    pin.updateFramePlacements(m, d)
    J = pin.getFrameJacobian(m, d, m.getFrameId("payload_com"), pin.LOCAL_WORLD_ALIGNED)[:3]
    expected = J.T @ np.array([0.0, 0.0, 2.0 * 9.81])
    assert np.allclose(loaded.gravity(q) - nominal.gravity(q), expected, atol=1e-9)
    with pytest.raises(ModelError, match="payload link 'gripper' is not a link"):
        ManipulatorModel.from_urdf(path, payload=Payload("gripper", 1.0))
    with pytest.raises(ModelError, match="payload mass must be > 0"):
        Payload("tool0", -1.0)


def test_excitation_derivatives_bounds_and_rest_start():
    ref = Excitation.random(center=[0.2, -0.5, 1.0], half_span=[0.6, 0.3, 0.0],
                            base_frequency=0.2, harmonics=4, seed=7)
    d0 = ref.derivatives(0.0)
    assert np.allclose(d0[1:3], 0.0, atol=1e-12)  # starts at rest
    h = 1e-5
    for t in (0.37, 2.9):
        numeric = (ref.derivatives(t + h)[:-1] - ref.derivatives(t - h)[:-1]) / (2 * h)
        assert np.allclose(numeric, ref.derivatives(t)[1:], atol=1e-6)
    assert np.allclose(ref.derivatives(1.3), ref.derivatives(1.3 + ref.period), atol=1e-12)
    lo, hi = ref.position_bounds()
    assert np.allclose(lo, [-0.4, -0.8, 1.0], atol=1e-6)
    assert np.allclose(hi, [0.8, -0.2, 1.0], atol=1e-6)
    t = np.linspace(0, ref.period, 3001)
    q = np.array([ref.derivatives(s)[0] for s in t])
    assert np.all(q >= lo - 1e-9) and np.all(q <= hi + 1e-9)


@pytest.mark.parametrize("arm", ["ur5", "panda"])
def test_each_arms_excitation_is_within_its_limits(arm):
    """The identification runs' excitations stay within the position range, the velocity limits
    and, on the true arm (links +30 %, the payload), the effort limits, over a period sampled at
    2000 instants: UR5 (seed 1) 0.67 of the velocity and 0.55 of the effort limits, Panda
    (seed 4) 0.83 and 0.67."""
    nominal, true = ManipulatorModel.from_urdf(example_arm(arm)), true_model(arm)
    ref = excitation_for(nominal, EXCITATION_SEED[arm])
    d = [ref.derivatives(s) for s in np.linspace(0.0, ref.period, 2000, endpoint=False)]
    q = np.array([row[0] for row in d])
    lim = nominal.limits
    assert np.all(q >= lim.position_lower) and np.all(q <= lim.position_upper)
    assert np.all(np.abs([row[1] for row in d]) < 0.9 * lim.velocity)
    tau = np.array([true.inverse_dynamics(row[0], row[1], row[2]) for row in d])
    assert np.all(np.abs(tau) < 0.9 * lim.effort)


# -- identification in the sim ------------------------------------------------------------------
def test_base_parameters_recovered_without_noise(recorded):
    """Noise-free: every base parameter within 1 % (relative to max(|β|, 1e-3 |β|∞))."""
    arm, nominal, true, run = recorded
    result = identify(nominal, samples_of(run.t, run.x, run.u, nominal.joint_names))
    truth = base_of(result.regressor, result.base, true)
    err = result.relative_errors(truth)
    assert err.max() <= 0.01, (arm, err.max(), result.base.names[int(err.argmax())])
    # the nominal model is far from it: what identification corrects
    assert result.relative_errors(result.beta_nominal).max() > 0.2 or \
        np.max(np.abs(result.beta_nominal - truth) / np.maximum(np.abs(truth), 1e-3 *
                                                                 np.abs(truth).max())) > 0.2
    assert np.all(result.consistency_margin > 0)
    assert result.consistency_gap < 1e-3
    assert result.base.unidentifiable  # some parameters never act (reported with a reason)
    assert "not identifiable" in result.report()


def test_base_parameters_recovered_with_position_noise(recorded):
    """Joint-position noise σ = 1e-4 rad: every base parameter within 5 %, for each of four
    noise seeds (parallel filtering: the regressor and the torque low-passed alike at 2 Hz;
    over noise seeds 0-15 the worst is 3.7 % on the Panda, 3.9 % on the UR5, where fitting on
    ``q`` and ``τ`` filtered alike at 5 Hz gave 4.3-7.8 %)."""
    arm, nominal, true, run = recorded
    worst = []
    for seed in (5, 6, 7, 8):
        result = identify(nominal, samples_of(run.t, run.x, run.u, nominal.joint_names,
                                              noise=1e-4, seed=seed))
        err = result.relative_errors(base_of(result.regressor, result.base, true))
        worst.append((float(err.max()), seed, result.base.names[int(err.argmax())]))
        assert np.all(result.consistency_margin > 0)
    assert max(worst)[0] <= 0.05, (arm, max(worst))


def test_parallel_filtering_is_unbiased_at_a_low_cut_off(ur5_run):
    """Noise-free, the fit's cut-off lowered to 1.5 Hz (below harmonics of the torque the
    non-linear ``Y(q)`` makes): the regressor and the torque filtered alike keep ``τ = Y π``
    exactly, so the base parameters stay within 1 %; filtering ``q`` and ``τ`` alike
    and fitting ``Y(q_f) π = τ_f`` at 1.5 Hz (the rows of :func:`prepare`) does not."""
    nominal, run = ur5_run
    truth_model = true_model("ur5")
    samples = samples_of(run.t, run.x, run.u, nominal.joint_names)
    result = identify(nominal, samples, fit_cutoff=1.5)
    truth = base_of(result.regressor, result.base, truth_model)
    assert result.relative_errors(truth).max() <= 0.01
    t, q, v, a, tau = prepare(samples, nominal, cutoff=1.5)
    cols = result.base.independent
    W = np.vstack([result.regressor(q[k], v[k], a[k])[:, cols] for k in range(t.size)])
    beta = np.linalg.lstsq(W, tau.reshape(-1), rcond=None)[0]
    assert np.max(np.abs(beta - truth) / np.maximum(np.abs(truth), 1e-3 * np.abs(truth).max())) \
        > 0.05


def test_torque_noise_is_anti_aliased_before_the_rows_rate(ur5_run):
    """White effort noise σ = 4e-3 N·m at 1 kHz: the efforts are low-passed (40 Hz) before they
    are sampled at the regressor rows' 100 Hz, so the noise above 50 Hz does not fold into the
    fit's band: every base parameter within 5 % over six noise seeds (worst 3.4 %; sampled
    without the anti-aliasing 7.4 %)."""
    nominal, run = ur5_run
    truth = None
    worst = 0.0
    for seed in range(100, 106):
        s = samples_of(run.t, run.x, run.u, nominal.joint_names)
        tau = s.tau + np.random.default_rng(seed).normal(0.0, 4e-3, s.tau.shape)
        result = identify(nominal, Samples(s.t, s.q, tau, s.joint_names, s.tau_offset))
        truth = base_of(result.regressor, result.base, true_model("ur5")) if truth is None \
            else truth
        worst = max(worst, float(result.relative_errors(truth).max()))
    assert worst <= 0.05, worst


@pytest.mark.parametrize("hold", [
    "zoh",
    pytest.param("predictive", marks=[pytest.mark.long, pytest.mark.xfail(strict=True, reason=(
        "without hold_cancel, not the hold's: the identified model's own continuous-time CT "
        "loop (no sampling) errs by 9.6e-6 rad (UR5, noisy identification; 2.9e-7 "
        "noise-free), where the exact model's is 1e-12 and its predictive-hold floor the "
        "sampling's 3.3e-8; the hold's correction d̂ corrects the prediction, not the law's "
        "cancellation (test_the_identified_models_floor_with_the_predictive_hold_is_its_"
        "continuous_loop); the predictive-cancel case removes it"))]),
    pytest.param(HoldConfig(correction=1.0, cancel=True), id="predictive-cancel"),
])
def test_computed_torque_on_the_identified_urdf_tracks_like_the_exact_model(recorded, tmp_path,
                                                                           hold):
    """The URDF written from the noisy identification, loaded as the controller's model: its
    sampled CT loop's error stays within 2x the loop on the true model (same hold, gains).
    With the predictive hold's model-error cancellation (UR5, max |e| after 1 s): exact
    3.33e-8, identified 3.39e-8 (1.02x), the nominal URDF 2.9e-4 (0.22 rad without it); the
    Panda 2.69e-7, 2.50e-7 (0.93x), 6.6e-4."""
    arm, nominal, true, run = recorded
    result = identify(nominal, samples_of(run.t, run.x, run.u, nominal.joint_names,
                                          noise=1e-4, seed=5))
    path = tmp_path / "identified.urdf"
    path.write_text(identified_urdf(nominal.source, result.regressor, result.pi))
    model_id = ManipulatorModel.from_urdf(path)
    assert np.allclose(result.regressor.parameters(model_id), result.pi, atol=1e-9)
    from fblin_ros.params.generate import reference_amplitude, start_pose

    q0 = start_pose(nominal)
    ref = JointSinusoid(offset=q0, amplitude=reference_amplitude(nominal, q0),
                        frequency=np.linspace(0.2, 0.5, nominal.n))
    errors = {}
    for name, ctl_model in (("exact", true), ("identified", model_id), ("nominal", nominal)):
        r = run_loop(true, ctl_model, ref, 3.0, hold=hold, wn=6.0, zeta=0.7)
        errors[name] = np.abs(r.error[r.t >= 1.0, :nominal.n]).max()
    assert errors["nominal"] > 50 * errors["identified"], errors  # the wrong model is far worse
    assert errors["identified"] <= 2.0 * errors["exact"], errors


def test_the_identified_models_floor_with_the_predictive_hold_is_its_continuous_loop(ur5_run,
                                                                                   tmp_path):
    """Why CT on the identified model does not reach the exact model's predictive-hold error:
    the sampled loop with the predictive hold errs as much as the identified model's own
    continuous-time loop (the law evaluated at every RK stage, no hold at all), whatever the
    hold's model correction ``d̂`` (0, the default 0.2, 1): the floor is the law's cancellation
    error ``M̂ v + ĥ − (M v + h)``, which ``d̂`` (a correction of the prediction to the
    interval's middle) does not enter; the exact model's continuous loop is at round-off.
    (``hold_cancel`` removes that error in the command itself: the test above.)"""
    from fblin_ros.params.generate import reference_amplitude, start_pose

    nominal, run = ur5_run
    true = true_model("ur5")
    result = identify(nominal, samples_of(run.t, run.x, run.u, nominal.joint_names,
                                          noise=1e-4, seed=5))
    path = tmp_path / "identified.urdf"
    path.write_text(identified_urdf(nominal.source, result.regressor, result.pi))
    model_id = ManipulatorModel.from_urdf(path)
    q0 = start_pose(nominal)
    ref = JointSinusoid(offset=q0, amplitude=reference_amplitude(nominal, q0),
                        frequency=np.linspace(0.2, 0.5, nominal.n))

    def error(model, hold, mode):
        ctl = ComputedTorqueController(model, ref, joint_gains(n=model.n, natural_frequency=6.0,
                                                               damping=0.7),
                                       effort_limit=np.full(model.n, np.inf), hold=hold)
        d0 = ref.derivatives(0.0)
        r = simulate(plant=ManipulatorPlant(true, effort_limit=False), controller=ctl,
                     x0=np.concatenate([d0[0], d0[1]]), t_final=2.0, dt=1e-3, mode=mode,
                     control_period=1e-3)
        assert r.ok, r.message
        return np.abs(r.error[r.t >= 1.0, :model.n]).max()

    continuous = error(model_id, "zoh", "continuous")
    exact_sampled = error(true, "predictive", "sampled")
    assert error(true, "zoh", "continuous") < 1e-3 * exact_sampled  # exact: sampling alone
    assert continuous > 20 * exact_sampled, (continuous, exact_sampled)
    for c in (0.0, 0.2, 1.0):
        sampled = error(model_id, HoldConfig("predictive", correction=c), "sampled")
        assert abs(sampled - continuous) <= 0.05 * continuous, (c, sampled, continuous)


# -- bags and refusals ------------------------------------------------------------------------
def write_bag(path, t, names, q, effort=None):
    with BagWriter(path) as bag:
        bag.add_topic("/joint_states", JOINT_STATE_TYPE)
        for k, tk in enumerate(t):
            ns = int(round(tk * 1e9))
            bag.write("/joint_states", encoders.encode_joint_state(
                ns, names, q[k], (), () if effort is None else effort[k]), ns)


@pytest.fixture(scope="module")
def ur5_run():
    nominal, _, run = excitation_run("ur5")
    return nominal, run


def _bag_of(run, nominal, path, *, drop=None, effort=True, stop=None):
    """The sim run as manipulator_sim would record it: effort at stamp k = the command held
    over the step that ended there."""
    names = list(nominal.joint_names)
    n = nominal.n
    q = run.x[1:, :n]
    u = run.u[:-1]
    t = run.t[1:]
    if stop is not None:
        keep = t <= stop
        q, u, t = q[keep], u[keep], t[keep]
    if drop is not None:
        i = names.index(drop)
        names.pop(i)
        q, u = np.delete(q, i, axis=1), np.delete(u, i, axis=1)
    write_bag(path, t, names, q, u if effort else None)
    return path


def test_fblin_identify_on_a_bag_writes_the_urdf_and_report(ur5_run, tmp_path, capsys):
    nominal, run = ur5_run
    bag = _bag_of(run, nominal, tmp_path / "excitation")
    out = tmp_path / "out" / "ur5_identified.urdf"
    assert fblin(["identify", str(bag), "--urdf", str(nominal.source), "-o", str(out)]) == 0
    printed = capsys.readouterr().out
    assert "condition number" in printed and "fit residual RMS" in printed
    assert out.is_file() and out.with_suffix(".txt").is_file()
    model = ManipulatorModel.from_urdf(out)
    reg = TorqueRegressor(model)
    base = base_parameters(TorqueRegressor(nominal))
    truth = base_of(reg, base, true_model("ur5"))
    err = np.abs(base.K_full @ reg.parameters(model) - truth)
    assert np.max(err / np.maximum(np.abs(truth), 1e-3 * np.abs(truth).max())) <= 0.01


@pytest.mark.parametrize("case, message", [
    ("no_efforts", r"carries no efforts.*record the joint_states of a sim or driver"),
    ("missing_joint", r"lacks joint\(s\) \['wrist_2_joint'\]"),
    ("too_short", r"the data span .* identification needs at least"),
    ("not_exciting", r"not exciting|do not excite"),
    ("no_topic", r"has no topic /joint_states"),
])
def test_bad_bags_are_refused_and_nothing_is_written(ur5_run, tmp_path, capsys, case, message):
    nominal, run = ur5_run
    bag = tmp_path / "bag"
    if case == "no_efforts":
        _bag_of(run, nominal, bag, effort=False)
    elif case == "missing_joint":
        _bag_of(run, nominal, bag, drop="wrist_2_joint")
    elif case == "too_short":
        _bag_of(run, nominal, bag, stop=1.0)
    elif case == "not_exciting":
        t = np.arange(0, 20, 1e-3)
        q = np.tile([0.1, -1.0, 1.0, -0.5, 0.5, 0.0], (t.size, 1))
        write_bag(bag, t, nominal.joint_names, q, np.tile(nominal.gravity(q[0]), (t.size, 1)))
    else:
        with BagWriter(bag) as b:
            b.add_topic("/other", JOINT_STATE_TYPE)
    out = tmp_path / "identified.urdf"
    assert fblin(["identify", str(bag), "--urdf", str(nominal.source), "-o", str(out)]) == 2
    printed = capsys.readouterr().out
    assert "nothing was written" in printed
    import re

    assert re.search(message, printed), printed
    assert "record" in printed  # what to record instead
    assert not out.exists() and not out.with_suffix(".txt").exists()


def test_samples_with_a_joint_missing_are_refused_by_name():
    nominal = ManipulatorModel.from_urdf(example_arm("ur5"))
    t = np.arange(0, 5, 1e-3)
    s = Samples(t, np.zeros((t.size, 5)), np.zeros((t.size, 5)), nominal.joint_names[:5])
    with pytest.raises(IdentificationError, match=r"no joint\(s\) \['wrist_3_joint'\]"):
        identify(nominal, s)


def test_the_identification_params_file_builds_and_stays_within_the_limits():
    """config/panda_identification.yaml: the controller's excitation and the sim's wrong arm
    (mass_scale 1.3, the payload) as the nodes build them; the excitation's peak velocity and
    the true arm's peak torque over a period within the URDF limits."""
    import yaml

    from conftest import CONFIG
    from fblin_ros.params.manipulator import (computed_torque_from_params,
                                              manipulator_plant_from_params)

    doc = yaml.safe_load((CONFIG / "panda_identification.yaml").read_text())
    ctl = computed_torque_from_params(doc["computed_torque"]["ros__parameters"])
    plant = manipulator_plant_from_params(doc["manipulator_sim"]["ros__parameters"])
    ref = ctl.reference
    assert isinstance(ref, Excitation) and ref.period == pytest.approx(10.0)
    model = ctl.model
    assert np.all(ref.peak(1) < model.limits.velocity)
    nominal_mass = sum(I.mass for I in model.model.inertias)
    assert sum(I.mass for I in plant.model.model.inertias) == pytest.approx(
        1.3 * nominal_mass + 1.0)
    t = np.linspace(0.0, ref.period, 200, endpoint=False)
    tau = np.array([plant.model.inverse_dynamics(*ref.derivatives(s)[:3]) for s in t])
    assert np.all(np.abs(tau).max(axis=0) < model.limits.effort)
    # the sim starts where the excitation does (at rest): no saturated start
    from fblin_ros.params.manipulator import manipulator_initial_state

    x0 = manipulator_initial_state(doc["manipulator_sim"]["ros__parameters"], plant)
    assert np.allclose(x0[:model.n], ref.derivatives(0.0)[0], atol=1e-4)
    assert np.allclose(x0[model.n:], 0.0) and np.allclose(ref.derivatives(0.0)[1], 0.0)
    bad = dict(doc["manipulator_sim"]["ros__parameters"], payload={"link": "panda_link7"})
    with pytest.raises(ValueError, match="needs payload.mass > 0"):
        manipulator_plant_from_params(bad)


def test_a_fit_the_model_cannot_explain_is_warned_about(ur5_run):
    """Efforts that do not belong to the motion (here: the run's efforts in reverse order)
    still fit somehow; the report says that most of the torque is unexplained."""
    nominal, run = ur5_run
    s = samples_of(run.t, run.x, run.u[::-1], nominal.joint_names)
    result = identify(nominal, s)
    assert any("unexplained" in note for note in result.notes)
    assert "warning: the fit leaves more than 10 % of the torque" in result.report()
    clean = identify(nominal, samples_of(run.t, run.x, run.u, nominal.joint_names))
    assert not clean.notes


def test_a_torque_glitch_is_left_out_with_the_filters_reach(ur5_run):
    """One recorded effort off by 60 N·m for one sample (a glitch seen in a DDS run: the
    command of one step): left out with the filter's reach around it, named in the report,
    and the base parameters still within 1 %."""
    nominal, run = ur5_run
    u = run.u.copy()
    k = int(np.searchsorted(run.t, 9.0))
    u[k, 1] += 60.0
    result = identify(nominal, samples_of(run.t, run.x, u, nominal.joint_names))
    import re

    assert any(re.search(r"\d torque jump\(s\) \(at t = 8\.99\d|9\.00\d", note)
               for note in result.notes), result.notes
    err = result.relative_errors(base_of(result.regressor, result.base, true_model("ur5")))
    assert err.max() <= 0.01
