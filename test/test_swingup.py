"""Spong's acrobot swing-up: from hanging down, within the torque limit, upright held for 5 s;
the energy bookkeeping Ė = u q̇2, the linearization and LQR, the kick, bad parameters."""
from __future__ import annotations

from math import cos, pi

import numpy as np
import pytest

from fblin_ros.cli import main as fblin
from fblin_ros.laws.swingup import (UPRIGHT_STATE, SwingUpController, SwingUpParams,
                                    linearize_plant, upright_error, wrap_angle)
from fblin_ros.reports.swingup import HANGING_STATE, swing_up
from fblin_ros.plants.acrobot import SPONG, TwoLinkUnderactuated


def test_from_hanging_down_within_the_torque_limit_upright_held_for_5_s():
    res = swing_up(t_final=12.0, dt=2e-3, record_every=5)
    run = res.run
    assert run.ok, run.message
    assert np.allclose(run.x[0], HANGING_STATE)
    assert res.max_effort <= res.torque_limit == 20.0
    assert res.caught is not None and res.caught < 5.0
    assert res.upright is not None and res.held_for() >= 5.0
    # held means held: the last 5 s stay within 1e-2 of the upright, ending at rest on it
    last = run.t >= run.t[-1] - 5.0
    assert np.max(np.linalg.norm(run.error[last], axis=1)) < 1e-2
    assert np.linalg.norm(run.error[-1]) < 1e-5
    # both phases were used, the swing one saturating on the way up
    phases = [f["phase"] for f in run.flags]
    assert phases[0] == "swing" and phases[-1] == "balance"
    assert any(f["saturated"] for f in run.flags)
    # the wrapped upright is the physical one: link 1 up (q1 = π/2 mod 2π), elbow straight
    q1, q2 = run.x[-1, :2]
    assert cos(q1 - pi / 2) == pytest.approx(1.0, abs=1e-8)
    assert cos(q2) == pytest.approx(1.0, abs=1e-8)


@pytest.mark.long  # 2 min of simulated swings (make test-long)
def test_near_hanging_starts_also_swing_up():
    """Energy pumping is chaotic: from a perturbed start the number of swings before the LQR
    catches varies (over 16 random starts, 15 held the upright within 30 s, median ~15 s).
    Four fixed random starts near hanging: at least three are caught and held for 5 s."""
    rng = np.random.default_rng(0)
    held = 0
    for _ in range(4):
        x0 = np.array([-pi / 2 + 0.1 * rng.normal(), 0.1 * rng.normal(), 0.2 * rng.normal(),
                       0.2 * rng.normal()])
        res = swing_up(x0=x0, t_final=30.0, dt=4e-3, record_every=10)
        assert res.run.ok and res.max_effort <= res.torque_limit
        held += res.upright is not None and res.held_for() >= 5.0
    assert held >= 3


def test_energy_changes_by_the_actuator_power():
    """Ė = u q̇2 along the swing (the model's energy and the plant's dynamics agree)."""
    model = TwoLinkUnderactuated(SPONG)
    res = swing_up(t_final=2.0, dt=1e-3, record_every=1)
    run = res.run
    E = np.array([model.energy(x[:2], x[2:]) for x in run.x])
    dE = np.gradient(E, run.t)
    power = run.u[:, 0] * run.x[:, 3]
    inner = slice(5, -5)
    # u is saturated in places (a kink): compare where it is smooth
    smooth = np.convolve(np.abs(np.diff(run.u[:, 0], prepend=run.u[0, 0])) < 0.5,
                         np.ones(5), "same") == 5
    assert np.max(np.abs(dE - power)[inner][smooth[inner]]) < 1e-3 * np.max(np.abs(power))
    assert E[-1] - E[0] > 20.0  # energy was pumped in


