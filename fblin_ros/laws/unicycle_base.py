"""Unicycle tracking through a lagged base: dynamic feedback linearization of relative degree 3.

The plant is :class:`~fblin_ros.plants.unicycle_base.LaggedUnicycle`: the kinematics (42) with
the twist ``(v, w)`` as states answering ``cmd_vel`` through ``v̇ = (v_cmd − v)/τ_v``,
``ẇ = (w_cmd − w)/τ_w``. The lecture's method (2.2.1, (43)–(47)) applied once more: with the
base's acceleration ``a = v̇`` as the compensator (``ξ = a``, ``ξ̇ = j``) the output
``y = (x1, x2)`` has relative degree 3 and, with ``R = [[c, −s], [s, c]]``, ``c, s = cos, sin x3``::

    ẏ = v (c, s),   ÿ = a (c, s) + v w (−s, c)
    y⃛ = R (j − v w², 2 a w + v ẇ)
    ν = y⃛_d − k0 e − k1 ė − k2 ë                                    (47) one order up
    j = (R^T ν)_1 + v w²,   ẇ_d = ((R^T ν)_2 − 2 a w)/v               (45), (46) one order up
    v_cmd = v + τ_v a,   w_cmd = w + τ_w ẇ_d                         the base's response inverted

so that ``y⃛ = ν`` and each axis' error ``z = (e, ė, ë)`` obeys the third-order chain
``e⃛ + k2 ë + k1 ė + k0 e = 0`` (:class:`~fblin_ros.laws.gains.ChainGains` of order 3,
Routh–Hurwitz checked). The law is singular at ``v = 0``, as (46) at ``ξ = 0``.

**Measured twist.** ``v, w`` are the odometry's twist (REP-105: in ``base_link``). A base that
reports no twist (``measured_twist = False``): the law integrates its own model,
``v̂̇ = a``, ``ŵ̇ = ẇ_d`` (the compensator carries them), and uses ``v̂, ŵ`` in their place.

**Disturbance estimate.** With a mis-set ``τ`` or a wheel-radius error the base's acceleration is
not what was asked: ``v̇ = a + d_v``. With ``p`` ``observer_poles`` the compensator carries, per
channel, an observer of ``v`` and of ``d_v`` with its first ``p − 2`` derivatives (``d`` modelled
as a polynomial in time: ``d⁽ᵖ⁻¹⁾ = 0``)::

    v̂̇ = a + d̂0 + l0 r,   d̂̇_i = d̂_{i+1} + l_{i+1} r,   d̂̇_{p−2} = l_{p−1} r,   r = v − v̂

(likewise ``w``), and the command asks for ``a − d̂0`` (``ẇ_d − d̂0_w``). Its error obeys
``sᵖ + l0 sᵖ⁻¹ + … + l_{p−1} = 0`` (Routh–Hurwitz checked) for such a ``d``; it drives the
tracking chain but not the reverse, so the loop is Hurwitz when both are. A mis-set ``τ`` makes
``d`` proportional to the asked acceleration, which varies with the reference: ``p = 3`` (a ramp
model) follows it with an error ``∝ d̈ l0/l_{p−1}``, where ``p = 2`` leaves ``∝ ḋ l0/l1``. Pose noise is never differentiated: the
only derivative the law uses is the measured twist, through ``ė`` and ``ë`` (noise gains in
:meth:`LaggedUnicycleController.noise_gains`).

**Limits.** ``|a| ≤ max_accel`` (``a`` clamped, and ``j`` projected so it does not push ``a``
further out: no wind-up), ``|ẇ_d| ≤ max_angular_accel``, ``|v_cmd| ≤ max_speed``,
``|w_cmd| ≤ max_turn_rate``, ``σ v ≥ v_min`` in the division. :func:`check_reference` refuses at
start-up a reference that needs more than ``margin`` of a limit, naming it.
"""
from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np

from fblin_ros.laws.controller import Controller, Evaluation
from fblin_ros.laws.gains import ChainGains, GainError, gains_from_poles, routh_hurwitz
from fblin_ros.laws.hold import HoldConfig
from fblin_ros.plants.unicycle_base import BaseResponse, LaggedUnicycle

#: default poles of each axis' third-order chain [1/s]
DEFAULT_POLES = (-2.0, -2.0, -2.0)
#: default poles of the disturbance observer of each velocity channel [1/s]
DEFAULT_OBSERVER_POLES = (-20.0, -20.0, -20.0)


