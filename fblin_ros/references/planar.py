"""Planar position references ``y_d(t) ∈ R²`` [m] for wheeled robots (lecture 2.2.1).

Every class answers ``derivatives(t) -> ndarray (order + 1, 2)`` (row ``k`` is ``y_d^(k)`` in
m/s**k, in the ``odom`` frame) and, for the unicycle's hot path, ``flat(t)`` →
``(x, y, ẋ, ẏ, ẍ, ÿ)`` as plain floats, with no array allocated. ``t`` [s] is the reference's
time: the controller's time (``UnicycleController.reference_time``: by default the time since
the first state; a :class:`PathSpline` built from a ``nav_msgs/Path`` carries its stamps in that
same time).

* :class:`Circle`, :class:`FigureEight` (lemniscate of Gerono), :class:`StraightLine` — analytic,
  exact to any order.
* :class:`StopAndRestart` — a line or an arc travelled with a speed that ramps up, cruises, ramps
  down to rest, dwells, and repeats; the ramps are quintic smoothsteps, so ``ÿ_d`` and ``y_d⃛`` are
  continuous.
* :class:`PathSpline` — a smooth interpolant of time-stamped points ``(t_i, x_i, y_i)``: a quintic
  spline (C⁴) with the robot at rest at both ends (held there beyond them, C² everywhere), or a
  natural cubic (C²) extrapolated along its end tangents; :func:`time_path` gives the knot times
  of a ``nav_msgs/Path`` (its stamps, or timed at a speed from the current reference).
"""
from __future__ import annotations

import bisect
import math
from collections.abc import Sequence

import numpy as np

_HALF_PI = 0.5 * math.pi


def _check_finite(name: str, value: float) -> float:
    value = float(value)
    if not math.isfinite(value):
        raise ValueError(f"{name} must be a finite number, got {value}")
    return value


def _check_order(order: int) -> int:
    if int(order) != order or order < 0:
        raise ValueError(f"order must be a non-negative integer, got {order!r}")
    return int(order)


def _point(name: str, value: Sequence[float]) -> tuple[float, float]:
    arr = np.asarray(value, dtype=float).ravel()
    if arr.shape != (2,) or not np.all(np.isfinite(arr)):
        raise ValueError(f"{name} must be two finite numbers (x, y) [m], got {value!r}")
    return float(arr[0]), float(arr[1])


class _Planar:
    """Shared ``derivatives`` built from ``flat`` (order 2) or ``_derivative(t, k)``."""

    dim = 2
    order = 2

    def flat(self, t: float) -> tuple[float, float, float, float, float, float]:
        raise NotImplementedError

    def _derivative(self, t: float, k: int) -> tuple[float, float]:
        raise NotImplementedError

    def derivatives(self, t: float) -> np.ndarray:
        """``[y_d, ẏ_d, …, y_d^(order)]`` at ``t`` [s], shape ``(order + 1, 2)``."""
        if self.order == 2:
            return np.array(self.flat(t)).reshape(3, 2)
        return np.array([self._derivative(t, k) for k in range(self.order + 1)])

    def heading(self, t: float, reverse: bool = False) -> float:
        """``x3d = atan2(ẏ2d, ẏ1d) + kπ`` [rad] (lecture 2.2.1), ``k = 1`` when ``reverse``.

        Where the reference is at rest the direction of its acceleration is used (the limit of
        the tangent as the speed goes to zero); ``0`` where both vanish.
        """
        r = self.flat(t)
        if r[2] * r[2] + r[3] * r[3] > 1e-24:
            th = math.atan2(r[3], r[2])
        elif r[4] * r[4] + r[5] * r[5] > 1e-24:
            th = math.atan2(r[5], r[4])
        else:
            th = 0.0
        if reverse:
            th += math.pi
        return (th + math.pi) % (2.0 * math.pi) - math.pi


