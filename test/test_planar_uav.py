"""Planar UAV: plant (48)–(50), flatness (2.3), the law (56)–(57) and its closed loops."""
from __future__ import annotations

import math

import numpy as np
import pytest

from scipy.spatial.transform import Rotation

from conftest import VerticalBob
from fblin_ros.laws.flatness import FlatnessError, flat_state, reference_feasibility
from fblin_ros.laws.gains import GainError, gains_from_poles
from fblin_ros.laws.planar_uav import (DEFAULT_POLES, PlanarUAVController, planar_uav_dfl,
                                       planar_uav_dfl_scalar, planar_uav_gains)
from fblin_ros.plants.planar_uav import (PlanarUAV, PlanarUAVParamError, PlanarUAVParams,
                                         odometry_to_state, roll_from_quaternion, state_to_odometry)
from fblin_ros.references.minsnap import MinimumSnap
from fblin_ros.references.planar_uav_refs import circle, figure_eight, hover, period
from fblin_ros.sim import ExitStatus, linear_error_prediction, simulate

P = PlanarUAVParams()
RNG = np.random.default_rng(7)


def _any_limit(run) -> bool:
    return any(f["thrust_guard"] or f["thrust_saturated"] or f["torque_saturated"]
               for f in run.flags)


# -- parameters and plant -------------------------------------------------------------------------

@pytest.mark.parametrize("kwargs, match", [
    ({"m": -1.0}, "m must be"), ({"J": 0.0}, "J must be"), ({"g": float("nan")}, "gravity"),
    ({"u1_max": 5.0}, "cannot even hover"), ({"u2_max": float("inf")}, "u2_max"),
    ({"m": "1"}, "m must be")])
def test_params_rejected_with_reason(kwargs, match):
    with pytest.raises(PlanarUAVParamError, match=match):
        PlanarUAVParams(**kwargs)


def test_dynamics_match_48_49_in_matrix_form():
    plant = PlanarUAV(P)
    for _ in range(20):
        x = RNG.normal(size=6)
        u = RNG.normal(size=2) * (5, 0.5)
        R = np.array([[math.cos(x[2]), -math.sin(x[2])], [math.sin(x[2]), math.cos(x[2])]])
        acc = (R @ [0.0, u[0]] + [0.0, -P.m * P.g]) / P.m
        expected = np.concatenate([x[3:], acc, [u[1] / P.J]])
        np.testing.assert_allclose(plant.dynamics(0.0, x, u), expected, atol=1e-12)


def test_clip_input_limits_and_nan_passthrough():
    plant = PlanarUAV(P)
    np.testing.assert_array_equal(plant.clip_input([-3.0, 9.0]), [0.0, P.u2_max])
    np.testing.assert_array_equal(plant.clip_input([1e3, -9.0]), [P.u1_max, -P.u2_max])
    np.testing.assert_array_equal(plant.clip_input([5.0, 0.1]), [5.0, 0.1])
    assert np.isnan(plant.clip_input([np.nan, 0.0])[0])
    np.testing.assert_array_equal(PlanarUAV(P, limits=False).clip_input([-3.0, 9.0]), [-3.0, 9.0])


def test_odometry_round_trip_and_body_frame_against_scipy_rotation():
    for _ in range(50):
        x = RNG.normal(size=6) * (3, 3, 2.5, 2, 2, 4)
        pos, quat, lin, ang = state_to_odometry(x)
        rot = Rotation.from_quat(quat)              # scalar-last (x, y, z, w), like ROS
        assert rot.as_euler("xyz")[0] == pytest.approx(math.remainder(x[2], 2 * math.pi))
        # REP-105: twist in base_link; world velocity = R · body velocity
        np.testing.assert_allclose(rot.apply(lin), [0.0, x[3], x[4]], atol=1e-12)
        np.testing.assert_allclose(ang, [x[5], 0, 0])
        back = odometry_to_state(pos, quat, lin, ang)
        x_wrapped = x.copy()
        x_wrapped[2] = math.remainder(x[2], 2 * math.pi)
        np.testing.assert_allclose(back, x_wrapped, atol=1e-12)