class InfeasibleReference(ValueError):
    """A reference the base cannot follow (:func:`check_reference`); ``limit`` names the limit."""

    def __init__(self, message: str, limit: str, t: float, value: float, bound: float) -> None:
        super().__init__(message)
        self.limit, self.t, self.value, self.bound = limit, t, value, bound


@dataclass(frozen=True)
class ReferenceDemand:
    """The peak demand of a planar reference on the base over a scan [m/s, rad/s, m/s², rad/s²],
    each with the time [s] it occurs; ``min_speed`` the lowest speed."""

    speed: tuple[float, float]
    turn_rate: tuple[float, float]
    accel: tuple[float, float]
    angular_accel: tuple[float, float]
    min_speed: tuple[float, float]


def reference_demand(reference, t0: float, t1: float, dt: float = 0.01) -> ReferenceDemand:
    """Sample ``reference.derivatives(t)`` (order ≥ 3) every ``dt`` on ``[t0, t1]``: speed
    ``|ẏ_d|``, turn rate ``u2d = (ẏ1 ÿ2 − ÿ1 ẏ2)/|ẏ|²``, tangential acceleration
    ``ẏ·ÿ/|ẏ|`` and angular acceleration ``u̇2d`` of the feedforward."""
    peak = {k: (0.0, t0) for k in ("speed", "turn_rate", "accel", "angular_accel")}
    low = (math.inf, t0)
    n = max(1, int(math.ceil((t1 - t0) / dt)))
    for i in range(n + 1):
        t = t0 + (t1 - t0) * i / n
        d = np.asarray(reference.derivatives(t), dtype=float)
        (vx, vy), (ax, ay), (jx, jy) = d[1], d[2], d[3]
        sp2 = vx * vx + vy * vy
        sp = math.sqrt(sp2)
        if sp < low[0]:
            low = (sp, t)
        if sp2 < 1e-12:
            continue
        cross = vx * ay - ax * vy
        vals = {"speed": sp, "turn_rate": abs(cross / sp2),
                "accel": abs((vx * ax + vy * ay) / sp),
                "angular_accel": abs(((vx * jy - jx * vy) * sp2
                                      - cross * 2.0 * (vx * ax + vy * ay)) / (sp2 * sp2))}
        for k, val in vals.items():
            if val > peak[k][0]:
                peak[k] = (val, t)
    return ReferenceDemand(peak["speed"], peak["turn_rate"], peak["accel"],
                           peak["angular_accel"], low)


#: the limit names as diff_drive_controller spells them, per field of ReferenceDemand
_LIMIT_NAMES = {"speed": ("max_speed", "linear.x.max_velocity", "m/s"),
                "turn_rate": ("max_turn_rate", "angular.z.max_velocity", "rad/s"),
                "accel": ("max_accel", "linear.x.max_acceleration", "m/s²"),
                "angular_accel": ("max_angular_accel", "angular.z.max_acceleration", "rad/s²")}


_WORDS = {"speed": "speed", "turn_rate": "turn rate", "accel": "acceleration",
          "angular_accel": "angular acceleration"}


def check_reference(reference, base: BaseResponse, t0: float, t1: float, *, margin: float = 0.9,
                    v_min: float = 0.0, dt: float = 0.01) -> ReferenceDemand:
    """Refuse (:class:`InfeasibleReference`) a reference whose feedforward needs more than
    ``margin`` of a base limit (the rest is the feedback's), or a speed below ``v_min`` (the
    law's singularity), anywhere on ``[t0, t1]``; else return its demand."""
    demand = reference_demand(reference, t0, t1, dt)
    for key, (param, ros_name, unit) in _LIMIT_NAMES.items():
        bound = getattr(base, param)
        value, t = getattr(demand, key)
        if value > margin * bound:
            raise InfeasibleReference(
                f"the reference needs {_WORDS[key]} {value:.4g} {unit} at t = {t:.3g} s, "
                f"beyond {margin:g} of the base's {param} = {bound:g} {unit} ({ros_name}): "
                "slow the reference down or raise the limit", param, t, value, bound)
    sp, t = demand.min_speed
    if sp < v_min:
        raise InfeasibleReference(
            f"the reference slows to {sp:.4g} m/s at t = {t:.3g} s, below v_min = {v_min:g} m/s "
            "(the law is singular at rest)", "v_min", t, sp, v_min)
    return demand


