"""Zero dynamics and the Theorem 1 verdict: the rules on known systems, the demos' verdicts, and
verdicts that match what the simulated closed loop does (the cart-pole non-collocated case: the
cart drifts away)."""
from __future__ import annotations

import json

import numpy as np
import pytest

from fblin_ros.cli import main as fblin
from fblin_ros.laws.computed_torque import joint_gains
from fblin_ros.laws.partial import JointSplit, PFLController
from fblin_ros.reports.zero_dynamics import DEMOS, load_demo
from fblin_ros.laws.zero_dynamics import (InternalDynamics, Verdict, analyze, classify,
                                          find_equilibrium, linearize)
from fblin_ros.plants.acrobot import TwoLinkUnderactuated, underactuated_plant
from fblin_ros.plants.cart_pole import CartPoleModel
from fblin_ros.plants.manipulator import ManipulatorPlant
from fblin_ros.references.joint import Setpoint
from fblin_ros.sim import ExitStatus, simulate

GAINS = joint_gains(n=1, kp=25.0, kd=10.0)


# -- the classification rules on systems whose answer is known --------------------------------
def test_rules_on_known_systems():
    assert classify(lambda e: -e, np.zeros(3)).verdict is Verdict.ASYMPTOTICALLY_STABLE
    saddle = classify(lambda e: np.array([e[1], e[0]]), np.zeros(2))
    assert saddle.verdict is Verdict.UNSTABLE and "positive real part" in saddle.reason
    # linear: a centre is stable, a double integrator (Jordan block at 0) drifts
    assert classify(lambda e: np.array([e[1], -4 * e[0]]), np.zeros(2)).verdict is Verdict.STABLE
    drift = classify(lambda e: np.array([e[1], 0.0]), np.zeros(2))
    assert drift.verdict is Verdict.UNSTABLE and "Jordan" in drift.reason
    # ẋ = 0 (semisimple zero eigenvalues, a continuum of equilibria): stable, not asymptotically
    assert classify(lambda e: 0 * e, np.zeros(2)).verdict is Verdict.STABLE
    # nonlinear, critical, no structure: the linearization cannot decide (ẋ = ±x³)
    for sign in (1.0, -1.0):
        assert classify(lambda e: sign * e**3, np.zeros(1)).verdict is Verdict.INCONCLUSIVE
    # damped by a cubic term (asymptotically stable in truth) and anti-damped (unstable): both
    # have the same linear centre and are not reversible -> inconclusive, honestly
    for sign in (1.0, -1.0):
        f = (lambda s: lambda e: np.array([e[1], -e[0] - s * e[1] ** 3]))(sign)
        assert classify(f, np.zeros(2)).verdict is Verdict.INCONCLUSIVE
    # a reversible nonlinear centre (pendulum): stable
    pend = classify(lambda e: np.array([e[1], -np.sin(e[0])]), np.zeros(2))
    assert pend.verdict is Verdict.STABLE and "reversible" in pend.reason
    assert np.allclose(pend.eigenvalues.imag, [-1, 1]) and np.allclose(pend.eigenvalues.real, 0)


def test_not_an_equilibrium_is_refused():
    with pytest.raises(ValueError, match="not an equilibrium"):
        classify(lambda e: e + 1.0, np.zeros(2))
    with pytest.raises(ValueError, match="no equilibrium"):
        find_equilibrium(lambda e: e**2 + 1.0, np.zeros(2))


def test_linearize_matches_the_analytic_jacobian():
    f = lambda e: np.array([np.sin(e[0]) * e[1], e[0] ** 2 - 3 * e[1]])
    J = linearize(f, np.array([0.3, -0.7]))
    assert np.allclose(J, [[np.cos(0.3) * -0.7, np.sin(0.3)], [0.6, -3.0]], atol=1e-8)


# -- w against the closed-form zero dynamics of the lecture's examples ------------------------
def test_cart_pole_w_matches_the_normalized_40_41():
    """m_c = m_p = ℓ = g = 1, (q1, q2) = (θ, x). Collocated (21): θ̈ = sin θ − cos θ ẍ with
    ẍ = v; non-collocated (32): ẍ = (sin θ − θ̈)/cos θ with θ̈ = v."""
    from fblin_ros.plants.cart_pole import CartPoleParams

    model = CartPoleModel(CartPoleParams(1.0, 1.0, 1.0, 1.0, np.inf))
    split = JointSplit.from_names(model.joint_names, passive=["pole"])
    rng = np.random.default_rng(7)
    for mode in ("collocated", "noncollocated"):
        w = InternalDynamics(model, split, mode, GAINS, np.array([0.2]))
        for _ in range(10):
            z, eta = rng.normal(size=2) * 0.3, rng.normal(size=2) * 0.5
            x = w.state(0.0, z, eta)
            v = -25.0 * z[0] - 10.0 * z[1]
            th = x[1]
            expected = (np.sin(th) - np.cos(th) * v if mode == "collocated"
                        else (np.sin(th) - v) / np.cos(th))
            out = w(z, eta, 0.0)
            assert out[0] == pytest.approx(eta[1])
            assert out[1] == pytest.approx(expected, rel=1e-10, abs=1e-12)
            z2, eta2 = w.coordinates(0.0, x)
            assert np.allclose(z2, z) and np.allclose(eta2, eta)


