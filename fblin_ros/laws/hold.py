"""The command a sampled loop holds between two states, and the predictor that chooses it.

A ROS loop evaluates its law once per state message, at ``t_k``, and the plant holds that command
until the next state arrives, ``t_{k+1} = t_k + T``. The continuous law
``u_c(t) = κ(t, x(t), ξ(t))`` — the loop in which ``ż = A z`` holds exactly — varies over that
interval; the held command decides how far the sampled loop strays from it:

* ``zoh`` — ``u_k = κ(t_k, x_k, ξ_k)``, the plain law. The held command lags ``u_c`` by ``T/2`` on
  average: the sampled error is O(T) (the computed-torque demo: a floor of 1.6e-4 rad at 1 kHz).
* ``midpoint`` — ``u_k = κ(t_k + T/2, x̂, ξ_k + ξ̇_k T/2)`` with ``x̂`` the state half a period ahead
  under the plain command held (the controller's model, open loop).
* ``predictive`` — ``u_k = κ(t_k + T/2, x̂, ξ̂)`` with ``(x̂, ξ̂)`` the continuous closed loop
  predicted to the interval's middle: the controller's model driven by the law itself at every RK
  stage. ``u_k`` is then the midpoint of ``u_c`` over ``[t_k, t_k + T)``, so ``∫ u_k`` matches
  ``∫ u_c`` to O(T³) per interval and the sampled error is O(T²) (the demo: 4.6e-7 rad at 1 kHz).
  For a static law (the held command drives the top of every error chain) the held command is
  refined to ``u_c(t_k + θT)``, interpolated between ``u_k = κ(t_k, x_k)`` and the midpoint's:
  the instant ``θ = 1/2 − O(T)`` (:func:`hold_instant`) at which the hold's residual over the
  interval leaves the steady output error unchanged to first order (for ``ë + k_d ė + k_p e``:
  ``θ = (1/2 + k_d T/6)/(1 + k_d T/2)``). Still O(T²), with a smaller constant: 3.5e-8 rad on the
  demo at 1 kHz, 4e-7 rad on the 7-DOF arm (3.3e-6 at the midpoint).

In both predicted modes the compensator is integrated with the midpoint rate
(``ξ_{k+1} = ξ_k + (t_{k+1} − t_k) ξ̇(t_k + T/2)``: the next update uses the held evaluation's
``ξ̇``), and the model the prediction integrates is corrected by what the last interval measured:
``ẋ = f(x, u) + d̂`` with ``d̂ ← (1 − c) d̂ + c r``,
``r = (x_k − x_{k−1})/(t_k − t_{k−1}) − f(x̂_{k−1}, u_{k−1})`` (the midpoint rule of the model under
the command actually held; angle states wrapped). ``c = correction``: 0 trusts the model alone, 1
takes the last residual as it is (twice the measurement noise of the plain law in the command),
0.2 (default) averages ~5 intervals. With a 5 % mass error between robot and model the correction
keeps the sampling error at the perfect model's (4e-7 rad), where the model alone leaves 1e-4.

Period, horizon and fallback. ``T`` is never assumed: it is the median of the last
:data:`PERIOD_WINDOW` intervals between state stamps that are at most ``max_gap`` (robust to
jitter and to dropped states). The prediction horizon is ``T/2 ≤ max_gap/2``. The first state
(no interval yet) holds the plain command; so does a state after a gap longer than ``max_gap``,
with ``status["hold_fallback"]`` set (a WARN on ``/diagnostics``). ``zoh`` does none of this:
its update is the plain law, unchanged.

The predictor is public (:class:`Predictor`, :meth:`Predictor.predict`): predicting a state by
its measured age before the law (delay compensation) is the same call with the commands held.
The linear model of the sampled loop, for the analysis of a bag, is
:func:`sampled_transition` (the designed ``A`` discretized with the hold) and
:class:`SampledLoop`.
"""
from __future__ import annotations

import math
from collections import deque
from collections.abc import Callable, Sequence
from dataclasses import dataclass

import numpy as np

from fblin_ros.laws.compiled import hold_blend, hold_residual

