"""Joint-space references for manipulators: sinusoid, quintic point-to-point, setpoint, and the
smooth interpolation of a trajectory_msgs/JointTrajectory (given as arrays; the node converts).

Each returns ``derivatives(t)`` of shape ``(order + 1, n)``: ``q_d, q̇_d, q̈_d, …`` [rad, rad/s, …].
"""
from __future__ import annotations

import math

from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np


class ReferenceSpecError(ValueError):
    """A reference specification that cannot be built, with the reason."""


def _vec(values, n: int | None, name: str) -> np.ndarray:
    arr = np.atleast_1d(np.asarray(values, dtype=float))
    if n is not None:
        if arr.size == 1:
            arr = np.full(n, float(arr[0]))
        elif arr.size != n:
            raise ReferenceSpecError(f"{name} needs {n} values (one per joint), got {arr.size}")
    if not np.all(np.isfinite(arr)):
        raise ReferenceSpecError(f"{name} must be finite, got {arr.tolist()}")
    return arr


@dataclass(frozen=True)
class Setpoint:
    """A constant ``q_d``; every derivative is zero."""

    position: np.ndarray
    order: int = 4

    def __post_init__(self) -> None:
        object.__setattr__(self, "position", _vec(self.position, None, "setpoint"))

    @property
    def dim(self) -> int:
        return self.position.size

    def derivatives(self, t: float) -> np.ndarray:
        """The same read-only array at every ``t`` (rows ``q_d, 0, 0, …``): nothing to compute,
        nothing allocated; copy it to change it."""
        out = self.__dict__.get("_out")
        if out is None:
            out = np.zeros((self.order + 1, self.dim))
            out[0] = self.position
            out.setflags(write=False)
            object.__setattr__(self, "_out", out)
        return out

    def position_bounds(self) -> tuple[np.ndarray, np.ndarray]:
        """``(min, max)`` of ``q_d`` over all time, per joint."""
        return self.position.copy(), self.position.copy()


@dataclass(frozen=True)
class JointSinusoid:
    """``q_d,i(t) = offset_i + amplitude_i sin(2π f_i t + phase_i)`` per joint.

    offset, amplitude [rad]; frequency [Hz]; phase [rad]. Derivatives are exact to any order.
    """

    offset: np.ndarray
    amplitude: np.ndarray
    frequency: np.ndarray
    phase: np.ndarray | float = 0.0
    order: int = 4

    def __post_init__(self) -> None:
        off = _vec(self.offset, None, "offset")
        n = off.size
        object.__setattr__(self, "offset", off)
        object.__setattr__(self, "amplitude", _vec(self.amplitude, n, "amplitude"))
        freq = _vec(self.frequency, n, "frequency")
        if np.any(freq < 0):
            raise ReferenceSpecError(f"frequency must be >= 0 Hz, got {freq.tolist()}")
        object.__setattr__(self, "frequency", freq)
        object.__setattr__(self, "phase", _vec(self.phase, n, "phase"))
        w = 2.0 * np.pi * freq
        object.__setattr__(self, "_w", w)
        k = np.arange(self.order + 1)[:, None]
        object.__setattr__(self, "_scaled", self.amplitude * w ** k)
        # d^k/dt^k sin(wt + φ) = w^k sin(wt + φ + kπ/2): every row from one sin of a (k, n) array
        object.__setattr__(self, "_W", np.repeat(w[None, :], self.order + 1, axis=0))
        object.__setattr__(self, "_Phi", self.phase + (0.5 * np.pi) * k)

    @property
    def dim(self) -> int:
        return self.offset.size

    def position_bounds(self) -> tuple[np.ndarray, np.ndarray]:
        """``(min, max)`` of ``q_d`` over all time, per joint: ``offset ∓ |amplitude|`` (a joint
        with frequency 0 stays at ``offset + amplitude sin(phase)``)."""
        a = np.where(self.frequency > 0, np.abs(self.amplitude), 0.0)
        still = np.where(self.frequency > 0, 0.0, self.amplitude * np.sin(self.phase))
        return self.offset + still - a, self.offset + still + a

    def derivatives(self, t: float) -> np.ndarray:
        # row k: amplitude w^k sin(wt + φ + kπ/2) — five array operations whatever the order
        # (numpy's per-call cost, not the arithmetic, is what a small reference costs); equal
        # to the explicit sin/cos cycle (derivatives_explicit) to round-off of the argument
        out = np.multiply(self._W, t)
        out += self._Phi
        np.sin(out, out=out)
        out *= self._scaled
        out[0] += self.offset
        return out

    def derivatives_explicit(self, t: float) -> np.ndarray:
        """The readable twin of :meth:`derivatives`: d^k/dt^k sin(wt + φ) cycles through
        (s, c, −s, −c) times w^k (a test holds the two equal)."""
        w = self._w
        arg = w * t + self.phase
        s, c = np.sin(arg), np.cos(arg)
        out = np.empty((self.order + 1, self.dim))
        scaled = self._scaled  # amplitude · w^k, precomputed
        out[0::4] = scaled[0::4] * s
        out[1::4] = scaled[1::4] * c
        out[2::4] = scaled[2::4] * -s
        out[3::4] = scaled[3::4] * -c
        out[0] += self.offset
        return out


