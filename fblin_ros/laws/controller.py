"""The controller object shared by ``sim.py`` and the ROS nodes.

A law is a pure function; a :class:`Controller` wraps one, holds the compensator ``ξ`` (the only
state) and integrates it over the time stamps it is given (docs/architecture.md). ``evaluate`` is the pure
part
that the continuous closed loop of ``sim.py`` calls at every integrator stage; ``update`` is what a
sampled loop (a ROS node) calls once per state message; the command it returns is held until the
next one, chosen by the controller's hold (:mod:`fblin_ros.laws.hold`: the plain law, or the law
half a period ahead of its model's prediction).
"""
from __future__ import annotations

from dataclasses import dataclass, field
from typing import Any

import numpy as np

from fblin_ros.laws.hold import ZOH, Hold, HoldConfig


@dataclass(slots=True)
class Evaluation:
    """One evaluation of a law.

    Attributes
    ----------
    u : ndarray
        The command in the plant's input units.
    xi_dot : ndarray
        Derivative of the compensator state (empty for a static law).
    error : ndarray
        The linearized output error ``z`` (e.g. ``(e, ė)``), so that ``ż = A z`` in closed loop.
    reference : ndarray
        The reference derivatives used, shape ``(k+1, dim)``.
    status : dict
        Named flags for diagnostics, e.g. ``{"saturated": False, "singular": False}``.
    """

    u: np.ndarray
    xi_dot: np.ndarray
    error: np.ndarray
    reference: np.ndarray
    status: dict[str, Any] = field(default_factory=dict)


