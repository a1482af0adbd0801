"""Joint references: derivatives checked against finite differences, boundary conditions."""
import numpy as np
import pytest

from fblin_ros.references.joint import (JointSinusoid, JointTrajectoryReference,
                                        QuinticPointToPoint, ReferenceSpecError, Setpoint,
                                        joint_reference)


def finite_difference_check(ref, ts, h=1e-5, rtol=1e-5, atol=1e-6):
    for t in ts:
        d = ref.derivatives(t)
        for k in range(min(ref.order, d.shape[0] - 1)):
            fd = (ref.derivatives(t + h)[k] - ref.derivatives(t - h)[k]) / (2 * h)
            np.testing.assert_allclose(d[k + 1], fd, rtol=rtol, atol=atol * max(1, abs(fd).max()))


def test_sinusoid_derivatives():
    ref = JointSinusoid(offset=[0.1, 0.2], amplitude=[0.5, 0.3], frequency=[0.7, 1.3],
                        phase=[0.0, 1.0])
    finite_difference_check(ref, np.linspace(0, 3, 13))
    assert ref.derivatives(0.0)[0] == pytest.approx([0.1, 0.2 + 0.3 * np.sin(1.0)])


def test_quintic_boundary_conditions_and_derivatives():
    ref = QuinticPointToPoint(start=[0.0, 1.0], goal=[1.0, -1.0], duration=2.0, t0=0.5)
    np.testing.assert_allclose(ref.derivatives(0.5)[0], [0.0, 1.0])
    np.testing.assert_allclose(ref.derivatives(2.5)[0], [1.0, -1.0])
    np.testing.assert_allclose(ref.derivatives(2.5)[1:], 0.0, atol=1e-12)
    np.testing.assert_allclose(ref.derivatives(0.0)[1:], 0.0)
    finite_difference_check(ref, np.linspace(0.6, 2.4, 10))


def test_trajectory_spline_passes_through_points_with_continuous_acceleration():
    t = [0.0, 1.0, 2.5, 3.0]
    P = [[0.0, 0.0], [1.0, 0.5], [0.2, 1.0], [0.0, 0.0]]
    ref = JointTrajectoryReference(t, P)
    for tk, pk in zip(t, P):
        np.testing.assert_allclose(ref.derivatives(tk)[0], pk, atol=1e-12)
    eps = 1e-7
    for tk in t[1:-1]:
        np.testing.assert_allclose(ref.derivatives(tk - eps)[2], ref.derivatives(tk + eps)[2],
                                   atol=1e-4)
    finite_difference_check(ref, [0.3, 1.7, 2.7], atol=1e-5)
    np.testing.assert_allclose(ref.derivatives(5.0)[0], [0.0, 0.0])


def test_trajectory_quintic_hermite_matches_given_derivatives():
    t = [0.0, 1.0, 2.0]
    P = [[0.0], [1.0], [0.0]]
    V = [[0.0], [0.5], [0.0]]
    A = [[0.0], [-1.0], [0.0]]
    ref = JointTrajectoryReference(t, P, V, A)
    d = ref.derivatives(1.0 - 1e-12)
    np.testing.assert_allclose(d[:, 0], [1.0, 0.5, -1.0], atol=1e-6)
    finite_difference_check(ref, [0.4, 1.3])


@pytest.mark.parametrize("build, match", [
    (lambda: JointTrajectoryReference([0, 0], [[0], [1]]), "strictly increasing"),
    (lambda: JointTrajectoryReference([0, 1], [[0]]), "one position row per time"),
    (lambda: JointSinusoid(offset=[0, 0], amplitude=[1, 2, 3], frequency=1), "needs 2 values"),
    (lambda: QuinticPointToPoint(start=[0], goal=[1], duration=0), "duration must be > 0"),
    (lambda: joint_reference("spiral", 2), "unknown reference type"),
    (lambda: Setpoint([np.nan]), "finite"),
])
def test_bad_reference_specifications(build, match):
    with pytest.raises(ReferenceSpecError, match=match):
        build()