def test_linearization_about_the_upright_matches_the_closed_form():
    model = TwoLinkUnderactuated(SPONG)
    A, B = linearize_plant(model, 1, UPRIGHT_STATE)
    p = SPONG
    a, b = (p.m1 * p.lc1 + p.m2 * p.l1) * p.g, p.m2 * p.lc2 * p.g
    # φ = (a cos q1 + b cos(q1 + q2), b cos(q1 + q2)); ∂φ/∂q at q1 = π/2, q2 = 0:
    dphi = -np.array([[a + b, b], [b, b]])
    Minv = np.linalg.inv(model.mass_matrix(UPRIGHT_STATE[:2]))
    assert np.allclose(A[:2], np.hstack([np.zeros((2, 2)), np.eye(2)]), atol=1e-9)
    assert np.allclose(A[2:, :2], -Minv @ dphi, atol=1e-6)
    assert np.allclose(A[2:, 2:], 0.0, atol=1e-6)
    assert np.allclose(B[2:, 0], Minv[:, 1], atol=1e-8)
    ctl = SwingUpController(model)
    assert np.all(np.linalg.eigvals(ctl.closed_loop_matrix).real < 0)
    Q, R = np.diag(ctl.params.q_weights), np.array([[ctl.params.r_weight]])
    S = ctl.S
    residual = A.T @ S + S @ A - S @ B @ np.linalg.solve(R, B.T) @ S + Q
    assert np.max(np.abs(residual)) < 1e-6 * np.max(np.abs(S))


def test_the_kick_is_what_leaves_the_hanging_equilibrium():
    """At rest hanging down every swing term vanishes (only round-off, cos(−π/2) ≈ 6e-17, would
    start the — violently unstable — pump): the kick makes the start deterministic."""
    model = TwoLinkUnderactuated(SPONG)
    still = SwingUpController(model, SwingUpParams(kick=0.0)).evaluate(0.0, HANGING_STATE,
                                                                       np.zeros(0))
    assert abs(still.u[0]) < 1e-12 and still.status["phase"] == "swing"
    kicked = SwingUpController(model).evaluate(0.0, HANGING_STATE, np.zeros(0))
    assert abs(kicked.u[0]) > 0.1
    # once moving (energy above the kick band) the kick is off: u is the same with and without
    x = HANGING_STATE + np.array([0.3, 0.2, 0.5, -0.4])
    a = SwingUpController(model, SwingUpParams(kick=0.0)).evaluate(0.0, x, np.zeros(0)).u
    b = SwingUpController(model).evaluate(0.0, x, np.zeros(0)).u
    assert a[0] == b[0]


def test_upright_error_wraps_both_angles():
    x = UPRIGHT_STATE + np.array([2 * pi + 0.1, -4 * pi - 0.2, 0.3, 0.4])
    assert np.allclose(upright_error(x), [0.1, -0.2, 0.3, 0.4])
    assert np.allclose(wrap_angle(np.array([pi, -pi, 3 * pi])), [-pi, -pi, -pi])


@pytest.mark.parametrize("kwargs, word", [({"torque_limit": 0.0}, "torque_limit"),
                                          ({"k_e": -1.0}, "k_e"),
                                          ({"kick": float("nan")}, "kick"),
                                          ({"q_weights": (1.0, 1.0, 1.0)}, "q_weights"),
                                          ({"balance_threshold": float("inf")},
                                           "balance_threshold")])
def test_bad_parameters_are_rejected(kwargs, word):
    with pytest.raises(ValueError, match=word):
        SwingUpParams(**kwargs)


def test_cli_reports_the_time(capsys):
    assert fblin(["swingup", "--t-final", "11", "--dt", "0.002"]) == 0
    out = capsys.readouterr().out
    assert "LQR balance from t =" in out and "held for" in out
    assert fblin(["swingup", "--t-final", "1", "--dt", "0.002"]) == 1  # too short to get there


def test_the_sampled_1khz_loop_swings_up_too():
    """A ROS-like loop: the command held for 1 ms between controller ticks."""
    from fblin_ros.plants.acrobot import underactuated_plant
    from fblin_ros.sim import simulate

    ctl = SwingUpController(TwoLinkUnderactuated(SPONG))
    run = simulate(plant=underactuated_plant("joint1", params=SPONG, torque_limit=20.0),
                   controller=ctl, x0=HANGING_STATE, t_final=9.0, dt=1e-3, mode="sampled",
                   control_period=1e-3, record_every=10)
    assert run.ok and np.max(np.abs(run.u)) <= 20.0
    balance = np.array([f["phase"] == "balance" for f in run.flags])
    assert balance[run.t >= 4.0].all()
    assert np.linalg.norm(run.error[-1]) < 1e-3
