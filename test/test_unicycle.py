"""Unicycle tracking by dynamic feedback linearization (lecture 2.2.1, (42)–(47)), without ROS.

The closed loops run in ``sim.py``: the continuous loop must reproduce ``expm(A t) z0`` to
integrator precision, the sampled loop within the O(T) bound stated below.
"""
from __future__ import annotations

import math

import numpy as np
import pytest

from fblin_ros.laws.gains import ChainGains, GainError
from fblin_ros.laws.hold import HoldConfig
from fblin_ros.laws.unicycle import (
    DEFAULT_POLES,
    UnicycleController,
    UnicycleFeedforward,
    UnicycleGains,
    UnicycleLimitsConfig,
    feedforward,
    feedforward_state,
    unicycle_dfl,
)
from fblin_ros.plants.unicycle import Unicycle, UnicycleLimits, rate_limit, wrap_angle
from fblin_ros.references.base import Reference
from fblin_ros.references.planar import (
    Circle,
    FigureEight,
    PathSpline,
    StopAndRestart,
    StraightLine,
    times_from_speed,
)
from fblin_ros.integrate import rk4_step
from fblin_ros.sim import ExitStatus, simulate, linear_error_prediction

RNG = np.random.default_rng(20261213)


def offset_start(ref, distance=0.5, direction_deg=90.0, heading_deg=30.0, reverse=False):
    """``x_d(0)`` moved ``distance`` [m] at ``direction_deg`` from the path tangent, yaw turned."""
    xd = feedforward_state(ref.derivatives(0.0), reverse)
    a = xd[2] + math.radians(direction_deg)
    return xd + np.array([distance * math.cos(a), distance * math.sin(a),
                          math.radians(heading_deg)])


def flags(run, name):
    return np.array([f[name] for f in run.flags], dtype=bool)


# ------------------------------------------------------------------------------------------
# plant (42)
# ------------------------------------------------------------------------------------------
def test_rk4_on_the_plant_matches_the_exact_arc():
    plant = Unicycle()
    for _ in range(20):
        x = RNG.normal(size=3)
        u = RNG.normal(size=2) * (1.0, 2.0)
        xr = x.copy()
        for _ in range(100):
            xr = rk4_step(lambda t, w: plant.dynamics(t, w, u), 0.0, xr, 0.01)
        np.testing.assert_allclose(xr, Unicycle.exact_step(x, u, 1.0), atol=1e-9)
    # the straight-line branch of the exact solution
    np.testing.assert_allclose(Unicycle.exact_step(np.zeros(3), np.array([1.0, 0.0]), 2.0),
                               [2.0, 0.0, 0.0])


def test_plant_limits_clip_and_ramp():
    lim = UnicycleLimits(max_speed=1.0, max_turn_rate=2.0, max_accel=0.5, max_angular_accel=4.0)
    plant = Unicycle(lim)
    np.testing.assert_allclose(plant.clip_input(np.array([3.0, -5.0])), [1.0, -2.0])
    np.testing.assert_allclose(Unicycle().clip_input(np.array([3.0, -5.0])), [3.0, -5.0])
    u_applied = np.zeros(2)
    for _ in range(10):  # 0.1 s at 0.5 m/s² → 0.05 m/s; 4 rad/s² → 0.4 rad/s
        u_applied = rate_limit(np.array([3.0, 5.0]), u_applied, 0.01, lim)
    np.testing.assert_allclose(u_applied, [0.05, 0.4])
    for _ in range(1000):
        u_applied = rate_limit(np.array([3.0, 5.0]), u_applied, 0.01, lim)
    np.testing.assert_allclose(u_applied, [1.0, 2.0])  # never beyond the speed limits
    np.testing.assert_allclose(rate_limit(np.array([0.3, 0.1]), np.zeros(2), 0.01,
                                          UnicycleLimits()), [0.3, 0.1])


@pytest.mark.parametrize("bad", [dict(max_speed=0.0), dict(max_turn_rate=-1.0),
                                 dict(max_accel=float("nan")), dict(max_angular_accel="fast")])
def test_plant_limits_reject_bad_values(bad):
    with pytest.raises(ValueError, match=next(iter(bad))):
        UnicycleLimits(**bad)


def test_wrap_angle():
    for a in RNG.uniform(-20, 20, size=50):
        w = wrap_angle(a)
        assert -math.pi <= w < math.pi
        assert math.isclose(math.cos(w), math.cos(a), abs_tol=1e-12)
        assert math.isclose(math.sin(w), math.sin(a), abs_tol=1e-12)


# ------------------------------------------------------------------------------------------
# references
# ------------------------------------------------------------------------------------------
ANALYTIC = [
    Circle(center=(1.0, -2.0), radius=1.5, omega=0.7, phase=0.3),
    Circle(radius=0.8, omega=-1.1),
    FigureEight(center=(0.5, 0.5), a=2.0, b=1.0, omega=0.4, phase=0.2),
    StraightLine((1.0, 2.0), (0.3, -0.4)),
    StopAndRestart(start=(1.0, 1.0), heading=0.4, speed=0.6, ramp=1.5, cruise=2.0, dwell=1.0),
    StopAndRestart(heading=-1.0, speed=0.4, ramp=1.0, cruise=1.0, dwell=0.5, radius=-1.2),
]


def _numeric_derivatives(ref, t, h=1e-5):
    y = lambda tt: ref.derivatives(tt)[0]  # noqa: E731
    d1 = (y(t + h) - y(t - h)) / (2 * h)
    d2 = (y(t + h) - 2 * y(t) + y(t - h)) / h**2
    return d1, d2


