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

Model-error cancellation (``cancel``, computed torque). The correction above makes the prediction
follow the robot; the law evaluated there still cancels the *model's* dynamics, and the
difference from the robot's drives the error equation as a disturbance whether the loop is
sampled or not (a floor no hold reaches: the model's own continuous-time loop). With ``cancel``
the residual is the robot's departure from the model's one-period prediction under the command
it held, ``r = (x_k − x̂_k)/Δt`` with ``x̂_k`` the model's RK4 step of ``Δt`` from ``x_{k−1}``
(computed after the command is out, :meth:`Hold.finish`) — the average of ``ẋ − f(x, u)`` over
the interval, a disturbance observer on the measured states; ``d̂ ← d̂ + c (r − d̂)``. The held
command then removes it where it acts: ``u − M̂(q̂) â`` for computed torque
(:meth:`~fblin_ros.laws.computed_torque.ComputedTorqueController.cancel_model_error`), ``â`` the
velocity part of ``d̂``, and the prediction is made without ``d̂`` (the loop the robot then
follows is the designed one). The residual under the cancelled command is the robot's error
less ``(M⁻¹M̂ − I) â``: the observer iterates ``δd̂ ← (1 − c M⁻¹M̂) δd̂`` per state, stable while
every eigenvalue of ``c M⁻¹M̂`` is below 2 — a model up to twice the robot's inertia at
``c = 1``, four times at 0.5 (``â`` extrapolated by one period tracked a fast friction 10x
better but held only to 4/3, and is not used). The residual comes from differenced states: its
noise is the velocity noise over ``Δt`` (times ``M̂`` in the command), so ``cancel`` is for
clean encoders and simulation; with a noisy velocity lower ``c``. A diverging observer (the
model too heavy) is caught by its own signature, a change of ``d̂`` that reverses state after
state without decaying (:data:`CANCEL_DIVERGING_STATES`): cancelling stops, ``cancel_stopped``
is flagged, and the plain predictive hold goes on. On the UR5 at 1 kHz, ω_n 6: a
noisy identification's model (9.6e-6 rad with the predictive hold alone) reaches 3.4e-8, the
exact model's 3.3e-8; the URDF without the +30 % links and the 1 kg payload goes from 0.22 rad
to 2.9e-4.

Period, horizon and fallback. ``T`` is never assumed: it is the median of the last
:data:`PERIOD_WINDOW` intervals between state stamps that are at most ``max_gap`` (robust to
jitter and to dropped states). The prediction horizon is ``T/2 ≤ max_gap/2``. The first state
(no interval yet) holds the plain command; so does a state after a gap longer than ``max_gap``,
with ``status["hold_fallback"]`` set (a WARN on ``/diagnostics``). ``zoh`` does none of this:
its update is the plain law, unchanged.

The predictor is its own module (:mod:`fblin_ros.laws.predictor`): predicting a state by its
measured age before the law (delay compensation) is the same call with the commands held. The
linear model of the sampled loop, for the analysis of a bag and the gain checks, is
:mod:`fblin_ros.laws.sampled_loop`.
"""
from __future__ import annotations

import math
from collections import deque
from dataclasses import dataclass

import numpy as np

from fblin_ros.integrate import STAGES, rk_step
from fblin_ros.laws.predictor import Predictor, wrap_difference

#: the hold modes (:class:`HoldConfig`): the plain law, the law half a period ahead of the
#: open-loop model, the law half a period ahead of the predicted closed loop
HOLD_MODES = ("zoh", "midpoint", "predictive")
#: stamp intervals the period is the median of
PERIOD_WINDOW = 15
#: an interval within this fraction of the period is regular: its residual corrects the model
REGULAR_INTERVAL = 0.25
#: ``cancel`` stops (the plain predictive hold goes on, ``status["cancel_stopped"]``) when one
#: component of ``d̂`` has changed sign-alternately this many states in a row, the change still
#: at least half what it was as many states before: the observer's own mode, ``(1 − c M⁻¹M̂)^k``,
#: not decaying (``c M⁻¹M̂ ≥ 2``: a model twice the robot's inertia or more; it grows, then
#: chatters at the effort limits). White residual noise alternates with probability 2/3 a state:
#: 60 in a row, about once in 3e10 states per component. Changes below
#: :data:`CANCEL_FLOOR` do not count (the exact model's round-off alternates too)
CANCEL_DIVERGING_STATES = 60
#: [state units / s]: a change of ``d̂`` smaller than this is round-off, not a diverging mode
CANCEL_FLOOR = 1e-6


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
    cancel : bool
        ``predictive``: cancel the model's error in the held command (module docstring), with
        ``correction`` the observer's weight (1 recommended; stable while the model's inertia
        is less than ``2/correction`` times the robot's); only for a law that can
        (``cancel_model_error``: computed torque).
    """

    mode: str = "predictive"
    max_gap: float = 0.5
    stages: int = 2
    correction: float = 0.2
    refine: bool = True
    cancel: bool = False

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
        if not isinstance(self.cancel, bool):
            raise ValueError(f"hold cancel must be true or false, got {self.cancel!r}")
        if self.cancel and self.mode != "predictive":
            raise ValueError(f"hold cancel needs the predictive hold, not {self.mode!r}: set "
                             "hold: predictive, or hold_cancel: false")
        if self.cancel and self.correction == 0.0:
            raise ValueError("hold cancel needs correction > 0 (hold_correction: the "
                             "observer's weight; 1 takes the last interval's residual as it is)")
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

    @property
    def samples(self) -> int:
        """How many intervals the estimate is the median of (at most ``window``)."""
        return len(self._intervals)

    def add(self, dt: float) -> None:
        """One interval between stamps [s] (> 0, at most ``max_gap``: the caller's rule)."""
        buf = self._intervals
        buf.append(dt)
        s = sorted(buf)
        n = len(s)
        self.value = s[n // 2] if n % 2 else 0.5 * (s[n // 2 - 1] + s[n // 2])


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
        self._step_args: tuple | None = None  # cancel: (t, x, u, T) of the command held
        self._next: tuple | None = None  # cancel: (x̂ at t + T, f(x̂, u), T), by finish()
        self._cancel = self.config.cancel
        #: ``cancel`` found its observer diverging and stopped (module docstring)
        self.cancel_stopped = False
        self._d_last: np.ndarray | None = None  # cancel: d̂ the watch saw last
        self._d_step: np.ndarray | None = None  # cancel: its last change
        self._alternating: np.ndarray | None = None  # per component: sign flips in a row
        self._steps: deque = deque(maxlen=CANCEL_DIVERGING_STATES)  # |change| per state
        self.n_fallbacks = 0

    def finish(self) -> None:
        """What the next state's residual needs and the command does not: the model's rate at
        the held state, ``f(x̂_mid, u)``; with ``cancel``, the model's RK4 step of a period under
        the command held and its rate there. A node calls this after publishing the command
        (off the round trip); otherwise the next :meth:`command` does it first."""
        if self._cancel:
            self._watch()
            args = self._step_args
            if args is not None:
                self._step_args = None
                t, x, u, T = args
                rate = self.predictor.rate
                x_next = rk_step(lambda tt, xx: rate(tt, xx, u), t, x, T, 4)
                self._next = (x_next, rate(t + T, x_next, u), T)
            return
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
            regular = T is None or abs(dt - T) <= REGULAR_INTERVAL * T
            if self._cancel:
                if regular and self._next is not None:
                    self.disturbance = self._step_residual(x, dt, c)
            elif c > 0.0 and self._rate_mid is not None and regular:
                self.disturbance = self._residual(x, dt, c)
            self.period.add(dt)
        elif gap:
            self.disturbance = None
        self._next = None
        self._x_prev = np.array(x, dtype=float)

    def _residual(self, x: np.ndarray, dt: float, c: float) -> np.ndarray:
        """The model correction after a state: ``r = (x − x_prev)/dt − f(x̂_mid, u)`` (angles
        wrapped), then ``d̂ + c (r − d̂)`` (``r`` itself for the first)."""
        r = wrap_difference(x - self._x_prev, self.predictor.angles) / dt - self._rate_mid
        return self._weighted(r, c)

    def _weighted(self, r: np.ndarray, c: float) -> np.ndarray:
        """The newest residual ``r`` into the correction: ``d̂ + c (r − d̂)``, ``r`` itself for
        the first."""
        d = self.disturbance
        return r if d is None else d + c * (r - d)

    def _watch(self) -> None:
        """``cancel``, after the command (:meth:`finish`): the observer's own mode diverging
        (:data:`CANCEL_DIVERGING_STATES`) stops the cancellation — the next command is the plain
        predictive hold's, its model correction starting afresh."""
        d = self.disturbance
        if d is None or d is self._d_last:
            return
        last_d, self._d_last = self._d_last, d
        if last_d is None:
            return
        step = d - last_d
        last, self._d_step = self._d_step, step
        if last is None:
            return
        flips = step * last < 0.0
        runs = self._alternating
        self._alternating = runs = np.where(flips, (0 if runs is None else runs) + 1, 0)
        size = np.abs(step)
        steps = self._steps
        if len(steps) == steps.maxlen and np.any(
                (runs >= CANCEL_DIVERGING_STATES) & (size >= 0.5 * steps[0])
                & (size > CANCEL_FLOOR)):
            self.cancel_stopped, self._cancel = True, False
            self.disturbance = None
        steps.append(size)

    def _step_residual(self, x: np.ndarray, dt: float, c: float) -> np.ndarray:
        """``cancel``: ``r = (x − x̂)/Δt``, ``x̂`` the model's step of ``T`` carried to ``Δt``
        by its rate there (angles wrapped), then ``d̂ + c (r − d̂)`` (``r`` itself for the
        first)."""
        x_next, rate, T = self._next
        r = wrap_difference(x - x_next - (dt - T) * rate, self.predictor.angles) / dt
        return self._weighted(r, c)

    def command(self, controller, t: float, x: np.ndarray, ev, dt: float | None, gap: bool):
        """The evaluation to hold until the next state (module docstring).

        ``ev`` is the law at ``(t, x, ξ)``; the returned evaluation keeps its ``error`` and
        ``reference`` (those of the measurement) and carries the held command ``u``, the ``ξ̇``
        to integrate with and the status of the held evaluation plus ``hold_fallback``.
        """
        self._observe(x, dt, gap)
        T = self.period.value
        if gap or T is None:
            self._rate_mid = self._rate_args = self._step_args = None
            if gap:
                self.n_fallbacks += 1
            return type(ev)(ev.u, ev.xi_dot, ev.error, ev.reference,
                            {**ev.status, "hold_fallback": gap})
        h = 0.5 * T
        xi = controller.xi
        pred = self.predictor
        # with cancel the command removes d̂ and the robot follows the designed loop: the
        # prediction is the model's own
        d = None if self._cancel else self.disturbance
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
        if self.config.correction > 0.0 and not self._cancel:
            self._rate_mid, self._rate_args = None, (t + h, x_mid, u)  # finish() computes it
        if self._refine and not controller.n_xi:
            # u_c(t + θT) between u_c(t) and u_c(t + T/2): a convex combination (θ ≤ 1/2), so
            # within any box limit both respect
            theta = self._instant(controller, T)
            u = ev.u + (2.0 * theta) * (u - ev.u)
        status = held.status
        if self._cancel:
            if self.disturbance is not None:
                u, status = controller.cancel_model_error(x_mid, u, self.disturbance)
            self._step_args = (t, self._x_prev, u, T)  # finish() predicts the next state
        status = ({**status, "hold_fallback": False, "cancel_stopped": self.cancel_stopped}
                  if self.config.cancel else {**status, "hold_fallback": False})
        return type(ev)(u, held.xi_dot, ev.error, ev.reference, status)

    def _instant(self, controller, T: float) -> float:
        """:func:`hold_instant` of the controller's ``A`` at ``T``, recomputed when the
        controller's (frozen) ``gains`` object changes or ``T`` moves by more than 1e-6 of itself
        (``θ = 1/2 − O(T)``: the stamps' round-off must not recompute it every state)."""
        gains = getattr(controller, "gains", None)
        key = self._instant_key
        if key is None or gains is None or key[0] is not gains or abs(key[1] - T) > 1e-6 * T:
            key = self._instant_key = (gains, T, hold_instant(controller.closed_loop_matrix, T))
        return key[2]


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
