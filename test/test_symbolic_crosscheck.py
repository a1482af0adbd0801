"""A cross-check of the whole package: the symbolic derivation of a model file reproduces the
hand-written laws numerically at random states — two-link computed torque (7), the unicycle with
ξ = u1 as a state (45)–(46), the planar UAV with ξ = (u1, u̇1) as states (56) — and the generic
controller closes the loop exactly like ż = A z (expm(A t) z0) on every shipped model."""
from __future__ import annotations

from dataclasses import asdict
from pathlib import Path

import numpy as np
import pytest

from fblin_ros.laws.computed_torque import ComputedTorqueController, computed_torque, joint_gains
from fblin_ros.laws.planar_uav import planar_uav_dfl, planar_uav_dfl_scalar, planar_uav_gains
from fblin_ros.laws.symbolic_law import SymbolicController, output_gains
from fblin_ros.laws.unicycle import UnicycleGains, unicycle_dfl
from fblin_ros.plants.planar_uav import PlanarUAVParams
from fblin_ros.plants.two_link import TwoLinkModel, TwoLinkParams
from fblin_ros.references.joint import JointSinusoid
from fblin_ros.sim import linear_error_prediction, simulate
from fblin_ros.symbolic import derive, load_model
from fblin_ros.symbolic.plant import ModelPlant

REPO = Path(__file__).resolve().parents[1]
MODELS = REPO / "config" / "models"
RNG_SEED = 11


def output_major(z: np.ndarray, p: int, gamma: int) -> np.ndarray:
    """``(e_1, …, e_p, ė_1, …)`` (derivative-major, ChainGains) -> output-major (Φ's z order)."""
    return np.asarray(z).reshape(gamma, p).T.ravel()


# --------------------------------------------------------------------------------------------
# two-link computed torque
# --------------------------------------------------------------------------------------------
@pytest.fixture(scope="module")
def two_link():
    params = TwoLinkParams()
    values = {k: v for k, v in asdict(params).items()}
    model = load_model(MODELS / "two_link.yaml").with_parameters(values)
    d = derive(model)
    return TwoLinkModel(params), d, d.compile()


def test_two_link_law_is_computed_torque(two_link):
    hand, d, c = two_link
    assert d.gamma == (2, 2)
    rng = np.random.default_rng(RNG_SEED)
    for _ in range(50):
        q = rng.uniform(-np.pi, np.pi, 2)
        dq = rng.uniform(-3, 3, 2)
        v = rng.uniform(-10, 10, 2)
        u_sym = np.array(c.law.fn([*q, *dq], v.tolist()))
        u_hand = hand.inverse_dynamics(q, dq, v)                 # M v + h + φ, (7)
        assert np.allclose(u_sym, u_hand, rtol=1e-11, atol=1e-10)
        # and the decoupling matrix is M⁻¹
        dec = np.array(c.decoupling.fn([*q, *dq]))
        assert np.allclose(dec[:4].reshape(2, 2), np.linalg.inv(hand.mass_matrix(q)), rtol=1e-11)


def test_two_link_symbolic_controller_equals_computed_torque_controller(two_link):
    hand, d, c = two_link
    ref = JointSinusoid(offset=[0.2, -0.3], amplitude=[0.5, 0.4], frequency=[0.3, 0.5])
    gains = joint_gains(n=2, kp=[25.0, 16.0], kd=[10.0, 8.0])
    ct = ComputedTorqueController(hand, ref, gains)
    sym = SymbolicController(d, ref, output_gains((2, 2), k=gains.k.tolist()), compiled=c)
    rng = np.random.default_rng(RNG_SEED + 1)
    for t in rng.uniform(0, 10, 30):
        x = np.concatenate([rng.uniform(-np.pi, np.pi, 2), rng.uniform(-3, 3, 2)])
        a = ct.evaluate(t, x, np.zeros(0))
        b = sym.evaluate(t, x, np.zeros(0))
        assert np.allclose(a.u, b.u, rtol=1e-11, atol=1e-9)
        assert np.allclose(output_major(a.error, 2, 2), b.error, atol=1e-12)
        u_fn, _ = computed_torque(hand, x[:2], x[2:], ref.derivatives(t), gains)
        assert np.allclose(u_fn, b.u, rtol=1e-11, atol=1e-9)
    A = sym.closed_loop_matrix
    P = np.eye(4)[[0, 2, 1, 3]]                                  # output-major <- derivative-major
    assert np.allclose(A, P @ ct.closed_loop_matrix @ P.T)


