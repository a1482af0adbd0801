"""The compiled computed-torque cycle (fblin_ros.laws.compiled) against its readable
twins: its RNEA against pinocchio's on every URDF we ship and every real robot of
example-robot-data (prismatic, continuous and mimic joints), its whole cycle against the numpy
law (reference, wrap, damping, Coulomb friction, saturation, the predictive hold over a run),
its state kept in step with the controller's setters, the fallbacks, and bad input."""
from __future__ import annotations

import numpy as np
import pytest

from conftest import CONFIG, needs_erd
from fblin_ros.laws.compiled import UNAVAILABLE, kernel_for
from fblin_ros.laws.computed_torque import ComputedTorqueController, joint_gains
from fblin_ros.paths import EXAMPLE_ARMS, example_arm
from fblin_ros.plants.manipulator import ManipulatorModel, ManipulatorPlant
from fblin_ros.plants.two_link import TwoLinkModel
from fblin_ros.references.joint import JointSinusoid, QuinticPointToPoint, Setpoint

pytestmark = pytest.mark.skipif(bool(UNAVAILABLE), reason=UNAVAILABLE or "built")
OURS = sorted(p.name for p in (CONFIG / "robots").glob("*.urdf"))
PANDA = CONFIG / "robots/panda_arm.urdf"
OFFSET = np.array([0.0, 0.2, 0.0, -1.5, 0.0, 1.8, 0.7])


def _urdfs():
    out = [pytest.param(CONFIG / "robots" / name, id=name) for name in OURS]
    return out + [pytest.param(name, id=name, marks=needs_erd) for name in sorted(EXAMPLE_ARMS)]


def _model(which, **kw) -> ManipulatorModel:
    return ManipulatorModel.from_urdf(which if not isinstance(which, str) else example_arm(which),
                                      **kw)


@pytest.mark.parametrize("urdf", _urdfs())
def test_rnea_is_pinocchios_on_every_urdf(urdf):
    """M(q) a + C(q, q̇) q̇ + N(q) of the kernel's own recursion equals pinocchio's rnea at random
    states — revolute joints on any axis, prismatic (cart-pole, grippers), continuous (acrobot,
    Kinova: the angle, where pinocchio takes (cos, sin)) and mimic joints (Panda's fingers)."""
    model = _model(urdf)
    kernel, why = kernel_for(model)
    assert kernel is not None, why
    rng = np.random.default_rng(1)
    for _ in range(50):
        q, v, a = rng.normal(0.0, 2.0, (3, model.n))
        expect = np.array(model.rigid_inverse_dynamics(q, v, a))
        got = kernel.rnea(q, v, a)
        assert np.allclose(got, expect, rtol=1e-12, atol=1e-12 * (1 + np.abs(expect).max())), \
            np.abs(got - expect).max()
        assert got is not kernel.rnea(q, v, a)  # a new array each call


def _pair(model, reference, **kw):
    gains = kw.pop("gains", joint_gains(n=model.n, kp=100.0, kd=20.0))
    return [ComputedTorqueController(model, reference, gains, compiled=c, **kw)
            for c in (True, False)]


def _close(a, b, scale=1.0):
    return np.allclose(a, b, rtol=1e-12, atol=1e-12 * scale)


def _same_evaluation(ev_c, ev_n, t=1.0):
    """Equal to round-off: of the RNEA's sums, and of the sinusoid's argument w t + φ (the
    kernel takes sin and cos of it, JointSinusoid sin of w t + φ + kπ/2), which grows with t."""
    grows = max(1.0, t)
    ref_scale = (1.0 + np.abs(ev_n.reference).max()) * grows
    assert _close(ev_c.reference, ev_n.reference, ref_scale)
    assert _close(ev_c.error, ev_n.error, ref_scale), np.abs(ev_c.error - ev_n.error).max()
    scale = (1.0 + np.abs(ev_n.u).max()) * grows
    assert _close(ev_c.u, ev_n.u, scale), np.abs(ev_c.u - ev_n.u).max()
    assert ev_c.reference.shape == ev_n.reference.shape
    assert ev_c.status == ev_n.status


