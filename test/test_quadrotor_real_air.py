"""The quadrotor law in the air a real vehicle flies in: rotor drag in the model, the flat map and
the law (Q51d)–(Q53d); the motor lag led (QL); the unknown remainder estimated (QD) — first in the
project's own plant against independent computations, then in rotorpy's simulator with its
defaults (rotor drag and induced inflow, 72 ms motor lag) against rotorpy's SE3Control flown in
the same test on the same reference (benchmarks/real_air.py)."""
from __future__ import annotations

import math

import numpy as np
import pytest
from scipy.linalg import expm

from fblin_ros.laws.gains import GainError
from fblin_ros.laws.quadrotor import (QuadrotorController, augmented_closed_loop_matrix,
                                      observer_gains, quadrotor_dfl_drag, quadrotor_dfl_scalar,
                                      quadrotor_gains)
from fblin_ros.laws.quadrotor_flatness import flat_state
from fblin_ros.laws.sampled_loop import check_sampled_loop, sampled_loop_of
from fblin_ros.plants.quadrotor import Quadrotor, QuadrotorParams
from fblin_ros.references.quadrotor_refs import circle, figure_eight
from fblin_ros.sim import linear_error_prediction, simulate

DRAG = (0.3, 0.25, 0.2)          # [N·s/m] on the 1 kg default vehicle: 0.3 m/s² per m/s
P = QuadrotorParams(drag=DRAG)
REF = figure_eight(center=(0, 0, 1.5), a=1.5, b=1.0, omega=1.0, yaw_mode="rate", yaw_rate=0.4)


def test_flat_map_with_drag_is_the_plant_with_drag():
    """d/dt of the flat state (central differences) equals the drag plant's f(x, u), and d/dt ξ
    the flat ξ̇: the map (Q51d)/(Q53d) against the plant, written separately."""
    plant = Quadrotor(P, limits=False)
    for t in (0.3, 1.1, 2.7, 4.4):
        h = 1e-5
        fs = flat_state(REF.derivatives(t), P)
        fp, fm = flat_state(REF.derivatives(t + h), P), flat_state(REF.derivatives(t - h), P)
        np.testing.assert_allclose((fp.x - fm.x) / (2 * h), plant.dynamics(t, fs.x, fs.u),
                                   atol=2e-8)
        np.testing.assert_allclose((fp.xi - fm.xi) / (2 * h), fs.xi_dot, atol=2e-8)
    # the drag-free map differs by what the drag asks for (the test can fail)
    assert np.abs(flat_state(REF.derivatives(1.1), P, drag=False).x[6:10]
                  - flat_state(REF.derivatives(1.1), P).x[6:10]).max() > 1e-3


def test_drag_law_at_zero_drag_is_the_scalar_law_and_on_the_flat_state_its_input():
    gains = quadrotor_gains(poles=[-3, -4, -5, -6])
    rng = np.random.default_rng(3)
    P0 = QuadrotorParams()
    for _ in range(5):
        t = float(rng.uniform(0, 5))
        fs = flat_state(REF.derivatives(t), P0)
        x = fs.x + rng.normal(0, 0.05, 13)
        xi = fs.xi + rng.normal(0, 0.2, 2)
        yd = REF.derivatives(t)
        k = [*gains.position.k.ravel(), *gains.yaw.k.ravel()]
        ref = quadrotor_dfl_scalar(x.tolist(), xi.tolist(), yd[:5].ravel().tolist(), k, P0.m,
                                   [v for r in P0.J for v in r], [v for r in P0.J_inv for v in r],
                                   P0.g, 0.01, 0.05)
        got = quadrotor_dfl_drag(x, xi, yd, gains, P0, thrust_min=0.01, r33_min=0.05)
        for a, b in zip(got[:3], ref[:3]):
            np.testing.assert_allclose(a, b, rtol=1e-9, atol=1e-9)
        # with drag, on its own flat state: zero error and the flat input
        fs = flat_state(yd, P)
        u, xi_dot, z, *_ = quadrotor_dfl_drag(fs.x, fs.xi, yd, gains, P)
        np.testing.assert_allclose(z, 0.0, atol=1e-9)
        np.testing.assert_allclose(u, fs.u, atol=1e-9)
        np.testing.assert_allclose(xi_dot, fs.xi_dot, atol=1e-8)