def test_roll_from_quaternion_ignores_small_yaw_pitch_and_rejects_bad_input():
    q = Rotation.from_euler("ZYX", [0.05, -0.03, 0.7]).as_quat()     # yaw, pitch, roll
    assert roll_from_quaternion(*q) == pytest.approx(0.7, abs=1e-12)
    assert roll_from_quaternion(*(2.0 * q)) == pytest.approx(0.7, abs=1e-12)   # not normalised
    with pytest.raises(ValueError, match="non-zero"):
        roll_from_quaternion(0.0, 0.0, 0.0, 0.0)
    with pytest.raises(ValueError, match="finite"):
        odometry_to_state((0, 0, 0), (0, 0, 0, 1), (0, float("nan"), 0), (0, 0, 0))


# -- gains ------------------------------------------------------------------------------------------

def test_gains_from_poles_real_and_complex_and_routh_hurwitz():
    g = planar_uav_gains()
    np.testing.assert_allclose(g.k[0], gains_from_poles(DEFAULT_POLES))
    poles = [-1 + 2j, -1 - 2j, -3, -4]
    g = planar_uav_gains(poles=poles)
    # the 8×8 A has each pole twice (once per axis): compare characteristic polynomials
    np.testing.assert_allclose(np.poly(g.closed_loop_matrix()), np.poly(np.repeat(poles, 2)).real,
                               rtol=1e-9, atol=1e-9)
    g = planar_uav_gains(k=[[24, 50, 35, 10], [120, 154, 71, 14]])      # per axis
    assert g.k.shape == (2, 4)
    with pytest.raises(GainError, match="k3·k2 > k1"):
        planar_uav_gains(k=[1, 5, 1, 1])
    with pytest.raises(GainError, match="k3·k2·k1"):
        planar_uav_gains(k=[10, 2, 3, 1])                   # 3 > 2, but 6 < 4 + 10
    with pytest.raises(GainError, match="> 0"):
        planar_uav_gains(k=[1, -1, 1, 1])
    with pytest.raises(GainError, match="negative real part"):
        planar_uav_gains(poles=[-1, -2, -3, 0.5])
    with pytest.raises(GainError, match="conjugate"):
        planar_uav_gains(poles=[-1 + 1j, -1 + 1j, -2, -3])
    with pytest.raises(GainError, match="4 closed-loop poles"):
        planar_uav_gains(poles=[-1, -2, -3])
    with pytest.raises(GainError, match="not both"):
        planar_uav_gains(k=[1, 2, 3, 4], poles=[-1, -2, -3, -4])


def test_routh_hurwitz_agrees_with_eigenvalues_on_random_gains():
    agree = 0
    for _ in range(300):
        k = RNG.uniform(0.01, 20.0, size=4)
        A = np.zeros((4, 4))
        A[:3, 1:] = np.eye(3)
        A[3] = -k
        eig_ok = bool(np.all(np.linalg.eigvals(A).real < 0))
        try:
            planar_uav_gains(k=k)
            rh_ok = True
        except GainError:
            rh_ok = False
        agree += rh_ok == eig_ok
    assert agree == 300


# -- flatness ---------------------------------------------------------------------------------------

@pytest.mark.parametrize("ref", [figure_eight(), circle(omega=1.2), hover(1.0, 2.0),
                                 MinimumSnap([[0, 1], [1, 2], [2, 1.5]], times=[0, 2, 4])])
def test_flat_state_is_consistent_with_the_dynamics(ref):
    """d/dt of the flat state (central differences) equals f(x_flat, u_flat); d/dt ξ = ξ̇."""
    plant = PlanarUAV(P)
    h = 1e-5
    for t in np.linspace(0.33, 3.73, 9):      # off the min-snap knots (crackle jumps there)
        fs = flat_state(ref.derivatives(t), P)
        fp, fm = flat_state(ref.derivatives(t + h), P), flat_state(ref.derivatives(t - h), P)
        xdot_fd = (fp.x - fm.x) / (2 * h)
        np.testing.assert_allclose(plant.dynamics(t, fs.x, fs.u), xdot_fd, atol=2e-5)
        np.testing.assert_allclose(fs.xi_dot, (fp.xi - fm.xi) / (2 * h), atol=2e-5)
        np.testing.assert_allclose(fs.xi[0], fs.u[0])