@pytest.mark.parametrize("ref", ANALYTIC, ids=lambda r: type(r).__name__)
def test_reference_derivatives_match_finite_differences(ref):
    assert isinstance(ref, Reference) and ref.dim == 2 and ref.order == 2
    for t in RNG.uniform(0.05, 20.0, size=25):
        d = ref.derivatives(t)
        assert d.shape == (3, 2)
        d1, d2 = _numeric_derivatives(ref, t)
        np.testing.assert_allclose(d[1], d1, atol=1e-7)
        np.testing.assert_allclose(d[2], d2, atol=2e-4)
        np.testing.assert_array_equal(d.ravel(), np.array(ref.flat(t)))


@pytest.mark.parametrize("ref", [Circle(radius=1.3, omega=0.9, phase=0.1, order=4),
                                 FigureEight(a=1.5, b=2.5, omega=0.6, order=4),
                                 StraightLine((0, 1), (2, 3), order=4)],
                         ids=lambda r: type(r).__name__)
def test_higher_order_derivatives_are_consistent(ref):
    """Each row is the derivative of the row above (central differences)."""
    h = 1e-5
    for t in RNG.uniform(0, 10, size=10):
        d, dp, dm = ref.derivatives(t), ref.derivatives(t + h), ref.derivatives(t - h)
        assert d.shape == (5, 2)
        np.testing.assert_allclose((dp[:-1] - dm[:-1]) / (2 * h), d[1:], atol=1e-6)
        r2 = type(ref).__new__(type(ref))
        r2.__dict__.update(ref.__dict__, order=2)
        np.testing.assert_allclose(r2.derivatives(t), d[:3], atol=1e-12)


def test_figure_eight_never_stops():
    ref = FigureEight(a=2.0, b=2.0, omega=0.3)
    t = np.linspace(0, 2 * math.pi / 0.3, 20001)
    speed = np.array([math.hypot(*ref.derivatives(tt)[1]) for tt in t])
    assert speed.min() > 0.2  # the minimum of ω·√(a² cos² θ + b² cos² 2θ) for a = b = 2
    np.testing.assert_allclose(ref.derivatives(t[-1])[0], ref.derivatives(0.0)[0], atol=1e-12)


def test_stop_and_restart_profile():
    ref = StopAndRestart(speed=0.5, ramp=2.0, cruise=3.0, dwell=3.0, cycles=2)
    assert ref.period == 10.0
    # rest at the start, in the dwell and after the last cycle
    for t in (-1.0, 0.0, 7.5, 9.99, 20.0, 100.0):
        assert ref.stopped(t)
        np.testing.assert_array_equal(ref.derivatives(t)[1:], 0.0)
    assert not ref.stopped(3.0)
    np.testing.assert_allclose(ref.derivatives(5.0)[1], [0.5, 0.0])
    np.testing.assert_allclose(ref.derivatives(10.0)[0], [2.5, 0.0], atol=1e-12)
    np.testing.assert_allclose(ref.derivatives(100.0)[0], [5.0, 0.0], atol=1e-12)
    # position, velocity and acceleration continuous at every phase boundary
    for tb in (0.0, 2.0, 5.0, 7.0, 10.0, 12.0, 15.0, 17.0, 20.0):
        left, right = ref.derivatives(tb - 1e-9), ref.derivatives(tb + 1e-9)
        np.testing.assert_allclose(left, right, atol=1e-7)


def test_times_from_speed():
    t = times_from_speed([0, 3, 3], [0, 4, 5], speed=2.0, t0=10.0)
    np.testing.assert_allclose(t, [10.0, 12.5, 13.0])
    with pytest.raises(ValueError, match="speed"):
        times_from_speed([0, 1], [0, 1], speed=0.0)


@pytest.mark.parametrize("kind", ["rest", "natural"])
def test_path_spline_interpolates_and_is_c2(kind):
    t = np.array([0.0, 1.0, 2.5, 3.0, 4.5, 6.0])
    x = np.array([0.0, 1.0, 2.0, 2.2, 3.0, 2.0])
    y = np.array([0.0, 0.5, 1.0, 2.0, 2.5, 4.0])
    ref = PathSpline(t + 100.0, x, y, kind=kind)
    assert isinstance(ref, Reference) and ref.order == 2
    for ti, xi, yi in zip(t + 100.0, x, y):
        np.testing.assert_allclose(ref.derivatives(ti)[0], [xi, yi], atol=1e-12)
    # C2 at every knot and at both ends (where the hold / tangent extension starts)
    for tk in t + 100.0:
        np.testing.assert_allclose(ref.derivatives(tk - 1e-9), ref.derivatives(tk + 1e-9),
                                   atol=1e-6)
    # derivatives are those of the interpolant (finite differences inside the intervals)
    for tt in RNG.uniform(100.05, 105.95, size=20):
        d1, d2 = _numeric_derivatives(ref, tt, h=1e-4)
        np.testing.assert_allclose(ref.derivatives(tt)[1], d1, atol=1e-6)
        np.testing.assert_allclose(ref.derivatives(tt)[2], d2, atol=1e-4)
    before, after = ref.derivatives(90.0), ref.derivatives(110.0)
    if kind == "rest":
        np.testing.assert_allclose(before, [[0, 0], [0, 0], [0, 0]], atol=1e-12)
        np.testing.assert_allclose(after, [[2, 4], [0, 0], [0, 0]], atol=1e-12)
    else:
        end = ref.derivatives(106.0)
        np.testing.assert_allclose(after[0], end[0] + 4.0 * end[1], atol=1e-9)
        np.testing.assert_allclose(after[2], [0, 0], atol=1e-12)