@dataclass(frozen=True)
class QuinticPointToPoint:
    """From ``start`` to ``goal`` in ``duration`` seconds from ``t0`` with zero velocity and
    acceleration at both ends: ``q_d = q0 + (q1 − q0)(10 s³ − 15 s⁴ + 6 s⁵)``, ``s = (t − t0)/T``.
    Held at ``start`` before ``t0`` and at ``goal`` after ``t0 + T``.
    """

    start: np.ndarray
    goal: np.ndarray
    duration: float
    t0: float = 0.0
    order: int = 3

    def __post_init__(self) -> None:
        q0 = _vec(self.start, None, "start")
        object.__setattr__(self, "start", q0)
        object.__setattr__(self, "goal", _vec(self.goal, q0.size, "goal"))
        if not (np.isfinite(self.duration) and self.duration > 0):
            raise ReferenceSpecError(f"duration must be > 0 s, got {self.duration}")

    @property
    def dim(self) -> int:
        return self.start.size

    def position_bounds(self) -> tuple[np.ndarray, np.ndarray]:
        """``(min, max)`` of ``q_d`` over all time: the blend is monotone, so start and goal."""
        return np.minimum(self.start, self.goal), np.maximum(self.start, self.goal)

    def derivatives(self, t: float) -> np.ndarray:
        T = self.duration
        s = min(max((t - self.t0) / T, 0.0), 1.0)
        inside = 0.0 < (t - self.t0) < T
        # the polynomial blend and its s-derivatives
        p = [10 * s**3 - 15 * s**4 + 6 * s**5,
             30 * s**2 - 60 * s**3 + 30 * s**4,
             60 * s - 180 * s**2 + 120 * s**3,
             60 - 360 * s + 360 * s**2]
        d = self.goal - self.start
        out = np.zeros((self.order + 1, self.dim))
        out[0] = self.start + d * p[0]
        if inside:
            for k in range(1, self.order + 1):
                out[k] = d * p[k] / T**k
        return out