def observer_gains(poles: Sequence[complex]) -> tuple[float, ...]:
    """``(l0, …, l_{p−1})`` of ``sᵖ + l0 sᵖ⁻¹ + … + l_{p−1}`` with these ``p ≥ 2`` roots,
    Routh–Hurwitz checked."""
    if len(poles) < 2:
        raise GainError(f"the disturbance observer needs at least 2 poles, got {len(poles)}")
    try:
        k = gains_from_poles(poles)  # k[i] multiplies s^i
    except GainError as exc:
        raise GainError(f"observer poles are not Hurwitz: {exc}") from None
    ok, reason = routh_hurwitz(k)
    if not ok:
        raise GainError(f"observer poles are not Hurwitz: {reason}")
    return tuple(float(v) for v in k[::-1])


def observer_error_matrix(gains: Sequence[float]) -> np.ndarray:
    """``A_o`` (p, p) of the observer's error ``(ṽ, d̃0, …)``: ``ė = A_o e`` for a ``d`` with
    ``d⁽ᵖ⁻¹⁾ = 0``."""
    p = len(gains)
    A = np.eye(p, k=1)
    A[:, 0] = -np.asarray(gains, dtype=float)
    return A


def sampled_observer_radius(gains: Sequence[float], period: float) -> float:
    """Spectral radius of the observer's error map over one period [s] as the controller
    integrates it (explicit Euler, ``I + T A_o``); it must be < 1."""
    M = np.eye(len(gains)) + period * observer_error_matrix(gains)
    return float(np.max(np.abs(np.linalg.eigvals(M))))