# -- the demos ----------------------------------------------------------------------------------
EXPECTED = {"acrobot_collocated": Verdict.STABLE, "pendubot_collocated": Verdict.STABLE,
            "cart_pole_collocated": Verdict.STABLE, "cart_pole_noncollocated": Verdict.UNSTABLE}


@pytest.mark.parametrize("name", DEMOS)
def test_demo_verdicts(name):
    demo = load_demo(name)
    _, a = demo.analyze()
    assert a.verdict is EXPECTED[name], a.reason
    assert a.residual < 1e-9


def test_cli_prints_every_demo(capsys):
    assert fblin(["zero-dynamics"]) == 0
    out = capsys.readouterr().out
    for name in DEMOS:
        assert f"## {name}" in out
    assert out.count("Theorem 1:") == len(DEMOS)
    assert fblin(["zero-dynamics", "cart_pole_noncollocated", "--json"]) == 0
    rows = json.loads(capsys.readouterr().out)
    assert rows[0]["verdict"] == "unstable" and rows[0]["internal"] == ["cart"]
    assert rows[0]["eigenvalues"] == [[0.0, 0.0], [0.0, 0.0]]
    assert fblin(["zero-dynamics", "no_such_config"]) == 2


# -- verdicts against the simulated closed loop ---------------------------------------------------
def held_at_setpoint(model, plant, passive, mode, y_d, eta0, d_eta, t_final=8.0):
    """The PFL loop holding y = y_d, started at z = 0 and η = η0 + δη."""
    ctl = PFLController(model, Setpoint([y_d]), GAINS, passive=passive, mode=mode)
    w = InternalDynamics(model, ctl.split, mode, GAINS, np.array([y_d]))
    x0 = w.state(0.0, np.zeros(2), eta0 + d_eta)
    run = simulate(plant=plant, controller=ctl, x0=x0, t_final=t_final, dt=2e-3,
                   record_every=5, divergence_bound=1e3)
    eta = np.array([w.coordinates(t, x)[1] for t, x in zip(run.t, run.x)])
    return run, eta


CASES = [
    # label, model, plant, passive, mode, y_d, internal guess
    ("acrobot collocated hanging", "acrobot", ["joint1"], "collocated", 0.0, [-1.5, 0.0],
     Verdict.STABLE),
    ("acrobot collocated upright", "acrobot", ["joint1"], "collocated", 0.0, [1.5, 0.0],
     Verdict.UNSTABLE),
    ("pendubot collocated", "pendubot", ["joint2"], "collocated", 0.0, [-1.5, 0.0],
     Verdict.STABLE),
    ("acrobot non-collocated hanging", "acrobot", ["joint1"], "noncollocated", -np.pi / 2,
     [0.1, 0.0], Verdict.STABLE),
    ("cart-pole collocated hanging", "cart_pole", ["pole"], "collocated", 0.0, [3.0, 0.0],
     Verdict.STABLE),
    ("cart-pole collocated upright", "cart_pole", ["pole"], "collocated", 0.0, [0.1, 0.0],
     Verdict.UNSTABLE),
    ("cart-pole non-collocated upright", "cart_pole", ["pole"], "noncollocated", 0.0, [0.0, 0.0],
     Verdict.UNSTABLE),
]


def robot(kind):
    if kind == "acrobot":
        return TwoLinkUnderactuated(), underactuated_plant("joint1")
    if kind == "pendubot":
        return TwoLinkUnderactuated(), underactuated_plant("joint2")
    return CartPoleModel(), ManipulatorPlant(CartPoleModel(), ["cart"], effort_limit=False)


@pytest.mark.parametrize("label, kind, passive, mode, y_d, guess, expected", CASES,
                         ids=[c[0] for c in CASES])