def test_flat_state_branches_and_singularity():
    d = np.zeros((5, 2))
    d[2] = (0.0, -12.0)                                    # accelerate down at 12 m/s² > g
    up = flat_state(d, P, branch="upright")
    pos = flat_state(d, P, branch="positive")
    assert up.u[0] < 0 and abs(up.x[2]) <= math.pi / 2
    assert pos.u[0] > 0 and abs(abs(pos.x[2]) - math.pi) < 1e-12
    d[2] = (0.0, -P.g)                                     # free fall
    with pytest.raises(FlatnessError, match="zero thrust"):
        flat_state(d, P)
    with pytest.raises(ValueError, match="shape"):
        flat_state(np.zeros((3, 2)), P)
    with pytest.raises(ValueError, match="branch"):
        flat_state(np.zeros((5, 2)), P, branch="sideways")


# -- the law -----------------------------------------------------------------------------------------

def test_scalar_hot_path_matches_matrix_form_of_56():
    g = planar_uav_gains(k=[[24, 50, 35, 10], [120, 154, 71, 14]])
    for _ in range(50):
        x = RNG.normal(size=6)
        xi = np.array([RNG.uniform(2, 20), RNG.normal()])
        yd = RNG.normal(size=(5, 2))
        u, xi_dot, z = planar_uav_dfl(x, xi, yd, g, P)
        u1, u2, d1, d2, zs, guard = planar_uav_dfl_scalar(x.tolist(), xi.tolist(),
                                                          yd.ravel().tolist(),
                                                          g.k.ravel().tolist(), P.m, P.J, P.g, 0.1)
        assert not guard
        np.testing.assert_allclose([u1, u2], u, rtol=1e-12, atol=1e-12)
        np.testing.assert_allclose([d1, d2], xi_dot, rtol=1e-12, atol=1e-12)
        np.testing.assert_allclose(zs, z, atol=1e-12)


def test_law_gives_snap_equal_to_v_by_53():
    """Feed (u2, ü1) into (53) (written independently of (56)): y⁽⁴⁾ = v of (57)."""
    g = planar_uav_gains()
    ref = figure_eight()
    ctl = PlanarUAVController(P, g, ref)
    for _ in range(20):
        t = RNG.uniform(0, 10)
        x = RNG.normal(size=6)
        xi = np.array([RNG.uniform(2, 20), RNG.normal()])
        ev = ctl.evaluate(t, x, xi)
        yd = ref.derivatives(t)
        e = ev.error.reshape(4, 2)
        v = yd[4] - np.einsum("ij,ji->i", g.k, e)
        x3, w = x[2], x[5]
        u2, u1dd = ev.u[1], ev.xi_dot[1]
        acc3 = u2 / P.J
        body = np.array([-2 * xi[1] * w - xi[0] * acc3, u1dd - xi[0] * w * w])   # (53)
        R = np.array([[math.cos(x3), -math.sin(x3)], [math.sin(x3), math.cos(x3)]])
        np.testing.assert_allclose(R @ body / P.m, v, rtol=1e-10, atol=1e-10)


def test_feedforward_on_the_flat_state_is_the_flat_input():
    ref = figure_eight()
    ctl = PlanarUAVController(P, planar_uav_gains(), ref)
    for t in np.linspace(0, 10, 11):
        fs = ctl.feedforward(t)
        ev = ctl.evaluate(t, fs.x, fs.xi)
        np.testing.assert_allclose(ev.error, 0.0, atol=1e-12)
        np.testing.assert_allclose(ev.u, fs.u, atol=1e-12)
        np.testing.assert_allclose(ev.xi_dot, fs.xi_dot, atol=1e-12)


