"""Commands for the states a lossy link loses: dead reckoning with the model.

A robot holds its last command until a new one comes. When a state is lost on the way to the
controller, the command computed for the state before is held two periods instead of one — with
the predictive hold, whose command is chosen for exactly one period, that is most of what a
dropped state costs. :class:`FillIn` (the controller node's ``fill_in: N``) answers a missing
state anyway: when none has come ``wait`` periods after the last one, the state the robot has
reached one period after it is predicted with the controller's own model under the command it
holds (:class:`fblin_ros.laws.hold.Predictor`, the hold's model correction ``d̂`` included), and
the law is run on that prediction (:meth:`fblin_ros.laws.controller.Controller.update`, so the
hold, the compensator and the reference clock advance as for a real state); again every period
after, up to ``N`` in a row. A real state, late or not, is acted on as ever (its stamp is the
controller's truth); the next fill-in waits for the next silence.

With an exact model this makes a lost state free: ``x̂`` is the state the robot reached. A
model error enters once per lost state, through one period's prediction. It is meant for
realtime links: in lockstep a state is never lost, and a sim paused by its recorder must not
be answered with predictions. With ``realtime_only`` (the node's default ``fill_in``) a
fill-in is due only while the states arrive on the wall clock at their stamps' period (the
median of the last arrival intervals within :data:`REALTIME_TOLERANCE` of the stamps'): a
robot or a realtime sim, not a lockstep sim stepping as fast as it can nor states sent by hand.

ROS-free: the node drives it from a steady-clock timer (:mod:`fblin_ros.ros.controller_node`),
the tests from a discrete-event loop (``test_faults_sampled.py``).
"""
from __future__ import annotations

import numpy as np

from fblin_ros.laws.hold import PeriodEstimator
from fblin_ros.laws.predictor import Predictor

#: a state is missing this many periods after the last one came (the next one is due at 1: a
#: late state costs at most a needless fill-in, a lost one is answered before the robot's next
#: tick even behind a relay)
WAIT = 1.1

#: ``realtime_only``: the link is realtime while the median arrival interval (wall clock) is
#: within this fraction of the median stamp interval
REALTIME_TOLERANCE = 0.2
#: ... once the medians are of this many arrival intervals at least (two or three states a few
#: ms apart by chance, sent by hand or by a test, are not a realtime link)
REALTIME_MIN_INTERVALS = 10


class FillIn:
    """Dead-reckoned commands for lost states (module docstring).

    Parameters
    ----------
    controller : Controller
        The law (its ``prediction_model()``; ``ValueError`` without one).
    max_fill : int
        Fill-ins in a row after a real state (≥ 1); then the controller waits (its stale-state
        watchdog takes over after ``state_timeout``).
    wait : float
        Periods after the last state's arrival before the first fill-in (> 1).
    realtime_only : bool
        Fill in only while the link is realtime (:attr:`realtime_link`; the arrival times
        given to :meth:`observe`).
    """

    def __init__(self, controller, max_fill: int, wait: float = WAIT,
                 realtime_only: bool = False) -> None:
        if int(max_fill) < 1:
            raise ValueError(f"max_fill must be >= 1, got {max_fill}")
        if not wait > 1.0:
            raise ValueError(f"wait must be more than one period, got {wait}")
        self.predictor = controller.hold_predictor
        if self.predictor is None:
            try:
                model = controller.prediction_model()
            except NotImplementedError as exc:
                raise ValueError(f"fill_in needs a model to predict with: {exc}") from None
            self.predictor = Predictor(model, stages=4, max_horizon=controller.max_gap)
        self.max_gap = controller.max_gap
        self.max_fill = int(max_fill)
        self.wait = float(wait)
        self.period = PeriodEstimator()
        self.realtime_only = bool(realtime_only)
        self.arrival_period = PeriodEstimator()  # of the arrival times (wall clock) [s]
        self._arrival: float | None = None
        self.count = 0  # fill-ins since the last real state
        self.total = 0
        self._last: tuple | None = None  # (t, x, ξ, u, ξ̇) the next fill-in predicts from
        self._t_real: float | None = None

    def reset(self) -> None:
        """Forget the period and the last state (a restart)."""
        self.period.reset()
        self.arrival_period.reset()
        self._arrival = None
        self.count = 0
        self._last = None
        self._t_real = None

    @property
    def realtime_link(self) -> bool:
        """The states arrive on the wall clock at their stamps' period (both medians known, of
        :data:`REALTIME_MIN_INTERVALS` intervals at least, and within
        :data:`REALTIME_TOLERANCE` of each other)."""
        T, Ta = self.period.value, self.arrival_period.value
        return (T is not None and Ta is not None
                and self.arrival_period.samples >= REALTIME_MIN_INTERVALS
                and abs(Ta - T) <= REALTIME_TOLERANCE * T)

    def observe(self, t: float, x: np.ndarray, xi: np.ndarray, ev,
                arrival: float | None = None) -> None:
        """A real state ``(t, x)`` was acted on: ``ev`` is the evaluation sent, ``xi`` the
        compensator it was computed with, ``arrival`` when it came [s, wall clock] (for
        ``realtime_only``). Kept, not copied (once per state, in the control cycle): the caller
        does not change these arrays afterwards."""
        if self._t_real is not None:
            dt = t - self._t_real
            if 0.0 < dt <= self.max_gap:
                self.period.add(dt)
                if arrival is not None and self._arrival is not None:
                    # per stamp period: the interval over a lost state spans two
                    periods = max(1, round(dt / self.period.value))
                    self.arrival_period.add((arrival - self._arrival) / periods)
        if arrival is not None:
            self._arrival = arrival
        if self._t_real is None or t >= self._t_real:
            self._t_real = t
        self._last = (t, x, xi, ev.u, ev.xi_dot)
        self.count = 0

    def delay(self) -> float | None:
        """Seconds from the last state's (or fill-in's) arrival to the next fill-in; None when
        none is due (no period yet, or ``max_fill`` reached)."""
        T = self.period.value
        if T is None or self._last is None or self.count >= self.max_fill:
            return None
        if self.realtime_only and not self.realtime_link:
            return None
        return (self.wait if self.count == 0 else 1.0) * T

    def step(self, controller):
        """The fill-in: the law on the state predicted one period after the last (real or
        filled) one, under the command held since; its :class:`Evaluation`, or None when none is
        due."""
        if self.delay() is None:
            return None
        T = self.period.value
        t, x, xi, u, xi_dot = self._last
        x_f, _ = self.predictor.predict(t, x, xi, u, T, disturbance=controller.model_correction,
                                        xi_dot=xi_dot)
        ev = controller.update(t + T, x_f)
        self._last = (t + T, x_f, np.array(controller.xi, dtype=float), ev.u, ev.xi_dot)
        self.count += 1
        self.total += 1
        return ev