def test_path_spline_agrees_with_scipy():
    from scipy.interpolate import CubicSpline, make_interp_spline

    t = np.array([0.0, 0.7, 1.9, 3.0])
    pts = np.array([[0.0, 0.0], [1.0, 0.2], [1.5, 1.0], [1.0, 2.0]])
    z = np.zeros(2)
    quintic = make_interp_spline(t, pts, k=5, bc_type=([(1, z), (2, z)], [(1, z), (2, z)]))
    cubic = CubicSpline(t, pts, bc_type="natural")
    for kind, spl in (("rest", quintic), ("natural", cubic)):
        ref = PathSpline(t, pts[:, 0], pts[:, 1], kind=kind)
        for tt in np.linspace(0.001, 2.999, 37):
            expected = np.array([spl(tt), spl(tt, 1), spl(tt, 2)])
            np.testing.assert_allclose(ref.derivatives(tt), expected, atol=1e-10)


def test_path_spline_with_two_points_is_a_rest_to_rest_move():
    ref = PathSpline([0.0, 2.0], [0.0, 1.0], [0.0, 0.0])
    np.testing.assert_allclose(ref.derivatives(1.0)[0], [0.5, 0.0], atol=1e-12)
    assert ref.derivatives(1.0)[1][0] > 0


@pytest.mark.parametrize("args, match", [
    (([0.0, 1.0, 1.0], [0, 1, 2], [0, 1, 2]), "strictly increase"),
    (([0.0, 1.0], [0, 1, 2], [0, 1]), "equal lengths"),
    (([0.0], [0.0], [0.0]), "at least 2"),
    (([0.0, 1.0], [0.0, float("nan")], [0.0, 1.0]), "finite"),
])
def test_path_spline_rejects_bad_input(args, match):
    with pytest.raises(ValueError, match=match):
        PathSpline(*args)
    with pytest.raises(ValueError, match="kind"):
        PathSpline([0, 1], [0, 1], [0, 1], kind="linear")


@pytest.mark.parametrize("make, match", [
    (lambda: Circle(radius=0.0), "radius"),
    (lambda: Circle(omega=0.0), "omega"),
    (lambda: Circle(center=(0.0, float("inf"))), "center"),
    (lambda: FigureEight(a=-1.0), "a, b"),
    (lambda: StraightLine(start=(1, 2, 3)), "start"),
    (lambda: StopAndRestart(ramp=0.0), "ramp"),
    (lambda: StopAndRestart(speed=-1.0), "speed"),
    (lambda: StopAndRestart(radius=0.0), "radius"),
    (lambda: StopAndRestart(cycles=0), "cycles"),
    (lambda: Circle(order=-1), "order"),
])
def test_references_reject_bad_parameters(make, match):
    with pytest.raises(ValueError, match=match):
        make()


# ------------------------------------------------------------------------------------------
# the laws
# ------------------------------------------------------------------------------------------
def test_feedforward_forward_and_reverse():
    ref = Circle(radius=2.0, omega=0.5, phase=0.0)  # at t=0: at (2, 0) moving along +y
    th, u1, u2 = feedforward(ref.derivatives(0.0))
    assert math.isclose(th, math.pi / 2) and math.isclose(u1, 1.0) and math.isclose(u2, 0.5)
    th, u1, u2 = feedforward(ref.derivatives(0.0), reverse=True)
    assert math.isclose(th, -math.pi / 2) and math.isclose(u1, -1.0) and math.isclose(u2, 0.5)
    np.testing.assert_allclose(feedforward_state(ref.derivatives(0.0)), [2.0, 0.0, math.pi / 2])


def test_feedforward_turn_rate_is_the_heading_rate():
    """u2d = d/dt atan2(ẏ2d, ẏ1d) (docs/theory.md errata 5), checked by differencing the heading."""
    ref = FigureEight(a=2.0, b=1.5, omega=0.5)
    h = 1e-6
    for t in RNG.uniform(0, 12.0, size=30):
        _, _, u2 = feedforward(ref.derivatives(t))
        thp = feedforward(ref.derivatives(t + h))[0]
        thm = feedforward(ref.derivatives(t - h))[0]
        assert u2 == pytest.approx(wrap_angle(thp - thm) / (2 * h), abs=1e-6)
        assert feedforward(ref.derivatives(t), reverse=True)[2] == pytest.approx(u2, abs=1e-12)


def test_feedforward_at_rest_is_finite():
    th, u1, u2 = feedforward(np.zeros((3, 2)))
    assert (th, u1, u2) == (0.0, 0.0, 0.0)
    th, u1, u2 = feedforward([[0, 0], [0, 0], [0.0, 1.0]])  # starting to move along +y
    assert math.isclose(th, math.pi / 2) and u1 == 0.0 and u2 == 0.0
    with pytest.raises(ValueError, match="reference"):
        feedforward(np.zeros((2, 2)))


def test_dfl_solves_the_lecture_system_43():
    """(45)–(46) agree with solving (43) [[c, −s ξ], [s, c ξ]] (ξ̇, u2) = v by numpy."""
    gains = UnicycleGains(kp=[[2.0, 0.3], [-0.2, 1.5]], kd=[[2.5, 0.0], [0.4, 3.0]])
    for _ in range(50):
        x = RNG.normal(size=3) * (2.0, 2.0, 3.0)
        xi = RNG.choice([-1, 1]) * RNG.uniform(0.1, 2.0)
        ref = RNG.normal(size=(3, 2))
        (u1, u2), xi_dot = unicycle_dfl(x, xi, ref, gains)
        c, s = math.cos(x[2]), math.sin(x[2])
        e = x[:2] - ref[0]
        ed = xi * np.array([c, s]) - ref[1]
        v = ref[2] - gains.kp @ e - gains.kd @ ed
        expected = np.linalg.solve(np.array([[c, -s * xi], [s, c * xi]]), v)
        assert u1 == xi
        np.testing.assert_allclose([xi_dot, u2], expected, rtol=1e-12, atol=1e-12)