class Circle(_Planar):
    """``y_d = c + R (cos θ, sin θ)``, ``θ = ω t + φ``: speed ``|R ω|`` [m/s], turn rate ``ω``.

    Parameters
    ----------
    center : (2,) [m]
    radius : float [m], > 0
    omega : float [rad/s], nonzero; positive is counter-clockwise
    phase : float [rad], the angle ``θ`` at ``t = 0``
    order : int, highest derivative returned by :meth:`derivatives`
    """

    def __init__(self, center: Sequence[float] = (0.0, 0.0), radius: float = 1.0,
                 omega: float = 0.5, phase: float = 0.0, order: int = 2) -> None:
        self.center = _point("center", center)
        self.radius = _check_finite("radius", radius)
        self.omega = _check_finite("omega", omega)
        self.phase = _check_finite("phase", phase)
        self.order = _check_order(order)
        if self.radius <= 0:
            raise ValueError(f"circle radius must be > 0 m, got {radius}")
        if self.omega == 0:
            raise ValueError("circle omega must be nonzero rad/s (use StraightLine for a setpoint)")

    def flat(self, t):
        th = self.omega * t + self.phase
        c, s = math.cos(th), math.sin(th)
        r, w = self.radius, self.omega
        rw = r * w
        rww = rw * w
        return (self.center[0] + r * c, self.center[1] + r * s, -rw * s, rw * c, -rww * c, -rww * s)

    def _derivative(self, t, k):
        th = self.omega * t + self.phase + k * _HALF_PI
        a = self.radius * self.omega**k
        base = self.center if k == 0 else (0.0, 0.0)
        return base[0] + a * math.cos(th), base[1] + a * math.sin(th)


class FigureEight(_Planar):
    """Lemniscate of Gerono: ``y_d = c + (a sin θ, b sin θ cos θ)``, ``θ = ω t + φ``.

    Its speed never vanishes: ``ẏ_d = ω (a cos θ, b cos 2θ)`` is zero only if ``cos θ`` and
    ``cos 2θ`` vanish together, which they never do — so the unicycle's feedforward exists
    everywhere. The period is ``2π/|ω|``.

    Parameters
    ----------
    center : (2,) [m]
    a : float [m], half-width along ``x``, > 0
    b : float [m], the loops reach ``y = ± b/2``, > 0
    omega : float [rad/s], nonzero
    phase : float [rad]
    order : int
    """

    def __init__(self, center: Sequence[float] = (0.0, 0.0), a: float = 2.0, b: float = 2.0,
                 omega: float = 0.3, phase: float = 0.0, order: int = 2) -> None:
        self.center = _point("center", center)
        self.a = _check_finite("a", a)
        self.b = _check_finite("b", b)
        self.omega = _check_finite("omega", omega)
        self.phase = _check_finite("phase", phase)
        self.order = _check_order(order)
        if self.a <= 0 or self.b <= 0:
            raise ValueError(f"figure-eight sizes a, b must be > 0 m, got a={a}, b={b}")
        if self.omega == 0:
            raise ValueError("figure-eight omega must be nonzero rad/s")

    def flat(self, t):
        th = self.omega * t + self.phase
        s1, c1 = math.sin(th), math.cos(th)
        s2, c2 = 2.0 * s1 * c1, c1 * c1 - s1 * s1
        w = self.omega
        a, hb = self.a, 0.5 * self.b
        return (self.center[0] + a * s1, self.center[1] + hb * s2,
                a * w * c1, 2.0 * hb * w * c2,
                -a * w * w * s1, -4.0 * hb * w * w * s2)

    def _derivative(self, t, k):
        th = self.omega * t + self.phase
        w = self.omega
        x = self.a * w**k * math.sin(th + k * _HALF_PI)
        y = 0.5 * self.b * (2.0 * w) ** k * math.sin(2.0 * th + k * _HALF_PI)
        if k == 0:
            return self.center[0] + x, self.center[1] + y
        return x, y


class StraightLine(_Planar):
    """``y_d = p0 + v t``: constant velocity ``v`` [m/s]; ``v = 0`` is a setpoint at ``p0``.

    Parameters
    ----------
    start : (2,) [m], the position at ``t = 0``
    velocity : (2,) [m/s]
    order : int
    """

    def __init__(self, start: Sequence[float] = (0.0, 0.0),
                 velocity: Sequence[float] = (0.5, 0.0), order: int = 2) -> None:
        self.start = _point("start", start)
        self.velocity = _point("velocity", velocity)
        self.order = _check_order(order)

    @classmethod
    def from_heading(cls, start: Sequence[float], heading: float, speed: float,
                     order: int = 2) -> StraightLine:
        """A line leaving ``start`` [m] along ``heading`` [rad] at ``speed`` [m/s]."""
        return cls(start, (speed * math.cos(heading), speed * math.sin(heading)), order)

    def flat(self, t):
        vx, vy = self.velocity
        return (self.start[0] + vx * t, self.start[1] + vy * t, vx, vy, 0.0, 0.0)

    def _derivative(self, t, k):
        if k == 0:
            return self.start[0] + self.velocity[0] * t, self.start[1] + self.velocity[1] * t
        if k == 1:
            return self.velocity
        return 0.0, 0.0


