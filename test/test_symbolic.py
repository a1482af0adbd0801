"""The symbolic derivation (lecture section 3): Examples 3 and 4, MIMO, non-minimum phase, dynamic
extension, generated code against the symbolic expressions."""
from __future__ import annotations

import math
import random
from pathlib import Path

import numpy as np
import pytest
import sympy

from fblin_ros.symbolic import (Model, ModelError, SingularDecoupling, derive, extend_model,
                                find_dynamic_extension, lie_derivative, load_model,
                                model_from_dict)

MODELS = Path(__file__).resolve().parents[1] / "config" / "models"
#: the quadrotor's derivation takes a minute or more of sympy: test_quadrotor_symbolic.py derives
#: it once (through `fblin derive`) and checks it against the hand-written law
ALL_MODELS = sorted(p.stem for p in MODELS.glob("*.yaml") if p.stem != "quadrotor")


@pytest.fixture(scope="module")
def derived():
    cache = {}

    def get(name):
        if name not in cache:
            cache[name] = derive(load_model(MODELS / f"{name}.yaml"))
        return cache[name]
    return get


def sym(model: Model, name: str) -> sympy.Symbol:
    return {s.name: s for s in (*model.states, *model.inputs, *model.parameters)}[name]


def random_states(model: Model, n: int = 20, seed: int = 3, spread: float = 1.0):
    rng = np.random.default_rng(seed)
    return [np.asarray(model.equilibrium) + rng.uniform(-spread, spread, model.n) for _ in range(n)]


def numeric(expr, model: Model, x, extra=None) -> float:
    subs = {k: sympy.Float(v) for k, v in model.parameters.items()}
    subs.update({s: sympy.Float(float(v)) for s, v in zip(model.states, x)})
    subs.update({k: sympy.Float(v) for k, v in (extra or {}).items()})
    return complex(sympy.sympify(expr).xreplace(subs).evalf(30)).real


# --------------------------------------------------------------------------------------------
# Lie derivatives
# --------------------------------------------------------------------------------------------
def test_lie_derivative_is_gradient_times_field():
    x1, x2 = sympy.symbols("x1 x2", real=True)
    h = x1**2 * sympy.sin(x2)
    f = sympy.Matrix([x2, -x1])
    assert sympy.simplify(lie_derivative(h, f, (x1, x2))
                          - (2 * x1 * sympy.sin(x2) * x2 - x1**3 * sympy.cos(x2))) == 0


# --------------------------------------------------------------------------------------------
# Example 3
# --------------------------------------------------------------------------------------------
def test_example3_relative_degree_and_law(derived):
    d = derived("example3")
    m = d.model
    x1, x2 = m.states
    w, mu = sym(m, "w"), sym(m, "mu")
    (out,) = d.outputs
    assert d.gamma == (2,)
    assert out.lglf[0][0] == 0 and sympy.simplify(out.lglf[1][0] - 1) == 0   # L_g h = 0, L_g L_f h = 1
    assert sympy.simplify(out.lf[1] - x2) == 0                                 # L_f h = x2
    assert sympy.simplify(out.lf[2] - (2 * w * (1 - mu * x1**2) * x2 - w**2 * x1)) == 0
    v = d.v[0]
    expected = -2 * w * (1 - mu * x1**2) * x2 + w**2 * x1 + v                  # errata 4
    assert sympy.simplify(d.law[0] - expected) == 0
    assert d.strict_at_point and not d.warnings
    assert d.normal_form.verdict.startswith("minimum phase")                    # ρ = n: no η