#: the hold modes (:class:`HoldConfig`): the plain law, the law half a period ahead of the
#: open-loop model, the law half a period ahead of the predicted closed loop
HOLD_MODES = ("zoh", "midpoint", "predictive")
#: the Runge–Kutta stages a prediction may use: explicit Euler, the midpoint method, classical RK4
STAGES = (1, 2, 4)
#: stamp intervals the period is the median of
PERIOD_WINDOW = 15
#: an interval within this fraction of the period is regular: its residual corrects the model
REGULAR_INTERVAL = 0.25


@dataclass(frozen=True)
class HoldConfig:
    """How a controller holds its command between states (module docstring).

    Attributes
    ----------
    mode : {"zoh", "midpoint", "predictive"}
        The held command.
    max_gap : float [s], > 0
        A stamp interval longer than this is a gap: that update holds the plain command and
        reports ``hold_fallback``; intervals beyond it never enter the period estimate. Also the
        bound of a prediction's horizon.
    stages : {1, 2, 4}
        Runge–Kutta stages of the prediction (Euler, midpoint method, RK4). Two keep the
        prediction's own error (O(T³)) far below the hold's.
    correction : float in [0, 1]
        Weight of the newest residual in the model correction ``d̂`` (0: the model alone).
    refine : bool
        ``predictive``, static laws: hold ``u_c`` at the instant :func:`hold_instant` instead
        of the midpoint.
    """

    mode: str = "predictive"
    max_gap: float = 0.5
    stages: int = 2
    correction: float = 0.2
    refine: bool = True

    def __post_init__(self) -> None:
        if self.mode not in HOLD_MODES:
            raise ValueError(f"hold must be one of {list(HOLD_MODES)}, got {self.mode!r}")
        if not (isinstance(self.max_gap, (int, float)) and math.isfinite(self.max_gap)
                and self.max_gap > 0):
            raise ValueError(f"max_gap must be a number of seconds > 0, got {self.max_gap!r}")
        if self.stages not in STAGES:
            raise ValueError(f"hold stages must be one of {list(STAGES)} (Euler, midpoint, "
                             f"RK4), got {self.stages!r}")
        if not (isinstance(self.correction, (int, float)) and 0.0 <= self.correction <= 1.0):
            raise ValueError(f"hold correction must be a number in [0, 1], got "
                             f"{self.correction!r}")
        if not isinstance(self.refine, bool):
            raise ValueError(f"hold refine must be true or false, got {self.refine!r}")
        object.__setattr__(self, "max_gap", float(self.max_gap))
        object.__setattr__(self, "correction", float(self.correction))

    @classmethod
    def of(cls, hold: HoldConfig | str) -> HoldConfig:
        """``hold`` itself, or the configuration of mode ``hold`` with the other defaults."""
        return hold if isinstance(hold, HoldConfig) else cls(mode=hold)


#: the plain law (what a controller without a model to predict with holds)
ZOH = HoldConfig("zoh")


