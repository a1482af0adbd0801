"""Internal coordinates by a method (3.3): the functions annihilated by the input distribution,
found by straightening it out (characteristics), Frobenius' condition when they cannot exist,
``Φ⁻¹`` by elimination with polynomial roots — each checked against an independent computation
(exact sympy simplification, or a closed-loop simulation on the zero-dynamics manifold)."""
from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest
import sympy

from fblin_ros.laws.symbolic_law import SymbolicController
from fblin_ros.references.joint import Setpoint
from fblin_ros.sim import simulate
from fblin_ros.symbolic import derive, lie_derivative, load_model
from fblin_ros.symbolic.derive import ZeroTester, _complete, _eta_candidates, _lg_zero, canon
from fblin_ros.symbolic.frobenius import annihilators, check_involutive, lie_bracket
from fblin_ros.symbolic.plant import ModelPlant

MODELS = Path(__file__).resolve().parents[1] / "config" / "models"


@pytest.fixture(scope="module")
def derived():
    cache = {}

    def get(name):
        if name not in cache:
            cache[name] = derive(load_model(MODELS / f"{name}.yaml"))
        return cache[name]
    return get


def exactly_annihilated(model, eta) -> bool:
    """``L_{g_j} η`` simplifies to 0 for every input (sympy, not sampling)."""
    return all(sympy.simplify(lie_derivative(eta, model.g[:, j], model.states)) == 0
               for j in range(model.m))


def candidates_complete(model, z, need) -> bool:
    """Whether the fast first try (x_i, x_i ± x_j, momenta) alone completes ∂z."""
    zt = ZeroTester(model)
    rows = sympy.Matrix(z).jacobian(sympy.Matrix(model.states))
    return _complete(model, rows, (e for e, _ in _eta_candidates(model)
                                   if not _lg_zero(model, e, zt)), need, zt) is not None


def eta_on_the_zero_dynamics_manifold(d, x0, t_final=3.0):
    """Track y_d = 0 from a state on z = 0: the law keeps z ≡ 0 and η follows η̇ = w(0, η)."""
    model = d.model
    ctl = SymbolicController(d, Setpoint(np.zeros(model.p), order=max(d.gamma)))
    run = simulate(plant=ModelPlant(model), controller=ctl, x0=np.array(x0, float),
                   t_final=t_final, dt=1e-3)
    assert run.ok, run.message
    eta = [sympy.lambdify([list(model.states)], e.xreplace(
        {k: sympy.Float(v) for k, v in model.parameters.items()}), "math")
        for e in d.normal_form.eta]
    return run, np.array([[f(list(x)) for f in eta] for x in run.x])


# --------------------------------------------------------------------------------------------
# the MIMO case: γ = (2, 1), η = x4 − x1 x2 + x1 sin x3
# --------------------------------------------------------------------------------------------
def test_mimo_case_finds_eta_and_the_verdict_unaided(derived):
    d = derived("mimo_coupled")
    m, nf = d.model, d.normal_form
    x1, x2, x3, x4 = m.states
    assert d.gamma == (2, 1) and m.n == 4
    assert not candidates_complete(m, nf.z, 1)                  # not in the candidate families
    assert nf.eta_source.startswith("found: by the method of characteristics")
    (eta,) = nf.eta
    assert sympy.simplify(eta - (x4 - x1 * x2 + x1 * sympy.sin(x3))) == 0
    assert exactly_annihilated(m, eta)
    assert nf.rank_generic == 4 and nf.rank_at_point == 4 and nf.involutive is True
    e = nf.eta_symbols[0]
    assert sympy.simplify(nf.zero_dynamics[0] + e) == 0          # η̇ = −η on z = 0
    assert np.allclose(nf.eigenvalues, [-1.0]) and nf.verdict == "minimum phase"
    # Φ⁻¹ by elimination, exact: x4 = η + z1_1 z1_2 − z1_1 sin z2_1
    assert nf.inverse is not None
    zeta = dict(zip(nf.z_symbols + nf.eta_symbols, nf.phi))
    assert all(sympy.simplify(xi.xreplace(zeta) - x) == 0 for xi, x in zip(nf.inverse, m.states))