def test_verdict_matches_the_simulated_closed_loop(label, kind, passive, mode, y_d, guess,
                                                   expected):
    model, plant = robot(kind)
    split = JointSplit.from_names(model.joint_names, passive=passive)
    _, a = analyze(model, split, mode, GAINS, [y_d], np.array(guess))
    assert a.verdict is expected, a.reason
    delta = 0.02
    d_eta = np.array([delta, 0.5 * delta])
    run, eta = held_at_setpoint(model, plant, passive, mode, y_d, a.eta0, d_eta)
    assert run.status is not ExitStatus.NAN_VALUE
    dev = np.linalg.norm(eta - a.eta0, axis=1)
    if expected is Verdict.STABLE:
        assert run.ok
        assert dev.max() < 10 * delta          # stays near η0 ...
        assert dev[len(dev) // 2:].max() > 0.3 * np.linalg.norm(d_eta)  # ... but does not settle
    elif np.all(np.abs(a.eigenvalues) < 1e-6):
        # a double integrator: the internal position drifts at the initial internal speed
        t = run.t
        assert np.allclose(eta[:, 0], eta[0, 0] + eta[0, 1] * t, atol=1e-9)
        assert dev[-1] > 3 * dev[0]
    else:
        assert dev.max() > 50 * delta           # leaves any small neighbourhood of η0


def test_cart_drifts_in_the_noncollocated_loop():
    """The config's own loop: the pole angle tracks, the cart keeps moving at a constant speed
    (ẍ → 0 as z → 0, ẋ does not): x grows linearly — the double integrator of the verdict."""
    demo = load_demo("cart_pole_noncollocated")
    run = simulate(plant=demo.plant, controller=demo.controller, x0=demo.x0, t_final=12.0,
                   dt=2e-3, record_every=10)
    assert run.ok
    t, x, xdot = run.t, run.x[:, 0], run.x[:, 2]
    assert np.linalg.norm(run.error[-1]) < 1e-3 * np.linalg.norm(run.error[0])
    late = t > 6.0
    # the sinusoidal pole reference shakes the cart; its mean speed stays put and is not zero
    mean_speed = np.polyfit(t[late], x[late], 1)[0]
    assert abs(mean_speed) > 0.05
    assert abs(x[-1]) > abs(x[np.searchsorted(t, 6.0)]) + 0.5 * abs(mean_speed) * 6.0
    assert np.sign(xdot[late]).tolist().count(np.sign(mean_speed)) > 0.5 * late.sum()


def test_demo_eigenvalues_are_the_locked_pendulums():
    """Analytic frequencies of the zero dynamics at the demo setpoints: the actuated joints locked,
    the passive link swings as a pendulum — ω² = (m1 ℓc1 + m2 (ℓ1 + ℓc2)) g / m11(q2 = 0)
    (acrobot), m2 ℓc2 g / m22 (pendubot), g / ℓ (cart-pole, point mass)."""
    from fblin_ros.plants.cart_pole import CartPoleParams
    from fblin_ros.plants.two_link import TwoLinkParams

    p, c = TwoLinkParams(), CartPoleParams()
    m11 = TwoLinkUnderactuated().mass_matrix(np.zeros(2))[0, 0]
    m22 = p.m2 * p.lc2**2 + p.I2
    expected = {"acrobot_collocated": (p.m1 * p.lc1 + p.m2 * (p.l1 + p.lc2)) * p.g / m11,
                "pendubot_collocated": p.m2 * p.lc2 * p.g / m22,
                "cart_pole_collocated": c.g / c.l}
    for name, w2 in expected.items():
        _, a = load_demo(name).analyze()
        assert np.allclose(np.sort(a.eigenvalues.imag), [-np.sqrt(w2), np.sqrt(w2)], rtol=1e-6)
        assert np.allclose(a.eigenvalues.real, 0.0, atol=1e-6)


def test_cli_refuses_a_config_without_a_pfl_controller(capsys):
    assert fblin(["zero-dynamics", "two_link_computed_torque"]) == 2
    assert "pfl_controller" in capsys.readouterr().err


def test_cli_analyses_another_equilibrium_on_request(capsys):
    """--near picks the equilibrium: the acrobot's locked elbow with link 1 up is unstable."""
    assert fblin(["zero-dynamics", "acrobot_collocated", "--near", "1.5", "--json"]) == 0
    row = json.loads(capsys.readouterr().out)[0]
    assert row["verdict"] == "unstable" and row["eta0"][0] == pytest.approx(np.pi / 2)
    assert fblin(["zero-dynamics", "acrobot_collocated", "--near", "1", "2"]) == 2
    assert "internal position" in capsys.readouterr().err
