"""Unicycle trajectory tracking: feedforward and dynamic feedback linearization (lecture 2.2.1).

Plant (42): ``ẋ1 = cos x3 u1``, ``ẋ2 = sin x3 u1``, ``ẋ3 = u2`` (positions [m] and yaw [rad] of
``base_link`` in ``odom``; ``u1`` [m/s] forward speed, ``u2`` [rad/s] turn rate). Output
``y = (x1, x2)``; the reference gives ``y_d, ẏ_d, ÿ_d`` (rows of a ``(3, 2)`` array).

Feedforward (lecture 2.2.1, docs/theory.md errata 5: ``d/dt atan a = ȧ/(1 + a²)``)::

    x3d = atan2(ẏ2d, ẏ1d) + kπ,   u1d = ±√(ẏ1d² + ẏ2d²),   u2d = (ẏ1d ÿ2d − ÿ1d ẏ2d)/(ẏ1d² + ẏ2d²)

with ``k = 0`` and ``+`` forward, ``k = 1`` and ``−`` in reverse.

Dynamic feedback linearization: the compensator ``ξ = u1`` makes ``ÿ = v`` (43)–(44) with::

    ξ̇ = v1 cos x3 + v2 sin x3                       (45)
    u2 = (v2 cos x3 − v1 sin x3)/ξ                  (46)
    v = ÿ_d − k_p (y − y_d) − k_d (ẏ − ẏ_d)          (47),   ẏ = ξ (cos x3, sin x3)

so the error ``z = (e, ė) = (y − y_d, ẏ − ẏ_d)`` [m, m/s] obeys ``ż = A z``,
``A = [[0, I], [−k_p, −k_d]]``. The law is singular at ``ξ = 0`` (the robot at rest):
:class:`UnicycleController` keeps ``|ξ| ≥ ξ_min`` with the sign of the direction of travel and
stands still while the reference is at rest (see its docstring for the exact rule).

The pure functions work on plain floats (``math``), so one evaluation is a few trig calls.
"""
from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass, field

import numpy as np

from fblin_ros.laws.controller import Controller, Evaluation
from fblin_ros.laws.gains import ChainGains, GainError, gains_from_natural_frequency
from fblin_ros.laws.hold import HoldConfig
from fblin_ros.plants.unicycle import Unicycle

# A reference speed² [m²/s²] below which the heading of the reference is undefined.
_SPEED2_EPS = 1e-18


# --------------------------------------------------------------------------------------------
# gains
# --------------------------------------------------------------------------------------------
def _as_2x2(value, name: str) -> np.ndarray:
    arr = np.asarray(value, dtype=float)
    if arr.ndim == 0:
        arr = arr * np.eye(2)
    elif arr.shape == (2,):
        arr = np.diag(arr)
    elif arr.shape == (4,):
        arr = arr.reshape(2, 2)
    if arr.shape != (2, 2):
        raise GainError(f"{name} must be a scalar, a 2-vector (diagonal) or a 2×2 matrix, "
                        f"got shape {np.shape(value)}")
    if not np.all(np.isfinite(arr)):
        raise GainError(f"{name} must be finite, got {arr.tolist()}")
    return arr