def _smoothstep(tau: float) -> tuple[float, float, float, float]:
    """Quintic smoothstep ``S = 10τ³ − 15τ⁴ + 6τ⁵`` on [0, 1]: ``(∫S, S, S', S'')`` at ``τ``."""
    t2 = tau * tau
    t3 = t2 * tau
    integral = t3 * tau * (2.5 - 3.0 * tau + t2)
    s = t3 * (10.0 - 15.0 * tau + 6.0 * t2)
    ds = 30.0 * t2 * (1.0 - 2.0 * tau + t2)
    dds = 60.0 * tau * (1.0 - 3.0 * tau + 2.0 * t2)
    return integral, s, ds, dds


class StopAndRestart(_Planar):
    """Travel, stop, dwell and restart, again and again, along a line or an arc.

    One cycle of duration ``T = 2 ramp + cruise + dwell`` [s]: the speed rises from 0 to ``speed``
    over ``ramp`` (a quintic smoothstep), holds for ``cruise``, falls back to 0 over ``ramp``, and
    stays 0 for ``dwell``. Each cycle covers ``speed · (ramp + cruise)`` metres of the path. The
    path leaves ``start`` along ``heading``; with a finite ``radius`` it is a circle turning left
    (``radius > 0``) or right (``radius < 0``). The reference starts at rest at ``t = 0`` and is at
    rest at ``start`` for ``t < 0``.

    Parameters
    ----------
    start : (2,) [m]
    heading : float [rad]
    speed : float [m/s], > 0, the cruise speed
    ramp, cruise, dwell : float [s]; ``ramp > 0``, the others ``≥ 0``
    radius : float [m], ``inf`` for a straight line
    cycles : int or None; after that many cycles the reference stays at rest (None: forever)
    """

    def __init__(self, start: Sequence[float] = (0.0, 0.0), heading: float = 0.0,
                 speed: float = 0.5, ramp: float = 2.0, cruise: float = 3.0, dwell: float = 3.0,
                 radius: float = math.inf, cycles: int | None = None) -> None:
        self.start = _point("start", start)
        self.heading0 = _check_finite("heading", heading)
        self.speed = _check_finite("speed", speed)
        self.ramp = _check_finite("ramp", ramp)
        self.cruise = _check_finite("cruise", cruise)
        self.dwell = _check_finite("dwell", dwell)
        if self.speed <= 0:
            raise ValueError(f"stop-and-restart speed must be > 0 m/s, got {speed}")
        if self.ramp <= 0 or self.cruise < 0 or self.dwell < 0:
            raise ValueError(f"need ramp > 0 s and cruise, dwell >= 0 s, got ramp={ramp}, "
                             f"cruise={cruise}, dwell={dwell}")
        radius = float(radius)
        if math.isnan(radius) or radius == 0:
            raise ValueError(f"radius must be nonzero (inf for a straight line), got {radius}")
        self.radius = radius
        if cycles is not None and (int(cycles) != cycles or cycles < 1):
            raise ValueError(f"cycles must be a positive integer or None, got {cycles!r}")
        self.cycles = cycles
        self.period = 2.0 * self.ramp + self.cruise + self.dwell
        self.distance_per_cycle = self.speed * (self.ramp + self.cruise)
        ch, sh = math.cos(self.heading0), math.sin(self.heading0)
        if math.isfinite(radius):
            self._center = (self.start[0] - radius * sh, self.start[1] + radius * ch)

    def arc_length(self, t: float) -> tuple[float, float, float]:
        """``(s, ṡ, s̈)`` [m, m/s, m/s²]: the distance travelled along the path and its rates."""
        if t <= 0.0:
            return 0.0, 0.0, 0.0
        k = math.floor(t / self.period)
        if self.cycles is not None and k >= self.cycles:
            return self.cycles * self.distance_per_cycle, 0.0, 0.0
        tau = t - k * self.period
        base = k * self.distance_per_cycle
        V, Tr, Tc = self.speed, self.ramp, self.cruise
        if tau < Tr:
            i, s, ds, _ = _smoothstep(tau / Tr)
            return base + V * Tr * i, V * s, V * ds / Tr
        if tau < Tr + Tc:
            return base + V * (0.5 * Tr + tau - Tr), V, 0.0
        if tau < 2.0 * Tr + Tc:
            u = (tau - Tr - Tc) / Tr
            i, s, ds, _ = _smoothstep(u)
            return base + V * (0.5 * Tr + Tc) + V * Tr * (u - i), V * (1.0 - s), -V * ds / Tr
        return base + self.distance_per_cycle, 0.0, 0.0

    def flat(self, t):
        s, ds, dds = self.arc_length(t)
        R = self.radius
        if math.isfinite(R):
            th = self.heading0 + s / R
            c, sn = math.cos(th), math.sin(th)
            px, py = self._center[0] + R * sn, self._center[1] - R * c
            kx, ky = -sn / R, c / R  # p''(s): curvature towards the centre
        else:
            c, sn = math.cos(self.heading0), math.sin(self.heading0)
            px, py = self.start[0] + s * c, self.start[1] + s * sn
            kx = ky = 0.0
        ds2 = ds * ds
        return px, py, c * ds, sn * ds, kx * ds2 + c * dds, ky * ds2 + sn * dds

    def stopped(self, t: float) -> bool:
        """True while the reference dwells at rest (inside a dwell, before 0 or after the end)."""
        return self.arc_length(t)[1] == 0.0


