"""The quadrotor in 3-D: plant (Q48)–(Q50), flatness, the law (Q51)–(Q57) and its closed loops."""
from __future__ import annotations

import math

import numpy as np
import pytest
from scipy.spatial.transform import Rotation

from conftest import VerticalBob
from fblin_ros.laws.gains import GainError
from fblin_ros.laws.quadrotor import (DEFAULT_POLES, InfeasibleReference, QuadrotorController,
                                      quadrotor_dfl, quadrotor_dfl_scalar, quadrotor_gains)
from fblin_ros.laws.quadrotor_flatness import FlatnessError, flat_state, reference_feasibility
from fblin_ros.params.quadrotor import offset_state
from fblin_ros.plants.quadrotor import (Quadrotor, QuadrotorParamError, QuadrotorParams,
                                        odometry_to_state, rotation_matrix, state_to_odometry,
                                        yaw_of)
from fblin_ros.references.minsnap import minimum_snap_with_yaw, unwrap_yaw
from fblin_ros.references.quadrotor_refs import circle, figure_eight, hover, period
from fblin_ros.sim import ExitStatus, linear_error_prediction, simulate

#: a full inertia matrix (products of inertia), so a law that assumed a diagonal J would show
P = QuadrotorParams(J=((0.012, 0.001, -0.0005), (0.001, 0.014, 0.0003), (-0.0005, 0.0003, 0.022)))
RNG = np.random.default_rng(15)


def random_state(tilt_max: float = 1.0) -> np.ndarray:
    """A state with a tilt below ``tilt_max`` [rad] (away from the law's guards)."""
    while True:
        q = Rotation.random(random_state=RNG.integers(1 << 31)).as_quat()
        if Rotation.from_quat(q).as_matrix()[2, 2] > math.cos(tilt_max):
            break
    return np.concatenate([RNG.normal(size=3), RNG.normal(size=3), q, RNG.normal(size=3)])


def _any_limit(run) -> bool:
    return any(f["thrust_guard"] or f["tilt_guard"] or f["thrust_saturated"] or
               f["torque_saturated"] for f in run.flags)


def yaw_turned(x: np.ndarray, offset) -> np.ndarray:
    return offset_state(x, offset)


def Drop() -> VerticalBob:
    """``z = 3 + sin(4 t)`` (:class:`conftest.VerticalBob`) as an ``(x, y, z, ψ)`` reference."""
    return VerticalBob(dim=4, z=2)


# -- parameters and plant -------------------------------------------------------------------------

@pytest.mark.parametrize("kwargs, match", [
    ({"m": -1.0}, "m must be"), ({"J": (1.0, 2.0)}, "3 diagonal"),
    ({"J": ((1, 0.5, 0), (0, 1, 0), (0, 0, 1))}, "symmetric"),
    ({"J": (1.0, -1.0, 1.0)}, "positive definite"), ({"u1_max": 5.0}, "cannot even hover"),
    ({"torque_max": (1.0, 0.0, 1.0)}, "torque_max"), ({"drag": (-1.0, 0, 0)}, "drag"),
    ({"motor_time_constant": -0.1}, "motor_time_constant"), ({"g": float("nan")}, "gravity")])
def test_params_rejected_with_reason(kwargs, match):
    with pytest.raises(QuadrotorParamError, match=match):
        QuadrotorParams(**kwargs)