@dataclass(frozen=True)
class UnicycleGains:
    """The 2×2 gains of (47), validated so that ``A = [[0, I], [−k_p, −k_d]]`` is Hurwitz.

    Attributes
    ----------
    kp : ndarray (2, 2) [1/s²]
        Position gain; a scalar or a 2-vector is taken as a diagonal.
    kd : ndarray (2, 2) [1/s]
        Velocity gain; likewise.

    The lecture asks for positive definite matrices; what the error dynamics need is ``A``
    Hurwitz, which is what is checked (for diagonal gains: every entry > 0, Routh–Hurwitz).
    Build them directly, from closed-loop poles (:meth:`from_poles`), from a natural frequency and
    damping ratio (:meth:`from_natural_frequency`) or from per-axis :class:`ChainGains`.
    """

    kp: np.ndarray
    kd: np.ndarray
    flat: tuple[float, ...] = field(init=False, repr=False, compare=False)

    def __post_init__(self) -> None:
        kp = _as_2x2(self.kp, "kp")
        kd = _as_2x2(self.kd, "kd")
        kp.setflags(write=False)
        kd.setflags(write=False)
        object.__setattr__(self, "kp", kp)
        object.__setattr__(self, "kd", kd)
        eig = np.linalg.eigvals(self.closed_loop_matrix())
        if not np.all(eig.real < 0.0):
            raise GainError("unicycle gains do not make A = [[0, I], [-kp, -kd]] Hurwitz: "
                            f"closed-loop eigenvalues {np.round(eig, 6).tolist()} "
                            "(all need a negative real part; diagonal gains must all be > 0)")
        object.__setattr__(self, "flat", tuple(float(v) for v in (*kp.ravel(), *kd.ravel())))

    @classmethod
    def from_poles(cls, poles: Sequence[complex] | Sequence[Sequence[complex]]) -> UnicycleGains:
        """Diagonal gains placing the poles of each axis' chain ``ë + k_d ė + k_p e = 0``.

        ``poles``: two poles for both axes (``[-2, -2]``, ``[-1+1j, -1-1j]``) or one pair per axis.
        """
        return cls.from_chain(ChainGains.from_poles(poles, 2, names=("x", "y")))

    @classmethod
    def from_chain(cls, chain: ChainGains) -> UnicycleGains:
        if chain.order != 2 or chain.n_outputs != 2:
            raise GainError(f"the unicycle needs second-order chains for 2 outputs, got order "
                            f"{chain.order} for {chain.n_outputs} outputs")
        return cls(np.diag(chain.k[:, 0]), np.diag(chain.k[:, 1]))

    @classmethod
    def from_natural_frequency(cls, omega_n: float, zeta: float) -> UnicycleGains:
        """``k_p = ω_n² I``, ``k_d = 2 ζ ω_n I`` [1/s², 1/s]."""
        kp, kd = gains_from_natural_frequency(omega_n, zeta)
        return cls(kp, kd)

    def closed_loop_matrix(self) -> np.ndarray:
        """``A`` (4, 4) of ``ż = A z``, ``z = (e1, e2, ė1, ė2)`` (the stacking of ChainGains)."""
        A = np.zeros((4, 4))
        A[:2, 2:] = np.eye(2)
        A[2:, :2] = -self.kp
        A[2:, 2:] = -self.kd
        return A

    def eigenvalues(self) -> np.ndarray:
        return np.linalg.eigvals(self.closed_loop_matrix())


DEFAULT_POLES = (-1.5, -1.5)
"""Default closed-loop poles of each axis [1/s]: ``k_p = 2.25``, ``k_d = 3``."""

#: the safe commands of :meth:`UnicycleController.safe_command`
SAFE_MODES = ("zero",)


# --------------------------------------------------------------------------------------------
# pure laws
# --------------------------------------------------------------------------------------------
def _flat_ref(ref) -> tuple[float, float, float, float, float, float]:
    """``(y1d, y2d, ẏ1d, ẏ2d, ÿ1d, ÿ2d)`` from a ``(≥3, 2)`` array or a flat 6-sequence."""
    if isinstance(ref, tuple) and len(ref) == 6:
        return ref
    r = np.asarray(ref, dtype=float)
    if r.shape == (6,):
        return tuple(r.tolist())
    if r.ndim != 2 or r.shape[0] < 3 or r.shape[1] != 2:
        raise ValueError(f"the unicycle needs y_d, ẏ_d, ÿ_d: a (3, 2) reference, got {r.shape}")
    return tuple(r[:3].ravel().tolist())