# --------------------------------------------------------------------------------------------
# unicycle, ξ = u1
# --------------------------------------------------------------------------------------------
def test_unicycle_with_xi_as_state_is_the_hand_written_dfl():
    d = derive(load_model(MODELS / "unicycle_compensator.yaml"))
    c = d.compile()
    gains = UnicycleGains.from_poles([[-1.0, -2.0], [-1.5, -2.5]])
    kp, kd = np.diag(gains.kp), np.diag(gains.kd)
    rng = np.random.default_rng(RNG_SEED + 2)
    for _ in range(50):
        x = rng.uniform(-2, 2, 3)
        xi = rng.choice([-1, 1]) * rng.uniform(0.2, 2.0)
        ref = rng.uniform(-1, 1, (3, 2))
        (u1, u2), xi_dot = unicycle_dfl(x, xi, ref, gains)
        xs = [*x, xi]
        z = np.array(c.outputs.fn(xs)).reshape(2, 2)             # (y_i, ẏ_i) per output
        e, de = z[:, 0] - ref[0], z[:, 1] - ref[1]
        v = ref[2] - kp * e - kd * de                            # (47)
        xi_dot_sym, u2_sym = c.law.fn(xs, v.tolist())            # inputs (a = ξ̇, u2)
        assert u1 == xi
        assert xi_dot_sym == pytest.approx(xi_dot, rel=1e-12, abs=1e-12)      # (45)
        assert u2_sym == pytest.approx(u2, rel=1e-12, abs=1e-12)              # (46)


def test_unicycle_by_automatic_extension_matches_the_hand_written_dfl():
    """The singular model + `dynamic_extension: auto`, run through SymbolicController."""
    d = derive(load_model(MODELS / "unicycle_singular.yaml"))
    assert dict(d.extension) == {"u1": 1}
    ref = JointSinusoid(offset=[0.0, 0.0], amplitude=[1.0, 1.0], frequency=[0.05, 0.05],
                        phase=[np.pi / 2, 0.0], order=2)
    gains = UnicycleGains.from_poles([-1.5, -1.5])
    k = np.column_stack([np.diag(gains.kp), np.diag(gains.kd)])
    ctl = SymbolicController(d, ref, output_gains((2, 2), k=k.tolist()))
    rng = np.random.default_rng(RNG_SEED + 3)
    for t in rng.uniform(0, 20, 30):
        x = rng.uniform(-2, 2, 3)
        xi = np.array([rng.uniform(0.2, 2.0)])
        ev = ctl.evaluate(t, x, xi)
        u, xi_dot = unicycle_dfl(x, xi[0], ref.derivatives(t), gains)
        assert np.allclose(ev.u, u, rtol=1e-12, atol=1e-12)
        assert np.allclose(ev.xi_dot, [xi_dot], rtol=1e-12, atol=1e-12)


# --------------------------------------------------------------------------------------------
# planar UAV, ξ = (u1, u̇1)
# --------------------------------------------------------------------------------------------
def _uav_model(name: str, params: PlanarUAVParams):
    return load_model(MODELS / name).with_parameters({"m": params.m, "J": params.J,
                                                       "g0": params.g})