class ResumeBlend:
    """Back onto ``base`` from a measured state: per joint the quintic from ``(q0, q̇0, 0)`` at
    ``t0`` to ``base``'s ``(q_d, q̇_d, q̈_d)`` at ``t0 + duration``, then ``base`` itself — C² at
    both ends, so a controller that starts (or restarts) far from its trajectory begins with zero
    error and zero desired acceleration (computed torque then commands ``C q̇ + N``, no jump) and
    is on the trajectory after ``duration`` seconds. Before ``t0``: its value at ``t0``.

    With ``τ = t − t0``, ``T = duration``, ``p(τ) = q0 + q̇0 τ + c3 τ³ + c4 τ⁴ + c5 τ⁵`` and, for
    ``h = q1 − q0 − q̇0 T``, ``h_v = q̇1 − q̇0``, ``a1 = q̈1``: ``c3 = (10 h − 4 h_v T + a1 T²/2)/T³``,
    ``c4 = (−15 h + 7 h_v T − a1 T²)/T⁴``, ``c5 = (6 h − 3 h_v T + a1 T²/2)/T⁵``.
    """

    def __init__(self, base, t0: float, q0, qd0, duration: float) -> None:
        if not (np.isfinite(duration) and duration > 0):
            raise ReferenceSpecError(f"resume_blend must be > 0 s, got {duration}")
        if base.order < 2:
            raise ReferenceSpecError("a resume blend needs a base reference with q̈_d")
        self.base = base.base if isinstance(base, ResumeBlend) else base
        self.dim, self.order = base.dim, base.order
        self.t0, self.duration = float(t0), float(duration)
        q0 = _vec(q0, self.dim, "q0")
        v0 = _vec(qd0, self.dim, "qd0")
        T = self.duration
        end = self.base.derivatives(self.t0 + T)
        h = end[0] - q0 - v0 * T
        hv = end[1] - v0
        a1 = end[2]
        self._c = np.array([q0, v0, np.zeros(self.dim),
                            (10 * h - 4 * hv * T + 0.5 * a1 * T * T) / T**3,
                            (-15 * h + 7 * hv * T - a1 * T * T) / T**4,
                            (6 * h - 3 * hv * T + 0.5 * a1 * T * T) / T**5])

    def derivatives(self, t: float) -> np.ndarray:
        tau = t - self.t0
        if tau >= self.duration:
            return self.base.derivatives(t)
        tau = max(tau, 0.0)
        out = np.zeros((self.order + 1, self.dim))
        c = self._c
        for k in range(min(self.order, 5) + 1):  # Σ_j c_j j!/(j − k)! τ^(j−k), by Horner
            acc = np.zeros(self.dim)
            for j in range(5, k - 1, -1):
                acc = acc * tau + math.prod(range(j - k + 1, j + 1)) * c[j]
            out[k] = acc
        return out


class JointTrajectoryReference:
    """Smooth interpolation through the points of a joint trajectory (absolute times [s]).

    With positions only, a C² cubic spline with zero end velocities (``bc_type="clamped"``); with
    positions, velocities and accelerations at every point, piecewise quintic Hermite (C²,
    matching all given values). Before the first point the first point is held, after the last the
    last one (zero velocity and acceleration).
    """

    order = 2

    def __init__(self, times: Sequence[float], positions: np.ndarray,
                 velocities: np.ndarray | None = None,
                 accelerations: np.ndarray | None = None) -> None:
        t = np.asarray(times, dtype=float)
        P = np.atleast_2d(np.asarray(positions, dtype=float))
        if t.ndim != 1 or t.size < 1 or P.shape[0] != t.size:
            raise ReferenceSpecError(f"need one position row per time, got {t.size} times and "
                                  f"{P.shape[0]} rows")
        if not (np.all(np.isfinite(t)) and np.all(np.isfinite(P))):
            raise ReferenceSpecError("trajectory times and positions must be finite")
        if np.any(np.diff(t) <= 0):
            raise ReferenceSpecError("trajectory times must be strictly increasing")
        self.times, self.positions = t, P
        self.dim = P.shape[1]
        self._quintic = None
        self._spline = None
        if t.size == 1:
            return
        if velocities is not None and accelerations is not None:
            V = np.atleast_2d(np.asarray(velocities, dtype=float))
            A = np.atleast_2d(np.asarray(accelerations, dtype=float))
            if V.shape != P.shape or A.shape != P.shape:
                raise ReferenceSpecError("velocities and accelerations must match positions' shape")
            self._quintic = self._quintic_coefficients(t, P, V, A)
        else:
            from scipy.interpolate import CubicSpline  # only a trajectory needs it

            self._spline = CubicSpline(t, P, axis=0, bc_type="clamped")

    @staticmethod
    def _quintic_coefficients(t, P, V, A):
        coeffs = []
        for k in range(t.size - 1):
            T = t[k + 1] - t[k]
            M = np.array([[1, 0, 0, 0, 0, 0], [0, 1, 0, 0, 0, 0], [0, 0, 2, 0, 0, 0],
                          [1, T, T**2, T**3, T**4, T**5],
                          [0, 1, 2 * T, 3 * T**2, 4 * T**3, 5 * T**4],
                          [0, 0, 2, 6 * T, 12 * T**2, 20 * T**3]])
            rhs = np.vstack([P[k], V[k], A[k], P[k + 1], V[k + 1], A[k + 1]])
            coeffs.append(np.linalg.solve(M, rhs))
        return np.array(coeffs)  # (segments, 6, n)

    def derivatives(self, t: float) -> np.ndarray:
        out = np.zeros((3, self.dim))
        ts = self.times
        if ts.size == 1 or t <= ts[0]:
            out[0] = self.positions[0]
            return out
        if t >= ts[-1]:
            out[0] = self.positions[-1]
            return out
        if self._spline is not None:
            for k in range(3):
                out[k] = self._spline(t, k)
            return out
        seg = int(np.searchsorted(ts, t, side="right") - 1)
        c = self._quintic[seg]
        s = t - ts[seg]
        out[0] = c[0] + s * (c[1] + s * (c[2] + s * (c[3] + s * (c[4] + s * c[5]))))
        out[1] = c[1] + s * (2 * c[2] + s * (3 * c[3] + s * (4 * c[4] + s * 5 * c[5])))
        out[2] = 2 * c[2] + s * (6 * c[3] + s * (12 * c[4] + s * 20 * c[5]))
        return out