def feedforward(ref, reverse: bool = False) -> tuple[float, float, float]:
    """``(x3d, u1d, u2d)`` [rad, m/s, rad/s] of lecture 2.2.1 from ``y_d, ẏ_d, ÿ_d``.

    Parameters
    ----------
    ref : array (3, 2) or 6 floats
        ``y_d`` [m], ``ẏ_d`` [m/s], ``ÿ_d`` [m/s²] in ``odom``.
    reverse : bool
        ``k = 1``: drive backwards (``x3d`` turned by π, ``u1d ≤ 0``).

    Where the reference is at rest (``|ẏ_d| = 0``) the heading is taken along ``ÿ_d`` (the limit of
    the tangent), or 0 if that vanishes too, and ``u2d = 0``; ``u1d = 0`` there. The curvature
    rate ``u2d`` does not depend on the direction of travel.
    """
    _, _, vx, vy, ax, ay = _flat_ref(ref)
    sp2 = vx * vx + vy * vy
    if sp2 > _SPEED2_EPS:
        th = math.atan2(vy, vx)
        u2d = (vx * ay - ax * vy) / sp2
    else:
        th = math.atan2(ay, ax) if ax * ax + ay * ay > _SPEED2_EPS else 0.0
        u2d = 0.0
    speed = math.sqrt(sp2)
    if reverse:
        th += math.pi
        speed = -speed
    th = (th + math.pi) % (2.0 * math.pi) - math.pi
    return th, speed, u2d


def feedforward_state(ref, reverse: bool = False) -> np.ndarray:
    """``x_d = (y1d, y2d, x3d)`` [m, m, rad]: the state that is exactly on the trajectory."""
    r = _flat_ref(ref)
    return np.array([r[0], r[1], feedforward(r, reverse)[0]])


def _dfl(x1: float, x2: float, x3: float, xi: float, r: Sequence[float], k: Sequence[float]):
    """The core of (45)–(47) on floats: ``(u2, ξ̇, e1, e2, ė1, ė2, c, s)``.

    ``r`` = ``(y1d, y2d, ẏ1d, ẏ2d, ÿ1d, ÿ2d)``, ``k`` = ``UnicycleGains.flat``.
    """
    c = math.cos(x3)
    s = math.sin(x3)
    e1 = x1 - r[0]
    e2 = x2 - r[1]
    ed1 = xi * c - r[2]
    ed2 = xi * s - r[3]
    v1 = r[4] - k[0] * e1 - k[1] * e2 - k[4] * ed1 - k[5] * ed2   # (47)
    v2 = r[5] - k[2] * e1 - k[3] * e2 - k[6] * ed1 - k[7] * ed2
    return (v2 * c - v1 * s) / xi, v1 * c + v2 * s, e1, e2, ed1, ed2, c, s   # (46), (45)


def unicycle_dfl(x: Sequence[float], xi: float, ref, gains: UnicycleGains
                 ) -> tuple[tuple[float, float], float]:
    """Dynamic feedback linearization (45)–(47): ``(u, ξ̇)`` with ``u = (ξ, u2)``.

    Parameters
    ----------
    x : 3 floats
        ``(x1, x2, x3)`` [m, m, rad], the pose of ``base_link`` in ``odom``.
    xi : float
        The compensator ``ξ = u1`` [m/s]; must be nonzero (the law is singular at 0 — keeping it
        away is the caller's job, :class:`UnicycleController` does).
    ref : array (3, 2) or 6 floats
        ``y_d, ẏ_d, ÿ_d``.
    gains : UnicycleGains

    Returns
    -------
    u : (float, float)
        ``(u1, u2) = (ξ, u2)`` [m/s, rad/s].
    xi_dot : float
        ``ξ̇`` [m/s²] of (45).
    """
    xi = float(xi)
    if xi == 0.0 or not math.isfinite(xi):
        raise ValueError(f"the unicycle DFL is singular at ξ = 0 (and needs a finite ξ), got {xi}")
    out = _dfl(float(x[0]), float(x[1]), float(x[2]), xi, _flat_ref(ref), gains.flat)
    return (xi, out[0]), out[1]


