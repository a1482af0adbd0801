"""Minimum-snap piecewise polynomials: constraints, continuity at the knots, optimality."""
from __future__ import annotations

import numpy as np
import pytest
import scipy.linalg

from fblin_ros.references.minsnap import MinimumSnap, TrajectoryError

W5 = np.array([[0, 1], [1.5, 2.5], [3, 1.5], [4, 3], [5.5, 1]], dtype=float)


def test_passes_through_waypoints_at_the_knot_times():
    ms = MinimumSnap(W5, times=[0, 2, 4, 5.5, 8])
    for t, w in zip(ms.knot_times, W5):
        np.testing.assert_allclose(ms.derivatives(t)[0], w, atol=1e-10)
    assert ms.dim == 2 and ms.order == 4 and ms.derivatives(1.0).shape == (5, 2)
    assert ms.duration == 8.0


@pytest.mark.parametrize("timing", [{"times": [0, 2, 4, 5.5, 8]}, {"average_speed": 1.3}])
def test_snap_is_continuous_at_every_interior_knot(timing):
    """Left and right limits of derivatives 0..4 agree at the knots (segments compared exactly)."""
    ms = MinimumSnap(W5, **timing)
    M = len(ms.knot_times) - 1
    for i in range(M - 1):
        left = ms.segment_derivatives(i, 1.0)
        right = ms.segment_derivatives(i + 1, 0.0)
        scale = np.maximum(1.0, np.abs(left))
        np.testing.assert_allclose(left / scale, right / scale, atol=1e-9,
                                   err_msg=f"discontinuity at knot {i + 1}")
    # and through the public interface, ε either side of a knot
    tk = ms.knot_times[2]
    np.testing.assert_allclose(ms.derivatives(tk - 1e-9), ms.derivatives(tk + 1e-9), atol=1e-6)
    # the snap really is non-trivial there (the test would be vacuous otherwise)
    assert np.abs(ms.segment_derivatives(1, 1.0)[4]).max() > 0.1


def test_rest_at_both_ends_up_to_snap_and_held_outside():
    ms = MinimumSnap(W5, average_speed=1.0, t0=3.0)
    assert ms.t_start == 3.0
    for t, w in ((ms.t_start, W5[0]), (ms.t_end, W5[-1])):
        d = ms.derivatives(t)
        np.testing.assert_allclose(d[0], w, atol=1e-10)
        np.testing.assert_allclose(d[1:], 0.0, atol=1e-9)
    np.testing.assert_array_equal(ms.derivatives(-5.0), [W5[0]] + [[0, 0]] * 4)
    np.testing.assert_array_equal(ms.derivatives(1e3), [W5[-1]] + [[0, 0]] * 4)


def test_single_segment_is_the_degree_9_rest_to_rest_polynomial():
    """Ten constraints fix a degree-9 segment: p(s) = a + (b−a)(126s⁵ − 420s⁶ + 540s⁷ − 315s⁸ + 70s⁹)."""
    a, b, T = np.array([1.0, -2.0]), np.array([3.0, 0.5]), 2.5
    ms = MinimumSnap([a, b], times=[0.0, T])
    for t in np.linspace(0, T, 7):
        s = t / T
        shape = 126 * s**5 - 420 * s**6 + 540 * s**7 - 315 * s**8 + 70 * s**9
        np.testing.assert_allclose(ms.derivatives(t)[0], a + (b - a) * shape, atol=1e-12)


def test_degree_9_qp_equals_the_c6_septic_spline():
    """With rest only up to jerk at the ends, the minimiser of ∫|p⁽⁴⁾|² is the septic spline that is
    C⁶ at the knots (its Euler–Lagrange equation is p⁽⁸⁾ = 0): the degree-9 QP must find it, and the
    degree-7 C⁶ system — a square linear system, no optimisation — gives it independently."""
    times = [0, 1.5, 3.5, 4.5, 7]
    qp = MinimumSnap(W5, times=times, degree=9, continuity=4, end_order=3)
    spline = MinimumSnap(W5, times=times, degree=7, continuity=6, end_order=3)
    assert spline.constraint_matrix.shape[0] == spline.constraint_matrix.shape[1]
    for t in np.linspace(0, 7, 41):
        np.testing.assert_allclose(qp.derivatives(t), spline.derivatives(t), atol=1e-7)
    assert qp.snap_energy() == pytest.approx(spline.snap_energy(), rel=1e-8)