def test_example4_normal_form_zero_dynamics_minimum_phase(derived):
    d = derived("example4")
    m = d.model
    x1, x2, x3 = m.states
    assert d.gamma == (2,)
    (out,) = d.outputs
    assert sympy.simplify(out.lf[1] - (x3 - x2**3)) == 0
    assert sympy.simplify(out.lglf[1][0] - (1 + 3 * x2**2)) == 0
    assert sympy.simplify(out.lf[2] - (x1**2 - x3 + 3 * x2**3)) == 0
    nf = d.normal_form
    (eta,) = nf.eta
    # η = x2 + x3 or an equivalent: L_g η = 0 and full-rank ∂Φ
    assert sympy.simplify(lie_derivative(eta, m.g[:, 0], m.states)) == 0
    assert sympy.simplify(eta - (x2 + x3)) == 0
    assert nf.rank_generic == 3 and nf.rank_at_point == 3
    # internal dynamics z1² − η, zero dynamics η̇ = −η
    z1 = nf.z_symbols[0]
    e = nf.eta_symbols[0]
    assert sympy.simplify(nf.internal[0] - (z1**2 - e)) == 0
    assert sympy.simplify(nf.zero_dynamics[0] + e) == 0
    assert np.allclose(nf.eigenvalues, [-1.0])
    assert nf.verdict == "minimum phase" and nf.minimum_phase is True


def test_example4_given_eta_is_checked_not_trusted():
    m = load_model(MODELS / "example4.yaml")
    x1, x2, x3 = m.states
    good = derive(m, eta=[x2 + x3])
    assert good.normal_form.eta_source == "given" and good.normal_form.verdict == "minimum phase"
    bad = derive(m, eta=[x2])                                     # L_g x2 = −1 ≠ 0
    assert bad.normal_form.eta is None
    assert "L_g η1 ≢ 0" in bad.normal_form.problem
    assert bad.normal_form.verdict.startswith("not computed")
    dependent = derive(m, eta=[x1])                               # L_g x1 = 0 but ∂Φ singular
    assert dependent.normal_form.eta is None
    assert "rank" in dependent.normal_form.problem


def test_zero_dynamics_linearization_matches_symbolic_zero_dynamics(derived):
    """Two computations of ∂w/∂η at η*: the chain rule at x* and the Jacobian of w(z*, η)."""
    for name in ("example4", "mimo", "nonminimum_phase"):
        d = derived(name)
        nf = d.normal_form
        J = sympy.Matrix(nf.zero_dynamics).jacobian(sympy.Matrix(nf.eta_symbols))
        eta_star = [numeric(e, d.model, d.model.equilibrium) for e in nf.eta]
        subs = {s: sympy.Float(v) for s, v in zip(nf.eta_symbols, eta_star)}
        subs.update({k: sympy.Float(v) for k, v in d.model.parameters.items()})
        J_num = np.array(J.xreplace(subs).evalf(), dtype=float)
        assert np.allclose(J_num, nf.linearization, atol=1e-12), name


# --------------------------------------------------------------------------------------------
# MIMO, non-minimum phase
# --------------------------------------------------------------------------------------------
def test_mimo_vector_relative_degree_nonsingular_G(derived):
    d = derived("mimo")
    m = d.model
    x1, x2 = m.states[:2]
    assert d.gamma == (2, 1) and d.rho == 3
    assert sympy.simplify(d.det_G - (2 + sympy.sin(x1))) == 0
    assert "nowhere" in d.singular_where
    assert d.strict_at_point and abs(np.linalg.det(d.G_at_point)) > 1.0
    assert sympy.simplify(d.G - sympy.Matrix([[1, 0], [x2, 2 + sympy.sin(x1)]])) == sympy.zeros(2)
    assert d.normal_form.verdict == "minimum phase"
    assert np.allclose(d.normal_form.eigenvalues, [-2.0])                    # η̇ = −a η, a = 2


def test_law_gives_y_gamma_equal_v_at_random_states(derived):
    """L_f^γ h + G u(x, v) = v for the generated law, at random states and random v."""
    rng = np.random.default_rng(0)
    for name in ALL_MODELS:
        d = derived(name)
        c = d.compile()
        m = d.model
        for x in random_states(m, 8):
            if abs(c.det_G.fn(x.tolist())[0]) < 1e-3:
                continue
            v = rng.normal(size=m.p)
            u = np.array(c.law.fn(x.tolist(), v.tolist()))
            dec = np.array(c.decoupling.fn(x.tolist()))
            G = dec[: m.p * m.p].reshape(m.p, m.p)
            b = dec[m.p * m.p:]
            assert np.allclose(b + G @ u, v, atol=1e-9 * (1 + np.abs(v).max())), name