def test_planar_uav_with_xi_as_states_is_56():
    params = PlanarUAVParams(m=1.3, J=0.02)
    d = derive(_uav_model("planar_uav_compensator.yaml", params))
    assert d.gamma == (4, 4)
    c = d.compile()
    gains = planar_uav_gains(poles=[-1.0, -1.5, -2.0, -2.5])
    rng = np.random.default_rng(RNG_SEED + 4)
    for _ in range(50):
        x = np.concatenate([rng.uniform(-2, 2, 2), rng.uniform(-0.8, 0.8, 1),
                            rng.uniform(-1, 1, 3)])
        xi = np.array([rng.uniform(2.0, 25.0), rng.uniform(-5, 5)])
        yd = rng.uniform(-1, 1, (5, 2))
        u, xi_dot, z = planar_uav_dfl(x, xi, yd, gains, params)
        scalar = planar_uav_dfl_scalar(x.tolist(), xi.tolist(), yd.ravel().tolist(),
                                       gains.k.ravel().tolist(), params.m, params.J, params.g,
                                       thrust_min=0.1)
        xs = [*x, *xi]
        y = np.array(c.outputs.fn(xs)).reshape(2, 4).T          # row k = y^(k)
        e = y - yd[:4]
        assert np.allclose(e.ravel(), z, atol=1e-12)             # (48), (51)
        v = yd[4] - gains.feedback(e)                            # (57)
        a_sym, u2_sym = c.law.fn(xs, v.tolist())                 # inputs (ü1, u2)
        assert a_sym == pytest.approx(xi_dot[1], rel=1e-11, abs=1e-9)          # (56)
        assert u2_sym == pytest.approx(u[1], rel=1e-11, abs=1e-9)
        assert u2_sym == pytest.approx(scalar[1], rel=1e-11, abs=1e-9)
        assert a_sym == pytest.approx(scalar[3], rel=1e-11, abs=1e-9)


def test_planar_uav_by_extension_controller_matches_56():
    params = PlanarUAVParams()
    d = derive(_uav_model("planar_uav.yaml", params))
    ref = JointSinusoid(offset=[0.0, 1.0], amplitude=[0.5, 0.3], frequency=[0.1, 0.2], order=4)
    gains = planar_uav_gains()
    ctl = SymbolicController(d, ref, output_gains((4, 4), k=gains.k.tolist()))
    rng = np.random.default_rng(RNG_SEED + 5)
    for t in rng.uniform(0, 10, 30):
        x = np.concatenate([rng.uniform(-2, 2, 2), rng.uniform(-0.8, 0.8, 1),
                            rng.uniform(-1, 1, 3)])
        xi = np.array([rng.uniform(2.0, 25.0), rng.uniform(-5, 5)])
        ev = ctl.evaluate(t, x, xi)
        u, xi_dot, z = planar_uav_dfl(x, xi, ref.derivatives(t), gains, params)
        assert np.allclose(ev.u, u, rtol=1e-11, atol=1e-9)
        assert np.allclose(ev.xi_dot, xi_dot, rtol=1e-11, atol=1e-9)
        assert np.allclose(ev.error, output_major(z, 2, 4), atol=1e-12)


# --------------------------------------------------------------------------------------------
# closed loops of the generic controller: ż = A z
# --------------------------------------------------------------------------------------------
CLOSED_LOOPS = {
    # model: (x0, xi0, reference)
    "example3": ([0.3, -0.2], None, dict(offset=[0.0], amplitude=[0.5], frequency=[0.2])),
    "example4": ([0.1, 0.2, -0.1], None, dict(offset=[0.0], amplitude=[0.3], frequency=[0.2])),
    "mimo": ([0.3, -0.2, 0.1, 0.4], None,
             dict(offset=[0.0, 0.2], amplitude=[0.5, 0.3], frequency=[0.2, 0.1])),
    "unicycle_singular": ([0.1, -0.1, 0.2], [0.8],
                          dict(offset=[0.0, 0.0], amplitude=[1.0, 1.0], frequency=[0.05, 0.05],
                               phase=[np.pi / 2, 0.0])),
    "planar_uav": ([0.1, -0.1, 0.0, 0.0, 0.0, 0.0], [9.81, 0.0],
                   dict(offset=[0.0, 0.0], amplitude=[0.5, 0.3], frequency=[0.1, 0.1])),
    "two_link": ([0.3, -0.4, 0.0, 0.5], None,
                 dict(offset=[0.2, -0.3], amplitude=[0.5, 0.4], frequency=[0.3, 0.5])),
}


