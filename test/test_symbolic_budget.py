"""The derivation at the speed of its algebra: numbers from the expression DAG instead of
``evalf`` on trees, ``cancel`` only on small expressions, a report that shortens what is too large
to show and says so, internal coordinates regular at ``x*`` (the quadrotor's verdict), the named
refusal when a given η is degenerate there, and the bench rows of ``fblin derive``."""
from __future__ import annotations

import math
from pathlib import Path

import numpy as np
import pytest
import sympy

from fblin_ros.symbolic import derive, load_model
from fblin_ros.symbolic.derive import CANON_TERMS, ZeroTester, canon
from fblin_ros.symbolic.model import model_from_dict
from fblin_ros.symbolic.numeric import dag_size, evaluate, expanded_terms
from fblin_ros.symbolic.report import render

MODELS = Path(__file__).resolve().parents[1] / "config" / "models"
x, y, z = sympy.symbols("x y z", real=True)


def test_evaluate_agrees_with_evalf_to_30_digits():
    exprs = [sympy.atan2(x * y + 1, 1 - z**2) * sympy.sqrt(2 + sympy.sin(x)),
             sympy.exp(-x) / (1 + y**2) ** sympy.Rational(3, 2) - sympy.log(3 + z) * sympy.pi,
             (x - y) ** -3 + sympy.Abs(z - 2) * sympy.cos(x * z)]
    pt = {x: sympy.Float("0.3", 30), y: sympy.Float("-1.7", 30), z: sympy.Float("0.25", 30)}
    got = evaluate(exprs, pt)
    for e, v in zip(exprs, got):
        want = complex(e.xreplace(pt).evalf(30))
        assert abs(v - want) < 1e-25 * (1 + abs(want))


def test_evaluate_refuses_a_division_by_zero_and_a_symbol_without_value():
    with pytest.raises(ZeroDivisionError):
        evaluate([1 / (x - y)], {x: 1.0, y: 1.0})
    with pytest.raises(ValueError, match="no value"):
        evaluate([x + z], {x: 1.0})


def test_a_shared_subexpression_is_computed_once_per_point():
    """A chain e_{k+1} = e_k² + e_k has 2^k leaves as a tree but k nodes as a DAG: the evaluator
    and dag_size see the DAG."""
    e = x
    for _ in range(40):
        e = e * e + e - x
    assert dag_size(e) < 200
    (v,) = evaluate([e], {x: 1e-3})
    ref = 1e-3
    for _ in range(40):
        ref = ref * ref + ref - 1e-3
    assert math.isclose(v.real, ref, rel_tol=1e-12)


def test_canon_cancels_small_expressions_and_leaves_large_ones_as_they_are():
    assert canon((x**2 - 1) / (x - 1)) == x + 1
    big = sympy.Mul(*[(x + y + z + k) for k in range(1, 9)]) / (x - y)
    assert expanded_terms(big, CANON_TERMS) > CANON_TERMS
    assert canon(big) is big or canon(big) == big
    assert expanded_terms((x + y) ** 3, 100) >= len(sympy.expand((x + y) ** 3).args)


def test_zero_test_confirms_exactly_only_in_the_ambiguous_band():
    m = model_from_dict({"states": ["x1"], "inputs": ["u"], "f": ["0"], "g": ["1"],
                         "h": ["x1"]})
    zt = ZeroTester(m)
    (x1,) = m.states
    assert zt.is_zero(sympy.sin(x1) ** 2 + sympy.cos(x1) ** 2 - 1)
    assert not zt.is_zero(sympy.sin(x1) ** 2)
    assert not zt.is_zero(sympy.Float("1e-14") * x1 + sympy.Float("1e-14"))   # exact check: not 0


def test_the_report_says_when_it_shortened_what_it_shows():
    d = derive(load_model(MODELS / "planar_uav_compensator.yaml"))
    full = render(d, budget_s=600.0)          # the time budget depends on the machine: not here
    assert "Shown in part" not in full and r"\cdots" not in full
    short = render(d, max_nodes=12, budget_s=600.0)
    assert "## Shown in part" in short and r"\cdots" in short
    n = int(short.split("- shortened: ")[1].split(" ")[0])
    assert n >= 3 and "more terms" in short
    no_time = render(d, budget_s=0.0)
    assert "simplification budget ran out" in no_time


