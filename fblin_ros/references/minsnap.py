"""Minimum-snap piecewise polynomials through waypoints (Mellinger & Kumar, ICRA 2011).

Each segment ``i`` (from knot ``t_i`` to ``t_{i+1}``, duration ``T_i``) is a polynomial of degree
``N`` (default 9) in the normalised time ``s = (t − t_i)/T_i``: ``p_i(s) = Σ_k c_ik s^k``. The
coefficients minimise the snap energy

    J = Σ_i ∫_0^{T_i} |p_i⁽⁴⁾(τ)|² dτ = Σ_i T_i⁻⁷ ∫_0^1 |d⁴p_i/ds⁴|² ds

subject to: ``p_i`` passes through waypoints ``w_i`` and ``w_{i+1}``; derivatives ``1..continuity``
(default 4, i.e. up to snap) are continuous at every interior knot; the trajectory starts and ends
at rest up to ``end_order`` (default 4: velocity, acceleration, jerk and snap zero), so holding the
first / last waypoint outside ``[t_0, t_M]`` is continuous up to snap as well. The quadratic
program is solved exactly through its KKT linear system (one factorisation, one right-hand side per
axis). Knot times are given, or follow from an average speed along the straight segments.

``derivatives(t)`` returns shape ``(order + 1, dim)``, row ``k`` the ``k``-th derivative [m/s**k].
"""
from __future__ import annotations

import bisect
import math
from collections.abc import Sequence
from math import factorial

import numpy as np
import scipy.linalg


class TrajectoryError(ValueError):
    """Waypoints, times or options that do not define a minimum-snap trajectory."""