def test_dynamics_match_newton_euler_written_with_scipy_rotations():
    """(Q48)–(Q50) against an independent Newton–Euler model: scipy's rotation matrix, numpy's
    cross products, q̇ from Ṙ = R [ω]× (the quaternion derivative's rotation part)."""
    drag = (0.1, 0.2, 0.05)
    plant = Quadrotor(QuadrotorParams(J=P.J, drag=drag))
    J = P.inertia
    for _ in range(20):
        x = random_state(3.0)
        u = np.array([RNG.uniform(0, 20), *RNG.normal(size=3) * 0.3])
        R = Rotation.from_quat(x[6:10]).as_matrix()
        v, w = x[3:6], x[10:13]
        force = R @ [0, 0, u[0]] - R @ np.diag(drag) @ R.T @ v
        acc = force / P.m - [0, 0, P.g]
        w_dot = np.linalg.solve(J, u[1:] - np.cross(w, J @ w))
        xd = plant.dynamics(0.0, x, u)
        np.testing.assert_allclose(xd[:3], v, atol=1e-14)
        np.testing.assert_allclose(xd[3:6], acc, atol=1e-12)
        np.testing.assert_allclose(xd[10:13], w_dot, atol=1e-9)
        # d/dt R(q) = R [ω]×, by a small step of q along q̇
        h = 1e-7
        R1 = Rotation.from_quat(x[6:10] + h * xd[6:10]).as_matrix()
        hat = np.array([[0, -w[2], w[1]], [w[2], 0, -w[0]], [-w[1], w[0], 0]])
        np.testing.assert_allclose((R1 - R) / h, R @ hat, atol=2e-6)


def test_motor_lag_adds_four_states_that_follow_the_command():
    plant = Quadrotor(QuadrotorParams(motor_time_constant=0.05))
    assert plant.n_x == 17
    x = plant.hover_state((0, 0, 1))
    np.testing.assert_allclose(plant.dynamics(0.0, x, [P.m * P.g, 0, 0, 0]), 0.0, atol=1e-12)
    xd = plant.dynamics(0.0, x, [P.m * P.g + 1.0, 0.1, 0, 0])
    np.testing.assert_allclose(xd[13:15], [1.0 / 0.05, 0.1 / 0.05])
    assert xd[5] == 0.0     # the actual thrust has not moved yet


def test_clip_input_limits_and_nan_passthrough():
    plant = Quadrotor(P)
    np.testing.assert_array_equal(plant.clip_input([-3.0, 9.0, -9.0, 0.1]),
                                  [0.0, 1.0, -1.0, 0.1])
    np.testing.assert_array_equal(plant.clip_input([1e3, 0, 0, 9.0]), [P.u1_max, 0, 0, 0.5])
    assert np.isnan(plant.clip_input([np.nan, 0, 0, 0])[0])
    np.testing.assert_array_equal(Quadrotor(P, limits=False).clip_input([-3, 9, 0, 0]),
                                  [-3, 9, 0, 0])


def test_odometry_round_trip_and_body_frame_against_scipy():
    for _ in range(50):
        x = random_state(3.0)
        pos, quat, lin, ang = state_to_odometry(x)
        rot = Rotation.from_quat(quat)
        np.testing.assert_allclose(rot.apply(lin), x[3:6], atol=1e-12)   # REP-105: twist in base
        np.testing.assert_allclose(ang, x[10:13])
        np.testing.assert_allclose(odometry_to_state(pos, quat, lin, ang), x, atol=1e-12)
    assert yaw_of(rotation_matrix(*Rotation.from_euler("ZYX", [0.7, 0.3, -0.2]).as_quat())) == \
        pytest.approx(0.7, abs=1e-12)
    with pytest.raises(ValueError, match="non-zero"):
        odometry_to_state((0, 0, 0), (0, 0, 0, 0), (0, 0, 0), (0, 0, 0))
    with pytest.raises(ValueError, match="finite"):
        odometry_to_state((0, 0, 0), (0, 0, 0, 1), (0, float("nan"), 0), (0, 0, 0))


# -- gains ------------------------------------------------------------------------------------------

def test_gains_per_chain_and_the_14_by_14_closed_loop():
    g = quadrotor_gains()
    A = g.closed_loop_matrix()
    assert A.shape == (14, 14)
    expected = np.concatenate([np.repeat(DEFAULT_POLES, 3), [-3.0, -4.0]])
    np.testing.assert_allclose(np.sort(np.linalg.eigvals(A).real), np.sort(expected), atol=1e-6)
    g = quadrotor_gains(k=[[24, 50, 35, 10], [120, 154, 71, 14], [24, 50, 35, 10]], k_yaw=[4, 4])
    np.testing.assert_array_equal(g.yaw.k, [[4, 4]])
    with pytest.raises(GainError, match="k3·k2 > k1"):
        quadrotor_gains(k=[1, 5, 1, 1])
    with pytest.raises(GainError, match="> 0"):
        quadrotor_gains(k_yaw=[1.0, -1.0])
    with pytest.raises(GainError, match="negative real part"):
        quadrotor_gains(yaw_poles=[-1.0, 0.5])
    with pytest.raises(GainError, match="4 closed-loop poles"):
        quadrotor_gains(poles=[-1, -2, -3])
    with pytest.raises(GainError, match="not both"):
        quadrotor_gains(k=[1, 2, 3, 4], poles=[-1, -2, -3, -4])