def test_dfl_refuses_the_singularity():
    with pytest.raises(ValueError, match="singular"):
        unicycle_dfl([0, 0, 0], 0.0, np.zeros((3, 2)), UnicycleGains(1.0, 2.0))
    with pytest.raises(ValueError, match="singular"):
        unicycle_dfl([0, 0, 0], float("nan"), np.zeros((3, 2)), UnicycleGains(1.0, 2.0))


def test_gains_forms_agree_and_bad_gains_are_rejected():
    g = UnicycleGains.from_poles(DEFAULT_POLES)
    np.testing.assert_allclose(g.kp, 2.25 * np.eye(2))
    np.testing.assert_allclose(g.kd, 3.0 * np.eye(2))
    chain = ChainGains(np.array([[2.25, 3.0], [2.25, 3.0]]))
    np.testing.assert_allclose(g.closed_loop_matrix(), chain.closed_loop_matrix())
    np.testing.assert_allclose(UnicycleGains([2.25, 2.25], [3, 3]).kp, g.kp)
    np.testing.assert_allclose(UnicycleGains.from_natural_frequency(1.5, 1.0).kd, g.kd)
    np.testing.assert_allclose(np.sort(g.eigenvalues().real), [-1.5] * 4, atol=1e-6)
    per_axis = UnicycleGains.from_poles([[-1, -2], [-3, -4]])
    np.testing.assert_allclose(np.diag(per_axis.kp), [2, 12])
    np.testing.assert_allclose(np.diag(per_axis.kd), [3, 7])
    with pytest.raises(GainError, match="Hurwitz"):
        UnicycleGains(kp=[1.0, -1.0], kd=[2.0, 2.0])
    with pytest.raises(GainError, match="Hurwitz"):
        UnicycleGains(kp=1.0, kd=0.0)
    with pytest.raises(GainError, match="2×2"):
        UnicycleGains(kp=[1.0, 2.0, 3.0], kd=1.0)
    with pytest.raises(GainError, match="finite"):
        UnicycleGains(kp=float("nan"), kd=1.0)
    with pytest.raises(GainError, match="negative real part"):
        UnicycleGains.from_poles([1.0, -1.0])
    with pytest.raises(GainError, match="second-order"):
        UnicycleGains.from_chain(ChainGains(np.array([[1.0, 3.0, 3.0]] * 2)))


@pytest.mark.parametrize("bad, match", [
    (dict(xi_min=0.0), "xi_min"), (dict(max_speed=0.01), "exceed"),
    (dict(max_turn_rate=-1.0), "max_turn_rate"), (dict(stop_radius=-0.1), "stop_radius"),
])
def test_controller_limits_reject_bad_values(bad, match):
    with pytest.raises(ValueError, match=match):
        UnicycleLimitsConfig(**bad)


def test_controller_rejects_a_reference_it_cannot_use():
    class Scalar:
        dim, order = 1, 2

        def derivatives(self, t):
            return np.zeros((3, 1))

    with pytest.raises(ValueError, match="planar"):
        UnicycleController(Scalar())


def test_initial_compensator_is_the_feedforward_speed_never_zero():
    ctl = UnicycleController(Circle(radius=2.0, omega=0.5))
    ctl.reset(0.0, np.zeros(3))
    np.testing.assert_allclose(ctl.xi, [1.0])
    rev = UnicycleController(Circle(radius=2.0, omega=0.5),
                             limits=UnicycleLimitsConfig(reverse=True))
    rev.reset(0.0, np.zeros(3))
    np.testing.assert_allclose(rev.xi, [-1.0])
    rest = UnicycleController(StopAndRestart(), limits=UnicycleLimitsConfig(xi_min=0.07))
    rest.reset(5.0, np.zeros(3))  # the reference starts at rest: ξ0 = ξ_min, not 0
    np.testing.assert_allclose(rest.xi, [0.07])
    fast = UnicycleController(Circle(radius=5.0, omega=1.0),
                              limits=UnicycleLimitsConfig(max_speed=2.0))
    fast.reset(0.0, np.zeros(3))
    np.testing.assert_allclose(fast.xi, [2.0])
    np.testing.assert_allclose(fast.constrain_compensator(np.array([-3.0])), [0.05])
    np.testing.assert_allclose(rev.constrain_compensator(np.array([0.3])), [-0.05])


def test_robot_at_rest_and_reference_at_rest_gives_a_finite_zero_command():
    ctl = UnicycleController(StraightLine((0, 0), (0, 0)))
    ctl.reset(0.0, np.zeros(3))
    ev = ctl.update(0.0, np.zeros(3))
    assert ev.status["standstill"] and ev.status["reference_stopped"]
    np.testing.assert_array_equal(ev.u, [0.0, 0.0])
    for t in np.arange(0.01, 1.0, 0.01):
        ev = ctl.update(t, np.zeros(3))
        assert np.all(np.isfinite(ev.u)) and np.all(ev.u == 0)
    assert ctl.xi[0] == pytest.approx(0.05)


# ------------------------------------------------------------------------------------------
# closed loops (sim.py)
# ------------------------------------------------------------------------------------------
@pytest.mark.parametrize("reverse", [False, True], ids=["forward", "reverse"])
def test_feedforward_alone_tracks_a_figure_eight_from_the_trajectory(reverse):
    """x(0) = x_d(0), perfect model, no feedback: the error stays ≤ 1e-6 over a whole period."""
    ref = FigureEight(a=2.0, b=2.0, omega=0.3)
    x0 = feedforward_state(ref.derivatives(0.0), reverse)
    run = simulate(plant=Unicycle(), controller=UnicycleFeedforward(ref, reverse=reverse), x0=x0,
                   t_final=2 * math.pi / 0.3, dt=5e-3)
    assert run.status is ExitStatus.COMPLETED
    assert np.abs(run.error).max() <= 1e-6
    assert np.all(np.sign(run.u[:, 0]) == (-1 if reverse else 1))