def test_drag_in_the_law_gives_back_the_designed_chain_expm_A_t_z0():
    """The drag plant, the law with the same drag, 0.8 m off: z(t) = expm(A t) z0 (continuous);
    the drag-free law on the same plant does not (it keeps an error ~ (k2/k0) × the drag)."""
    ctl = QuadrotorController(P, quadrotor_gains(), REF)
    x0 = ctl.feedforward(0.0).x + np.r_[0.8, 0, 0, np.zeros(10)]
    run = simulate(plant=Quadrotor(P), controller=ctl, x0=x0, t_final=3.0, dt=2e-3,
                   record_every=5)
    assert run.ok, run.message
    pred = linear_error_prediction(ctl.closed_loop_matrix, run.error[0], run.t)
    dev = np.abs(run.error - pred).max()
    blind = QuadrotorController(QuadrotorParams(), quadrotor_gains(), REF)
    off = simulate(plant=Quadrotor(P), controller=blind, x0=x0, t_final=3.0, dt=2e-3,
                   record_every=5)
    late = np.abs(off.error[-50:, :3]).max()
    print(f"drag in the law: max |z − expm(A t) z0| = {dev:.2e}; drag-free law: late |e| = "
          f"{late:.3f} m")
    assert dev <= 1e-6
    assert late > 0.01


def test_observer_augmented_loop_is_hurwitz_and_holds_sampled():
    gains = quadrotor_gains(poles=[-6, -7, -8, -9], yaw_poles=[-8, -9])
    for poles in ((-12, -15), (-12, -15, -18)):
        obs = observer_gains(poles)
        A = augmented_closed_loop_matrix(gains, obs)
        eig = np.sort_complex(np.linalg.eigvals(A))
        want = np.sort_complex(np.concatenate([gains.eigenvalues(), np.repeat(poles, 3)]))
        np.testing.assert_allclose(eig, want, atol=1e-5)
        ctl = QuadrotorController(P, gains, REF, observer=obs)
        for period in (0.01, 0.002):
            check = check_sampled_loop(sampled_loop_of(ctl, ctl.augmented_closed_loop_matrix),
                                       [period])
            print(f"observer {poles} at {1 / period:.0f} Hz: {check.describe()}")
            assert check.holds
    # a gain set that is not Hurwitz is refused by Routh–Hurwitz, like every chain
    with pytest.raises(GainError):
        observer_gains(l=(-1.0, 4.0))
    with pytest.raises(GainError, match="2 or 3"):
        observer_gains((-1.0, -2.0, -3.0, -4.0))


def test_observer_rejects_what_the_model_leaves_out_in_the_projects_sim():
    """The plant 10 % heavier than the model and its drag half the model's: without the
    observer a steady error stays; with it (ramp model) the error decays as its augmented A
    says (the plant's effect is a slowly varying d, so 'decays' is to ≤ 1 mm)."""
    plant = Quadrotor(QuadrotorParams(m=1.1, drag=tuple(2 * d for d in DRAG)))
    ref = circle(center=(0, 0, 1.5), radius=1.0, omega=1.2)
    finals = {}
    for name, obs in (("none", None), ("ramp", observer_gains((-12, -15, -18)))):
        ctl = QuadrotorController(P, quadrotor_gains(poles=[-6, -7, -8, -9]), ref, observer=obs)
        run = simulate(plant=plant, controller=ctl, x0=flat_state(ref.derivatives(0.0), P).x,
                       t_final=4.0, dt=5e-3, mode="sampled", control_period=0.01,
                       record_every=2)
        assert run.ok, run.message
        finals[name] = float(np.abs(run.error[-100:, :3]).max())
    print(f"model 10 % light, drag half: late |e| without observer {finals['none'] * 1e3:.2f} mm,"
          f" with {finals['ramp'] * 1e3:.3f} mm")
    assert finals["none"] > 0.02
    assert finals["ramp"] < 1e-3