def test_controller_rejects_bad_configuration():
    g = planar_uav_gains()
    with pytest.raises(ValueError, match="2-D reference"):
        PlanarUAVController(P, g, hover(order=2))
    with pytest.raises(ValueError, match="thrust_min"):
        PlanarUAVController(P, g, hover(), thrust_min=0.0)
    with pytest.raises(ValueError, match="thrust_min"):
        PlanarUAVController(P, g, hover(), thrust_min=1e3)
    from fblin_ros.laws.gains import ChainGains
    with pytest.raises(GainError, match="shape"):
        PlanarUAVController(P, ChainGains(np.array([[1.0, 2.0]] * 2)), hover())


# -- closed loops ---------------------------------------------------------------------------------------

@pytest.mark.parametrize("ref", [figure_eight(), circle(center=(0, 2), radius=1.0, omega=1.0)],
                         ids=["figure-eight", "circle"])
def test_figure_eight_from_the_flat_state_is_tracked_to_1e_6_over_a_full_loop(ref):
    ctl = PlanarUAVController(P, planar_uav_gains(), ref)
    x0 = ctl.feedforward(0.0).x
    run = simulate(plant=PlanarUAV(P), controller=ctl, x0=x0, t_final=period(ref), dt=1e-3,
                   record_every=10)
    assert run.ok, run.message
    assert not _any_limit(run)
    np.testing.assert_allclose(run.xi[0], ctl.feedforward(0.0).xi)
    err = np.abs(run.error).max()
    print(f"{type(ref).__name__} on the trajectory: max |z| = {err:.2e}")
    assert err <= 1e-6
    # the whole state stays on the flat state, through the full loop
    np.testing.assert_allclose(run.x[-1], ctl.feedforward(run.t[-1]).x, atol=1e-6)
    assert np.linalg.norm(run.x[-1, :2] - x0[:2]) < 1e-3                # and the loop closes


@pytest.mark.parametrize("offset", [
    (1.0, 0.0, 0.0, 0.0, 0.0, 0.0),                     # 1 m off along world y
    (0.0, -1.0, 0.0, 0.0, 0.0, 0.0),                    # 1 m low
    (0.6, 0.8, 0.15, -0.3, 0.2, 0.5)])                  # 1 m off diagonally, tilted and moving
def test_offset_start_follows_expm_A_t_z0_while_no_limit_is_active(offset):
    ref = figure_eight()
    ctl = PlanarUAVController(P, planar_uav_gains(), ref)
    x0 = ctl.feedforward(0.0).x + offset
    run = simulate(plant=PlanarUAV(P), controller=ctl, x0=x0, t_final=10.0, dt=1e-3)
    assert run.ok, run.message
    assert not _any_limit(run)
    np.testing.assert_allclose(run.error[0][:2], offset[:2], atol=1e-12)
    pred = linear_error_prediction(ctl.closed_loop_matrix, run.error[0], run.t)
    dev = np.abs(run.error - pred).max()
    print(f"offset {offset}: max |z − expm(A t) z0| = {dev:.2e}, final |e| = "
          f"{np.abs(run.error[-1, :2]).max():.2e} m")
    assert dev <= 1e-4
    assert np.abs(run.error[-1, :2]).max() < 1e-3


@pytest.mark.parametrize("period, bound", [(1e-3, 1e-3), (1e-2, 1e-2)])
def test_sampled_loop_error_is_order_dt(period, bound):
    """Zero-order hold + Euler on ξ at the controller tick: the position error against expm(A t) z0
    stays below the stated bound (measured 3.3e-4 m at 1 kHz and 3.3e-3 m at 100 Hz)."""
    ref = figure_eight()
    ctl = PlanarUAVController(P, planar_uav_gains(), ref)
    x0 = ctl.feedforward(0.0).x.copy()
    x0[0] += 1.0
    run = simulate(plant=PlanarUAV(P), controller=ctl, x0=x0, t_final=10.0, dt=1e-3,
                   mode="sampled", control_period=period)
    assert run.ok, run.message
    pred = linear_error_prediction(ctl.closed_loop_matrix, run.error[0], run.t)
    dev = np.abs(run.error[:, :2] - pred[:, :2]).max()
    print(f"sampled at {1 / period:.0f} Hz: max position deviation from expm = {dev:.2e} m")
    assert dev <= bound
    assert np.abs(run.error[-1, :2]).max() < 5 * bound