# -- the law -----------------------------------------------------------------------------------------

def _scalar(x, xi, yd, g, thrust_min=0.1, r33_min=0.05):
    k = tuple(g.position.k.ravel()) + tuple(g.yaw.k.ravel())
    return quadrotor_dfl_scalar(x.tolist(), xi.tolist(), yd.ravel().tolist(), k, P.m,
                                [v for r in P.J for v in r], [v for r in P.J_inv for v in r],
                                P.g, thrust_min, r33_min)


def test_scalar_hot_path_matches_the_matrix_form():
    g = quadrotor_gains(k=[[24, 50, 35, 10], [120, 154, 71, 14], [10, 30, 30, 8]], k_yaw=[9, 5])
    for _ in range(50):
        x, xi, yd = random_state(1.2), np.array([RNG.uniform(2, 20), RNG.normal()]), \
            RNG.normal(size=(5, 4))
        u, xi_dot, z = quadrotor_dfl(x, xi, yd, g, P)
        us, xds, zs, tg, tiltg, _ = _scalar(x, xi, yd, g)
        assert not (tg or tiltg)
        np.testing.assert_allclose(us, u, rtol=1e-11, atol=1e-11)
        np.testing.assert_allclose(xds, xi_dot, rtol=1e-11, atol=1e-11)
        np.testing.assert_allclose(zs, z, atol=1e-12)


def test_law_gives_snap_and_yaw_acceleration_equal_to_v():
    """Apply the law's (τ, ü1) to the plant and differentiate the outputs numerically (central
    differences of p⃛ and ψ̇ along the closed-loop vector field): p⁽⁴⁾ = v_p, ψ̈ = v_ψ of (Q57)."""
    g = quadrotor_gains()
    ref = figure_eight(yaw_mode="rate", yaw_rate=0.4)
    ctl = QuadrotorController(P, g, ref, tilt_max=1.5)
    plant = Quadrotor(P, limits=False)

    def outputs(w):          # p⃛ from (Q51) and ψ̇ from (Q52): evaluate at zero reference
        x, xi = w[:13], w[13:]
        R = np.array(rotation_matrix(*x[6:10])).reshape(3, 3)
        jerk = R @ [xi[0] * x[11], -xi[0] * x[10], xi[1]] / P.m
        b1d = R @ np.cross(x[10:13], [1, 0, 0])
        n2 = R[0, 0] ** 2 + R[1, 0] ** 2
        return np.concatenate([jerk, [(R[0, 0] * b1d[1] - R[1, 0] * b1d[0]) / n2]])

    for _ in range(10):
        t = RNG.uniform(0, 10)
        x = random_state(0.8)
        xi = np.array([RNG.uniform(5, 15), RNG.normal()])
        ev = ctl.evaluate(t, x, xi)
        yd = ref.derivatives(t)
        e = ev.error
        k = g.position.k
        v_p = yd[4, :3] - (k[:, 0] * e[0:3] + k[:, 1] * e[4:7] + k[:, 2] * e[8:11]
                           + k[:, 3] * e[11:14])
        v_psi = yd[2, 3] - g.yaw.k[0] @ [e[3], e[7]]
        f = np.concatenate([plant.dynamics(t, x, ev.u), ev.xi_dot])
        w = np.concatenate([x, xi])
        h = 1e-6
        d = (outputs(w + h * f) - outputs(w - h * f)) / (2 * h)
        np.testing.assert_allclose(d[:3], v_p, rtol=1e-6, atol=1e-5)
        assert d[3] == pytest.approx(v_psi, rel=1e-6, abs=1e-5)