def test_every_feasible_perturbation_raises_the_snap_energy():
    ms = MinimumSnap(W5, times=[0, 2, 4, 5.5, 8])
    Q, A = ms.cost_matrix, ms.constraint_matrix
    c = ms.coefficients.reshape(-1, 2)
    np.testing.assert_allclose(A @ c, ms.constraint_rhs, atol=1e-9)
    null = scipy.linalg.null_space(A)
    assert null.shape[1] > 0
    J0 = np.trace(c.T @ Q @ c)
    assert J0 == pytest.approx(ms.snap_energy(), rel=1e-9)
    rng = np.random.default_rng(3)
    for _ in range(20):
        d = null @ rng.normal(size=(null.shape[1], 2)) * 1e-2
        assert np.trace((c + d).T @ Q @ (c + d)) > J0
    # first-order optimality: the gradient is orthogonal to the feasible directions
    np.testing.assert_allclose(null.T @ (Q @ c), 0.0, atol=1e-8 * max(1.0, np.abs(Q @ c).max()))


def test_average_speed_sets_segment_durations():
    ms = MinimumSnap(W5, average_speed=2.0, min_segment_time=0.8)
    lengths = np.linalg.norm(np.diff(W5, axis=0), axis=1)
    np.testing.assert_allclose(np.diff(ms.knot_times), np.maximum(lengths / 2.0, 0.8))


def test_three_dimensional_waypoints_work_too():
    ms = MinimumSnap(np.c_[W5, np.arange(5.0)], average_speed=1.0, order=6)
    assert ms.derivatives(1.0).shape == (7, 3)


@pytest.mark.parametrize("kwargs, match", [
    ({"waypoints": [[0, 0]], "times": [0]}, "shape"),
    ({"waypoints": W5, "times": [0, 1, 1, 2, 3]}, "strictly increasing"),
    ({"waypoints": W5, "times": [0, 1, 2]}, "knot times"),
    ({"waypoints": W5}, "exactly one"),
    ({"waypoints": W5, "times": [0, 1, 2, 3, 4], "average_speed": 1.0}, "exactly one"),
    ({"waypoints": W5, "average_speed": -1.0}, "average_speed"),
    ({"waypoints": [[0, 0], [0, 0], [1, 1]], "average_speed": 1.0}, "coincide"),
    ({"waypoints": [[0, np.nan], [1, 1]], "times": [0, 1]}, "finite"),
    ({"waypoints": W5, "times": [0, 1, 2, 3, 4], "degree": 7, "continuity": 6}, "constraints"),
    ({"waypoints": W5, "times": [0, 1, 2, 3, 4], "continuity": 9}, "continuity"),
])
def test_bad_input_is_refused_with_a_reason(kwargs, match):
    kwargs = dict(kwargs)
    w = kwargs.pop("waypoints")
    with pytest.raises(TrajectoryError, match=match):
        MinimumSnap(w, **kwargs)


def test_a_moving_start_is_continuous_up_to_snap():
    from fblin_ros.references.minsnap import minimum_snap_through
    from fblin_ros.references.planar_uav_refs import figure_eight

    f8 = figure_eight()
    t_now = 2.3
    cur = f8.derivatives(t_now)
    ms = minimum_snap_through([[2, 2], [3, 1]], t_now=t_now, current=cur, average_speed=1.0)
    assert ms.t_start == t_now
    np.testing.assert_allclose(ms.derivatives(t_now), cur, atol=1e-9)
    np.testing.assert_allclose(ms.derivatives(ms.t_end), [[3, 1]] + [[0, 0]] * 4, atol=1e-9)
    # stamped points: passed at their stamps
    ms = minimum_snap_through([[2, 2], [3, 1]], [4.0, 6.0], t_now=t_now, current=cur)
    np.testing.assert_allclose(ms.derivatives(4.0)[0], [2, 2], atol=1e-9)
    np.testing.assert_allclose(ms.knot_times, [t_now, 4.0, 6.0])
    # at rest from the first point when nothing is being followed
    ms = minimum_snap_through([[0, 1], [1, 1]], t_now=0.0)
    np.testing.assert_allclose(ms.derivatives(0.0), [[0, 1]] + [[0, 0]] * 4, atol=1e-9)
    with pytest.raises(TrajectoryError, match="after now"):
        minimum_snap_through([[2, 2], [3, 1]], [1.0, 6.0], t_now=t_now, current=cur)
    with pytest.raises(TrajectoryError, match="one stamp per point"):
        minimum_snap_through([[2, 2], [3, 1]], [4.0], t_now=t_now)
    with pytest.raises(TrajectoryError):
        minimum_snap_through([[0, 1]], t_now=0.0)           # one point, nothing to connect