WAYPOINTS = [[0, 1], [1.5, 2.5], [3, 1.5], [4, 3], [5.5, 1]]


@pytest.mark.parametrize("timing, bound", [
    ({"times": [0, 2, 4, 6, 8]}, 1e-6),
    # knots off the 1 ms grid: an RK4 step straddles a knot where the 5th derivative (crackle)
    # jumps, so the integrator's local error there is O(dt²) in e⃛ (measured 1.2e-6; the position
    # error stays at 5e-9 m). Not a law error: with knots on the grid it is 7e-11.
    ({"average_speed": 1.0}, 2e-6)])
def test_minimum_snap_through_5_waypoints_is_tracked_inside_the_thrust_limits(timing, bound):
    ref = MinimumSnap(WAYPOINTS, **timing)
    ctl = PlanarUAVController(P, planar_uav_gains(), ref)
    report = ctl.check_reference(ref.t_start, ref.t_end)
    assert report.ok, report.reason
    assert 0 < report.thrust_range[0] < report.thrust_range[1] < P.u1_max
    x0 = ctl.feedforward(ref.t_start).x
    np.testing.assert_allclose(x0, [0, 1, 0, 0, 0, 0], atol=1e-12)   # starts at rest, level
    run = simulate(plant=PlanarUAV(P), controller=ctl, x0=x0, t_final=ref.duration + 1.0,
                   dt=1e-3, record_every=5)
    assert run.ok, run.message
    assert not _any_limit(run)
    print(f"min-snap {timing}: thrust {run.u[:, 0].min():.3f}..{run.u[:, 0].max():.3f} N, "
          f"|u2| <= {np.abs(run.u[:, 1]).max():.3f} N·m, max |z| = {np.abs(run.error).max():.2e}")
    assert 0 < run.u[:, 0].min() and run.u[:, 0].max() < P.u1_max
    assert np.abs(run.u[:, 1]).max() < P.u2_max
    assert np.abs(run.error[:, :2]).max() <= 1e-7
    assert np.abs(run.error).max() <= bound
    np.testing.assert_allclose(run.x[-1], [5.5, 1, 0, 0, 0, 0], atol=1e-6)


def test_negative_thrust_reference_is_refused_by_the_check():
    ctl = PlanarUAVController(P, planar_uav_gains(), VerticalBob())
    report = ctl.check_reference(0.0, 2.0)
    assert not report.ok
    assert report.thrust_range[0] < 0
    assert "thrust" in report.reason and "t = " in report.reason


@pytest.mark.parametrize("mode", ["continuous", "sampled"])
def test_negative_thrust_reference_run_anyway_is_guarded_and_reported_never_nan(mode):
    ctl = PlanarUAVController(P, planar_uav_gains(), VerticalBob())
    x0 = ctl.feedforward(0.0).x
    run = simulate(plant=PlanarUAV(P), controller=ctl, x0=x0, t_final=5.0, dt=1e-3, mode=mode)
    assert run.status is ExitStatus.COMPLETED, run.message
    assert np.all(np.isfinite(run.x)) and np.all(np.isfinite(run.u)) and np.all(np.isfinite(run.xi))
    assert any(f["thrust_guard"] for f in run.flags)
    assert run.u[:, 0].min() >= 0.0 and run.u[:, 0].max() <= P.u1_max     # sim-side limits
    assert run.xi[:, 0].min() > 0.9 * ctl.thrust_min


def test_free_fall_at_start_initialises_xi_at_the_hover_thrust():
    class FreeFall:
        dim, order = 2, 4

        def derivatives(self, t):
            d = np.zeros((5, 2))
            d[0, 1] = 10 - 0.5 * P.g * t * t
            d[1, 1] = -P.g * t
            d[2, 1] = -P.g
            return d

    ctl = PlanarUAVController(P, planar_uav_gains(), FreeFall())
    np.testing.assert_allclose(ctl.initial_compensator(0.0, np.zeros(6)), [P.hover_thrust, 0.0])
    run = simulate(plant=PlanarUAV(P), controller=ctl, x0=np.array([0, 10, 0, 0, 0, 0.0]),
                   t_final=1.0, dt=1e-3)
    assert np.all(np.isfinite(run.u))