def _falling(k: int, r: int) -> float:
    """``k!/(k−r)!`` (0 when r > k)."""
    return float(factorial(k) // factorial(k - r)) if r <= k else 0.0


class MinimumSnap:
    """A minimum-snap trajectory through ``waypoints`` (module docstring).

    After construction ``coefficients`` (M, N+1, dim) holds the solution in normalised time, and
    ``cost_matrix`` / ``constraint_matrix`` / ``constraint_rhs`` the QP (``min cᵀQc, A c = b``).

    Parameters
    ----------
    waypoints : array_like, shape (M+1, dim)
        Positions [m], at least 2, consecutive ones distinct when ``average_speed`` is used.
    times : array_like, shape (M+1,), optional
        Strictly increasing knot times [s] at which each waypoint is passed.
    average_speed : float, optional
        [m/s]: segment ``i`` lasts ``max(|w_{i+1} − w_i| / average_speed, min_segment_time)``.
        Exactly one of ``times`` and ``average_speed``.
    t0 : float
        Start time [s] when ``average_speed`` is used.
    degree : int
        Polynomial degree ``N`` of each segment, ≥ 2·``end_order``+1 (default 9).
    continuity : int
        Highest derivative continuous at interior knots, 4..N−1 (default 4: snap).
    end_order : int
        Derivatives ``1..end_order`` are zero at both ends (default 4), 0..N.
    order : int
        Highest derivative ``derivatives(t)`` returns (default 4), 0..N.
    min_segment_time : float
        [s], lower bound of a segment duration from ``average_speed``.
    start_derivatives : array_like, shape (end_order, dim), optional
        Derivatives ``1..end_order`` at the first waypoint instead of zero: to start from a moving
        reference without a jump (then holding *before* ``t_start`` is not continuous).
    speed_dims : int, optional
        Only the first ``speed_dims`` coordinates count for the segment lengths of
        ``average_speed`` (default all): a quadrotor's ``(x, y, z)`` and not its yaw
        (:func:`minimum_snap_with_yaw`).
    """

    def __init__(self, waypoints: Sequence[Sequence[float]], times: Sequence[float] | None = None,
                 *, average_speed: float | None = None, t0: float = 0.0, degree: int = 9,
                 continuity: int = 4, end_order: int = 4, order: int = 4,
                 min_segment_time: float = 0.1,
                 start_derivatives: Sequence[Sequence[float]] | None = None,
                 speed_dims: int | None = None) -> None:
        w = np.asarray(waypoints, dtype=float)
        if w.ndim != 2 or w.shape[0] < 2 or w.shape[1] < 1:
            raise TrajectoryError(f"waypoints must have shape (M+1 >= 2, dim), got {w.shape}")
        if not np.all(np.isfinite(w)):
            raise TrajectoryError("waypoints must be finite")
        for name, val, lo, hi in (("degree", degree, 1, 15), ("continuity", continuity, 0, degree - 1),
                                  ("end_order", end_order, 0, degree), ("order", order, 0, degree)):
            if not (isinstance(val, (int, np.integer)) and lo <= val <= hi):
                raise TrajectoryError(f"{name} must be an integer in {lo}..{hi}, got {val!r}")
        if (times is None) == (average_speed is None):
            raise TrajectoryError("give either the knot times or an average speed, exactly one")
        M = w.shape[0] - 1
        if times is not None:
            t = np.asarray(times, dtype=float).ravel()
            if t.shape != (M + 1,):
                raise TrajectoryError(f"need {M + 1} knot times for {M + 1} waypoints, got {t.size}")
            if not np.all(np.isfinite(t)) or np.any(np.diff(t) <= 0):
                raise TrajectoryError(f"knot times must be finite and strictly increasing, got "
                                      f"{t.tolist()}")
        else:
            if not (math.isfinite(average_speed) and average_speed > 0):
                raise TrajectoryError(f"average_speed must be > 0 m/s, got {average_speed}")
            if not (math.isfinite(min_segment_time) and min_segment_time > 0):
                raise TrajectoryError(f"min_segment_time must be > 0 s, got {min_segment_time}")
            sd = w.shape[1] if speed_dims is None else int(speed_dims)
            if not 1 <= sd <= w.shape[1]:
                raise TrajectoryError(f"speed_dims must lie in 1..{w.shape[1]}, got {speed_dims}")
            lengths = np.linalg.norm(np.diff(w[:, :sd], axis=0), axis=1)
            if np.any(lengths == 0):
                raise TrajectoryError("consecutive waypoints coincide; give knot times to hover "
                                      "at a waypoint")
            durations = np.maximum(lengths / average_speed, min_segment_time)
            t = float(t0) + np.concatenate([[0.0], np.cumsum(durations)])
        self.waypoints = w
        self.knot_times = t
        self.dim = int(w.shape[1])
        self.order = int(order)
        self.degree = int(degree)
        self.continuity = int(continuity)
        self.end_order = int(end_order)
        if start_derivatives is None:
            self.start_derivatives = np.zeros((self.end_order, self.dim))
        else:
            sd = np.asarray(start_derivatives, dtype=float)
            if sd.shape != (self.end_order, self.dim) or not np.all(np.isfinite(sd)):
                raise TrajectoryError(f"start_derivatives must be finite with shape "
                                      f"({self.end_order}, {self.dim}), got {sd.shape}")
            self.start_derivatives = sd
        self.coefficients = self._solve()            # (M, N+1, dim), in normalised time
        self._build_evaluators()

    # -- the QP ------------------------------------------------------------------------------
    def _solve(self) -> np.ndarray:
        w, N = self.waypoints, self.degree
        M = w.shape[0] - 1
        nc = N + 1
        T = np.diff(self.knot_times)
        n = M * nc
        # cost Hessian: ∫_0^1 (d⁴p/ds⁴)² ds, scaled by T⁻⁷ per segment
        Qs = np.zeros((nc, nc))
        for k in range(4, nc):
            for j in range(4, nc):
                Qs[k, j] = _falling(k, 4) * _falling(j, 4) / (k + j - 7)
        Q = scipy.linalg.block_diag(*[Qs * Ti**-7 for Ti in T])

        def row(seg: int, r: int, s: float, scale: float) -> np.ndarray:
            a = np.zeros(n)
            for k in range(r, nc):
                a[seg * nc + k] = scale * _falling(k, r) * (s ** (k - r) if k > r else 1.0)
            return a

        rows, rhs = [], []
        for i in range(M):                              # waypoints
            rows += [row(i, 0, 0.0, 1.0), row(i, 0, 1.0, 1.0)]
            rhs += [w[i], w[i + 1]]
        zero = np.zeros(self.dim)
        for r in range(1, self.end_order + 1):          # rest at both ends (or a moving start)
            rows += [row(0, r, 0.0, T[0] ** -r), row(M - 1, r, 1.0, T[-1] ** -r)]
            rhs += [self.start_derivatives[r - 1], zero]
        for i in range(1, M):                           # continuity at interior knots
            for r in range(1, self.continuity + 1):
                rows.append(row(i - 1, r, 1.0, T[i - 1] ** -r) - row(i, r, 0.0, T[i] ** -r))
                rhs.append(zero)
        A = np.array(rows)
        b = np.array(rhs)
        self.cost_matrix, self.constraint_matrix, self.constraint_rhs = Q, A, b
        if A.shape[0] > n:
            raise TrajectoryError(
                f"{A.shape[0]} constraints for {n} coefficients: lower continuity "
                f"({self.continuity}) or end_order ({self.end_order}), or raise degree ({N})")
        K = np.block([[2.0 * Q, A.T], [A, np.zeros((A.shape[0], A.shape[0]))]])
        sol_rhs = np.vstack([np.zeros((n, self.dim)), b])
        try:
            lu = scipy.linalg.lu_factor(K, check_finite=True)
            sol = scipy.linalg.lu_solve(lu, sol_rhs)
        except (np.linalg.LinAlgError, ValueError) as exc:   # pragma: no cover - guarded by counts
            raise TrajectoryError(f"the minimum-snap KKT system is singular: {exc}") from exc
        if not np.all(np.isfinite(sol)) or np.max(np.abs(A @ sol[:n] - b)) > 1e-6 * max(
                1.0, np.max(np.abs(w))):
            raise TrajectoryError("the minimum-snap KKT system is singular or ill-conditioned for "
                                  "these knot times (segments of very different durations?)")
        return sol[:n].reshape(M, nc, self.dim)

    def _build_evaluators(self) -> None:
        """Per segment ``E`` of shape ((order+1)·dim, N+1) with ``derivs = E @ (1, s, …, s^N)``."""
        N, M, dim = self.degree, self.coefficients.shape[0], self.dim
        T = np.diff(self.knot_times)
        self._E = []
        for i in range(M):
            E = np.zeros((self.order + 1, dim, N + 1))
            c = self.coefficients[i]
            for r in range(self.order + 1):
                for j in range(N + 1 - r):
                    E[r, :, j] = T[i] ** -r * _falling(j + r, r) * c[j + r]
            self._E.append(E.reshape((self.order + 1) * dim, N + 1))
        self._powers = np.arange(N + 1)
        self._knots = self.knot_times.tolist()
        self._T = T.tolist()

    # -- the Reference protocol ---------------------------------------------------------------
    @property
    def t_start(self) -> float:
        return float(self.knot_times[0])

    @property
    def t_end(self) -> float:
        return float(self.knot_times[-1])

    @property
    def duration(self) -> float:
        return self.t_end - self.t_start

    def snap_energy(self) -> float:
        """``J = Σ ∫ |p⁽⁴⁾|² dτ`` [m²/s⁷] of the solution (what the QP minimised)."""
        N = self.degree
        total = 0.0
        for i, Ti in enumerate(self._T):
            for k in range(4, N + 1):
                for j in range(4, N + 1):
                    q = _falling(k, 4) * _falling(j, 4) / (k + j - 7) * Ti**-7
                    total += q * float(self.coefficients[i, k] @ self.coefficients[i, j])
        return total

    def segment_derivatives(self, i: int, s: float) -> np.ndarray:
        """Derivatives of segment ``i`` at normalised time ``s`` (may lie outside [0, 1])."""
        spow = s ** self._powers
        return (self._E[i] @ spow).reshape(self.order + 1, self.dim)

    def derivatives(self, t: float) -> np.ndarray:
        """``(order + 1, dim)``; before ``t_start`` / after ``t_end`` the end waypoint is held at rest
        (continuous there up to ``end_order``)."""
        knots = self._knots
        if t < knots[0] or t > knots[-1]:
            out = np.zeros((self.order + 1, self.dim))
            out[0] = self.waypoints[0] if t < knots[0] else self.waypoints[-1]
            return out
        i = min(bisect.bisect_right(knots, t) - 1, len(self._T) - 1)
        return self.segment_derivatives(i, (t - knots[i]) / self._T[i])


def minimum_snap_through(points: Sequence[Sequence[float]], stamps: Sequence[float] | None = None,
                         *, t_now: float, current: np.ndarray | None = None,
                         average_speed: float = 1.0, min_segment_time: float = 0.5,
                         order: int = 4, speed_dims: int | None = None) -> MinimumSnap:
    """A minimum-snap trajectory from "now" through ``points`` — what a received Path becomes.

    Parameters
    ----------
    points : array_like, shape (K ≥ 1, dim)
        Waypoints [m].
    stamps : array_like, shape (K,), optional
        Times [s] (the caller's clock) at which to pass each point, strictly increasing and later
        than ``t_now``; without them the timing follows ``average_speed`` [m/s].
    t_now : float
        [s] when the trajectory starts.
    current : ndarray, shape (≥5, dim), optional
        The reference being followed, ``y_d..y_d⁽⁴⁾`` at ``t_now``: the trajectory starts from its
        position with its derivatives, so the switch is continuous up to snap. Without it the
        first point is the start, at rest.

    Raises
    ------
    TrajectoryError
        Fewer than two distinct positions in all, bad stamps or speed.
    """
    pts = np.asarray(points, dtype=float)
    if pts.ndim != 2 or pts.shape[0] < 1:
        raise TrajectoryError(f"points must have shape (K >= 1, dim), got {pts.shape}")
    start_d = None
    times = None if stamps is None else np.asarray(stamps, dtype=float).ravel()
    if times is not None:
        if times.shape != (pts.shape[0],):
            raise TrajectoryError(f"need one stamp per point: {pts.shape[0]} points, "
                                  f"{times.size} stamps")
        early = times <= t_now if current is not None else times < t_now - 1e-9
        if np.any(early):
            raise TrajectoryError(f"stamps must lie after now (t = {t_now:.3f} s), got "
                                  f"{times.tolist()}")
    if current is not None:
        cur = np.asarray(current, dtype=float)
        if cur.shape[0] < 5 or cur.shape[1] != pts.shape[1]:
            raise TrajectoryError(f"current reference must have shape (>=5, {pts.shape[1]}), got "
                                  f"{cur.shape}")
        start_d = cur[1:5]
        if np.linalg.norm(pts[0] - cur[0]) > 1e-9 or times is not None:
            pts = np.vstack([cur[0], pts])
            if times is not None:
                times = np.concatenate([[t_now], times])
    if times is not None:
        return MinimumSnap(pts, times, order=order, start_derivatives=start_d)
    return MinimumSnap(pts, average_speed=average_speed, t0=t_now, order=order,
                       min_segment_time=min_segment_time, start_derivatives=start_d,
                       speed_dims=speed_dims)


def unwrap_yaw(yaws: Sequence[float], start: float | None = None) -> np.ndarray:
    """Headings [rad] made continuous: each is moved by a multiple of 2π to within π of the one
    before it (the first to within π of ``start`` when given), so the trajectory turns the short
    way between waypoints."""
    y = np.asarray(yaws, dtype=float).ravel()
    if not np.all(np.isfinite(y)):
        raise TrajectoryError(f"yaw angles must be finite, got {y.tolist()}")
    out = np.empty_like(y)
    prev = start
    for i, a in enumerate(y):
        out[i] = a if prev is None else prev + math.remainder(a - prev, math.tau)
        prev = out[i]
    return out


def minimum_snap_with_yaw(points: Sequence[Sequence[float]], yaws: Sequence[float],
                          stamps: Sequence[float] | None = None, *, t_now: float,
                          current: np.ndarray | None = None, average_speed: float = 1.0,
                          min_segment_time: float = 0.5, order: int = 4) -> MinimumSnap:
    """A minimum-snap trajectory of ``(x, y, z, ψ)`` from "now" through poses — what a quadrotor's
    Path becomes (:func:`minimum_snap_through` with the heading as a fourth coordinate).

    The headings are unwrapped (:func:`unwrap_yaw`, from the current reference's heading) and
    joined to the position in the same QP, so ``ψ`` is continuous to its 4th derivative (the
    law uses it to its 2nd); without stamps the segment durations follow the *position*
    distance at ``average_speed`` [m/s] (``speed_dims = 3``). ``points`` (K, 3) [m], ``yaws``
    (K,) [rad]; ``current`` the followed reference's ``(≥5, 4)`` derivatives at ``t_now``.
    """
    pts = np.asarray(points, dtype=float)
    if pts.ndim != 2 or pts.shape[1] != 3:
        raise TrajectoryError(f"points must have shape (K, 3), got {pts.shape}")
    yaw0 = None if current is None else float(np.asarray(current)[0, 3])
    psi = unwrap_yaw(yaws, yaw0)
    if psi.shape[0] != pts.shape[0]:
        raise TrajectoryError(f"need one yaw per point: {pts.shape[0]} points, {psi.size} yaws")
    return minimum_snap_through(np.column_stack([pts, psi]), stamps, t_now=t_now,
                                current=current, average_speed=average_speed,
                                min_segment_time=min_segment_time, order=order, speed_dims=3)