def test_motor_lag_lead_in_the_projects_sim():
    """A 50 ms first-order lag on thrust and moments, 100 Hz: the lead (QL) keeps the position
    error ≤ 1/5 of the law without it (and both bounded)."""
    lagged = QuadrotorParams(motor_time_constant=0.05)
    plant = Quadrotor(lagged)
    ref = circle(center=(0, 0, 1.5), radius=1.0, omega=1.5, yaw_mode="rate", yaw_rate=0.5)
    out = {}
    for name, model in (("lead", lagged), ("none", QuadrotorParams())):
        ctl = QuadrotorController(model, quadrotor_gains(poles=[-4, -5, -6, -7]), ref)
        fs = flat_state(ref.derivatives(0.0), model)
        x0 = np.concatenate([fs.x, fs.u])
        run = simulate(plant=plant, controller=ctl, x0=x0, t_final=5.0, dt=1e-3,
                       mode="sampled", control_period=0.01, record_every=10,
                       measure=lambda t, x: x[:13])      # odometry: the actuators unseen
        assert run.ok, run.message
        out[name] = float(np.abs(run.error[100:, :3]).max())
    print(f"50 ms motor lag at 100 Hz: max |e| after 1 s with the lead {out['lead'] * 1e3:.3f} mm,"
          f" without {out['none'] * 1e3:.3f} mm")
    assert out["lead"] * 5 <= out["none"]


def test_lead_command_gives_the_held_command_on_average():
    """(QL) against the exact solution of T u̇ = c − u over one period."""
    T, h = 0.072, 0.01
    ctl = QuadrotorController(QuadrotorParams(motor_time_constant=T), quadrotor_gains(), REF)
    x0 = ctl.feedforward(0.0).x
    ctl.reset(0.0, x0)
    ctl.update(0.0, x0)
    ev = ctl.update(h, ctl.feedforward(h).x)
    a0, c = ctl.actuator, ev.u
    mean = c + (a0 - c) * (T / h) * (1 - math.exp(-h / T))
    held = ctl.last.u
    np.testing.assert_allclose(mean, held, rtol=1e-9, atol=1e-12)
    assert np.abs(c - held).max() > 1e-6          # it does lead


# -- rotorpy ------------------------------------------------------------------------------------

rotorpy = pytest.importorskip("rotorpy")
from benchmarks import real_air  # noqa: E402

NAMES = sorted(real_air.references())
FAST = 3.0                          # [s] flown in `make test` (the RMS is over 1..3 s)
_se3: dict = {}


def se3_rms(name: str, step: float, duration: float) -> float:
    key = (name, step, duration)
    if key not in _se3:
        flight = real_air.fly(name, "se3", step=step, duration=duration)
        assert flight.stable
        _se3[key] = flight.rms
    return _se3[key]


def _compare(name, step, duration, bound, **kw):
    se3 = se3_rms(name, step, duration)
    ours = real_air.fly(name, "dfl", step=step, duration=duration, **kw)
    ratio = ours.rms / se3
    print(f"rotorpy defaults, {name}, {1 / step:.0f} Hz {kw}: RMS after 1 s ours "
          f"{ours.rms * 1e3:.3f} mm, SE3Control {se3 * 1e3:.2f} mm: {ratio:.4f}x")
    assert ours.stable, f"{name}: not stable (flipped {ours.flipped})"
    assert ratio <= bound