@pytest.mark.parametrize("direction_deg, heading_deg", [(90, 30), (-90, -30), (180, 30), (0, -30)])
def test_dfl_error_follows_the_linear_error_dynamics(direction_deg, heading_deg):
    """Offset start (0.5 m, 30°): z(t) = expm(A t) z0 to ≤ 1e-4 while ξ stays off its bound,
    and the position error is below 1 mm by 10 s with the default gains."""
    ref = FigureEight(a=2.0, b=2.0, omega=0.3)
    ctl = UnicycleController(ref)
    x0 = offset_start(ref, 0.5, direction_deg, heading_deg)
    run = simulate(plant=Unicycle(), controller=ctl, x0=x0, t_final=12.0, dt=2e-3)
    assert run.status is ExitStatus.COMPLETED
    bound = flags(run, "xi_at_bound") | flags(run, "saturated") | flags(run, "standstill")
    assert not bound.any(), "the default gains keep ξ away from ξ_min on this start"
    pred = linear_error_prediction(ctl.closed_loop_matrix, run.error[0], run.t)
    assert np.abs(run.error - pred).max() <= 1e-4
    assert np.linalg.norm(run.error[0, :2]) == pytest.approx(0.5)
    late = run.t >= 10.0
    assert np.linalg.norm(run.error[late, :2], axis=1).max() < 1e-3
    assert np.all(run.xi[:, 0] >= 0.05)


def test_dfl_in_reverse_follows_the_linear_error_dynamics():
    ref = Circle(radius=2.0, omega=0.4)
    ctl = UnicycleController(ref, limits=UnicycleLimitsConfig(reverse=True))
    x0 = offset_start(ref, 0.5, 90, 30, reverse=True)
    run = simulate(plant=Unicycle(), controller=ctl, x0=x0, t_final=12.0, dt=2e-3)
    assert run.ok and not flags(run, "xi_at_bound").any()
    assert np.all(run.u[:, 0] < 0)  # it really drives backwards
    pred = linear_error_prediction(ctl.closed_loop_matrix, run.error[0], run.t)
    assert np.abs(run.error - pred).max() <= 1e-4
    assert np.linalg.norm(run.error[run.t >= 10.0, :2], axis=1).max() < 1e-3


def test_dfl_with_coupled_gain_matrices_follows_expm():
    """Full 2×2 k_p, k_d (Hurwitz, not diagonal): the error is still exactly ż = A z."""
    gains = UnicycleGains(kp=[[2.0, 0.5], [-0.5, 2.0]], kd=[[3.0, 0.2], [0.0, 2.8]])
    ref = FigureEight(a=2.0, b=2.0, omega=0.3)
    ctl = UnicycleController(ref, gains=gains)
    run = simulate(plant=Unicycle(), controller=ctl, x0=offset_start(ref, 0.3, 90, 20),
                   t_final=10.0, dt=2e-3)
    assert run.ok and not flags(run, "xi_at_bound").any()
    pred = linear_error_prediction(gains.closed_loop_matrix(), run.error[0], run.t)
    assert np.abs(run.error - pred).max() <= 1e-4


def test_dfl_tracks_a_path_spline_exactly_once_on_it():
    """A stamped path (absolute times), natural cubic: z = expm(A t) z0 in the continuous loop."""
    t = 50.0 + np.array([0.0, 3.0, 6.0, 9.0, 12.0])
    ref = PathSpline(t, [0.0, 1.0, 2.5, 3.0, 2.0], [0.0, 0.8, 0.6, 1.8, 3.0], kind="natural")
    ctl = UnicycleController(ref, absolute_time=True)
    xd = feedforward_state(ref.derivatives(50.0))
    x0 = xd + np.array([0.0, 0.2, 0.3])
    run = simulate(plant=Unicycle(), controller=ctl, x0=x0, t_final=12.0, dt=1e-3, t0=50.0)
    assert run.ok and not flags(run, "xi_at_bound").any()
    pred = linear_error_prediction(ctl.closed_loop_matrix, run.error[0], run.t)
    assert np.abs(run.error - pred).max() <= 1e-4


# The sampled loop (a ROS loop: one update per state, command held for T = control_period),
# compared with expm(A t) z0 at the controller's ticks on this start (0.5 m, −30°):
# * hold="zoh": max deviation measured 0.74–0.79 · T · |z0| for T = 5–40 ms (first order);
# * hold="midpoint" (the law half a period ahead on the plain command's arc) and "predictive"
#   (default: half a period ahead of the closed loop predicted with (42) and ξ): 6.1–6.2 · T² ·
#   |z0|, T measured from the stamps (the first tick, with no interval yet, holds the plain
#   command: that tick's O(T²) kick is most of the deviation); the steady lag after 10 s is
#   6.6 µm (midpoint) and 4.4 µm (predictive) at 100 Hz (zoh: 1.1 mm).
def _sampled(period, **kw):
    ref = FigureEight(a=2.0, b=2.0, omega=0.3)
    ctl = UnicycleController(ref, **kw)
    run = simulate(plant=Unicycle(), controller=ctl, x0=offset_start(ref, 0.5, 270, -30),
                   t_final=12.0, dt=1e-3, mode="sampled", control_period=period,
                   record_every=int(round(period / 1e-3)))
    assert run.ok
    pred = linear_error_prediction(ctl.closed_loop_matrix, run.error[0], run.t)
    dev = np.abs(run.error - pred).max()
    lag = np.linalg.norm(run.error[run.t >= 10.0, :2], axis=1).max()
    return dev, np.linalg.norm(run.error[0]), lag


def test_sampled_loop_with_a_zero_order_hold_is_first_order_in_the_period():
    dev, z0, lag = _sampled(0.02, hold="zoh")
    dev_half, _, lag_half = _sampled(0.01, hold="zoh")
    assert dev <= 1.0 * 0.02 * z0 and dev_half <= 1.0 * 0.01 * z0
    assert 1.8 < dev / dev_half < 2.2
    assert lag_half < 0.15 * 0.01  # 1.1 mm at 100 Hz