# --------------------------------------------------------------------------------------------
# controllers
# --------------------------------------------------------------------------------------------
@dataclass(frozen=True)
class UnicycleLimitsConfig:
    """The controller's own rules around the singularity and its command limits.

    Attributes
    ----------
    xi_min : float [m/s], > 0
        The compensator is kept at ``σ ξ ≥ ξ_min`` (``σ = +1`` forward, ``−1`` reverse). Below it
        the commanded turn rate ``u2 ∝ 1/ξ`` would blow up.
    max_speed : float [m/s], > xi_min
        ``|ξ| = |u1| ≤ max_speed``; ``ξ`` is clamped, not only the command, so no wind-up.
    max_turn_rate : float [rad/s], > 0
        ``|u2| ≤ max_turn_rate``; reported as ``saturated`` when it clips.
    reverse : bool
        Drive backwards (``k = 1``, ``σ = −1``).
    stop_radius : float [m], ≥ 0
        Standstill: while the reference is at rest (``|ẏ_d| < ξ_min``) and the position error is
        below this, the command is zero. 0 disables standstill.
    """

    xi_min: float = 0.05
    max_speed: float = math.inf
    max_turn_rate: float = math.inf
    reverse: bool = False
    stop_radius: float = 0.05

    def __post_init__(self) -> None:
        for name in ("xi_min", "max_speed", "max_turn_rate"):
            value = getattr(self, name)
            if not (isinstance(value, (int, float)) and not math.isnan(value) and value > 0):
                raise ValueError(f"{name} must be a number > 0, got {value!r}")
        if not self.max_speed > self.xi_min:
            raise ValueError(f"max_speed ({self.max_speed} m/s) must exceed xi_min "
                             f"({self.xi_min} m/s)")
        if not (math.isfinite(self.stop_radius) and self.stop_radius >= 0):
            raise ValueError(f"stop_radius must be a finite number >= 0 m, got {self.stop_radius}")

    @property
    def sign(self) -> float:
        return -1.0 if self.reverse else 1.0


def _reference_flat(reference):
    flat = getattr(reference, "flat", None)
    if flat is not None:
        return flat
    return lambda t: _flat_ref(reference.derivatives(t))


def _check_reference(reference) -> None:
    dim = getattr(reference, "dim", None)
    order = getattr(reference, "order", None)
    if dim != 2 or order is None or order < 2:
        raise ValueError(f"the unicycle needs a planar reference (dim 2) with derivatives up to "
                         f"order 2, got dim={dim}, order={order}")