def test_feedforward_on_the_flat_state_is_the_flat_input():
    ref = figure_eight(yaw_mode="forward")
    ctl = QuadrotorController(P, quadrotor_gains(), ref)
    for t in np.linspace(0, 10, 11):
        fs = ctl.feedforward(t)
        assert yaw_of(fs.R.ravel()) == pytest.approx(math.remainder(ref.derivatives(t)[0, 3],
                                                                    math.tau), abs=1e-12)
        ev = ctl.evaluate(t, fs.x, fs.xi)
        np.testing.assert_allclose(ev.error, 0.0, atol=1e-12)
        np.testing.assert_allclose(ev.u, fs.u, atol=1e-12)
        np.testing.assert_allclose(ev.xi_dot, fs.xi_dot, atol=1e-12)


@pytest.mark.parametrize("ref", [figure_eight(yaw_mode="rate", yaw_rate=0.3),
                                 circle(omega=1.2, yaw_mode="forward"), hover((1, 2, 3), 0.5),
                                 minimum_snap_with_yaw([[1, 1, 2], [2, 0, 1.5]], [1.5, -2.8],
                                                       t_now=0.0,
                                                       current=hover((0, 0, 1)).derivatives(0))],
                         ids=["figure-eight", "circle-forward", "hover", "min-snap"])
def test_flat_state_is_consistent_with_the_dynamics(ref):
    """d/dt of the flat state (central differences) equals f(x_flat, u_flat); d/dt ξ = ξ̇."""
    plant = Quadrotor(P)
    h = 1e-5
    for t in np.linspace(0.33, 3.73, 7):
        fs = flat_state(ref.derivatives(t), P)
        fp, fm = flat_state(ref.derivatives(t + h), P), flat_state(ref.derivatives(t - h), P)
        np.testing.assert_allclose(plant.dynamics(t, fs.x, fs.u), (fp.x - fm.x) / (2 * h),
                                   atol=3e-5)
        np.testing.assert_allclose(fs.xi_dot, (fp.xi - fm.xi) / (2 * h), atol=3e-5)


def test_flat_state_singularities():
    d = np.zeros((5, 4))
    d[2, 2] = -P.g                               # free fall
    with pytest.raises(FlatnessError, match="zero thrust"):
        flat_state(d, P)
    d[2] = (5.0, 0.0, -P.g, 0.0)                 # thrust horizontal
    with pytest.raises(FlatnessError, match="horizontal"):
        flat_state(d, P)
    d[2] = (0.0, 0.0, -12.0, 0.0)                # down faster than g: negative thrust upright
    fs = flat_state(d, P)
    assert fs.u[0] < 0 and fs.R[2, 2] == pytest.approx(1.0)
    with pytest.raises(ValueError, match="shape"):
        flat_state(np.zeros((5, 3)), P)


# -- the closed loops -------------------------------------------------------------------------------

def test_offset_start_1m_30deg_follows_expm_A_t_z0():
    """Continuous loop from 1 m off and turned 30° in heading: z(t) = expm(A t) z0."""
    ref = figure_eight(center=(0, 0, 1.5), yaw_mode="rate", yaw_rate=0.2)
    ctl = QuadrotorController(P, quadrotor_gains(), ref)
    x0 = yaw_turned(ctl.feedforward(0.0).x, [1.0, 0.0, 0.0, math.radians(30)])
    run = simulate(plant=Quadrotor(P), controller=ctl, x0=x0, t_final=5.0, dt=1e-3)
    assert run.ok, run.message
    assert not _any_limit(run)
    z0 = run.error[0]
    np.testing.assert_allclose(z0[:4], [1.0, 0, 0, math.radians(30)], atol=1e-12)
    pred = linear_error_prediction(ctl.closed_loop_matrix, z0, run.t)
    dev = np.abs(run.error - pred).max() / np.linalg.norm(z0)
    print(f"1 m, 30° offset: max |z − expm(A t) z0| = {dev:.2e}·|z0| (|z0| = "
          f"{np.linalg.norm(z0):.3f}), |e(5 s)| = {np.abs(run.error[-1, :3]).max():.2e} m")
    assert dev <= 1e-6