@pytest.mark.parametrize("urdf, friction", [
    pytest.param(PANDA, "none", id="panda_arm"),
    pytest.param(CONFIG / "robots/acrobot.urdf", "none", id="acrobot-continuous"),
    pytest.param("xarm7", "coulomb", id="xarm7-damping-coulomb", marks=needs_erd),
    pytest.param("panda", "none", id="panda-mimic", marks=needs_erd),
    pytest.param("kinova", "none", id="kinova-continuous", marks=needs_erd),
])
def test_the_cycle_is_the_numpy_laws(urdf, friction):
    """controller.evaluate, compiled and numpy, on a sinusoid (the kernel's own reference) and on
    a quintic (the reference's own derivatives handed over): the same command, error, reference
    and status at random states and times, saturated or not, errors wrapped where the joint is
    continuous — with a reference that runs past ±π there."""
    model = _model(urdf, friction=friction)
    n = model.n
    rng = np.random.default_rng(2)
    offset = rng.uniform(-0.5, 0.5, n)
    sinusoid = JointSinusoid(offset=offset, amplitude=rng.uniform(0.0, 4.0, n),
                             frequency=rng.uniform(0.0, 2.0, n), phase=rng.uniform(-3, 3, n))
    quintic = QuinticPointToPoint(start=offset, goal=offset + 5.0, duration=2.0)
    saturated = 0
    for ref in (sinusoid, quintic):
        compiled, numpy_law = _pair(model, ref)
        assert compiled.compiled_reason == "compiled kernel"
        assert numpy_law.compiled_reason.startswith("numpy law")
        for _ in range(100):
            t = rng.uniform(0.0, 50.0)
            x = np.concatenate([rng.uniform(-4, 4, n), rng.normal(0.0, 2.0, n)])
            ev_c, ev_n = compiled.evaluate(t, x, compiled.xi), numpy_law.evaluate(t, x, compiled.xi)
            _same_evaluation(ev_c, ev_n, t)
            saturated += ev_n.status["saturated"]
    assert saturated > 0  # both branches of the check ran
    if model.continuous.size:
        assert compiled.wrap.any()


@pytest.mark.parametrize("reference", ["sinusoid", "quintic"])
@pytest.mark.parametrize("hold", ["zoh", "predictive"])
def test_a_sampled_run_is_the_numpy_laws(hold, reference):
    """600 steps of a 1 kHz sampled loop on the Panda (damped, 5 % heavier than the model), the
    controller's update compiled and numpy, each closing its own loop: the predictive hold's
    flow and second law evaluation (flow_held) included, the two runs stay equal to round-off
    and the error really decays — on the kernel's own sinusoid and on a quintic whose
    derivatives the controller hands over."""
    truth = ManipulatorPlant(ManipulatorModel.from_urdf(PANDA, mass_scale=1.05))
    model = ManipulatorModel.from_urdf(PANDA)
    ref = (JointSinusoid(offset=OFFSET, amplitude=0.3, frequency=0.4) if reference == "sinusoid"
           else QuinticPointToPoint(start=OFFSET, goal=OFFSET + 0.3, duration=0.5))
    compiled, numpy_law = _pair(model, ref, hold=hold)
    d0 = ref.derivatives(0.0)
    x0 = np.concatenate([d0[0] + 0.05, d0[1]])
    runs = []
    for ctl in (compiled, numpy_law):
        x, errors = x0.copy(), []
        ctl.reset(0.0, x)
        for k in range(600):
            t = k * 1e-3
            ev = ctl.update(t, x)
            errors.append(ev.error.copy())
            x = truth.rk4_step(t, x, ev.u, 1e-3)
        runs.append(np.array(errors))
    assert np.allclose(runs[0], runs[1], rtol=1e-9, atol=1e-12), np.abs(runs[0] - runs[1]).max()
    # the loop closes (not a comparison of two idle runs): the position error has shrunk; its
    # rate against expm(A t) z0 is test_computed_torque's
    e0 = np.abs(runs[0][0, :7]).max()
    assert np.abs(runs[0][-1, :7]).max() < 0.5 * e0


def test_the_kernel_follows_the_controllers_setters():
    """A new reference, new gains and new effort limits set after construction are the ones the
    compiled cycle uses (it keeps copies: each setter refreshes them)."""
    model = ManipulatorModel.from_urdf(PANDA)
    first = JointSinusoid(offset=OFFSET, amplitude=0.3, frequency=0.4)
    compiled, numpy_law = _pair(model, first)
    x = np.concatenate([OFFSET + 0.02, np.full(7, 0.05)])
    second = JointSinusoid(offset=OFFSET + 0.1, amplitude=0.2, frequency=1.1, phase=0.5, order=2)
    gains = joint_gains(n=7, natural_frequency=4.0, damping=0.9)
    for step in ("reference", "setpoint", "gains", "limit"):
        for ctl in (compiled, numpy_law):
            if step == "reference":
                ctl.set_reference(second)
            elif step == "setpoint":
                ctl.set_reference(Setpoint(position=OFFSET - 0.1))
            elif step == "gains":
                ctl.set_gains(gains)
            else:
                ctl.effort_limit = np.full(7, 3.0)
        _same_evaluation(compiled.evaluate(0.7, x, compiled.xi),
                         numpy_law.evaluate(0.7, x, compiled.xi))
    assert compiled.evaluate(0.7, x, compiled.xi).status["saturated"]