@pytest.mark.parametrize("hold, lag_bound", [("midpoint", 0.1), ("predictive", 0.05)])
def test_sampled_loop_with_a_predicted_hold_is_second_order_in_the_period(hold, lag_bound):
    dev, z0, lag = _sampled(0.02, hold=hold)
    dev_half, _, lag_half = _sampled(0.01, hold=hold)
    print(f"{hold}: deviation {dev / (0.02**2 * z0):.2f}, {dev_half / (0.01**2 * z0):.2f} · T² "
          f"|z0|; steady lag {lag:.2e} m at 50 Hz, {lag_half:.2e} m at 100 Hz")
    assert dev <= 8.0 * 0.02**2 * z0 and dev_half <= 8.0 * 0.01**2 * z0
    assert 3.5 < dev / dev_half < 4.5
    assert lag_half < lag_bound * 0.01**2 and lag < lag_bound * 0.02**2


def test_hold_options_are_validated():
    with pytest.raises(ValueError, match="hold"):
        UnicycleController(Circle(), hold="foh")
    with pytest.raises(ValueError, match="max_gap"):
        UnicycleController(Circle(), hold=HoldConfig(max_gap=-0.01))


def test_xi_bound_is_hit_reported_and_survived():
    """Starting 1.5 m ahead of the reference the law wants to stop: ξ hits ξ_min, is reported,
    never crosses it, and the robot still converges (around a loop)."""
    ref = Circle(radius=3.0, omega=0.2)
    ctl = UnicycleController(ref, limits=UnicycleLimitsConfig(max_turn_rate=3.0))
    x0 = offset_start(ref, 1.5, 0, 0)
    run = simulate(plant=Unicycle(), controller=ctl, x0=x0, t_final=40.0, dt=2e-3,
                   mode="sampled", control_period=0.01)
    assert run.ok
    assert flags(run, "xi_at_bound").any()
    assert np.all(run.xi[:, 0] >= 0.05 - 1e-15) and np.all(run.u[:, 0] >= 0.0)
    assert np.abs(run.u[:, 1]).max() <= 3.0
    assert np.linalg.norm(run.error[-1, :2]) < 1e-3


@pytest.mark.parametrize("radius", [math.inf, 2.0], ids=["line", "arc"])
@pytest.mark.parametrize("mode", ["continuous", "sampled"])
@pytest.mark.parametrize("start", ["on", "off"])
def test_stop_and_restart_stays_bounded(radius, mode, start):
    """Three stop/restart cycles: no NaN, commands within limits, at rest in every dwell, and
    tracking again by the end of every cruise."""
    ref = StopAndRestart(speed=0.5, ramp=2.0, cruise=3.0, dwell=3.0, radius=radius, cycles=3)
    limits = UnicycleLimitsConfig(max_speed=1.0, max_turn_rate=2.0, xi_min=0.05,
                                  stop_radius=0.05)
    ctl = UnicycleController(ref, limits=limits)
    x0 = np.zeros(3) if start == "on" else np.array([-0.3, 0.2, 0.5])
    run = simulate(plant=Unicycle(), controller=ctl, x0=x0, t_final=3 * ref.period + 5.0,
                   dt=2e-3, mode=mode, control_period=0.02)
    assert run.status is ExitStatus.COMPLETED
    assert np.all(np.isfinite(run.u)) and np.all(np.isfinite(run.xi))
    assert np.abs(run.u[:, 0]).max() <= 1.0 and np.abs(run.u[:, 1]).max() <= 2.0
    moving = run.u[:, 0] != 0.0
    assert np.all(run.u[moving, 0] >= 0.05 - 1e-4)  # never creeping below ξ_min
    err = np.linalg.norm(run.error[:, :2], axis=1)
    assert err.max() <= np.linalg.norm(x0[:2]) + 0.05
    for k in range(3):
        cruise_end = np.searchsorted(run.t, k * ref.period + ref.ramp + ref.cruise)
        assert err[cruise_end] < 3e-3
        dwell = (run.t > (k + 1) * ref.period - 1.0) & (run.t < (k + 1) * ref.period - 0.01)
        np.testing.assert_array_equal(run.u[dwell], 0.0)  # standing still, not circling
        assert np.all(flags(run, "standstill")[dwell])
        assert err[dwell].max() < limits.stop_radius


def test_sampled_loop_with_a_sim_side_speed_limit_reports_no_nan():
    """The drive clips what the controller asks (plant.clip_input): still bounded and finite."""
    ref = FigureEight(a=2.0, b=2.0, omega=0.3)
    ctl = UnicycleController(ref)
    plant = Unicycle(UnicycleLimits(max_speed=0.8, max_turn_rate=1.0))
    run = simulate(plant=plant, controller=ctl, x0=offset_start(ref, 1.0, 90, 60), t_final=30.0,
                   dt=1e-3, mode="sampled", control_period=0.01)
    assert run.ok
    assert np.abs(run.u[:, 0]).max() <= 0.8 and np.abs(run.u[:, 1]).max() <= 1.0
    assert np.linalg.norm(run.error[-1, :2]) < 1e-2


def test_a_gap_in_the_stamps_restarts_xi_from_the_feedforward():
    ref = Circle(radius=2.0, omega=0.5)
    ctl = UnicycleController(ref, hold=HoldConfig(max_gap=0.5))
    x0 = feedforward_state(ref.derivatives(0.0)) + np.array([0.3, 0.0, 0.0])
    ctl.reset(0.0, x0)
    for t in np.arange(0.0, 1.0, 0.01):
        ctl.update(t, x0)  # the robot does not move: ξ winds towards what the law wants
    assert ctl.xi[0] != pytest.approx(1.0, abs=1e-3)
    ev = ctl.update(5.0, x0)  # 4 s without a state
    assert ctl.n_restarts == 1
    assert ctl.xi[0] == pytest.approx(1.0)  # |u1d| = R ω
    assert np.all(np.isfinite(ev.u))
    assert ev.status["hold_fallback"]  # and that update held the plain law
    with pytest.raises(ValueError, match="max_gap"):
        UnicycleController(ref, hold=HoldConfig(max_gap=0.0))