def continue_trajectory(current, t_start: float, times: np.ndarray, positions: np.ndarray,
                        velocities: np.ndarray | None = None,
                        accelerations: np.ndarray | None = None) -> JointTrajectoryReference:
    """A trajectory received at ``t_start`` that continues the ``current`` reference.

    ``times`` are absolute (controller time). If the trajectory starts after ``t_start``, the
    current reference's ``q_d`` (and ``q̇_d``, ``q̈_d`` when the points carry them) at ``t_start``
    is put first, so ``q_d`` stays continuous where the trajectory takes over.
    """
    times = np.asarray(times, dtype=float)
    P = np.atleast_2d(np.asarray(positions, dtype=float))
    V, A = velocities, accelerations
    if times.size and times[0] > t_start + 1e-9:
        now = current.derivatives(t_start)
        times = np.concatenate([[t_start], times])
        P = np.vstack([now[0], P])
        if V is not None and A is not None:
            V = np.vstack([now[1], V])
            A = np.vstack([now[2], A])
    return JointTrajectoryReference(times, P, V, A)


#: the analytic joint references :func:`joint_reference` builds by name
@dataclass(frozen=True)
class Excitation:
    """An exciting trajectory for identification: a finite Fourier series per joint (Swevers,
    Ganseman, Tükel, De Schutter, Van Brussel 1997),

    ``q_d,i(t) = q0_i + Σ_{l=1..L} (a_il / (l ω_f)) sin(l ω_f t) − (b_il / (l ω_f)) cos(l ω_f t)``,

    ``ω_f = 2π f_base``: periodic with period ``1 / f_base`` (so a bag of whole periods averages
    noise), exact derivatives of any order. :meth:`random` draws ``a, b`` from a seed and scales
    each joint to a half-span; ``fblin_ros.identify.excitation`` picks the seed that keeps the
    regressor best conditioned within the position, velocity and effort limits.

    offset : (n,) ``q0`` [rad]; a, b : (n, L) [rad/s]; base_frequency : f_base [Hz], > 0.
    """

    offset: np.ndarray
    a: np.ndarray
    b: np.ndarray
    base_frequency: float
    order: int = 4

    def __post_init__(self) -> None:
        off = _vec(self.offset, None, "offset")
        a = np.atleast_2d(np.asarray(self.a, dtype=float))
        b = np.atleast_2d(np.asarray(self.b, dtype=float))
        if a.shape != b.shape or a.shape[0] != off.size or not np.all(np.isfinite(a + b)):
            raise ReferenceSpecError(f"excitation coefficients a, b need shape ({off.size}, L) "
                                     f"and finite values, got {a.shape} and {b.shape}")
        if not (np.isfinite(self.base_frequency) and self.base_frequency > 0):
            raise ReferenceSpecError(f"excitation base frequency must be > 0 Hz, got "
                                     f"{self.base_frequency}")
        object.__setattr__(self, "offset", off)
        object.__setattr__(self, "a", a)
        object.__setattr__(self, "b", b)
        w = 2.0 * np.pi * float(self.base_frequency) * np.arange(1, a.shape[1] + 1)  # l ω_f
        c = -(b + 1j * a) / w  # q = q0 + Re Σ c_l e^{i l ω_f t}
        k = np.arange(self.order + 1)[:, None, None]
        object.__setattr__(self, "_w", w)
        object.__setattr__(self, "_c", (1j * w) ** k * c)  # (order+1, n, L): d^k/dt^k

    @classmethod
    def random(cls, *, center, half_span, base_frequency: float = 0.1, harmonics: int = 5,
               seed: int = 0, order: int = 4) -> Excitation:
        """Coefficients drawn from ``seed`` (normal, the higher harmonics weighted down as
        ``1/l``), starting at rest (``q̇_d(0) = q̈_d(0) = 0``: ``Σ_l a_il = 0``,
        ``Σ_l l b_il = 0``), each joint scaled so that ``q_d`` spans ``center ± half_span``
        [rad] over a period (a joint with half-span 0 stays at its centre)."""
        center = _vec(center, None, "center")
        n = center.size
        half = _vec(half_span, n, "half_span")
        if harmonics < 2:
            raise ReferenceSpecError(f"an excitation needs >= 2 harmonics, got {harmonics}")
        if np.any(half < 0):
            raise ReferenceSpecError(f"half_span must be >= 0, got {half.tolist()}")
        rng = np.random.default_rng(int(seed))
        l = np.arange(1, harmonics + 1, dtype=float)
        a = rng.standard_normal((n, harmonics)) / l
        b = rng.standard_normal((n, harmonics)) / l
        a -= a.mean(axis=1, keepdims=True)
        b -= np.outer(b @ l, l) / (l @ l)
        unit = cls(np.zeros(n), a, b, base_frequency, order)
        lo, hi = unit.position_bounds()
        scale = np.where(hi > lo, 2.0 * half / np.maximum(hi - lo, 1e-300), 0.0)
        mid = 0.5 * (lo + hi) * scale
        return cls(center - mid, a * scale[:, None], b * scale[:, None], base_frequency, order)

    @property
    def dim(self) -> int:
        return self.offset.size

    @property
    def period(self) -> float:
        """``1 / f_base`` [s]."""
        return 1.0 / float(self.base_frequency)

    def derivatives(self, t: float) -> np.ndarray:
        out = (self._c * np.exp(1j * self._w * t)).sum(axis=2).real
        out[0] += self.offset
        return out

    def position_bounds(self, samples: int = 2000) -> tuple[np.ndarray, np.ndarray]:
        """``(min, max)`` of ``q_d`` over a period (sampled at ``samples`` points per period
        and at every harmonic's quarter-period, widened by the sampling's bound on the rest)."""
        t = np.linspace(0.0, self.period, samples, endpoint=False)
        q = (self._c[0][None] * np.exp(1j * t[:, None, None] * self._w)).sum(axis=2).real
        slack = np.abs(self._c[1]).sum(axis=1) * 0.5 * self.period / samples
        return self.offset + q.min(axis=0) - slack, self.offset + q.max(axis=0) + slack

    def peak(self, k: int, samples: int = 2000) -> np.ndarray:
        """``max_t |q_d^(k)|`` over a period, per joint (``k = 1``: the velocity)."""
        t = np.linspace(0.0, self.period, samples, endpoint=False)
        d = (self._c[k][None] * np.exp(1j * t[:, None, None] * self._w)).sum(axis=2).real
        return np.abs(d).max(axis=0)


