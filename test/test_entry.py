"""Entering a reference from where the vehicle is (fblin_ros.references.entry and
ThrustVectoredController.enter): the blend's boundary conditions and derivatives, the designed
transient's path against the sampled loop, and the entry's choice and refusal."""
from __future__ import annotations

import math

import numpy as np
import pytest

from fblin_ros.laws.planar_uav import PlanarUAVController, planar_uav_gains
from fblin_ros.laws.quadrotor import QuadrotorController, quadrotor_gains
from fblin_ros.laws.quadrotor_flatness import flat_state
from fblin_ros.laws.thrust_vectored import InfeasibleReference
from fblin_ros.plants.planar_uav import PlanarUAV, PlanarUAVParams
from fblin_ros.plants.quadrotor import Quadrotor, QuadrotorParams
from fblin_ros.references.entry import EntryBlend, LinearTransient, blend_coefficients
from fblin_ros.references.planar_uav_refs import hover as planar_hover
from fblin_ros.references.quadrotor_refs import circle, hover
from fblin_ros.sim import simulate


def test_blend_meets_its_ends_to_the_mth_derivative():
    rng = np.random.default_rng(3)
    d = rng.normal(size=(5, 3))
    T = 0.8
    c = blend_coefficients(d, T)
    for k in range(5):
        # Δ^(k)(τ) = Σ_j c_j j!/(j − k)! τ^(j − k)
        def dk(tau, k=k):
            return sum(c[j] * math.factorial(j) / math.factorial(j - k) * tau ** (j - k)
                       for j in range(k, c.shape[0]))
        np.testing.assert_allclose(dk(0.0), d[k], atol=1e-12)
        np.testing.assert_allclose(dk(T), 0.0, atol=1e-9)


def test_blend_derivatives_are_finite_differences_and_the_base_after():
    base = circle(center=(0, 0, 1), radius=1.0, omega=1.0)
    off = np.zeros((5, 4))
    off[0] = (0.4, -0.2, 0.3, 0.5)
    off[1] = (0.1, 0.0, -0.2, 0.0)
    blend = EntryBlend(base, 1.0, off, 1.5)
    np.testing.assert_allclose(blend.derivatives(1.0)[:5], base.derivatives(1.0)[:5] + off,
                               atol=1e-12)
    h = 1e-5
    for t in (1.2, 1.9, 2.4):
        fd = (blend.derivatives(t + h) - blend.derivatives(t - h)) / (2 * h)
        np.testing.assert_allclose(fd[:-1], blend.derivatives(t)[1:], rtol=1e-6, atol=1e-5)
    np.testing.assert_array_equal(blend.derivatives(2.5), base.derivatives(2.5))
    # continuous to the snap where it hands over
    np.testing.assert_allclose(blend.derivatives(2.5 - 1e-9), base.derivatives(2.5), atol=1e-6)
    # a blend of a blend enters the base, not the blend
    assert EntryBlend(blend, 3.0, off, 1.0).base is base


def test_blend_refuses_a_bad_duration_or_offset():
    base = hover((0, 0, 1))
    with pytest.raises(ValueError, match="duration > 0"):
        EntryBlend(base, 0.0, np.zeros((5, 4)), 0.0)
    with pytest.raises(ValueError, match="finite rows of 4"):
        EntryBlend(base, 0.0, np.full((5, 4), np.nan), 1.0)
    with pytest.raises(ValueError, match="finite rows of 4"):
        EntryBlend(base, 0.0, np.zeros((5, 3)), 1.0)


def test_linear_transient_is_the_path_the_exact_loop_flies():
    """The planar UAV on its own model from a start offset: the outputs of the sampled loop are
    LinearTransient's ``y_d + e`` (the law's designed error ``e^{A t} z0``)."""
    P = PlanarUAVParams()
    ref = planar_hover(0.0, 1.5)
    ctl = PlanarUAVController(P, planar_uav_gains(poles=[-3, -4, -5, -6]), ref)
    x0 = ctl.feedforward(0.0).x + np.array([0.3, -0.2, 0, 0, 0, 0])
    run = simulate(plant=PlanarUAV(P), controller=ctl, x0=x0, t_final=2.0, dt=1e-3,
                   record_every=10)
    assert run.ok, run.message
    path = LinearTransient(ref, 0.0, ctl.closed_loop_matrix, run.error[0], ctl.error_layout)
    y = np.array([path.derivatives(t)[0] for t in run.t])
    np.testing.assert_allclose(run.x[:, :2], y, atol=1e-6)