def test_new_gains_take_effect_at_once():
    ref = FigureEight()
    ctl = UnicycleController(ref)
    x = offset_start(ref, 0.5, 90, 30)
    ctl.reset(0.0, x)
    before = ctl.evaluate(0.0, x, ctl.xi)
    g = UnicycleGains.from_poles([-3.0, -3.0])
    ctl.set_gains(g)
    after = ctl.evaluate(0.0, x, ctl.xi)
    np.testing.assert_allclose(ctl.closed_loop_matrix, g.closed_loop_matrix())
    assert not np.allclose(before.u, after.u)
    (u1, u2), xi_dot = unicycle_dfl(x, ctl.xi[0], ref.derivatives(0.0), g)
    np.testing.assert_allclose(after.u, [u1, u2])
    np.testing.assert_allclose(after.xi_dot, [xi_dot])


def test_a_path_that_starts_at_rest_starts_xi_at_its_bound_and_is_followed():
    """The 'rest' spline starts with ẏ_d = 0: ξ0 = ξ_min; the robot stands, then leaves with
    the reference and arrives at the last point at rest."""
    t = np.array([0.0, 4.0, 8.0, 12.0])
    ref = PathSpline(t, [0.0, 1.0, 2.0, 2.0], [0.0, 0.5, 0.5, 1.5], kind="rest")
    ctl = UnicycleController(ref, limits=UnicycleLimitsConfig(max_turn_rate=3.0))
    x0 = np.array([0.0, 0.0, math.atan2(0.5, 1.0)])
    run = simulate(plant=Unicycle(), controller=ctl, x0=x0, t_final=16.0, dt=1e-3,
                   mode="sampled", control_period=0.01)
    assert run.ok
    assert run.xi[0, 0] == pytest.approx(0.05)
    assert flags(run, "standstill")[0]
    err = np.linalg.norm(run.error[:, :2], axis=1)
    assert err.max() < 0.06
    np.testing.assert_allclose(run.x[-1, :2], [2.0, 1.5], atol=0.05)
    np.testing.assert_array_equal(run.u[-1], 0.0)  # arrived and standing still


def test_yaw_from_quaternion_is_the_heading_of_base_link_x():
    from scipy.spatial.transform import Rotation

    from fblin_ros.plants.unicycle import quaternion_from_yaw, yaw_from_quaternion

    for _ in range(50):
        yaw, pitch, roll = RNG.uniform(-math.pi, math.pi), RNG.uniform(-1.2, 1.2), \
            RNG.uniform(-1.0, 1.0)
        R = Rotation.from_euler("ZYX", [yaw, pitch, roll])
        qx, qy, qz, qw = R.as_quat() * RNG.uniform(0.5, 3.0)  # not of unit norm
        x_axis = R.as_matrix()[:, 0]
        assert yaw_from_quaternion(qx, qy, qz, qw) == pytest.approx(
            math.atan2(x_axis[1], x_axis[0]), abs=1e-12)
        assert yaw_from_quaternion(*quaternion_from_yaw(yaw)) == pytest.approx(yaw, abs=1e-12)
    with pytest.raises(ValueError, match="zero or not finite"):
        yaw_from_quaternion(0.0, 0.0, 0.0, 0.0)
    with pytest.raises(ValueError, match="zero or not finite"):
        yaw_from_quaternion(0.0, 0.0, float("nan"), 1.0)
    with pytest.raises(ValueError, match="vertical"):
        q = Rotation.from_euler("Y", -math.pi / 2).as_quat()
        yaw_from_quaternion(*q)


def test_noisy_odometry_keeps_the_error_at_the_noise_level():
    """1 mm / 0.5° Gaussian noise on every odometry at 100 Hz: the DFL differentiates nothing
    (ẏ comes from ξ and the yaw), so the tracking error stays at the noise level."""
    ref = FigureEight(a=2.0, b=2.0, omega=0.3)
    ctl = UnicycleController(ref)
    rng = np.random.default_rng(7)
    sigma = np.array([1e-3, 1e-3, math.radians(0.5)])

    def measure(t, x):
        return x + rng.normal(0.0, sigma)

    run = simulate(plant=Unicycle(), controller=ctl, x0=offset_start(ref, 0.5, 90, 30),
                   t_final=25.0, dt=1e-3, mode="sampled", control_period=0.01, measure=measure,
                   record_every=10)
    assert run.ok
    xd = np.array([ref.derivatives(t)[0] for t in run.t])
    true_err = np.linalg.norm(run.x[:, :2] - xd, axis=1)
    late = run.t >= 10.0
    rms = float(np.sqrt(np.mean(true_err[late] ** 2)))
    assert rms < 2e-3, rms  # measured 0.4–0.7 mm over seeds 7–9
    assert not flags(run, "xi_at_bound").any()


def test_a_reset_controller_repeats_its_run_exactly():
    ref = FigureEight()
    ctl = UnicycleController(ref)
    kw = dict(plant=Unicycle(), controller=ctl, x0=offset_start(ref, 0.3, 90, 10), t_final=3.0,
              dt=1e-3, mode="sampled", control_period=0.01)
    first = simulate(**kw)
    second = simulate(**kw)
    np.testing.assert_array_equal(first.u, second.u)
    np.testing.assert_array_equal(first.xi, second.xi)