def test_update_clamps_xi_at_the_guard():
    ctl = PlanarUAVController(P, planar_uav_gains(), hover())
    np.testing.assert_allclose(ctl.constrain_compensator(np.array([-1.0, -5.0])),
                               [ctl.thrust_min, 0.0])
    np.testing.assert_allclose(ctl.constrain_compensator(np.array([-1.0, 3.0])),
                               [ctl.thrust_min, 3.0])
    np.testing.assert_allclose(ctl.constrain_compensator(np.array([5.0, -3.0])), [5.0, -3.0])


def test_feasibility_report_flags_torque_and_thrust_ceiling():
    fast = figure_eight(omega=3.0, a=2.0, b=2.0)
    rep = reference_feasibility(fast, P, 0.0, period(fast))
    assert not rep.ok and ("u1_max" in rep.reason or "torque" in rep.reason)
    rep = reference_feasibility(figure_eight(), P, 0.0, period(figure_eight()))
    assert rep.ok and rep.reason == ""


# -- references ----------------------------------------------------------------------------------------

@pytest.mark.parametrize("ref", [figure_eight(center=(1, 2), a=1.5, b=1.0, omega=0.7, phase=0.3),
                                 circle(center=(0, 2), radius=0.8, omega=-1.1, phase=1.0),
                                 hover(0.5, 1.0, order=6)])
def test_reference_derivatives_are_consistent_by_central_differences(ref):
    h = 1e-5
    for t in (0.0, 0.7, 3.1):
        d = ref.derivatives(t)
        assert d.shape == (ref.order + 1, 2)
        fd = (ref.derivatives(t + h) - ref.derivatives(t - h)) / (2 * h)
        np.testing.assert_allclose(fd[:-1], d[1:], atol=1e-7 * max(1.0, np.abs(d).max()))


def test_figure_eight_and_circle_shapes():
    f8 = figure_eight(center=(0, 1.5), a=1.0, b=0.8, omega=0.6)
    pts = np.array([f8.derivatives(t)[0] for t in np.linspace(0, period(f8), 400)])
    assert pts[:, 0].max() == pytest.approx(1.0, abs=1e-4)
    assert pts[:, 1].max() == pytest.approx(1.9, abs=1e-4)
    c = circle(center=(1, 2), radius=0.5)
    for t in (0.0, 1.0, 2.0):
        assert np.linalg.norm(c.derivatives(t)[0] - (1, 2)) == pytest.approx(0.5)
    with pytest.raises(ValueError, match="radius"):
        circle(radius=0.0)
    with pytest.raises(ValueError, match="order"):
        figure_eight(order=-1)
    with pytest.raises(ValueError, match="center"):
        figure_eight(center=(0, 1, 2))


def test_mass_mismatch_leaves_the_predicted_hover_offset():
    """No integral action: with the vehicle 10 % heavier than the model, hover settles where
    (57) balances the model's acceleration estimate ë = ξ1/m_model − g = g (m/m_model − 1)
    against k0 e: e_z = −(k2/k0) g (m/m_model − 1). Faster poles (larger k0/k2) shrink it."""
    gains = planar_uav_gains()
    k0, k2 = gains.k[1, 0], gains.k[1, 2]
    for scale in (1.1, 0.95):
        heavy = PlanarUAV(PlanarUAVParams(m=scale * P.m, J=scale * P.J))
        ctl = PlanarUAVController(P, gains, hover(0.0, 1.5))
        run = simulate(plant=heavy, controller=ctl, x0=np.array([0, 1.5, 0, 0, 0, 0.0]),
                       t_final=25.0, dt=2e-3, record_every=50)
        assert run.ok
        expected = -(k2 / k0) * P.g * (scale - 1.0)
        print(f"mass × {scale}: hover offset {run.error[-1, 1]:+.4f} m, predicted {expected:+.4f} m")
        assert run.error[-1, 1] == pytest.approx(expected, abs=1e-4)
        assert abs(run.error[-1, 0]) < 1e-9
        assert run.xi[-1, 0] == pytest.approx(scale * P.m * P.g, rel=1e-6)