class PeriodEstimator:
    """The sampling period [s]: the median of the last ``window`` intervals given to :meth:`add`
    (``value`` is None before the first)."""

    def __init__(self, window: int = PERIOD_WINDOW) -> None:
        self._intervals: deque[float] = deque(maxlen=window)
        self.value: float | None = None

    def reset(self) -> None:
        self._intervals.clear()
        self.value = None

    def add(self, dt: float) -> None:
        """One interval between stamps [s] (> 0, at most ``max_gap``: the caller's rule)."""
        buf = self._intervals
        buf.append(dt)
        s = sorted(buf)
        n = len(s)
        self.value = s[n // 2] if n % 2 else 0.5 * (s[n // 2 - 1] + s[n // 2])


def wrap_difference(dx: np.ndarray, angles: Sequence[int]) -> np.ndarray:
    """``dx`` with its ``angles`` components wrapped into ``[−π, π)`` (in place)."""
    for i in angles:
        dx[i] = (dx[i] + math.pi) % (2.0 * math.pi) - math.pi
    return dx


def residual_numpy(x: np.ndarray, x_prev: np.ndarray, rate: np.ndarray, dt: float, c: float,
                   d: np.ndarray | None, angles: Sequence[int]) -> np.ndarray:
    """The model correction after a state: ``r = (x − x_prev)/dt − f(x̂_mid, u)`` (angles
    wrapped), then ``d̂ + c (r − d̂)`` (``r`` itself for the first). The readable twin of the
    compiled ``hold_residual`` (:mod:`fblin_ros.laws.compiled`), equal bit for bit (tested)."""
    r = wrap_difference(x - x_prev, angles) / dt - rate
    return r if d is None else d + c * (r - d)


def blend_numpy(u0: np.ndarray, u: np.ndarray, b: float) -> np.ndarray:
    """``u0 + b (u − u0)``; the twin of the compiled ``hold_blend``."""
    return u0 + b * (u - u0)


#: the hold's per-state arithmetic: compiled where the extension is built, else numpy
RESIDUAL = hold_residual or residual_numpy
BLEND = hold_blend or blend_numpy


class Predictor:
    """The state a model reaches ``horizon`` seconds ahead: a fixed number of Runge–Kutta stages.

    Parameters
    ----------
    model
        The controller's own model, with the interface of a ``sim.py`` plant: ``dynamics(t, x,
        u) -> ẋ`` and optionally ``clip_input(u)`` (actuator limits), ``exact_step(x, u, h)`` (the
        exact solution under a held input: the unicycle's arc) and ``angle_states`` (indices of
        states that wrap at ±π).
    stages : {1, 2, 4}
        Euler, the midpoint method or classical RK4 over the whole horizon (one step).
    max_horizon : float [s]
        The longest horizon :meth:`predict` accepts.

    The prediction is O(h^{stages+1}) accurate: for the hold's ``h = T/2`` at 1 kHz the midpoint
    method's error is far below the hold's own.
    """

    def __init__(self, model, *, stages: int = HoldConfig.stages,
                 max_horizon: float = HoldConfig.max_gap) -> None:
        if stages not in STAGES:
            raise ValueError(f"stages must be one of {list(STAGES)}, got {stages!r}")
        if not (math.isfinite(max_horizon) and max_horizon > 0):
            raise ValueError(f"max_horizon must be a number of seconds > 0, got {max_horizon}")
        self.model = model
        self.stages = int(stages)
        self.max_horizon = float(max_horizon)
        self._f = model.dynamics
        self._clip = getattr(model, "clip_input", None)
        self._exact = getattr(model, "exact_step", None)
        self.angles = tuple(int(i) for i in getattr(model, "angle_states", ()))

    def rate(self, t: float, x: np.ndarray, u: np.ndarray) -> np.ndarray:
        """``ẋ = f(t, x, u)`` of the model, ``u`` through its actuator limits."""
        return self._f(t, x, self._clip(u) if self._clip is not None else u)

    def predict(self, t: float, x: np.ndarray, xi: np.ndarray,
                u_or_law: np.ndarray | Callable, horizon: float, *,
                disturbance: np.ndarray | None = None, xi_dot: np.ndarray | None = None,
                first=None) -> tuple[np.ndarray, np.ndarray]:
        """``(x, ξ)`` at ``t + horizon`` [s].

        Parameters
        ----------
        t : float
            Time of ``x`` [s] (the law's and the reference's clock).
        x : ndarray, shape (n_x,)
            The plant state at ``t``.
        xi : ndarray, shape (n_ξ,)
            The compensator at ``t`` (empty for a static law).
        u_or_law : ndarray or callable
            A held input ``u`` (the commands sent: open loop; delay compensation), or the law
            ``law(t, x, ξ) -> Evaluation`` (a :class:`Controller`'s ``evaluate``): the closed loop,
            the law evaluated at every stage and ``ξ`` integrated with its ``ξ̇``.
        horizon : float
            ``0 ≤ horizon ≤ max_horizon`` [s]; outside raises ``ValueError``.
        disturbance : ndarray, optional
            ``d`` added to ``ẋ`` (the model correction of the hold).
        xi_dot : ndarray, optional
            Open loop only: ``ξ̇`` held over the horizon (default 0: ``ξ`` is returned as given).
        first : Evaluation, optional
            Closed loop only: ``law(t, x, ξ)``, if already evaluated (saves the first stage).

        Returns
        -------
        (ndarray, ndarray)
            The predicted state and compensator (new arrays).
        """
        h = float(horizon)
        if not 0.0 <= h <= self.max_horizon:
            raise ValueError(f"prediction horizon {horizon} s outside [0, {self.max_horizon}] s "
                             "(the state is older than the predictor's bound)")
        x = np.asarray(x, dtype=float)
        xi = np.asarray(xi, dtype=float)
        d = disturbance
        if not callable(u_or_law):
            u = np.asarray(u_or_law, dtype=float)
            if self._clip is not None:
                u = self._clip(u)
            xi_h = xi.copy() if xi_dot is None else xi + h * np.asarray(xi_dot, dtype=float)
            if self._exact is not None:
                x_h = np.asarray(self._exact(x, u, h), dtype=float)
                return (x_h if d is None else x_h + h * d), xi_h
            f = self._f
            return self._rk(lambda tt, xx, _xi: (f(tt, xx, u) if d is None else
                                                  f(tt, xx, u) + d, None), t, x, xi, h)[0], xi_h
        law, f, clip = u_or_law, self._f, self._clip

        def rates(tt, xx, xx_i, ev=None):
            ev = law(tt, xx, xx_i) if ev is None else ev
            dx = f(tt, xx, clip(ev.u) if clip is not None else ev.u)
            return (dx if d is None else dx + d), ev.xi_dot

        return self._rk(rates, t, x, xi, h, first)

    def _rk(self, rates, t, x, xi, h, first=None):
        """One explicit Runge–Kutta step of ``stages`` stages over ``h`` of ``(ẋ, ξ̇) =
        rates(t, x, ξ)``; a ``None`` ξ̇ leaves ξ as is."""
        k1, m1 = rates(t, x, xi, first) if first is not None else rates(t, x, xi)
        has_xi = m1 is not None and xi.size
        if self.stages == 1:
            return x + h * k1, (xi + h * m1 if has_xi else xi)
        h2 = 0.5 * h
        k2, m2 = rates(t + h2, x + h2 * k1, xi + h2 * m1 if has_xi else xi)
        if self.stages == 2:
            return x + h * k2, (xi + h * m2 if has_xi else xi)
        k3, m3 = rates(t + h2, x + h2 * k2, xi + h2 * m2 if has_xi else xi)
        k4, m4 = rates(t + h, x + h * k3, xi + h * m3 if has_xi else xi)
        s = h / 6.0
        x_h = x + s * (k1 + 2.0 * (k2 + k3) + k4)
        return x_h, (xi + s * (m1 + 2.0 * (m2 + m3) + m4) if has_xi else xi)


def rk_floats(stage: Callable, t: float, x: list, xi: list, h: float, stages: int,
              k1: list, m1: list) -> tuple[list, list]:
    """:meth:`Predictor._rk` on lists of plain floats, the same operations in the same order
    (so the same bits): one step of ``stages`` stages over ``h`` of ``(ẋ, ξ̇) = stage(t, x, ξ)``
    from the first stage's rates ``(k1, m1)``. A law whose state is a few floats predicts its
    hold with it at a fraction of the arrays' cost (``Controller.closed_loop_held``)."""
    if stages == 1:
        return [a + h * b for a, b in zip(x, k1)], [a + h * b for a, b in zip(xi, m1)]
    h2 = 0.5 * h
    k2, m2 = stage(t + h2, [a + h2 * b for a, b in zip(x, k1)],
                   [a + h2 * b for a, b in zip(xi, m1)])
    if stages == 2:
        return [a + h * b for a, b in zip(x, k2)], [a + h * b for a, b in zip(xi, m2)]
    k3, m3 = stage(t + h2, [a + h2 * b for a, b in zip(x, k2)],
                   [a + h2 * b for a, b in zip(xi, m2)])
    k4, m4 = stage(t + h, [a + h * b for a, b in zip(x, k3)],
                   [a + h * b for a, b in zip(xi, m3)])
    s = h / 6.0
    return ([a + s * (p + 2.0 * (q + r) + w) for a, p, q, r, w in zip(x, k1, k2, k3, k4)],
            [a + s * (p + 2.0 * (q + r) + w) for a, p, q, r, w in zip(xi, m1, m2, m3, m4)])


class Hold:
    """The stateful part of a predicted hold: the period estimate, the model correction, and the
    choice of the held command (:meth:`command`, called by ``Controller.update``).

    Parameters
    ----------
    config : HoldConfig
        ``mode`` is ``midpoint`` or ``predictive`` (``zoh`` needs no Hold).
    model
        The controller's model (:class:`Predictor`).
    """

    def __init__(self, config: HoldConfig, model) -> None:
        if config.mode == "zoh":
            raise ValueError("a zero-order hold needs no predictor")
        from fblin_ros.laws.controller import Evaluation  # controller.py imports this module

        self._evaluation = Evaluation
        self.config = config
        self._refine = config.mode == "predictive" and config.refine
        self.predictor = Predictor(model, stages=config.stages, max_horizon=config.max_gap)
        self.period = PeriodEstimator()
        self.reset()

    def reset(self) -> None:
        """Forget the period, the correction and the last interval (a new run)."""
        self.period.reset()
        #: the model correction d̂ added to ẋ (None before the first regular interval)
        self.disturbance: np.ndarray | None = None
        self._x_prev: np.ndarray | None = None
        self._rate_mid: np.ndarray | None = None  # f(x̂_mid, u) of the command held since then
        self._rate_args: tuple | None = None  # (t, x̂_mid, u) of that rate, not computed yet
        self._instant_key: tuple | None = None  # (A, T, θ) of the last hold_instant
        self.n_fallbacks = 0

    def finish(self) -> None:
        """The model's rate at the held state, ``f(x̂_mid, u)`` — what the next state's residual
        needs and the command does not: a node calls this after publishing the command (off
        the round trip); otherwise the next :meth:`command` does it first."""
        args = self._rate_args
        if args is not None:
            self._rate_args = None
            self._rate_mid = self.predictor.rate(*args)

    def _observe(self, x: np.ndarray, dt: float | None, gap: bool) -> None:
        """The interval that ended at this state: the period estimate and the residual."""
        self.finish()
        c = self.config.correction
        if dt is not None and dt > 0.0 and not gap:
            T = self.period.value
            if c > 0.0 and self._rate_mid is not None and (
                    T is None or abs(dt - T) <= REGULAR_INTERVAL * T):
                self.disturbance = RESIDUAL(x, self._x_prev, self._rate_mid, dt, c,
                                            self.disturbance, self.predictor.angles)
            self.period.add(dt)
        elif gap:
            self.disturbance = None
        self._x_prev = np.array(x, dtype=float)

    def command(self, controller, t: float, x: np.ndarray, ev, dt: float | None, gap: bool):
        """The evaluation to hold until the next state (module docstring).

        ``ev`` is the law at ``(t, x, ξ)``; the returned evaluation keeps its ``error`` and
        ``reference`` (those of the measurement) and carries the held command ``u``, the ``ξ̇``
        to integrate with and the status of the held evaluation plus ``hold_fallback``.
        """
        Evaluation = self._evaluation
        self._observe(x, dt, gap)
        T = self.period.value
        if gap or T is None:
            self._rate_mid = self._rate_args = None
            if gap:
                self.n_fallbacks += 1
            return Evaluation(u=ev.u, xi_dot=ev.xi_dot, error=ev.error, reference=ev.reference,
                              status={**ev.status, "hold_fallback": gap})
        h = 0.5 * T
        xi = controller.xi
        pred = self.predictor
        d = self.disturbance
        predictive = self.config.mode == "predictive"
        # a law whose closed loop on its own model is known in closed form predicts it exactly
        # (computed torque: ż = A z + d̂) and evaluates itself there; the others by Runge–Kutta
        # through the law (predictive) or under the command (midpoint)
        flow = controller.closed_loop_held(t, x, ev, h, d) if predictive else None
        if flow is not None:
            x_mid, held = flow
        else:
            if predictive:
                x_mid, xi_mid = pred.predict(t, x, xi, controller.evaluate, h, disturbance=d,
                                             first=ev)
            else:
                x_mid, xi_mid = pred.predict(t, x, xi, ev.u, h, disturbance=d,
                                             xi_dot=ev.xi_dot)
            held = controller.evaluate(t + h, x_mid, controller.constrain_compensator(xi_mid))
        u = held.u
        if self.config.correction > 0.0:
            self._rate_mid, self._rate_args = None, (t + h, x_mid, u)  # finish() computes it
        if self._refine and not controller.n_xi:
            # u_c(t + θT) between u_c(t) and u_c(t + T/2): a convex combination (θ ≤ 1/2), so
            # within any box limit both respect
            theta = self._instant(controller, T)
            u = BLEND(ev.u, u, 2.0 * theta)
        return Evaluation(u=u, xi_dot=held.xi_dot, error=ev.error, reference=ev.reference,
                          status={**held.status, "hold_fallback": False})

    def lane_values(self, controller) -> tuple | None:
        """What a compiled step of the next state needs of this hold
        (:mod:`fblin_ros.ros.command_lane`): ``(T, c, d̂, x_prev, rate_mid, intervals, window,
        instant)`` — the period, the correction's gain, the correction (None: none yet), the
        last state, the model's rate at the last held state (None: none), the period's
        intervals oldest first and how many it keeps, and ``(T, θ)`` of the cached hold
        instant (None: not refined) — or None where that state's command is not the
        closed-form one or is not cached: not ``predictive``, no period yet, :meth:`finish`
        not run, or the instant not computed for ``controller``'s gains."""
        T = self.period.value
        if self.config.mode != "predictive" or T is None or self._rate_args is not None:
            return None
        instant = None
        if self._refine:
            key = self._instant_key
            if key is None or key[0] is not getattr(controller, "gains", None):
                return None
            instant = key[1], key[2]
        return (T, self.config.correction, self.disturbance, self._x_prev, self._rate_mid,
                list(self.period._intervals), self.period._intervals.maxlen, instant)

    def lane_advance(self, x: np.ndarray, dt: float, disturbance: np.ndarray | None,
                     t_h: float, x_h: np.ndarray, u_h: np.ndarray) -> None:
        """The state a compiled step commanded, bookkept as :meth:`command` does: the
        period's new interval ``dt``, the correction (``disturbance``: the step's, None: left
        as it was), the last state ``x`` and the rate still to compute at ``(t_h, x_h, u_h)``."""
        if disturbance is not None:
            self.disturbance = disturbance
        self.period.add(dt)
        self._x_prev = x
        if self.config.correction > 0.0:
            self._rate_mid, self._rate_args = None, (t_h, x_h, u_h)

    def _instant(self, controller, T: float) -> float:
        """:func:`hold_instant` of the controller's ``A`` at ``T``, recomputed when the
        controller's (frozen) ``gains`` object changes or ``T`` moves by more than 1e-6 of itself
        (``θ = 1/2 − O(T)``: the stamps' round-off must not recompute it every state)."""
        gains = getattr(controller, "gains", None)
        key = self._instant_key
        if key is None or gains is None or key[0] is not gains or abs(key[1] - T) > 1e-6 * T:
            key = self._instant_key = (gains, T, hold_instant(controller.closed_loop_matrix, T))
        return key[2]


# -- the linear model of the sampled loop (the analysis of a bag) -------------------------------
def chain_split(A: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """``(A0, B0, K)`` with ``A = A0 − B0 K``: the integrator chains and their feedback.

    The rows of a designed ``A`` (companion chains, in any stacking) are either a chain's
    ``ż_i = z_j`` — a unit row — or a top derivative ``ż_i = v = −K z`` (gains of a Hurwitz
    chain are never a unit row). ``B0`` selects the latter rows, ``K`` is minus them.
    """
    A = np.asarray(A, dtype=float)
    n = A.shape[0]
    unit = (np.count_nonzero(A, axis=1) == 1) & np.isclose(A.max(axis=1), 1.0, rtol=0, atol=0)
    rows = np.flatnonzero(~unit)
    A0 = A.copy()
    A0[rows] = 0.0
    B0 = np.zeros((n, rows.size))
    B0[rows, np.arange(rows.size)] = 1.0
    return A0, B0, -A[rows]


def hold_instant(A: np.ndarray, T: float) -> float:
    """The instant ``θ`` (a fraction of the period ``T`` [s]) at which a static law's continuous
    command is best held: ``θ = tr Θ / m``, clipped to ``[0, 1/2]``.

    Over one interval the held ``v* = v_c(θT)`` differs from ``v_c(s) ≈ v_c(0) + s v̇`` by
    ``(θT − s) v̇``, which moves the error state by ``δz(T) = (Γ θT − Γ₂) v̇`` with
    ``Γ = ∫_0^T e^{A0(T−s)} B0 ds`` and ``Γ₂ = ∫_0^T e^{A0(T−s)} B0 s ds`` (``A = A0 − B0 K``,
    :func:`chain_split`). The steady output error responds to a steady ``δz`` per period through
    ``W = −E A⁻¹`` (``E`` picks each chain's ``e``); ``W δz = 0`` gives
    ``Θ = (W Γ)⁻¹ W Γ₂ / T`` — exactly ``θ I`` for equal chains, ``θ → 1/2`` as ``T → 0``. For
    ``ë + k_d ė + k_p e = 0``: ``θ = (1/2 + k_d T/6) / (1 + k_d T/2)``. ``A0`` is nilpotent, so
    ``Γ`` and ``Γ₂`` are finite sums ``Σ_j A0^j B0 T^{j+1}/(j+1)!`` and ``… T^{j+2}/(j+2)!``.
    """
    A0, B0, _ = chain_split(A)
    n, m = B0.shape
    bottom = ~A0.any(axis=0)  # no component is the derivative of these: each chain's e
    W = -np.linalg.inv(A)[bottom]
    G = np.zeros((n, m))
    G2 = np.zeros((n, m))
    P = B0.copy()
    f1 = T
    f2 = 0.5 * T * T
    for j in range(n):
        G += f1 * P
        G2 += f2 * P
        P = A0 @ P
        if not P.any():
            break
        f1 *= T / (j + 2)
        f2 *= T / (j + 3)
    WG = W @ G
    if WG.shape[0] != WG.shape[1]:
        return 0.5
    theta = float(np.trace(np.linalg.solve(WG, W @ G2))) / (m * T)
    return min(max(theta, 0.0), 0.5)


def expm(M: np.ndarray) -> np.ndarray:
    """``e^M`` of a small square matrix by scaling and squaring a Taylor series, numpy only
    (a node's start-up does not import scipy for it; scipy's ``expm`` is its reference in the
    tests). ``M`` is scaled by ``2^-s`` to a 1-norm ≤ 1/4, where 16 terms leave a remainder
    below ``(1/4)^17/17! ≈ 2e-25`` of the series, then squared ``s`` times."""
    M = np.asarray(M, dtype=float)
    norm = float(np.abs(M).sum(axis=0).max()) if M.size else 0.0
    if not math.isfinite(norm):
        raise ValueError("expm of a matrix with NaN or inf entries")
    s = max(0, math.ceil(math.log2(norm / 0.25))) if norm > 0.25 else 0
    X = M / (2.0 ** s)
    E = np.eye(M.shape[0]) + X
    term = X
    for j in range(2, 17):
        term = term @ X / j
        E += term
    for _ in range(s):
        E = E @ E
    return E


def _taylor(M: np.ndarray, order: int) -> np.ndarray:
    """``Σ_{j ≤ order} M^j / j!``: what an explicit Runge–Kutta method of ``order`` ≤ 4 stages
    does to a linear system over one step (its stability polynomial)."""
    out = np.eye(M.shape[0])
    term = out
    for j in range(1, order + 1):
        term = term @ M / j
        out = out + term
    return out


def sampled_transition(A: np.ndarray, dt: float, mode: str, horizon: float | None = None, *,
                       stages: int | None = None, instant: float | None = None) -> np.ndarray:
    """``Φ`` of ``z_{k+1} = Φ z_k``: the designed ``A`` sampled every ``dt`` [s] with the hold.

    With ``A = A0 − B0 K`` (:func:`chain_split`), ``E = expm(A0 dt)`` and
    ``Γ = ∫_0^dt expm(A0 s) ds B0``, the held ``v`` is ``−K P z_k``:

    * ``zoh``: ``P = I`` — ``Φ = E − Γ K``, the textbook sampled state feedback;
    * ``midpoint``: ``P = Φ_zoh(h)`` — the error ``h`` ahead with the plain ``v`` held;
    * ``predictive``: ``P = expm(A h)`` — the designed closed loop ``h`` ahead; with
      ``instant`` ``θ`` (:func:`hold_instant`, a static law's refinement)
      ``P = (1 − 2θ) I + 2θ expm(A h)``, the command interpolated at ``θ dt``;

    ``h`` = ``horizon`` (default ``dt/2``). ``stages`` replaces each prediction's ``expm`` by
    its Runge–Kutta polynomial (what the controller computes exactly). ``Φ → expm(A dt)`` as
    ``dt → 0``: ``predictive`` agrees with it to O(dt³), ``zoh`` to O(dt²) only. ``mode``
    "continuous" gives ``expm(A dt)``.
    """
    import scipy.linalg  # the analysis of a bag, not a node's start-up

    A = np.asarray(A, dtype=float)
    if mode == "continuous":
        return scipy.linalg.expm(A * dt)
    if mode not in HOLD_MODES:
        raise ValueError(f"hold must be one of {list(HOLD_MODES)} (or 'continuous'), got "
                         f"{mode!r}")
    h = 0.5 * dt if horizon is None else float(horizon)
    A0, B0, K = chain_split(A)
    n, m = B0.shape

    def held(step, exact=True):
        """``(E, Γ)`` of the chain with ``v`` held over ``step``."""
        aug = np.zeros((n + m, n + m))
        aug[:n, :n] = A0 * step
        aug[:n, n:] = B0 * step
        e = scipy.linalg.expm(aug) if exact or stages is None else _taylor(aug, stages)
        return e[:n, :n], e[:n, n:]

    E, G = held(dt)
    if mode == "zoh":
        return E - G @ K
    if mode == "predictive":
        P = scipy.linalg.expm(A * h) if stages is None else _taylor(A * h, stages)
        if instant is not None:
            P = (1.0 - 2.0 * instant) * np.eye(n) + (2.0 * instant) * P
        return E - G @ K @ P
    Eh, Gh = held(h, exact=False)
    return E - G @ K @ (Eh - Gh @ K)


@dataclass(frozen=True)
class SampledLoop:
    """The designed ``A`` of a controller and the hold its sampled loop used: the linear model a
    sampled bag is predicted against (:meth:`transition`).

    Attributes
    ----------
    A : ndarray (n_z, n_z)
        The designed continuous closed loop ``ż = A z``.
    hold : HoldConfig
    telemetry_every : int
        The controller published its error every this many states (``telemetry_every``).
    static : bool
        A static law (no compensator): ``predictive`` refines the held command to
        :func:`hold_instant` when ``hold.refine``.
    exact_flow : bool
        The controller predicts its closed loop in closed form
        (``Controller.closed_loop_flow``: computed torque), so ``predictive`` holds
        ``expm(A h)``, not its ``hold.stages`` Runge–Kutta polynomial.
    """

    A: np.ndarray
    hold: HoldConfig = HoldConfig()
    telemetry_every: int = 1
    static: bool = True
    exact_flow: bool = False

    def transition(self, dt: float, period: float, first: bool = False) -> np.ndarray:
        """``Φ`` over ``dt`` [s] between two error samples of a loop sampled every ``period``
        [s]: ``round(dt/period)`` (at least 1) equal steps, each with the hold half a period
        ahead; the ``first`` state and a gap beyond ``max_gap`` hold the plain command."""
        n = max(1, int(round(dt / period)))
        step = dt / n
        hold = self.hold
        if hold.mode == "zoh" or step > hold.max_gap:
            return np.linalg.matrix_power(sampled_transition(self.A, step, "zoh"), n)
        instant = (hold_instant(self.A, period) if hold.mode == "predictive" and hold.refine
                   and self.static else None)
        stages = None if self.exact_flow and hold.mode == "predictive" else hold.stages
        rest = sampled_transition(self.A, step, hold.mode, 0.5 * period, stages=stages,
                                  instant=instant)
        if first:
            return np.linalg.matrix_power(rest, n - 1) @ sampled_transition(self.A, step, "zoh")
        return np.linalg.matrix_power(rest, n)

    def eigenvalues(self, period: float) -> list[complex]:
        """The sampled loop's poles as continuous-time eigenvalues ``log(μ)/T`` [1/s] (``μ`` the
        eigenvalues of ``Φ(T)``), sorted by real, then imaginary part."""
        mu = np.linalg.eigvals(self.transition(period, period))
        lam = np.log(mu.astype(complex)) / period
        return sorted((complex(v) for v in lam), key=lambda v: (v.real, v.imag))