@pytest.mark.parametrize("name", sorted(CLOSED_LOOPS))
def test_generic_controller_closed_loop_is_expm_At_z0(name):
    x0, xi0, spec = CLOSED_LOOPS[name]
    model = load_model(MODELS / f"{name}.yaml")
    d = derive(model)
    ref = JointSinusoid(order=max(d.gamma), **spec)
    ctl = SymbolicController(d, ref, xi0=xi0)
    run = simulate(plant=ModelPlant(model), controller=ctl, x0=np.array(x0), t_final=4.0, dt=1e-3)
    assert run.ok, run.message
    pred = linear_error_prediction(ctl.closed_loop_matrix, run.error[0], run.t)
    scale = max(1.0, np.abs(run.error[0]).max())
    assert np.abs(run.error - pred).max() < 1e-8 * scale
    assert np.abs(run.error[0]).max() > 1e-2          # it started off the reference
    assert not any(f["singular"] for f in run.flags)


def test_generic_controller_stops_at_the_singularity_instead_of_dividing_by_zero():
    d = derive(load_model(MODELS / "unicycle_singular.yaml"))
    ref = JointSinusoid(offset=[0.0, 0.0], amplitude=[1.0, 1.0], frequency=[0.05, 0.05], order=2)
    ctl = SymbolicController(d, ref, xi0=[0.0])          # ξ0 = 0: exactly singular
    ev = ctl.evaluate(0.0, np.zeros(3), np.zeros(1))
    assert ev.status["singular"] and np.isnan(ev.u[1])
    run = simulate(plant=ModelPlant(d.original), controller=ctl, x0=np.zeros(3), t_final=0.1)
    assert run.status.name == "NAN_VALUE"


def test_safe_command_is_zero_or_the_equilibrium_input_and_references_are_validated():
    """``safe_command``: zero, or the ``u*`` holding ``x*`` (``f(x*) + g(x*) u* = 0``);
    ``set_reference`` refuses a reference the law cannot use and keeps the current one."""
    model = load_model(MODELS / "example3.yaml")
    d = derive(model)
    ref = JointSinusoid(offset=[0.0], amplitude=[0.5], frequency=[0.2], order=2)
    ctl = SymbolicController(d, ref)
    np.testing.assert_array_equal(ctl.safe_command("zero"), np.zeros(model.m))
    u_star = ctl.safe_command("equilibrium")
    plant = ModelPlant(model)
    np.testing.assert_allclose(plant.dynamics(0.0, np.array(model.equilibrium), u_star), 0.0,
                               atol=1e-12)
    with pytest.raises(ValueError, match="safe mode"):
        ctl.safe_command("hover")
    for bad in (JointSinusoid([0.0, 0.0], [0.1, 0.1], [0.2, 0.2], order=2),   # 2 outputs
                JointSinusoid([0.0], [0.1], [0.2], order=1)):                  # no ÿ_d
        with pytest.raises(ValueError, match="reference"):
            ctl.set_reference(bad)
        assert ctl.reference is ref