def test_nonminimum_phase_is_flagged(derived):
    d = derived("nonminimum_phase")
    nf = d.normal_form
    assert d.gamma == (2,)
    assert nf.verdict == "non-minimum phase" and nf.minimum_phase is False
    assert np.allclose(nf.eigenvalues, [1.0])
    assert sympy.simplify(nf.zero_dynamics[0] - nf.eta_symbols[0]) == 0       # η̇ = η


def test_marginal_zero_dynamics_is_inconclusive():
    m = model_from_dict({"states": ["x1", "x2", "x3"], "inputs": ["u"],
                         "f": ["x2", "x3", "-x3**3"], "g": [0, 1, 0], "h": ["x1"]})
    nf = derive(m).normal_form
    assert nf.verdict.startswith("inconclusive")
    assert nf.minimum_phase is None


def test_relative_degree_not_defined_at_the_point():
    """Definition 1: L_g h = x1 vanishes at x* = 0 although γ = 1 generically."""
    m = model_from_dict({"states": ["x1"], "inputs": ["u"], "f": ["-x1"], "g": ["x1"],
                         "h": ["x1"]})
    d = derive(m)
    assert d.gamma == (1,)
    assert not d.outputs[0].strict_at_point and not d.strict_at_point
    assert any("not defined at x*" in w for w in d.warnings)


# --------------------------------------------------------------------------------------------
# Dynamic extension
# --------------------------------------------------------------------------------------------
def test_singular_G_offers_dynamic_extension():
    m = load_model(MODELS / "unicycle_singular.yaml")
    plain = Model(**{**{k: getattr(m, k) for k in m.__dataclass_fields__},
                     "dynamic_extension": None})
    with pytest.raises(SingularDecoupling) as err:
        derive(plain)
    msg = str(err.value)
    assert "singular everywhere" in msg and "one integrator on u1" in msg
    assert err.value.gamma == (1, 1)
    assert find_dynamic_extension(plain) == {"u1": 1}


def test_unicycle_extension_reproduces_45_46(derived):
    d = derived("unicycle_singular")
    assert dict(d.extension) == {"u1": 1} and d.original_gamma == (1, 1)
    assert d.gamma == (2, 2)
    m = d.model
    x3, xi = m.states[2], m.states[3]
    v1, v2 = d.v
    assert sympy.simplify(d.det_G - xi) == 0 and "u1 = 0" in d.singular_where
    assert sympy.simplify(d.law[0] - (v1 * sympy.cos(x3) + v2 * sympy.sin(x3))) == 0          # (45)
    assert sympy.simplify(d.law[1] - (v2 * sympy.cos(x3) - v1 * sympy.sin(x3)) / xi) == 0     # (46)


def test_planar_uav_extension_reproduces_56(derived):
    d = derived("planar_uav")
    assert dict(d.extension) == {"u1": 2} and d.original_gamma == (2, 2) and d.gamma == (4, 4)
    m = d.model
    x3, x6 = m.states[2], m.states[5]
    xi1, xi2 = m.states[6], m.states[7]
    mass, J = sym(m, "m"), sym(m, "J")
    v = sympy.Matrix(d.v)
    R = sympy.Matrix([[sympy.cos(x3), -sympy.sin(x3)], [sympy.sin(x3), sympy.cos(x3)]])
    rhs = mass * R.T * v - sympy.Matrix([-2 * xi2 * x6, -xi1 * x6**2])
    u2, u1_ddot = -J / xi1 * rhs[0], rhs[1]                                                  # (56)
    assert [i.name for i in m.inputs] == ["u1ddot", "u2"]
    assert sympy.simplify(d.law[0] - u1_ddot) == 0
    assert sympy.simplify(d.law[1] - u2) == 0
    assert d.strict_at_point   # hover: ξ1* = m g