# -- the controller's validated reference and safe command; the ROS-free builder --------------------

def test_set_reference_checks_and_refuses_an_infeasible_reference_keeping_the_current_one():
    from fblin_ros.laws.planar_uav import InfeasibleReference

    ctl = PlanarUAVController(P, planar_uav_gains(), hover())
    current = ctl.reference
    with pytest.raises(InfeasibleReference, match="infeasible: t = .*thrust") as err:
        ctl.set_reference(VerticalBob(), check=(0.0, 2.0))
    assert not err.value.report.ok and err.value.report.thrust_range[0] < 0
    assert ctl.reference is current and ctl.reference_report is None
    with pytest.raises(ValueError, match="4th"):
        ctl.set_reference(hover(order=3))
    assert ctl.reference is current
    report = ctl.set_reference(VerticalBob(), check=(0.0, 2.0), refuse_infeasible=False)
    assert not report.ok and ctl.reference_report is report        # flown anyway, reported
    report = ctl.set_reference(figure_eight(), check=(0.0, period(figure_eight())))
    assert report.ok and ctl.reference_report is report
    assert report.thrust_range[0] < P.m * P.g < report.thrust_range[1]


def test_safe_command_is_hover_or_zero():
    ctl = PlanarUAVController(P, planar_uav_gains(), hover())
    np.testing.assert_array_equal(ctl.safe_command("hover"), [P.m * P.g, 0.0])
    np.testing.assert_array_equal(ctl.safe_command(), [P.m * P.g, 0.0])
    np.testing.assert_array_equal(ctl.safe_command("zero"), [0.0, 0.0])
    with pytest.raises(ValueError, match="safe mode"):
        ctl.safe_command("land")


def test_the_builder_reads_its_defaults_from_the_law_and_refuses_infeasible_references():
    from fblin_ros.params.planar_uav import (PLANAR_UAV_CONTROLLER_PARAMS, planar_uav_from_params,
                                             planar_uav_initial_state,
                                             planar_uav_plant_from_params)

    specs = {s.name: s for s in PLANAR_UAV_CONTROLLER_PARAMS}
    assert tuple(specs["poles"].default) == DEFAULT_POLES
    assert (specs["mass"].default, specs["thrust_max"].default) == (P.m, P.u1_max)
    ctl = planar_uav_from_params()
    assert ctl.params == P and ctl.thrust_min == pytest.approx(0.05 * P.m * P.g)
    np.testing.assert_allclose(ctl.gains.k, planar_uav_gains().k)
    ref = figure_eight()
    for t in (0.0, 1.7):
        np.testing.assert_array_equal(ctl.reference.derivatives(t), ref.derivatives(t))
    assert ctl.reference_report.ok
    with pytest.raises(ValueError, match=r"reference refused \(refuse_infeasible: true\): t = "):
        planar_uav_from_params({"reference": {"type": "circle", "omega": 4.0}})
    flown = planar_uav_from_params({"refuse_infeasible": False,
                                    "reference": {"type": "circle", "omega": 4.0}})
    assert not flown.reference_report.ok and isinstance(flown.reference, type(circle()))
    plant = planar_uav_plant_from_params({"mass": 2.0, "thrust_max": 40.0})
    assert plant.params.m == 2.0 and plant.params.u1_max == 40.0
    x0 = planar_uav_initial_state({"start_on_reference": True,
                                   "initial_offset": [0.5, 0, 0, 0, 0, 0]})
    np.testing.assert_allclose(x0, ctl.feedforward(0.0).x + [0.5, 0, 0, 0, 0, 0], atol=1e-12)
    with pytest.raises(ValueError, match="initial_state"):
        planar_uav_initial_state({"initial_state": [0.0, 1.0]})