def _quad_start(offset, params=QuadrotorParams()):
    ref = hover((0.0, 0.0, 1.0))
    x0 = flat_state(ref.derivatives(0.0), params).x.copy()
    x0[:3] += offset[:3]
    x0[6:10] = (0.0, 0.0, math.sin(0.5 * offset[3]), math.cos(0.5 * offset[3]))
    return ref, x0


def test_entry_starts_with_zero_error_and_lands_on_the_reference():
    P = QuadrotorParams()
    ref, x0 = _quad_start((1.2, -0.8, 0.5, 0.7), P)
    ctl = QuadrotorController(P, quadrotor_gains(poles=(-6, -7, -8, -9)), ref)
    T = ctl.enter(0.0, x0, mode="blend")
    assert 0.5 <= T < 5.0
    assert isinstance(ctl.reference, EntryBlend)
    assert np.abs(ctl.evaluate(0.0, x0, ctl.xi).error).max() <= 1e-12
    run = simulate(plant=Quadrotor(P), controller=ctl, x0=x0, t_final=T + 0.5, dt=1e-3,
                   mode="sampled", control_period=0.002, record_every=10)
    assert run.ok, run.message
    # on its own model the blend is flown to the sampled loop's accuracy (500 Hz: 2e-6 m; the
    # designed transient from x0 would have saturated), and it ends on the hover point
    assert np.abs(run.error[:, :4]).max() <= 1e-5
    np.testing.assert_allclose(run.x[-1, :3], (0.0, 0.0, 1.0), atol=1e-5)
    assert run.u[:, 0].max() <= P.u1_max and np.all(np.abs(run.u[:, 1:]) <= P.torque_max)


def test_entry_auto_keeps_the_designed_transient_where_it_can_be_flown():
    P = QuadrotorParams()
    ref, x0 = _quad_start((0.01, 0.0, 0.0, 0.0), P)
    ctl = QuadrotorController(P, quadrotor_gains(poles=(-2, -3, -4, -5)), ref)
    assert ctl.enter(0.0, x0) == 0.0
    assert ctl.reference is ref
    ref, x0 = _quad_start((3.0, 0.0, 0.0, 0.0), P)
    ctl = QuadrotorController(P, quadrotor_gains(poles=(-6, -7, -8, -9)), ref)
    assert ctl.enter(0.0, x0) > 0.0  # 3 m with these poles would saturate
    assert ctl.enter(0.0, x0, mode="direct") == 0.0 and ctl.reference is ref


def test_entry_refused_when_no_blend_stays_within_the_limits():
    P = QuadrotorParams()
    ref, x0 = _quad_start((2.0, 0.0, 0.0, 0.0), P)
    ctl = QuadrotorController(P, quadrotor_gains(poles=(-6, -7, -8, -9)), ref)
    with pytest.raises(InfeasibleReference, match="infeasible: .*torque"):
        ctl.enter(0.0, x0, mode="blend", duration=0.3)
    assert ctl.reference is ref
    with pytest.raises(ValueError, match="auto, blend or direct"):
        ctl.enter(0.0, x0, mode="sometimes")


def test_planar_uav_enters_through_the_blend_too():
    P = PlanarUAVParams()
    ref = planar_hover(0.0, 1.5)
    ctl = PlanarUAVController(P, planar_uav_gains(poles=[-6, -7, -8, -9]), ref)
    x0 = ctl.feedforward(0.0).x + np.array([2.0, -1.0, 0, 0, 0, 0])
    T = ctl.enter(0.0, x0)  # 2 m with these poles saturates: auto blends
    assert T > 0.0
    run = simulate(plant=PlanarUAV(P), controller=ctl, x0=x0, t_final=T + 0.5, dt=5e-4,
                   mode="sampled", control_period=0.002, record_every=10)
    assert run.ok, run.message
    assert np.abs(run.error[:, :2]).max() <= 1e-5
    np.testing.assert_allclose(run.x[-1, :2], (0.0, 1.5), atol=1e-5)
    assert run.u[:, 0].max() <= P.u1_max and np.abs(run.u[:, 1]).max() <= P.u2_max