def test_automatic_extension_of_the_planar_uav_needs_two_integrators():
    m = load_model(MODELS / "planar_uav.yaml")
    assert find_dynamic_extension(m) == {"u1": 2}
    ext = extend_model(m, {"u1": 2})
    assert ext.state_names[-2:] == ("u1", "u1dot")
    assert ext.equilibrium[-2:] == pytest.approx((9.81, 0.0))


# --------------------------------------------------------------------------------------------
# Generated code against the symbolic expressions
# --------------------------------------------------------------------------------------------
@pytest.mark.parametrize("name", ALL_MODELS)
def test_generated_code_agrees_with_symbolic(name, derived):
    d = derived(name)
    c = d.compile()
    m = d.model
    rng = random.Random(1)
    nf = d.normal_form
    for x in random_states(m, 5):
        xs = x.tolist()
        v = [rng.uniform(-1, 1) for _ in d.v]
        if abs(numeric(d.det_G, m, x)) < 1e-6:
            continue
        law = c.law.fn(xs, v)
        vsub = dict(zip(d.v, v))
        for got, e in zip(law, d.law):
            assert got == pytest.approx(numeric(e, m, x, vsub), rel=1e-10, abs=1e-10)
        for got, e in zip(c.outputs.fn(xs), nf.z):
            assert got == pytest.approx(numeric(e, m, x), rel=1e-10, abs=1e-10)
        assert c.det_G.fn(xs)[0] == pytest.approx(numeric(d.det_G, m, x), rel=1e-10, abs=1e-12)
        u = [rng.uniform(-1, 1) for _ in m.inputs]
        usub = dict(zip(m.inputs, u))
        for got, e in zip(c.dynamics.fn(xs, u), m.vector_field()):
            assert got == pytest.approx(numeric(e, m, x, usub), rel=1e-10, abs=1e-10)
        if c.phi is not None:
            phi = c.phi.fn(xs)
            for got, e in zip(phi, nf.phi):
                assert got == pytest.approx(numeric(e, m, x), rel=1e-10, abs=1e-10)
            if c.phi_inverse is not None:
                assert np.allclose(c.phi_inverse.fn(list(phi)), xs, atol=1e-10)


def test_phi_inverse_found_where_elimination_works(derived):
    assert derived("mimo").normal_form.inverse is not None
    assert derived("nonminimum_phase").normal_form.inverse is not None
    # Example 4's inverse needs the real root of a cubic (test_symbolic_eta checks it)
    d = derived("example4")
    assert d.normal_form.inverse is not None and d.normal_form.zero_dynamics is not None


def test_generated_law_is_plain_python_floats(derived):
    c = derived("example3").compile()
    out = c.law.fn([0.1, 0.2], [0.3])
    assert type(out) is tuple and type(out[0]) is float
    assert "math" not in c.law.source or "import" not in c.law.source
    assert math.isfinite(out[0])


def test_model_from_sympy_objects_equals_the_model_file(derived):
    """The library takes sympy objects as well as model files: Example 3 both ways."""
    x1, x2, u, w, mu = sympy.symbols("x1 x2 u w mu", real=True)
    m = Model(states=(x1, x2), inputs=(u,),
              f=[x2, 2 * w * (1 - mu * x1**2) * x2 - w**2 * x1], g=[0, 1], h=[x1],
              parameters={w: 1.0, mu: 0.5}, name="example3-sympy")
    d = derive(m)
    file_law = derived("example3").law[0]
    assert d.gamma == (2,)
    assert sympy.simplify(d.law[0] - file_law) == 0
    c = d.compile()
    assert c.law.fn([0.3, -0.2], [0.1]) == pytest.approx(
        derived("example3").compile().law.fn([0.3, -0.2], [0.1]), rel=1e-14)
    with pytest.raises(ModelError, match="f has 1 entries but there are 2 states"):
        Model(states=(x1, x2), inputs=(u,), f=[x2], g=[0, 1], h=[x1])
    with pytest.raises(ModelError, match="must be control-affine"):
        Model(states=(x1, x2), inputs=(u,), f=[x2 * u, x1], g=[0, 1], h=[x1])