class Controller:
    """Base class: subclasses implement :meth:`evaluate`, and :meth:`initial_compensator` if dynamic.

    ``n_xi`` is the compensator dimension (0 for static feedback). ``A`` is the designed closed-loop
    matrix of the error ``z`` returned in :class:`Evaluation`.

    A controller opts in to a predicted hold by giving the model it predicts with
    (:meth:`prediction_model`) and calling :meth:`configure_hold`; without one it holds the plain
    law (``zoh``).
    """

    n_xi: int = 0

    def __init__(self) -> None:
        self.xi = np.zeros(self.n_xi)
        self.t_last: float | None = None
        self.last: Evaluation | None = None
        self.x_last: np.ndarray | None = None  # the state of the last update
        self.hold_config: HoldConfig = ZOH
        self._hold: Hold | None = None

    # -- the hold -----------------------------------------------------------------------------
    def prediction_model(self):
        """The controller's own model of the plant, for the predicted holds: an object with
        ``dynamics(t, x, u)`` (and optionally ``clip_input``, ``exact_step``, ``angle_states``),
        as a ``sim.py`` plant. A controller without one can only hold the plain law."""
        raise NotImplementedError(f"{type(self).__name__} has no model to predict with: its "
                                  "hold must be 'zoh'")

    def configure_hold(self, hold: HoldConfig | str) -> None:
        """Hold the command between states as ``hold`` says (a mode name or a
        :class:`~fblin_ros.laws.hold.HoldConfig`, :mod:`fblin_ros.laws.hold`); ``ValueError``
        for an unknown mode or a controller without a model to predict with."""
        config = HoldConfig.of(hold)
        if config.mode == "zoh":
            self._hold = None
        else:
            try:
                model = self.prediction_model()
            except NotImplementedError as exc:
                raise ValueError(str(exc)) from None
            if config.cancel and type(self).cancel_model_error is Controller.cancel_model_error:
                raise ValueError(f"hold cancel: {type(self).__name__} cannot cancel its "
                                 "model's error in the command (computed torque can); set "
                                 "hold_cancel: false")
            self._hold = Hold(config, model)
        self.hold_config = config

    @property
    def hold(self) -> str:
        """The hold mode: ``zoh``, ``midpoint`` or ``predictive``."""
        return self.hold_config.mode

    @property
    def max_gap(self) -> float:
        """A stamp interval longer than this [s] is a gap (:meth:`on_gap`, the hold's fallback)."""
        return self.hold_config.max_gap

    @property
    def hold_period(self) -> float | None:
        """The sampling period measured from the stamps [s] (None with ``zoh`` or before the
        second state)."""
        return None if self._hold is None else self._hold.period.value

    @property
    def hold_predictor(self):
        """The predicted hold's :class:`~fblin_ros.laws.hold.Predictor` of the controller's
        model (None with ``zoh``)."""
        return None if self._hold is None else self._hold.predictor

    @property
    def model_correction(self) -> np.ndarray | None:
        """The predicted hold's model correction ``d̂`` added to ``ẋ`` (None with ``zoh`` or
        before the first regular interval)."""
        return None if self._hold is None else self._hold.disturbance

    def on_gap(self, t: float, x: np.ndarray) -> None:
        """Called by :meth:`update` when more than ``max_gap`` passed since the last state; the
        default does nothing (a dynamic law may restart its compensator)."""

    def closed_loop_flow(self, t: float, x: np.ndarray, ev: Evaluation, h: float,
                         disturbance: np.ndarray | None) -> np.ndarray | None:
        """The state ``h`` [s] after ``(t, x)`` in closed loop on the controller's own model
        (``ẋ = f(x, κ(x)) + disturbance``), in closed form; ``None`` (the default) when the law
        does not know it — the predictive hold then integrates the law through its model.
        ``ev`` is the law at ``(t, x)``."""
        return None

    def closed_loop_held(self, t: float, x: np.ndarray, ev: Evaluation, h: float,
                         disturbance: np.ndarray | None) -> tuple[np.ndarray, Evaluation] | None:
        """``(x_h, law at (t + h, x_h))`` for the :meth:`closed_loop_flow` state ``x_h`` (the
        predictive hold's held evaluation); ``None`` when the flow is not known. A law may
        fuse the two (computed torque: the error at ``t + h`` is the flow's own, the reference
        evaluated once), or compute the hold's Runge–Kutta prediction itself, faster (the
        unicycle: on floats); the default evaluates the law at the flow's state."""
        x_h = self.closed_loop_flow(t, x, ev, h, disturbance)
        if x_h is None:
            return None
        return x_h, self.evaluate(t + h, x_h, self.constrain_compensator(self.xi))

    def cancel_model_error(self, x: np.ndarray, u: np.ndarray,
                           disturbance: np.ndarray) -> tuple[np.ndarray, dict]:
        """``(command, status)``: ``u`` changed so that the robot, whose rate departs from the
        model's by ``disturbance`` (added to ``ẋ``), moves at ``x`` as the model would under
        ``u`` (the predictive hold's ``cancel``, :mod:`fblin_ros.laws.hold`). A law that can
        overrides it; the default cannot (``configure_hold`` refuses ``cancel``)."""
        raise NotImplementedError

    # -- the pure part ------------------------------------------------------------------------
    def evaluate(self, t: float, x: np.ndarray, xi: np.ndarray) -> Evaluation:
        raise NotImplementedError

    def initial_compensator(self, t0: float, x0: np.ndarray) -> np.ndarray:
        """``ξ(t0)``; dynamic laws start it from the feedforward (never at a singular value)."""
        return np.zeros(self.n_xi)

    @property
    def closed_loop_matrix(self) -> np.ndarray:
        raise NotImplementedError

    # -- the stateful part --------------------------------------------------------------------
    def reset(self, t0: float, x0: np.ndarray) -> None:
        self.xi = np.asarray(self.initial_compensator(t0, np.asarray(x0, float)), float).copy()
        self.t_last = None
        self.last = None
        self.x_last = None
        if self._hold is not None:
            self._hold.reset()

    def update(self, t: float, x: np.ndarray) -> Evaluation:
        """Advance ``ξ`` to ``t`` (explicit Euler on the last held ``ξ̇``), evaluate, and choose
        the command to hold until the next state (``zoh``: the plain law; otherwise
        :meth:`fblin_ros.laws.hold.Hold.command`).

        A time stamp that does not advance (a repeated or out-of-order message) leaves ``ξ`` as is.
        After more than ``max_gap`` since the last state :meth:`on_gap` is called first.
        """
        t_prev = self.t_last
        dt = None if t_prev is None else t - t_prev
        gap = dt is not None and dt > self.hold_config.max_gap
        if gap:
            self.on_gap(t, x)
        if self.n_xi and self.last is not None and dt is not None and dt > 0.0:
            self.xi = self.constrain_compensator(self.xi + dt * self.last.xi_dot)
        ev = self.evaluate(t, x, self.xi)
        if self._hold is not None:
            ev = self._hold.command(self, t, x, ev, dt, gap)
        if self.t_last is None or t >= self.t_last:
            self.t_last = t
        self.last = ev
        self.x_last = x
        return ev

    def finish(self) -> None:
        """The last :meth:`update`'s work that its command does not need but the next update
        does (the predictive hold's model rate at the held state): a node calls it once the
        command is out; without the call the next update does it first (same numbers)."""
        if self._hold is not None:
            self._hold.finish()

    def constrain_compensator(self, xi: np.ndarray) -> np.ndarray:
        """Keep ``ξ`` away from the law's singularity; the default leaves it unchanged."""
        return xi

    def set_reference(self, reference) -> None:
        """Follow ``reference`` from now on, after checking it fits the law (``ValueError``)."""
        raise NotImplementedError

    def safe_command(self, mode: str) -> np.ndarray:
        """The command for a bad or stale state in the documented ``mode`` (a law's own list)."""
        raise NotImplementedError