REFERENCE_TYPES = ("sinusoid", "setpoint", "quintic", "excitation")


def joint_reference(kind: str, n: int, *, offset=0.0, amplitude=0.0, frequency=0.0, phase=0.0,
                    goal=None, start=None, duration: float = 1.0, t0: float = 0.0,
                    harmonics: int = 5, seed: int = 0, a=None, b=None):
    """Build a joint reference by name, as a parameter file describes it.

    ``kind``: ``sinusoid`` (offset, amplitude, frequency [Hz], phase), ``setpoint`` (offset),
    ``quintic`` (start, goal, duration, t0), ``excitation`` (:meth:`Excitation.random`: centre
    ``offset``, half-span ``amplitude``, base ``frequency`` [Hz], ``harmonics``, ``seed``; or,
    with ``a`` and ``b``, :class:`Excitation` itself: ``offset`` its ``q0``, ``a`` and ``b``
    its coefficients row-major, ``n · harmonics`` values each [rad/s]).
    Scalars apply to every joint.
    """
    if kind != "excitation" and (a is not None or b is not None):
        raise ReferenceSpecError(f"coefficients a, b are an excitation's (type excitation), not "
                                 f"a {kind} reference's")
    if kind == "excitation":
        freq = np.atleast_1d(np.asarray(frequency, dtype=float))
        if freq.size != 1:
            raise ReferenceSpecError("an excitation takes one base frequency [Hz] for all "
                                     f"joints, got {freq.tolist()}")
        if (a is None) != (b is None):
            raise ReferenceSpecError("an excitation's coefficients need both a and b (or "
                                     "neither, for the series of the seed)")
        if a is not None:
            coeffs = []
            for name, c in (("a", a), ("b", b)):
                c = np.asarray(c, dtype=float).ravel()
                if c.size != n * int(harmonics):
                    raise ReferenceSpecError(
                        f"excitation coefficients {name} need {n} x {int(harmonics)} values "
                        f"(joints x harmonics, row-major), got {c.size}")
                coeffs.append(c.reshape(n, int(harmonics)))
            return Excitation(_vec(offset, n, "offset"), coeffs[0], coeffs[1], float(freq[0]))
        return Excitation.random(center=_vec(offset, n, "offset"), half_span=amplitude,
                                 base_frequency=float(freq[0]), harmonics=int(harmonics),
                                 seed=int(seed))
    if kind == "sinusoid":
        return JointSinusoid(offset=_vec(offset, n, "offset"), amplitude=amplitude,
                             frequency=frequency, phase=phase)
    if kind == "setpoint":
        return Setpoint(_vec(offset, n, "offset"))
    if kind == "quintic":
        if goal is None:
            raise ReferenceSpecError("a quintic reference needs a goal")
        return QuinticPointToPoint(start=_vec(offset if start is None else start, n, "start"),
                                   goal=_vec(goal, n, "goal"), duration=duration, t0=t0)
    raise ReferenceSpecError(f"unknown reference type {kind!r}; use one of "
                             f"{', '.join(REFERENCE_TYPES)}")


def check_within_limits(reference, lower: np.ndarray, upper: np.ndarray,
                        names: Sequence[str]) -> None:
    """Refuse (``ReferenceSpecError``, one sentence naming the joint) an analytic reference whose
    ``q_d`` leaves the position limits ``[lower, upper]`` at any time (``position_bounds``)."""
    bounds = getattr(reference, "position_bounds", None)
    if bounds is None:
        return
    lo, hi = bounds()
    for i in np.flatnonzero((lo < lower - 1e-12) | (hi > upper + 1e-12)):
        raise ReferenceSpecError(
            f"the reference of joint '{names[i]}' spans [{lo[i]:.4g}, {hi[i]:.4g}], outside its "
            f"position limits [{lower[i]:.4g}, {upper[i]:.4g}]: move reference.offset or reduce "
            "reference.amplitude / reference.goal")