class LaggedUnicycleController(Controller):
    """The module's law; compensator ``ξ = (a, v̂, d̂_v…, ŵ, d̂_w…)`` [m/s², m/s, m/s², …,
    rad/s, rad/s², …]: ``n_xi = 3 + 2 (p − 1)`` with ``p`` observer poles (``p = 1`` without).

    Parameters
    ----------
    reference
        Planar (``dim`` 2) with derivatives up to order 3.
    gains : ChainGains, order 3, 2 outputs
    base : BaseResponse
        The controller's model of the base: ``τ_v, τ_w`` and the limits (scales unused).
    observer_poles : p ≥ 2 poles or None
        The disturbance observer (module docstring); None: ``d̂ = 0``.
    measured_twist : bool
        Use the state's ``v, w`` (the odometry's twist); False: the law's own ``v̂, ŵ``.
    v_min : float [m/s], > 0
        ``σ v`` is kept ≥ this in the division of ``ẇ_d``; ``a`` cannot push ``σ v`` below it.
    reverse : bool
        Drive backwards (``σ = −1``).
    """

    n_xi = 3

    def __init__(self, reference, gains: ChainGains | None = None,
                 base: BaseResponse | None = None, *,
                 observer_poles: Sequence[complex] | None = DEFAULT_OBSERVER_POLES,
                 measured_twist: bool = True, v_min: float = 0.05, reverse: bool = False,
                 absolute_time: bool = False, hold: HoldConfig | str = HoldConfig()) -> None:
        if observer_poles is None or not measured_twist:
            self.observer = None
        else:
            self.observer = observer_gains(observer_poles)
        #: disturbance states per channel (0 without an observer)
        self._nd = 0 if self.observer is None else len(self.observer) - 1
        self.n_xi = 3 + 2 * self._nd
        super().__init__()
        if not (math.isfinite(v_min) and v_min > 0):
            raise ValueError(f"v_min must be a number > 0 m/s, got {v_min!r}")
        self.t_origin = 0.0
        self.base = base or BaseResponse()
        self.v_min = float(v_min)
        self._sigma = -1.0 if reverse else 1.0
        self.measured_twist = bool(measured_twist)
        self.set_reference(reference, absolute_time)
        self.set_gains(gains or ChainGains.from_poles(DEFAULT_POLES, 2, names=("x", "y")))
        self.configure_hold(hold)

    @property
    def compensator_names(self) -> tuple[str, ...]:
        """Names of the entries of ``ξ`` (telemetry)."""
        d = [f"d{i}" for i in range(self._nd)]
        return ("a", "v_hat", *(f"{n}_v" for n in d), "w_hat", *(f"{n}_w" for n in d))

    def prediction_model(self) -> LaggedUnicycle:
        """The controller's base model (nominal ``τ``, its limits)."""
        b = self.base
        return LaggedUnicycle(BaseResponse(b.tau_v, b.tau_w, b.max_speed, b.max_turn_rate,
                                           b.max_accel, b.max_angular_accel))

    def set_gains(self, gains: ChainGains) -> None:
        if gains.order != 3 or gains.n_outputs != 2:
            raise GainError(f"the lagged unicycle needs third-order chains for 2 outputs, got "
                            f"order {gains.order} for {gains.n_outputs} outputs")
        self.gains = gains
        self._A = gains.closed_loop_matrix()
        self._k = [tuple(float(v) for v in row) for row in gains.k]  # (k0, k1, k2) per axis

    def set_reference(self, reference, absolute_time: bool = False) -> None:
        dim = getattr(reference, "dim", 2)
        order = getattr(reference, "order", None)
        if dim != 2 or order is None or order < 3:
            raise ValueError(f"the lagged-base unicycle needs a planar reference with "
                             f"derivatives up to order 3, got dim={dim}, order={order}")
        self.reference = reference
        self.absolute_time = bool(absolute_time)

    @property
    def closed_loop_matrix(self) -> np.ndarray:
        """``A`` (6, 6), ``z = (e1, e2, ė1, ė2, ë1, ë2)``."""
        return self._A

    def reference_time(self, t: float) -> float:
        return t if self.absolute_time else t - self.t_origin

    def reset(self, t0: float, x0: np.ndarray) -> None:
        self.t_origin = float(t0)
        super().reset(t0, x0)

    def initial_compensator(self, t0: float, x0: np.ndarray) -> np.ndarray:
        """``a0`` = the reference's tangential acceleration (within ``max_accel``); ``v̂, ŵ``
        from the state's twist (or the reference's speed and turn rate without one); ``d̂ = 0``."""
        d = np.asarray(self.reference.derivatives(self.reference_time(t0)), dtype=float)
        (vx, vy), (ax, ay) = d[1], d[2]
        sp = math.hypot(vx, vy)
        a0 = (vx * ax + vy * ay) / sp if sp > 1e-9 else 0.0
        a0 = min(max(a0, -self.base.max_accel), self.base.max_accel)
        x0 = np.asarray(x0, dtype=float)
        if self.measured_twist and x0.size >= 5:
            v0, w0 = float(x0[3]), float(x0[4])
        else:
            v0 = self._sigma * max(sp, self.v_min)
            w0 = (vx * ay - ax * vy) / (sp * sp) if sp > 1e-9 else 0.0
        zeros = [0.0] * self._nd
        return np.array([a0, v0, *zeros, w0, *zeros])

    def constrain_compensator(self, xi: np.ndarray) -> np.ndarray:
        """``|a| ≤ max_accel``."""
        a_max = self.base.max_accel
        if abs(xi[0]) <= a_max:
            return xi
        out = np.array(xi, dtype=float)
        out[0] = math.copysign(a_max, xi[0])
        return out

    def check_observer(self, period: float) -> float:
        """The observer's sampled error map at the control ``period`` [s] (explicit Euler, as
        the compensator is integrated): its spectral radius, or :class:`GainError` when it is
        ≥ 1 (real poles need ``|p| T < 2``)."""
        if self.observer is None or not period:
            return 0.0
        rho = sampled_observer_radius(self.observer, period)
        if not rho < 1.0:
            raise GainError(f"base.observer_poles refused: the observer's sampled error map has "
                            f"spectral radius {rho:.4f} >= 1 at T = {period * 1e3:g} ms; real "
                            f"poles need |p| < 2/T = {2.0 / period:g} 1/s (a third of that keeps "
                            "it well damped)")
        return rho

    def safe_command(self, mode: str = "zero") -> np.ndarray:
        if mode != "zero":
            raise ValueError(f"safe mode must be one of ['zero'], got {mode!r}")
        return np.zeros(2)

    def noise_gains(self, t: float, x: np.ndarray, xi: np.ndarray | None = None) -> np.ndarray:
        """How measurement noise reaches the command at ``(t, x, ξ)``: ``∂u/∂x`` (2, 5), the rows
        ``v_cmd``, ``w_cmd``, the columns the measured ``x1, x2, x3, v, w`` (central differences
        of the law; the noise gain of each odometry field).

        The pose is never differentiated: its noise enters only through ``e`` and ``ė``, so with
        ``n`` the normal of the heading and ``k = (k0, k1, k2)`` of that axis, the leading terms
        are ``∂w_cmd/∂(n·y) = −τ_w k0/v`` [rad/s per m], ``∂w_cmd/∂x3 ≈ −τ_w k1`` [rad/s per
        rad], ``∂v_cmd/∂v = 1`` (twist noise passes once and the base's lag filters it),
        ``∂w_cmd/∂w = 1 − τ_w (k2 + 2a/v)``; ``v_cmd`` sees the pose only through ``ξ``
        (integrated)."""
        x = np.asarray(x, dtype=float)
        xi = self.xi if xi is None else np.asarray(xi, dtype=float)
        J = np.empty((2, 5))
        for i in range(5):
            h = 1e-6 * max(1.0, abs(x[i]))
            xp, xm = x.copy(), x.copy()
            xp[i] += h
            xm[i] -= h
            J[:, i] = (self.evaluate(t, xp, xi).u - self.evaluate(t, xm, xi).u) / (2.0 * h)
        return J

    def evaluate(self, t: float, x: np.ndarray, xi: np.ndarray) -> Evaluation:
        """The law at ``(t, x, ξ)``: ``u = (v_cmd, w_cmd)``, ``ξ̇``, ``z = (e, ė, ë)``."""
        b = self.base
        sig = self._sigma
        d = np.asarray(self.reference.derivatives(self.reference_time(t)), dtype=float)
        x1, x2, th = float(x[0]), float(x[1]), float(x[2])
        nd = self._nd
        a, vh = float(xi[0]), float(xi[1])
        wh = float(xi[2 + nd])
        dv = float(xi[2]) if nd else 0.0
        dw = float(xi[3 + nd]) if nd else 0.0
        if self.measured_twist:
            v, w = float(x[3]), float(x[4])
        else:
            v, w = vh, wh
        c, s = math.cos(th), math.sin(th)
        # the acceleration the base can give: a clamped (constrain_compensator), and not
        # pushing σ v below v_min or beyond max_speed
        at_low = sig * v <= self.v_min and sig * a < 0.0
        at_high = abs(v) >= b.max_speed and a * v > 0.0
        a_eff = 0.0 if (at_low or at_high) else a
        v_div = sig * max(sig * v, self.v_min)
        e = (x1 - d[0, 0], x2 - d[0, 1])
        ed = (v * c - d[1, 0], v * s - d[1, 1])
        edd = (a_eff * c - v * w * s - d[2, 0], a_eff * s + v * w * c - d[2, 1])
        nu = [d[3, i] - k[0] * e[i] - k[1] * ed[i] - k[2] * edd[i]
              for i, k in enumerate(self._k)]
        nu_t = c * nu[0] + s * nu[1]
        nu_n = -s * nu[0] + c * nu[1]
        j = nu_t + v * w * w
        wdot = (nu_n - 2.0 * a_eff * w) / v_div
        accel_limited = abs(a) >= b.max_accel and a * j > 0.0
        if accel_limited or ((at_low or at_high) and a * j > 0.0) or (at_low and sig * j < 0.0):
            j = 0.0
        saturated = False
        if abs(wdot) > b.max_angular_accel:
            wdot, saturated = math.copysign(b.max_angular_accel, wdot), True
        v_cmd = v + b.tau_v * (a_eff - dv)
        w_cmd = w + b.tau_w * (wdot - dw)
        if abs(v_cmd) > b.max_speed:
            v_cmd, saturated = math.copysign(b.max_speed, v_cmd), True
        if abs(w_cmd) > b.max_turn_rate:
            w_cmd, saturated = math.copysign(b.max_turn_rate, w_cmd), True
        # what the model of the base gives for the command actually sent, its limits included:
        # a − d̂0 unsaturated; less where the command or the acceleration is clipped, so the
        # observer does not take a saturation for a disturbance (no wind-up)
        rate_v = min(max((v_cmd - v) / b.tau_v, -b.max_accel), b.max_accel)
        rate_w = min(max((w_cmd - w) / b.tau_w, -b.max_angular_accel), b.max_angular_accel)
        # the observer: v̂̇ = rate + d̂0 + l0 r (the base gives rate + d), or the model alone
        xi_dot = np.empty(self.n_xi)
        xi_dot[0] = j
        if nd:
            L = self.observer
            for k0, meas, rate in ((1, float(x[3]), rate_v), (2 + nd, float(x[4]), rate_w)):
                r = meas - xi[k0]
                xi_dot[k0] = rate + xi[k0 + 1] + L[0] * r
                for i in range(nd):
                    nxt = xi[k0 + 2 + i] if i + 1 < nd else 0.0
                    xi_dot[k0 + 1 + i] = nxt + L[i + 1] * r
        else:
            xi_dot[1], xi_dot[2] = rate_v, rate_w
        status = {"saturated": saturated, "accel_limited": accel_limited,
                  "speed_at_bound": at_low or at_high}
        return Evaluation(u=np.array((v_cmd, w_cmd)), xi_dot=xi_dot,
                          error=np.array((e[0], e[1], ed[0], ed[1], edd[0], edd[1])),
                          reference=d[:4], status=status)