def test_default_compensator_starts_on_the_reference_feedforward():
    """Without xi0, ξ(t0) puts the output derivatives on the reference: the unicycle's speed is
    ẏ_d projected on the heading (never the singular 0), the UAV's thrust hovers, u1 = m (g + z̈_d)."""
    d = derive(load_model(MODELS / "unicycle_singular.yaml"))
    ref = JointSinusoid(offset=[0.0, 0.0], amplitude=[1.0, 1.0], frequency=[0.05, 0.05],
                        phase=[np.pi / 2, 0.0], order=2)
    ctl = SymbolicController(d, ref)
    x0 = np.array([1.1, 0.1, 1.6])
    yd = ref.derivatives(0.0)[1]
    assert ctl.initial_compensator(0.0, x0) == pytest.approx(
        [yd[0] * np.cos(1.6) + yd[1] * np.sin(1.6)], rel=1e-6)
    run = simulate(plant=ModelPlant(d.original), controller=ctl, x0=x0, t_final=2.0, dt=1e-3)
    assert run.ok
    pred = linear_error_prediction(ctl.closed_loop_matrix, run.error[0], run.t)
    assert np.abs(run.error - pred).max() < 1e-9

    p = PlanarUAVParams()
    d = derive(_uav_model("planar_uav.yaml", p))
    ref = JointSinusoid(offset=[0.0, 1.0], amplitude=[0.5, 0.3], frequency=[0.1, 0.1], order=4)
    ctl = SymbolicController(d, ref)
    xi0 = ctl.initial_compensator(0.0, np.array([0.0, 1.0, 0.0, 0.0, 0.0, 0.0]))
    zdd = ref.derivatives(0.0)[2, 1]
    assert xi0[0] == pytest.approx(p.m * (p.g + zdd), rel=1e-6)


def test_generic_controller_rejects_bad_configuration():
    d = derive(load_model(MODELS / "mimo.yaml"))
    ref2 = JointSinusoid(offset=[0.0, 0.0], amplitude=[1.0, 1.0], frequency=[0.1, 0.1], order=2)
    ref1 = JointSinusoid(offset=[0.0], amplitude=[1.0], frequency=[0.1], order=2)
    low = JointSinusoid(offset=[0.0, 0.0], amplitude=[1.0, 1.0], frequency=[0.1, 0.1], order=1)
    with pytest.raises(ValueError, match="dimension 1"):
        SymbolicController(d, ref1)
    with pytest.raises(ValueError, match="order 2"):
        SymbolicController(d, low)
    from fblin_ros.laws.gains import GainError
    with pytest.raises(GainError, match="one list per output"):
        output_gains((2, 1), poles=[-1.0, -2.0])
    with pytest.raises(GainError, match="not Hurwitz"):
        output_gains((2, 1), k=[[1.0, -1.0], [2.0]])
    with pytest.raises(GainError, match="needs 1 values"):
        output_gains((2, 1), k=[[1.0, 1.0], [2.0, 3.0]])
    with pytest.raises(ValueError, match="xi0"):
        SymbolicController(d, ref2, xi0=[1.0])
    ok = SymbolicController(d, ref2, output_gains((2, 1), poles=[[-1.0, -2.0], [-3.0]]),
                            u_max=[0.5, 0.5], u_min=[-0.5, -0.5])
    assert np.allclose(np.sort(np.linalg.eigvals(ok.closed_loop_matrix).real), [-3, -2, -1])
    ev = ok.evaluate(0.0, np.array([2.0, 0.0, 0.0, 0.0]), np.zeros(0))
    assert ev.status["saturated"] and np.all(np.abs(ev.u) <= 0.5)


# --------------------------------------------------------------------------------------------
# zero dynamics: the symbolic normal form against the package's PFL analysis (Theorem 1)
# --------------------------------------------------------------------------------------------
def _pendubot_model():
    """Example 1 with u2 = 0 (joint 2 passive), output q1, η = (q2, p2 = m12 q̇1 + m22 q̇2)."""
    import yaml

    from fblin_ros.symbolic import model_from_dict

    d = yaml.safe_load((MODELS / "two_link.yaml").read_text())
    d.update(name="pendubot", inputs=["u1"], g=d["g"]["u1"], h=["q1"], outputs=["q1"],
             equilibrium=[0.0, -np.pi / 2, 0.0, 0.0], eta=["q2", "m12*dq1 + m22*dq2"])
    return model_from_dict(d)