def test_a_clipped_reference_runs_the_numpy_law():
    """set_reference(clip=True) — a trajectory received at run time kept inside the position
    limits — is the numpy law's (the kernel does not clip): the clip is reported, and a
    reference without clipping goes back to the kernel."""
    model = ManipulatorModel.from_urdf(PANDA)
    ref = JointSinusoid(offset=OFFSET, amplitude=3.0, frequency=0.4)
    compiled, numpy_law = _pair(model, ref)
    x = np.concatenate([OFFSET, np.zeros(7)])
    for ctl in (compiled, numpy_law):
        ctl.set_reference(ref, clip=True)
    ev = compiled.evaluate(0.6, x, compiled.xi)
    assert ev.status.get("reference_clipped")
    _same_evaluation(ev, numpy_law.evaluate(0.6, x, compiled.xi))
    compiled.set_reference(ref)
    assert "reference_clipped" not in compiled.evaluate(0.6, x, compiled.xi).status


def test_where_the_kernel_does_not_apply_the_controller_says_why():
    """compiled=True on a model or a law the kernel does not run is a ValueError saying why;
    the default falls back to the numpy law and compiled_reason says so."""
    two_link = TwoLinkModel()
    ref = Setpoint(position=[0.1, 0.2])
    gains = joint_gains(n=2, kp=100.0, kd=20.0)
    with pytest.raises(ValueError, match="not a pinocchio"):
        ComputedTorqueController(two_link, ref, gains, compiled=True)
    ctl = ComputedTorqueController(two_link, ref, gains)
    assert "not a pinocchio" in ctl.compiled_reason
    model = ManipulatorModel.from_urdf(PANDA)
    with pytest.raises(ValueError, match="pd_gravity"):
        ComputedTorqueController(model, Setpoint(position=OFFSET), joint_gains(n=7, kp=1, kd=1),
                                 law="pd_gravity", compiled=True)
    assert ComputedTorqueController(model, Setpoint(position=OFFSET), joint_gains(n=7, kp=1, kd=1),
                                    compiled=False).compiled_reason == "numpy law: compiled=False"


def test_bad_input_is_a_clear_error_or_the_numpy_laws_answer():
    """A state of the wrong size is a ValueError naming it; a list or an integer array is taken
    as float64; a NaN gives the NaN command the numpy law gives (the controller's own checks
    report it); a reference with fewer than three rows is refused."""
    model = ManipulatorModel.from_urdf(PANDA)
    kernel, _ = kernel_for(model)
    ref = np.zeros((3, 7))
    with pytest.raises(ValueError, match="x: expected 14 values"):
        kernel.law(np.zeros(13), ref)
    with pytest.raises(ValueError, match="ref: expected 21 values"):
        kernel.law(np.zeros(14), np.zeros((2, 7)))
    with pytest.raises(ValueError, match="ref"):
        kernel.law(np.zeros(14), np.zeros((3, 6)))
    with pytest.raises(RuntimeError, match="no sinusoid"):
        kernel.cycle(0.0, np.zeros(14))
    with pytest.raises(RuntimeError, match="no flow"):
        kernel.flow_held(0.0, np.zeros(14), None, ref)
    kernel.set_flow(np.eye(14), np.zeros((14, 14)))
    with pytest.raises(ValueError, match="d: expected 14"):
        kernel.flow_held(0.0, np.zeros(14), np.zeros(3), ref)
    with pytest.raises(ValueError, match="Phi"):
        kernel.set_flow(np.eye(13), np.zeros((14, 14)))
    with pytest.raises(TypeError):
        kernel.law(np.zeros(14))
    as_list = kernel.rnea([0.0] * 7, [0] * 7, np.zeros(7, dtype=int))
    assert np.allclose(as_list, model.rigid_inverse_dynamics(np.zeros(7), np.zeros(7),
                                                             np.zeros(7)))
    strided = np.zeros(28)[::2]  # not contiguous: converted
    assert np.allclose(kernel.rnea(strided[:7], strided[7:], strided[:7]), as_list)
    compiled, numpy_law = _pair(model, Setpoint(position=OFFSET))
    x = np.concatenate([OFFSET, np.zeros(7)])
    x[3] = np.nan
    assert np.isnan(compiled.evaluate(0.0, x, compiled.xi).u).any()
    assert np.isnan(numpy_law.evaluate(0.0, x, compiled.xi).u).any()
    with pytest.raises(ValueError, match="parent"):
        type(kernel)(n=1, parent=[0], prismatic=[False], coordinate=[0], scaling=[1.0],
                     offset=[0.0], axis=[0, 0, 1.0], rotation=np.eye(3).ravel(),
                     translation=np.zeros(3), mass=[1.0], com=np.zeros(3),
                     inertia=np.eye(3).ravel(), armature=[0.0], damping=[0.0], coulomb=[0.0],
                     friction_width=0.01, gravity=[0, 0, -9.81])