def test_reference_heading_matches_the_feedforward_and_survives_rest():
    for ref in ANALYTIC[:3]:
        for t in (0.0, 1.3, 7.7):
            assert ref.heading(t) == pytest.approx(feedforward(ref.derivatives(t))[0], abs=1e-12)
            assert wrap_angle(ref.heading(t, reverse=True) - ref.heading(t) - math.pi) == \
                pytest.approx(0.0, abs=1e-12)
    s = StopAndRestart(heading=0.7, radius=3.0)
    assert s.heading(0.0) == 0.0  # at rest and not accelerating: no direction
    assert s.heading(1e-3) == pytest.approx(0.7, abs=1e-6)  # leaving along its heading
    assert StraightLine((0, 0), (0, 0)).heading(5.0) == 0.0


def test_path_timing_keeps_stamps_or_times_the_points_at_a_speed():
    """``time_path``: the knots a nav_msgs/Path becomes (the node only reads the message)."""
    from fblin_ros.references.planar import time_path

    xy = [(0, 0), (1, 0), (1, 1)]
    t, x, y = time_path(xy, [10.0, 12.0, 15.0], t0=9.0, t_now=0.5, speed=1.0)
    np.testing.assert_allclose(t, [1.0, 3.0, 6.0])                 # stamps − t0
    np.testing.assert_allclose(np.c_[x, y], xy)
    # not all stamped: the current reference position first, repeats dropped, timed at speed
    t, x, y = time_path([(1, 0), (1, 0), (1, 2)], [0.0, 1.0, 2.0], t0=0.0, t_now=4.0,
                        speed=0.5, current=(0.0, 0.0))
    np.testing.assert_allclose(t, [4.0, 6.0, 10.0])
    np.testing.assert_allclose(np.c_[x, y], [[0, 0], [1, 0], [1, 2]])
    t, _, _ = time_path([(0, 0), (3, 4)], [0, 0], 20.0, t0=10.0, t_now=1.0, speed=5.0)
    np.testing.assert_allclose(t, [10.0, 11.0])                    # from the header stamp
    t, _, _ = time_path([(0, 0.0005), (3, 4)], [0, 0], t0=0.0, t_now=2.0, speed=5.0,
                        current=(0.0, 0.0))                          # within 1 mm: not prepended
    np.testing.assert_allclose(t, [2.0, 2.0 + math.hypot(3, 4 - 0.0005) / 5.0])
    for pts, why in (([], "no poses"), ([(0, 0), (math.nan, 1)], "NaN"),
                     ([(0, 0), (0, 0)], "two distinct")):
        with pytest.raises(ValueError, match=why):
            time_path(pts, [0.0] * len(pts), t0=0.0, t_now=0.0, speed=1.0, current=(0.0, 0.0))


def test_safe_command_reference_validation_and_the_last_state():
    ctl = UnicycleController(Circle(radius=2.0, omega=0.5))
    np.testing.assert_array_equal(ctl.safe_command("zero"), [0.0, 0.0])
    with pytest.raises(ValueError, match="safe mode"):
        ctl.safe_command("brake")
    ctl.reset(0.0, np.array([2.0, 0.0, math.pi / 2]))
    assert ctl.x_last is None
    x = np.array([2.0, 0.1, math.pi / 2])
    ctl.update(0.01, x)
    np.testing.assert_array_equal(ctl.x_last, x)                   # update is overridden
    before = ctl.reference

    class Scalar(Reference):
        dim, order = 1, 2

        def derivatives(self, t):
            return np.zeros((3, 1))

    for bad in (Scalar(), StraightLine(order=1)):
        with pytest.raises(ValueError, match="planar reference"):
            ctl.set_reference(bad)
        assert ctl.reference is before                               # the current one stays
    ctl.set_reference(StraightLine((2.0, 0.0), (0.0, 0.0)), absolute_time=True)
    assert ctl.absolute_time and isinstance(ctl.reference, StraightLine)


def test_the_builder_reads_its_defaults_from_the_law():
    """One default, the law's: the builder's controller with nothing given has the law's poles
    and singularity rules; a params-file section sets them."""
    from fblin_ros.params.unicycle import (UNICYCLE_CONTROLLER_PARAMS, unicycle_from_params,
                                           unicycle_initial_state, unicycle_plant_from_params)

    specs = {s.name: s for s in UNICYCLE_CONTROLLER_PARAMS}
    assert tuple(specs["poles"].default) == DEFAULT_POLES
    ctl = unicycle_from_params()
    np.testing.assert_allclose(ctl.gains.kp, UnicycleGains.from_poles(DEFAULT_POLES).kp)
    law = UnicycleController(FigureEight())
    assert (ctl.limits.xi_min, ctl.limits.stop_radius, ctl.max_gap, ctl.hold) == (
        law.limits.xi_min, law.limits.stop_radius, law.max_gap, law.hold)
    assert isinstance(ctl.reference, FigureEight) and ctl.absolute_time
    ctl = unicycle_from_params({"kp": [4.0], "kd": [4.0], "max_speed": 0,
                                "reference": {"type": "circle", "radius": 2.0}})
    np.testing.assert_allclose(ctl.gains.kp, 4.0 * np.eye(2))
    assert math.isinf(ctl.limits.max_speed) and ctl.reference.radius == 2.0
    with pytest.raises(ValueError, match="reference.type"):
        unicycle_from_params({"reference": {"type": "spiral"}})
    plant = unicycle_plant_from_params({"max_speed": 1.5, "max_accel": 0.0})
    assert plant.limits.max_speed == 1.5 and math.isinf(plant.limits.max_accel)
    np.testing.assert_array_equal(unicycle_initial_state({"initial_pose": [1, 2, 3]}), [1, 2, 3])
    with pytest.raises(ValueError, match="initial_pose"):
        unicycle_initial_state({"initial_pose": [1, 2]})