class UnicycleController(Controller):
    """Dynamic feedback linearization (45)–(47) with ``ξ = u1``, ``n_xi = 1``.

    The rule at the singularity ``ξ = 0`` (reported in ``Evaluation.status`` → ``/diagnostics``):

    1. ``ξ`` starts from the feedforward speed, ``ξ0 = σ max(|u1d(t0)|, ξ_min)`` — never 0.
    2. ``ξ`` is kept in ``σ ξ ∈ [ξ_min, max_speed]``: :meth:`constrain_compensator` clamps it after
       every integration step, the law divides by the clamped value, and ``ξ̇`` is zeroed where it
       would push ``ξ`` further out of the interval (projection; no wind-up). ``xi_at_bound`` is
       set while ``σ ξ ≤ ξ_min`` (outside standstill); the error then no longer follows
       ``ż = A z``.
    3. Standstill: while the reference is at rest (``|ẏ_d| < ξ_min``, ``reference_stopped``) and
       ``|y − y_d| < stop_radius``, the command is ``u = 0`` and ``ξ̇ = −k̄_d (ξ − σ ξ_min)``
       (``k̄_d`` the mean diagonal of ``k_d``) brings ``ξ`` to its bound, ready to restart. Without
       it the DFL would keep the robot creeping at ``ξ_min`` around a stopped goal. When the
       reference moves again the law resumes with ``ξ = σ ξ_min``.
    4. ``|u2| ≤ max_turn_rate`` (``saturated`` when it clips).
    5. A gap of more than ``max_gap`` [s] between two states restarts ``ξ`` as in rule 1
       (:meth:`on_gap`).

    In a sampled loop (``update``, what a node calls once per odometry) the command held until
    the next state is chosen by ``hold`` (:mod:`fblin_ros.laws.hold`): ``predictive`` (default)
    and ``midpoint`` evaluate the law half a period ahead — of the closed loop predicted with
    the kinematics (42) and ``ξ``, or of the pose reached on the arc of the plain command — which
    makes the sampled error O(T²); ``zoh`` holds the plain command (O(T)).

    The reference's time is ``t − t0`` (``t0`` given to :meth:`reset`) unless ``absolute_time``.
    """

    n_xi = 1

    def __init__(self, reference, gains: UnicycleGains | None = None,
                 limits: UnicycleLimitsConfig | None = None, absolute_time: bool = False,
                 hold: HoldConfig | str = HoldConfig()) -> None:
        super().__init__()
        self.t_origin = 0.0
        self.set_reference(reference, absolute_time)
        self.set_gains(gains or UnicycleGains.from_poles(DEFAULT_POLES))
        self.limits = limits or UnicycleLimitsConfig()
        lim = self.limits
        self._sigma = lim.sign
        self._xi_lo = lim.xi_min
        self._xi_hi = lim.max_speed
        self._w_max = lim.max_turn_rate
        self._r2 = lim.stop_radius * lim.stop_radius
        self.n_restarts = 0
        self.configure_hold(hold)

    def prediction_model(self) -> Unicycle:
        """The kinematics (42), without drive limits (the law keeps its own); a held command is
        followed on its exact arc."""
        return Unicycle()

    # -- configuration -----------------------------------------------------------------------
    def set_gains(self, gains: UnicycleGains) -> None:
        """New gains from the next evaluation on (``ξ`` carries over)."""
        self.gains = gains
        self._A = gains.closed_loop_matrix()
        self._kd_bar = 0.5 * float(gains.kd[0, 0] + gains.kd[1, 1])

    def set_reference(self, reference, absolute_time: bool = False) -> None:
        """Follow ``reference`` from now on (``ξ`` carries over: it is the robot's speed).

        ``reference`` must be planar (``dim`` 2) with derivatives up to order 2, else
        ``ValueError`` and the current reference stays. ``absolute_time``: its clock is the
        ``t`` given to :meth:`update` (a node owning the time origin), else ``t − t0``.
        """
        _check_reference(reference)
        self.reference = reference
        self.absolute_time = bool(absolute_time)
        self._flat = _reference_flat(reference)

    @property
    def closed_loop_matrix(self) -> np.ndarray:
        return self._A

    def reference_time(self, t: float) -> float:
        return t if self.absolute_time else t - self.t_origin

    def reset(self, t0: float, x0: np.ndarray) -> None:
        """Start a run at ``t0`` [s] from ``x0``: the reference clock, ``ξ0`` (rule 1) and the
        hold (period estimate, model correction) start afresh."""
        self.t_origin = float(t0)
        super().reset(t0, x0)

    def safe_command(self, mode: str = "zero") -> np.ndarray:
        """The command for a bad or stale state: ``zero`` — ``u = (0, 0)`` [m/s, rad/s], the robot
        stops (``ξ`` is left as is; a gap longer than ``max_gap`` restarts it)."""
        if mode not in SAFE_MODES:
            raise ValueError(f"safe mode must be one of {list(SAFE_MODES)}, got {mode!r}")
        return np.zeros(2)

    def initial_compensator(self, t0: float, x0: np.ndarray) -> np.ndarray:
        """``ξ0 = σ max(|u1d(t0)|, ξ_min)`` [m/s], clamped to ``max_speed``: never 0."""
        r = self._flat(self.reference_time(t0))
        speed = math.hypot(r[2], r[3])
        return np.array([self._sigma * min(max(speed, self._xi_lo), self._xi_hi)])

    def on_gap(self, t: float, x: np.ndarray) -> None:
        """Rule 5: after a gap (a dropped link, a paused bag) ``ξ`` restarts from the feedforward
        speed instead of extrapolating over the gap."""
        self.xi = self.initial_compensator(t, x)
        self.last = None
        self.n_restarts += 1

    def constrain_compensator(self, xi: np.ndarray) -> np.ndarray:
        """``σ ξ`` clamped into ``[ξ_min, max_speed]`` (rule 2)."""
        return np.array([self._clamp(float(xi[0]))])

    def _clamp(self, xi: float) -> float:
        sig = self._sigma
        return sig * min(max(sig * xi, self._xi_lo), self._xi_hi)

    # -- the law ----------------------------------------------------------------------------
    def evaluate(self, t: float, x: np.ndarray, xi: np.ndarray) -> Evaluation:
        """The law at ``(t, x, ξ)`` (the continuous loop calls this at every RK4 stage)."""
        u1, u2, xi_dot, err, r, status = self._law(t, float(x[0]), float(x[1]), float(x[2]),
                                                    float(xi[0]))
        return Evaluation(u=np.array((u1, u2)), xi_dot=np.array((xi_dot,)), error=np.array(err),
                          reference=np.array(r).reshape(3, 2), status=status)

    def _law(self, t: float, x1: float, x2: float, x3: float, xi: float):
        """(45)–(47) with rules 2–4 on floats: ``(u1, u2, ξ̇, z, r, status)``."""
        r = self._flat(self.reference_time(t))
        sig = self._sigma
        sxi = sig * xi
        at_low = sxi <= self._xi_lo
        at_high = sxi >= self._xi_hi
        xi_eff = sig * (self._xi_lo if at_low else self._xi_hi if at_high else sxi)
        u2, xi_dot, e1, e2, ed1, ed2, c, s = _dfl(x1, x2, x3, xi_eff, r, self.gains.flat)
        ref_stopped = r[2] * r[2] + r[3] * r[3] < self._xi_lo * self._xi_lo
        standstill = ref_stopped and e1 * e1 + e2 * e2 < self._r2
        saturated = False
        if standstill:
            u1 = u2 = 0.0
            xi_dot = -self._kd_bar * (xi_eff - sig * self._xi_lo)
            ed1, ed2 = -r[2], -r[3]
        else:
            u1 = xi_eff
            if (at_low and sig * xi_dot < 0.0) or (at_high and sig * xi_dot > 0.0):
                xi_dot = 0.0
            if u2 > self._w_max:
                u2, saturated = self._w_max, True
            elif u2 < -self._w_max:
                u2, saturated = -self._w_max, True
        status = {"xi_at_bound": at_low and not standstill, "speed_limited": at_high,
                  "saturated": saturated, "reference_stopped": ref_stopped,
                  "standstill": standstill}
        return u1, u2, xi_dot, (e1, e2, ed1, ed2), r, status