def test_the_compiled_law_parameter_reaches_the_controller():
    """``compiled_law`` (default true) of a params file: the kernel, or the numpy law when
    false — the Panda demo's section, resolved as the node resolves it."""
    import yaml

    from fblin_ros.params.manipulator import COMPUTED_TORQUE_PARAMS, computed_torque_from_params
    from fblin_ros.params.spec import resolve

    doc = yaml.safe_load((CONFIG / "panda_computed_torque.yaml").read_text())
    section = doc["computed_torque"]["ros__parameters"]
    section = {**section, "urdf": str(CONFIG / "robots" / "panda_arm.urdf")}
    assert computed_torque_from_params(resolve(COMPUTED_TORQUE_PARAMS, section)
                                       ).compiled_reason == "compiled kernel"
    off = resolve(COMPUTED_TORQUE_PARAMS, {**section, "compiled_law": False})
    assert computed_torque_from_params(off).compiled_reason == "numpy law: compiled=False"
    with pytest.raises(ValueError, match="compiled_law"):
        resolve(COMPUTED_TORQUE_PARAMS, {**section, "compiled_law": "maybe"})


def test_a_compiled_controller_copies_and_pickles():
    """deepcopy and pickle of a controller running the kernel (a C object) give a controller
    that runs its own kernel with the same gains, limits, reference and hold state: the same
    commands as the original from there on."""
    import copy
    import pickle

    model = ManipulatorModel.from_urdf(PANDA)
    ref = JointSinusoid(offset=OFFSET, amplitude=0.3, frequency=0.4)
    ctl = ComputedTorqueController(model, ref, joint_gains(n=7, natural_frequency=5.0,
                                                           damping=0.8),
                                   effort_limit=np.full(7, 50.0), hold="predictive")
    x = np.concatenate([OFFSET + 0.01, np.full(7, 0.02)])
    ctl.reset(0.0, x)
    for k in range(5):
        ctl.update(k * 1e-3, x)
    twins = [copy.deepcopy(ctl), pickle.loads(pickle.dumps(ctl))]
    for twin in twins:
        assert twin.compiled_reason == "compiled kernel"
        assert twin._kernel is not ctl._kernel
    for k in range(5, 10):
        expect = ctl.update(k * 1e-3, x)
        for twin in twins:
            got = twin.update(k * 1e-3, x)
            assert np.array_equal(got.u, expect.u) and got.status == expect.status


def test_the_holds_arithmetic_is_its_numpy_twin_bit_for_bit():
    """hold_residual and hold_blend (every predictive hold's per-state arithmetic) equal the numpy
    lines of fblin_ros.laws.hold exactly: random states, angles wrapped across ±π (the
    unicycle's heading), with and without a previous correction; bad input is refused."""
    from fblin_ros.laws.compiled import hold_blend, hold_residual
    from fblin_ros.laws.hold import blend_numpy, residual_numpy

    rng = np.random.default_rng(3)
    for m, angles in ((3, (2,)), (14, ()), (6, (0, 5))):
        for _ in range(200):
            x, xp, rate, d = rng.normal(0.0, 4.0, (4, m))
            xp[list(angles)] += rng.choice([-2 * np.pi, 0.0, 2 * np.pi], len(angles))
            dt, c = rng.uniform(1e-4, 1e-2), rng.uniform(0.0, 1.0)
            for prev in (None, d):
                expect = residual_numpy(x, xp, rate, dt, c, prev, angles)
                got = hold_residual(x, xp, rate, dt, c, prev, angles)
                assert np.array_equal(got, expect), np.abs(got - expect).max()
            u0, u = rng.normal(0.0, 50.0, (2, m))
            b = rng.uniform(0.0, 1.0)
            assert np.array_equal(hold_blend(u0, u, b), blend_numpy(u0, u, b))
    with pytest.raises(ValueError, match="x_prev: expected 3"):
        hold_residual(np.zeros(3), np.zeros(2), np.zeros(3), 1e-3, 0.5, None, ())
    with pytest.raises(IndexError, match="angle index 3"):
        hold_residual(np.zeros(3), np.zeros(3), np.zeros(3), 1e-3, 0.5, None, (3,))
    with pytest.raises(TypeError):
        hold_blend(np.zeros(3), np.zeros(3))