def test_the_flown_references_derivatives_are_their_finite_differences():
    """Before blaming the law: every derivative the law uses, against central differences."""
    for name in NAMES:
        ref = real_air.references()[name]()
        for t in np.arange(0.05, 5.0, 0.173):
            h = 1e-4
            d, dp, dm = ref.derivatives(t), ref.derivatives(t + h), ref.derivatives(t - h)
            fd = (dp - dm) / (2 * h)
            for k in range(4):
                cols = range(4) if k < 2 else range(3)
                for c in cols:
                    assert abs(fd[k, c] - d[k + 1, c]) <= 1e-5 * (1 + abs(d[k + 1, c])), (
                        name, t, k, c)


@pytest.mark.slow
@pytest.mark.parametrize("name", NAMES)
def test_rotorpy_defaults_100hz_a_tenth_of_se3control(name):
    _compare(name, 0.01, FAST, 0.1)


@pytest.mark.slow
@pytest.mark.parametrize("scale", [0.5, 1.5])
@pytest.mark.parametrize("name", ["circle", "lissajous forward-yaw"])
def test_rotorpy_drag_mis_set_by_half_100hz_within_0_3_of_se3control(name, scale):
    _compare(name, 0.01, FAST, 0.3, drag_scale=scale)


@pytest.mark.long
@pytest.mark.parametrize("scale", [0.5, 1.5])
@pytest.mark.parametrize("name", NAMES)
def test_rotorpy_drag_mis_set_by_half_every_reference(name, scale):
    for step in (0.01, 0.002):
        _compare(name, step, 4.0, 0.3, drag_scale=scale)


@pytest.mark.long
@pytest.mark.parametrize("name", NAMES)
def test_rotorpy_defaults_500hz_a_tenth_of_se3control(name):
    _compare(name, 0.002, 4.0, 0.1)


@pytest.mark.slow
def test_rotorpy_defaults_500hz_lissajous_forward_yaw():
    """The case that flipped: forward yaw, drag and lag, here at 500 Hz for 2 s (the full
    table at 500 Hz, 4 s each, is `make test-long`)."""
    _compare("lissajous forward-yaw", 0.002, 2.0, 0.1)


@pytest.mark.long
@pytest.mark.parametrize("name", ["raw step 0.4 m", "raw step 1 m and yaw"])
def test_rotorpy_raw_hover_steps_500hz_enter_through_the_blend(name):
    """A raw step: the vehicle starts at rest away from a hover point (both controllers see the
    step itself). The designed transient from there is slow (0.5–1.5× SE3Control after 1 s) or
    saturates; entered through the blend the vehicle can fly, ≤ 0.1× (measured 0.07, 0.02 at
    100 Hz and 500 Hz; the 100 Hz flights run in `make test` with every reference)."""
    _compare(name, 0.002, FAST, 0.1)
    off = real_air.fly(name, "dfl", step=0.002, duration=FAST, entry="direct")
    assert off.stable and off.rms > 0.3 * se3_rms(name, 0.002, FAST)  # what the blend buys


@pytest.mark.long
@pytest.mark.parametrize("name", ["rotorpy circle", "rotorpy lissajous forward-yaw",
                                  "rotorpy min-snap 6 waypoints with yaw"])
def test_rotorpy_own_trajectory_classes_derivative_errors_and_all(name):
    """rotorpy's own trajectory classes, their derivative errors included (the ForwardYaw's
    call-history yaw rate, MinSnap's end snap), fed to both: still ≤ 0.1× SE3Control
    (measured 0.018, 0.006, 0.004 at 100 Hz)."""
    factory = real_air.rotorpy_references()[name]
    se3 = real_air.fly(name, "se3", reference=factory)
    ours = real_air.fly(name, "dfl", reference=factory)
    print(f"{name}, 100 Hz: ours {ours.rms * 1e3:.3f} mm, SE3Control {se3.rms * 1e3:.2f} mm")
    assert se3.stable and ours.stable
    assert ours.rms <= 0.1 * se3.rms