def test_zero_dynamics_that_vanish_on_z_star_are_stable_not_minimum_phase():
    """ẋ3 = 0: on z = 0 every x3 is an equilibrium (the linear test alone is inconclusive)."""
    m = model_from_dict({"states": ["x1", "x2", "x3"], "inputs": ["u"],
                         "f": ["x2", "x3*x1", "0"], "g": [0, 1, 0], "h": ["x1"]})
    nf = derive(m).normal_form
    assert nf.verdict.startswith("not minimum phase, but stable") and nf.minimum_phase is False
    assert np.allclose(nf.eigenvalues, [0.0])


def test_a_given_eta_degenerate_at_x_star_is_named_with_what_to_change():
    m = model_from_dict({"states": ["x1", "x2", "x3"], "inputs": ["u"],
                         "f": ["x2", "0", "-x3"], "g": [0, 1, 0], "h": ["x1"],
                         "eta": ["x3**3"]})
    nf = derive(m).normal_form
    assert nf.rank_generic == 3 and nf.rank_at_point == 2
    assert "eta = x3**3: its gradient at x* lies in the span" in nf.verdict
    assert "`eta:` in the model file" in nf.verdict


@pytest.mark.slow
def test_the_quadrotor_verdict_is_computed_with_an_eta_regular_at_hover():
    """The search took η = qx (generic rank 15, rank 14 at hover: its gradient there repeats the
    y-chain's ÿ ∝ −2 u1 qw qx); it now takes qw, ∂Φ(x*) has full rank, and the zero dynamics on
    z = z* are q̇w = 0: stable, not asymptotically (the quaternion's norm is conserved)."""
    d = derive(load_model(MODELS / "quadrotor.yaml"))
    nf = d.normal_form
    qw = next(s for s in d.model.states if s.name == "qw")
    assert d.gamma == (4, 4, 4, 2) and nf.eta == (qw,)
    assert nf.rank_generic == nf.rank_at_point == 15
    assert np.allclose(nf.eigenvalues, [0.0]) and nf.minimum_phase is False
    assert nf.verdict.startswith("not minimum phase, but stable")
    text = render(d)
    assert "## Shown in part" in text and "verdict: not minimum phase, but stable" in text


def test_the_bench_has_a_derive_row_per_model_beside_plain_sympy():
    from benchmarks.symbolic import DERIVE_TARGET_S, derive_rows

    rows = derive_rows(1, models=[MODELS / "example4.yaml"], chains=(2,))
    names = [r.name for r in rows]
    assert names == ["fblin derive example4.yaml", "fblin derive 2-link chain"]
    assert rows[0].target == DERIVE_TARGET_S and rows[1].target is None
    for r in rows:
        assert r.value > 0 and "plain sympy" in r.note
        base = float(r.note.split("unsimplified) ")[1].split(" s")[0])
        cpu = float(r.note.split("CPU ")[1].split(" s")[0])
        assert cpu > 0
        assert 0 < base < r.value


def test_generated_code_keeps_small_powers_grouped():
    """``y/x**2`` printed as ``y/x*x`` (= y) was the codegen's bug: uncancelled laws have such
    quotients (the quadrotor's yaw chain), cancelled ones had hidden it."""
    from fblin_ros.symbolic.codegen import compile_exprs

    exprs = [y / x**2, y / x**3 + z, (x**2) ** sympy.Rational(1, 3), z * x**-2, 2 ** (x**2),
             -y / (x**4) - x**2 * y]
    fn = compile_exprs([[x, y, z]], exprs).fn
    pt = {x: 1.7, y: -0.6, z: 0.45}
    want = [complex(e.xreplace(pt).evalf()).real for e in exprs]
    assert np.allclose(fn([1.7, -0.6, 0.45]), want, rtol=1e-13)