def test_symbolic_zero_dynamics_equal_the_pfl_analysis():
    """Collocated PFL of the acrobot (upright) and the pendubot (hanging): the eigenvalues of the
    symbolic zero dynamics' linearization (η = passive angle and momentum, as given in the model
    and as found by the candidate search) equal those of laws.zero_dynamics (η = passive angle
    and rate: the same spectrum in other coordinates)."""
    import dataclasses

    from fblin_ros.laws.partial import JointSplit
    from fblin_ros.laws.zero_dynamics import Verdict, analyze

    hand = TwoLinkModel(TwoLinkParams())
    gains = joint_gains(n=1, kp=4.0, kd=4.0)
    cases = (
        (load_model(MODELS / "acrobot.yaml"), "joint1", [np.pi / 2 - 0.07, 0.0],
         "non-minimum phase", Verdict.UNSTABLE),
        (_pendubot_model(), "joint2", [-1.5, 0.0], "inconclusive", Verdict.STABLE),
    )
    for model, passive, guess, verdict, pfl_verdict in cases:
        split = JointSplit.from_names(hand.joint_names, passive=[passive])
        _, a = analyze(hand, split, "collocated", gains, [0.0], np.array(guess))
        assert a.verdict is pfl_verdict
        for given in (True, False):
            m = model if given else dataclasses.replace(model, eta=None)
            d = derive(m.with_parameters(asdict(TwoLinkParams())))
            nf = d.normal_form
            assert nf.eta_source == "given" if given else "momenta" in nf.eta_source
            assert d.gamma == (2,) and nf.rank_at_point == 4
            assert np.allclose(a.eta0[0], d.model.equilibrium[hand.joint_names.index(passive)])
            assert np.allclose(np.sort_complex(nf.eigenvalues), np.sort_complex(a.eigenvalues),
                               atol=1e-6)
            assert nf.verdict.startswith(verdict)


@pytest.mark.parametrize("theta0, verdict, pfl", [(0.0, "non-minimum phase", "UNSTABLE"),
                                                  (np.pi, "inconclusive", "STABLE")],
                         ids=["upright", "hanging"])
def test_cart_pole_symbolic_zero_dynamics_equal_the_pfl_analysis(theta0, verdict, pfl):
    """Example 2 (errata 1), collocated output x: the momentum η found by the search gives the
    zero dynamics (the pendulum with the cart held) of laws.zero_dynamics on the closed form."""
    import dataclasses

    from fblin_ros.laws.partial import JointSplit
    from fblin_ros.laws.zero_dynamics import Verdict, analyze
    from fblin_ros.plants.cart_pole import CartPoleModel, CartPoleParams

    p = CartPoleParams()
    model = load_model(MODELS / "cart_pole.yaml").with_parameters(
        {"m_c": p.m_c, "m_p": p.m_p, "l": p.l, "g": p.g})
    d = derive(dataclasses.replace(model, equilibrium=(0.0, theta0, 0.0, 0.0)))
    nf = d.normal_form
    assert d.gamma == (2,) and "momenta" in nf.eta_source and nf.inverse is not None
    hand = CartPoleModel(p)
    split = JointSplit.from_names(hand.joint_names, passive=["pole"])
    _, a = analyze(hand, split, "collocated", joint_gains(n=1, kp=4.0, kd=4.0), [0.0],
                   np.array([theta0 + 0.1, 0.0]))
    assert a.eta0[0] == pytest.approx(theta0, abs=1e-9) and a.verdict is Verdict[pfl]
    assert np.allclose(np.sort_complex(nf.eigenvalues), np.sort_complex(a.eigenvalues),
                       atol=1e-6)
    assert np.allclose(np.abs(nf.eigenvalues), np.sqrt(p.g / p.l))
    assert nf.verdict.startswith(verdict)