def test_mimo_case_zero_dynamics_in_closed_loop(derived):
    """On z = 0 under the derived law, η(x(t)) = η0 e^{−t} (the verdict, simulated)."""
    d = derived("mimo_coupled")
    run, eta = eta_on_the_zero_dynamics_manifold(d, [0.0, 0.0, 0.0, 0.7])
    assert np.abs(run.error).max() < 1e-12                      # z stays 0
    assert np.abs(eta[:, 0] - 0.7 * np.exp(-run.t)).max() < 1e-9


def test_mimo_case_given_the_same_eta_agrees(derived):
    """`--eta` with the issue's η gives the same normal form as the search."""
    m = load_model(MODELS / "mimo_coupled.yaml")
    x1, x2, x3, x4 = m.states
    given = derive(m, eta=[x4 - x1 * x2 + x1 * sympy.sin(x3)]).normal_form
    found = derived("mimo_coupled").normal_form
    assert given.eta_source == "given" and given.verdict == found.verdict == "minimum phase"
    assert np.allclose(given.eigenvalues, found.eigenvalues)


# --------------------------------------------------------------------------------------------
# SISO: η = x3 exp(−x2) needs the PDE
# --------------------------------------------------------------------------------------------
def test_siso_eta_needs_the_pde_and_is_found(derived):
    d = derived("siso_characteristics")
    m, nf = d.model, d.normal_form
    x1, x2, x3 = m.states
    assert d.gamma == (2,)
    assert not candidates_complete(m, nf.z, 1)
    assert nf.eta_source.startswith("found: by the method of characteristics")
    (eta,) = nf.eta
    assert sympy.simplify(eta - x3 * sympy.exp(-x2)) == 0 and exactly_annihilated(m, eta)
    z1, z2 = nf.z_symbols
    e = nf.eta_symbols[0]
    assert sympy.simplify(nf.inverse[2] - e * sympy.exp(z2)) == 0
    assert sympy.simplify(nf.zero_dynamics[0] + e) == 0 and nf.verdict == "minimum phase"
    run, eta_t = eta_on_the_zero_dynamics_manifold(d, [0.0, 0.0, 0.5])
    assert np.abs(eta_t[:, 0] - 0.5 * np.exp(-run.t)).max() < 1e-9


@pytest.mark.parametrize("name", ["acrobot", "cart_pole", "example4", "mimo", "nonminimum_phase",
                                  "mimo_coupled", "siso_characteristics", "planar_uav"])
def test_characteristics_give_n_minus_m_independent_annihilated_functions(name):
    """The method on every shipped model with an involutive Δ: n − m functions, each exactly
    annihilated (sympy simplify), with a Jacobian of rank n − m."""
    m = load_model(MODELS / f"{name}.yaml")
    zt = ZeroTester(m)
    assert check_involutive(m.g, m.states, zt, simplify=canon).involutive
    etas, how = annihilators(m.g, m.states, m.equilibrium, dict(m.parameters), zt, canon=canon)
    assert len(etas) == m.n - m.m and "characteristics" in how
    for e in etas:
        assert exactly_annihilated(m, e), (name, e)
    J = sympy.Matrix(etas).jacobian(sympy.Matrix(m.states))
    assert zt.rank(J) == m.n - m.m


def test_acrobot_characteristics_give_the_passive_momentum():
    """Collocated acrobot: straightening out g gives the passive joint's momentum
    p1 = m11 dq1 + m12 dq2 (docs/theory.md (20)–(21)) up to a factor that depends on q2 alone."""
    m = load_model(MODELS / "acrobot.yaml")
    zt = ZeroTester(m)
    etas, _ = annihilators(m.g, m.states, m.equilibrium, dict(m.parameters), zt, canon=canon)
    q1, q2, dq1, dq2 = m.states
    p = {s.name: s for s in m.parameters}
    m11 = (p["m1"] * p["lc1"]**2 + p["m2"] * (p["l1"]**2 + p["lc2"]**2 + 2 * p["l1"] * p["lc2"]
                                                * sympy.cos(q2)) + p["I1"] + p["I2"])
    m12 = p["m2"] * (p["lc2"]**2 + p["l1"] * p["lc2"] * sympy.cos(q2)) + p["I2"]
    ratios = [sympy.simplify(e / (m11 * dq1 + m12 * dq2)) for e in etas]
    assert any(r.free_symbols & set(m.states) == {q2} for r in ratios), ratios