def times_from_speed(x: Sequence[float], y: Sequence[float], speed: float,
                     t0: float = 0.0) -> np.ndarray:
    """Time stamps [s] for points ``(x_i, y_i)`` [m] travelled at an average ``speed`` [m/s].

    For a ``nav_msgs/Path`` whose poses carry no stamps: ``t_i = t0 + (chord length to i)/speed``.
    Repeated points must be removed first (they would get equal stamps).
    """
    speed = _check_finite("speed", speed)
    if speed <= 0:
        raise ValueError(f"path speed must be > 0 m/s, got {speed}")
    xy = np.column_stack([np.asarray(x, float), np.asarray(y, float)])
    d = np.hypot(*np.diff(xy, axis=0).T)
    return float(t0) + np.concatenate([[0.0], np.cumsum(d)]) / speed


def time_path(xy, stamps, header_stamp: float = 0.0, *, t0: float, t_now: float, speed: float,
              current: Sequence[float] | None = None) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """The knots ``(t, x, y)`` [s, m, m] of a path in controller time (``stamp − t0``).

    ``xy`` (n, 2) [m] are a nav_msgs/Path's positions, ``stamps`` (n,) its poses' stamps and
    ``header_stamp`` its header's [s]. Stamps that are all non-zero and strictly increasing are
    kept. Otherwise consecutive repeated positions are dropped, ``current`` (the reference position
    now) is put first if the path does not start there (so ``y_d`` stays continuous), and the
    points are timed at ``speed`` [m/s] (:func:`times_from_speed`) from the header stamp, or from
    ``t_now`` when it is zero. ``ValueError`` for no, non-finite or fewer than two distinct points.
    """
    xy = np.asarray(xy, dtype=float).reshape(-1, 2)
    st = np.asarray(stamps, dtype=float)
    if not len(xy):
        raise ValueError("the path has no poses")
    if not np.all(np.isfinite(xy)):
        raise ValueError("the path has NaN or inf positions")
    if len(st) >= 2 and np.all(st > 0.0) and np.all(np.diff(st) > 0.0):
        return st - t0, xy[:, 0], xy[:, 1]
    if current is not None and np.hypot(*(xy[0] - current)) > 1e-3:
        xy = np.vstack([current, xy])
    xy = xy[np.concatenate([[True], np.any(np.diff(xy, axis=0) != 0.0, axis=1)])]
    if len(xy) < 2:
        raise ValueError("the path needs two distinct positions (or stamped poses); it has one "
                         "and the robot's reference is already there")
    start = header_stamp - t0 if header_stamp > 0.0 else t_now
    return times_from_speed(xy[:, 0], xy[:, 1], speed, start), xy[:, 0], xy[:, 1]