@pytest.mark.parametrize("ref", [figure_eight(center=(0, 0, 1.5), yaw_mode="rate", yaw_rate=0.3),
                                 circle(center=(1, 0, 2), omega=1.0, yaw_mode="forward")],
                         ids=["figure-eight", "circle-forward"])
def test_flatness_initialised_trajectory_is_tracked_to_1e_9(ref):
    ctl = QuadrotorController(P, quadrotor_gains(), ref)
    x0 = ctl.feedforward(0.0).x
    run = simulate(plant=Quadrotor(P), controller=ctl, x0=x0, t_final=4.0, dt=1e-3,
                   record_every=10)
    assert run.ok, run.message
    np.testing.assert_allclose(run.xi[0], ctl.feedforward(0.0).xi)
    err = np.abs(run.error).max()
    print(f"on the trajectory ({type(ref).__name__}): max |z| = {err:.2e}")
    assert err <= 1e-9
    end = ctl.feedforward(run.t[-1])
    np.testing.assert_allclose(run.x[-1, [*range(6), 10, 11, 12]],
                               end.x[[*range(6), 10, 11, 12]], atol=1e-8)
    np.testing.assert_allclose(np.reshape(rotation_matrix(*run.x[-1, 6:10]), (3, 3)), end.R,
                               atol=1e-9)                   # q and −q: one attitude


def test_sampled_loop_error_is_order_dt():
    """Zero-order hold + Euler on ξ at 500 Hz: the position error against expm(A t) z0 stays
    small (the sampled loop the ROS lockstep run reproduces)."""
    ref = figure_eight(center=(0, 0, 1.5))
    ctl = QuadrotorController(P, quadrotor_gains(), ref)
    x0 = yaw_turned(ctl.feedforward(0.0).x, [1.0, 0, 0, math.radians(30)])
    run = simulate(plant=Quadrotor(P), controller=ctl, x0=x0, t_final=4.0, dt=1e-3,
                   mode="sampled", control_period=2e-3)
    assert run.ok, run.message
    pred = linear_error_prediction(ctl.closed_loop_matrix, run.error[0], run.t)
    dev = np.abs(run.error[:, :3] - pred[:, :3]).max()
    print(f"sampled at 500 Hz: max position deviation from expm = {dev:.2e} m")
    assert dev <= 2e-3


def test_min_snap_through_poses_with_yaw_is_tracked_inside_the_limits():
    start = hover((0, 0, 1), 0.0)
    ref = minimum_snap_with_yaw([[1, 1, 1.5], [2, 0, 2], [0, -1, 1]], [1.57, 3.1, -3.1],
                                t_now=0.0, current=start.derivatives(0.0), average_speed=1.0)
    # the headings are unwrapped: 3.1 → −3.1 turns 0.08 rad, not 6.2
    np.testing.assert_allclose(ref.waypoints[:, 3], unwrap_yaw([0, 1.57, 3.1, -3.1]))
    assert ref.waypoints[-1, 3] == pytest.approx(math.tau - 3.1)
    ctl = QuadrotorController(P, quadrotor_gains(), ref)
    report = ctl.check_reference(ref.t_start, ref.t_end)
    assert report.ok, report.reason
    run = simulate(plant=Quadrotor(P), controller=ctl, x0=ctl.feedforward(0.0).x,
                   t_final=ref.duration + 0.5, dt=1e-3, record_every=5)
    assert run.ok and not _any_limit(run)
    # knots off the 1 ms grid: an RK4 step straddling a knot, where the 5th derivative jumps,
    # leaves an O(dt²) local error in e⃛ (as for the planar UAV); the position stays exact
    print(f"min-snap with yaw: max |e| = {np.abs(run.error[:, :4]).max():.2e}, max |z| = "
          f"{np.abs(run.error).max():.2e}")
    assert np.abs(run.error[:, :4]).max() <= 1e-7
    assert np.abs(run.error).max() <= 1e-5
    np.testing.assert_allclose(run.x[-1, :3], [0, -1, 1], atol=1e-6)
    assert yaw_of(rotation_matrix(*run.x[-1, 6:10])) == pytest.approx(-3.1, abs=1e-6)