# --------------------------------------------------------------------------------------------
# Frobenius: a non-involutive input distribution
# --------------------------------------------------------------------------------------------
def test_non_involutive_input_distribution_is_reported(derived):
    d = derived("non_involutive")
    m, nf = d.model, d.normal_form
    x1, x2, x3 = m.states
    br = lie_bracket(m.g[:, 0], m.g[:, 1], m.states)
    assert list(br) == [0, 0, 1]                                 # [g1, g2] = ∂/∂x3 ∉ Δ
    assert nf.involutive is False and nf.eta is None and nf.eta_source == "does not exist"
    assert "not involutive: [g_u1, g_u2] = (0, 0, 1) is not in span{g}" in nf.distribution
    assert "no η exists" in nf.problem and "Frobenius" in nf.problem
    assert nf.verdict == ("not computed: no η with L_g η = 0 exists (the input distribution is "
                          "not involutive)")
    assert d.gamma == (1, 1) and d.law is not None             # the law itself exists
    # and the only function annihilated by both g1 and g2 is a constant: x3 fails g2
    assert _lg_zero(m, x3, ZeroTester(m)) == [1]
    given = derive(m, eta=[x3]).normal_form
    assert given.eta is None and "L_g η1 ≢ 0 for input u2" in given.problem


def test_involutive_distribution_that_is_not_constant():
    """The unicycle with ξ: Δ = span{∂/∂ξ, ∂/∂x3} is involutive; without ξ, span{(cos x3,
    sin x3, 0), ∂/∂x3} is not ([g1, g2] = (sin x3, −cos x3, 0))."""
    ext = load_model(MODELS / "unicycle_compensator.yaml")
    assert check_involutive(ext.g, ext.states, ZeroTester(ext)).involutive
    kin = load_model(MODELS / "unicycle_singular.yaml")
    inv = check_involutive(kin.g, kin.states, ZeroTester(kin))
    x3 = kin.states[2]
    assert not inv.involutive and inv.pair == (0, 1)
    assert sympy.simplify(sympy.Matrix(inv.bracket)
                          - sympy.Matrix([sympy.sin(x3), -sympy.cos(x3), 0])) == sympy.zeros(3, 1)


# --------------------------------------------------------------------------------------------
# Φ⁻¹ where sympy can invert it: Example 4's cubic
# --------------------------------------------------------------------------------------------
def test_example4_inverse_is_the_real_root_of_the_cubic(derived):
    """Φ = (x1, x3 − x2³, x2 + x3): x2 solves x2³ + x2 = η − z2 (one real root, Cardano)."""
    d = derived("example4")
    nf = d.normal_form
    assert nf.inverse is not None
    c = d.compile()
    rng = np.random.default_rng(5)
    for x in rng.uniform(-3, 3, (50, 3)).tolist() + [[0, 0, 0], [10.0, -7.0, 25.0]]:
        zeta = list(c.phi.fn(x))
        back = c.phi_inverse.fn(zeta)
        assert np.allclose(back, x, atol=1e-9 * (1 + np.abs(x).max())), (x, back)
    # the zero dynamics in η: w(z, η) = z1² − η
    z1 = nf.z_symbols[0]
    e = nf.eta_symbols[0]
    assert sympy.simplify(nf.internal[0] - (z1**2 - e)) == 0


def test_a_characteristic_without_an_elementary_closed_form_is_reported():
    """dx3/dx2 = exp(−x2²) integrates to erf, which a model cannot use: no η, and the report says
    why (instead of an η that generated code or the JSON reader could not handle)."""
    from fblin_ros.symbolic import model_from_dict

    m = model_from_dict({"states": ["x1", "x2", "x3"], "inputs": ["u"],
                         "f": ["x2", "-x1", "-x3"], "g": [0, 1, "exp(-x2**2)"], "h": ["x1"]})
    nf = derive(m).normal_form
    assert nf.eta is None and nf.eta_source == "not found"
    assert "needs erf, which a model expression cannot use" in nf.problem
    assert nf.verdict == "not computed: no valid η"