class PathSpline(_Planar):
    """A C² (or better) interpolant through time-stamped points ``(t_i, x_i, y_i)``.

    Parameters
    ----------
    t : (n,) [s], strictly increasing, ``n ≥ 2``
    x, y : (n,) [m]
    kind : {"rest", "natural"}
        ``"rest"`` (default): a quintic spline (C⁴ inside) with zero velocity and acceleration at
        both ends; before ``t_0`` and after ``t_{n−1}`` the reference holds the end point — C² for
        all ``t``: a path is started from rest and ends at rest. ``"natural"``: a natural cubic
        spline (C², ``ÿ = 0`` at the ends) continued along its end tangents at constant velocity —
        also C² for all ``t``: for a robot already moving when the path arrives.

    Evaluation is a bisection over the knots and Horner's rule on plain floats (no scipy call at
    run time); scipy builds the spline once.
    """

    def __init__(self, t: Sequence[float], x: Sequence[float], y: Sequence[float],
                 kind: str = "rest") -> None:
        from scipy.interpolate import BSpline, CubicSpline, PPoly, make_interp_spline

        t = np.asarray(t, dtype=float).ravel()
        x = np.asarray(x, dtype=float).ravel()
        y = np.asarray(y, dtype=float).ravel()
        if not (t.size == x.size == y.size):
            raise ValueError(f"path arrays must have equal lengths, got t:{t.size} x:{x.size} "
                             f"y:{y.size}")
        if t.size < 2:
            raise ValueError(f"a path needs at least 2 points, got {t.size}")
        if not (np.all(np.isfinite(t)) and np.all(np.isfinite(x)) and np.all(np.isfinite(y))):
            raise ValueError("path times and points must be finite (no NaN or inf)")
        if np.any(np.diff(t) <= 0):
            i = int(np.argmax(np.diff(t) <= 0))
            raise ValueError(f"path time stamps must strictly increase; t[{i}]={t[i]:.9g} s, "
                             f"t[{i + 1}]={t[i + 1]:.9g} s")
        if kind not in ("rest", "natural"):
            raise ValueError(f"path spline kind must be 'rest' or 'natural', got {kind!r}")
        self.kind = kind
        self.t_start, self.t_end = float(t[0]), float(t[-1])
        self.points = np.column_stack([x, y])
        pts = np.column_stack([x, y])
        if kind == "rest":
            zero = np.zeros(2)
            bc = ([(1, zero), (2, zero)], [(1, zero), (2, zero)])
            spl = make_interp_spline(t, pts, k=5, bc_type=bc)
            polys = [PPoly.from_spline(BSpline(spl.t, spl.c[:, i], spl.k)) for i in range(2)]
            breaks = polys[0].x
            coeffs = np.stack([p.c for p in polys], axis=-1)  # (k+1, m, 2)
        else:
            cs = CubicSpline(t, pts, bc_type="natural")
            breaks, coeffs = cs.x, cs.c
        keep = np.diff(breaks) > 0
        self._breaks = breaks[:-1][keep].tolist()
        # per interval: ascending-power coefficients for x and y, as Python floats
        c = coeffs[:, keep, :][::-1]  # (k+1, m, 2), c[j] multiplies (t - t_i)^j
        self._cx = [c[:, i, 0].tolist() for i in range(c.shape[1])]
        self._cy = [c[:, i, 1].tolist() for i in range(c.shape[1])]
        self._end = self._eval(self.t_end - self._breaks[-1], len(self._breaks) - 1)
        self._begin = self._eval(0.0, 0)

    def _eval(self, h: float, i: int) -> tuple[float, ...]:
        cx, cy = self._cx[i], self._cy[i]
        out = []
        for c in (cx, cy):
            p = dp = ddp = 0.0
            for j in range(len(c) - 1, -1, -1):  # Horner for p, p', p''
                ddp = ddp * h + 2.0 * dp
                dp = dp * h + p
                p = p * h + c[j]
            out.append((p, dp, ddp))
        (x, vx, ax), (y, vy, ay) = out
        return x, y, vx, vy, ax, ay

    def flat(self, t):
        if t >= self.t_end:
            x, y, vx, vy, ax, ay = self._end
            if self.kind == "rest":
                return x, y, 0.0, 0.0, 0.0, 0.0
            h = t - self.t_end
            return x + vx * h, y + vy * h, vx, vy, 0.0, 0.0
        if t <= self.t_start:
            x, y, vx, vy, ax, ay = self._begin
            if self.kind == "rest":
                return x, y, 0.0, 0.0, 0.0, 0.0
            h = t - self.t_start
            return x + vx * h, y + vy * h, vx, vy, 0.0, 0.0
        i = bisect.bisect_right(self._breaks, t) - 1
        return self._eval(t - self._breaks[i], i)

    @property
    def duration(self) -> float:
        return self.t_end - self.t_start