def test_negative_thrust_reference_is_refused_with_time_and_reason():
    ctl = QuadrotorController(P, quadrotor_gains(), hover(), thrust_min=1e-6)
    with pytest.raises(InfeasibleReference, match=r"infeasible: t = .* s: the reference needs "
                                                  r"thrust -.* N < "):
        ctl.set_reference(Drop(), check=(0.0, 2.0))
    report = reference_feasibility(Drop(), P, 0.0, 2.0)
    assert not report.ok and report.thrust_range[0] < 0
    steep = circle(radius=2.0, omega=3.0)
    rep = reference_feasibility(steep, P, 0.0, period(steep), tilt_max=math.radians(45))
    assert not rep.ok and "tilt" in rep.reason


@pytest.mark.parametrize("mode", ["continuous", "sampled"])
def test_negative_thrust_reference_flown_anyway_is_guarded_never_nan(mode):
    ctl = QuadrotorController(P, quadrotor_gains(), Drop())
    run = simulate(plant=Quadrotor(P), controller=ctl, x0=ctl.feedforward(0.0).x,
                   t_final=3.0, dt=1e-3, mode=mode)
    assert run.status is ExitStatus.COMPLETED, run.message
    assert np.all(np.isfinite(run.x)) and np.all(np.isfinite(run.u))
    assert any(f["thrust_guard"] for f in run.flags)
    assert run.xi[:, 0].min() > 0.9 * ctl.thrust_min


def test_safe_command_and_bad_configuration():
    ctl = QuadrotorController(P, quadrotor_gains(), hover())
    np.testing.assert_array_equal(ctl.safe_command(), [P.m * P.g, 0, 0, 0])
    np.testing.assert_array_equal(ctl.safe_command("zero"), [0, 0, 0, 0])
    with pytest.raises(ValueError, match="safe mode"):
        ctl.safe_command("land")
    with pytest.raises(ValueError, match="yaw"):
        QuadrotorController(P, quadrotor_gains(), circle().parts[0])   # (x, y) only: no yaw
    with pytest.raises(ValueError, match="tilt_max"):
        QuadrotorController(P, quadrotor_gains(), hover(), tilt_max=2.0)
    with pytest.raises(ValueError, match="thrust_min"):
        QuadrotorController(P, quadrotor_gains(), hover(), thrust_min=0.0)


def test_the_builder_reads_the_params_file_and_refuses_infeasible_references():
    import yaml

    from conftest import CONFIG
    from fblin_ros.params.quadrotor import (quadrotor_from_params, quadrotor_initial_state,
                                            quadrotor_plant_from_params)

    doc = yaml.safe_load((CONFIG / "quadrotor.yaml").read_text())
    ctl = quadrotor_from_params(doc["quadrotor_controller"]["ros__parameters"])
    assert ctl.reference_report.ok and ctl.params.J == QuadrotorParams().J
    sim = doc["quadrotor_sim"]["ros__parameters"]
    x0 = quadrotor_initial_state(sim)
    np.testing.assert_allclose(x0[:3] - ctl.feedforward(0.0).x[:3], [1.0, 0, 0], atol=1e-12)
    assert yaw_of(rotation_matrix(*x0[6:10])) == pytest.approx(math.radians(30), abs=1e-12)
    assert quadrotor_plant_from_params(sim).n_x == 13
    lagged = quadrotor_plant_from_params({**sim, "motor_time_constant": 0.03})
    assert lagged.n_x == 17 and quadrotor_initial_state(
        {**sim, "motor_time_constant": 0.03}).shape == (17,)
    with pytest.raises(ValueError, match=r"reference refused \(refuse_infeasible: true\): t = "):
        quadrotor_from_params({"reference": {"type": "circle", "omega": 6.0, "radius": 2.0}})
    with pytest.raises(ValueError, match="quadruples"):
        quadrotor_from_params({"reference": {"type": "min_snap", "waypoints": [0, 0, 1]}})
    with pytest.raises(ValueError, match="initial_state"):
        quadrotor_initial_state({"initial_state": [0.0, 1.0]})