class UnicycleFeedforward(Controller):
    """Open-loop feedforward ``u = (u1d, u2d)`` of lecture 2.2.1 (no feedback, ``n_xi = 0``).

    From ``x(0) = x_d(0)`` and a perfect model it follows the trajectory exactly. The reported
    error is the same ``z = (e, ė)`` as the DFL's, with ``ẏ = u1 (cos x3, sin x3)``.
    """

    n_xi = 0

    def __init__(self, reference, reverse: bool = False, absolute_time: bool = False) -> None:
        super().__init__()
        _check_reference(reference)
        self.reference = reference
        self.reverse = bool(reverse)
        self.absolute_time = bool(absolute_time)
        self.t_origin = 0.0
        self._flat = _reference_flat(reference)

    def reset(self, t0: float, x0: np.ndarray) -> None:
        self.t_origin = float(t0)
        super().reset(t0, x0)

    def evaluate(self, t: float, x: np.ndarray, xi: np.ndarray) -> Evaluation:
        r = self._flat(t if self.absolute_time else t - self.t_origin)
        _, u1, u2 = feedforward(r, self.reverse)
        c, s = math.cos(float(x[2])), math.sin(float(x[2]))
        return Evaluation(
            u=np.array((u1, u2)), xi_dot=np.zeros(0),
            error=np.array((x[0] - r[0], x[1] - r[1], u1 * c - r[2], u1 * s - r[3])),
            reference=np.array(r).reshape(3, 2), status={})
