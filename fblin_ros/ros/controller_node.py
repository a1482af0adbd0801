"""The base of every controller node: state in, command out first, telemetry after.

NaN, malformed and stale states give a documented safe command and a diagnostic; gains that may
change at run time are re-validated (Hurwitz) and applied in one place. The command is the
controller's held command (its ``hold``, :mod:`fblin_ros.laws.hold`); a state after a gap longer
than ``max_gap`` holds the plain law, with a WARN (``hold_fallback``) and a throttled log.

A real link (:mod:`fblin_ros.laws.delay`): every state's age (node clock now − header stamp) and
the stamp gaps are measured and reported (``/diagnostics``; ``~/state_age``
sensor_msgs/TimeReference, header stamp = the state's, ``time_ref`` = when it was received, at the
telemetry rate); a duplicate stamp is not acted on again (the last command is repeated, so a
lockstep sim that republishes a state is answered), an older one is dropped, both counted; a stamp
``stamp_reset`` or more behind the newest restarts the reference clock and the compensators with
a WARN. ``delay_compensation: predict`` acts on the state predicted forward by its age.

``message_io: cdr`` (the default): a node that implements :meth:`ControllerNode.parse_state_cdr`
takes its state from a raw subscription (the CDR bytes, read with one ``struct`` call), and the
state age and :class:`fblin_ros.ros.telemetry.Telemetry` go out as CDR bytes from templates — the
bytes rclpy would send (tested), without its message conversions. The law's bookkeeping for the
next state (``Controller.finish``) runs after the command is out. The first command after a start
waits (at most ``first_command_wait``) until the node's graph shows the state sender's command
reader.
"""
from __future__ import annotations

import math
import time
from collections.abc import Sequence
from typing import Any

import numpy as np
from rclpy.node import Node

from rclpy.clock import Clock, ClockType
from sensor_msgs.msg import TimeReference
from std_msgs.msg import Header

from fblin_ros.bag.cdr import HEADER
from fblin_ros.bag.encoders import time_reference_template
from fblin_ros.laws.delay import DUPLICATE, NEW, RESET, DelayCompensator, StampMonitor
from fblin_ros.laws.fill_in import FillIn
from fblin_ros.laws.gains import GainError
from fblin_ros.laws.sampled_loop import check_sampled_loop, sampled_loop_of
from fblin_ros.params.common import CONTROLLER_NODE_PARAMS
from fblin_ros.params.spec import Param
from fblin_ros import topics
from fblin_ros.ros.conversions import StateError
from fblin_ros.ros.diagnostics import ERROR, OK, WARN, DiagnosticsReporter
from fblin_ros.ros.graph import reads_in_participant_of
from fblin_ros.ros.params import Parameters
from fblin_ros.ros.qos import CONTROL_QOS, LATEST_QOS

__all__ = ["ControllerNode", "StateError", "WATCHDOG_TICK"]

#: the stale-state watchdog's stated latency [s] (``min(WATCHDOG_TICK, state_timeout/10)``): the
#: safe command follows the last valid state within ``state_timeout`` + this (the deadline timer
#: fires on time; this is the executor's margin, tested), and is repeated no faster
WATCHDOG_TICK = 0.002


def _rearm(timer, period: float, current: float) -> float:
    """``timer`` fires ``period`` [s] from now, then every ``period`` (the period set only when it
    differs from ``current``, the one it has: a reset is one call to rcl); returns ``period``."""
    if period != current:
        timer.timer_period_ns = max(int(period * 1e9), 1)
    timer.reset()
    return period


class ControllerNode(Node):
    """The thin adapter every controller node is: state in, command out, telemetry after.

    Subclasses set ``self.controller`` (a :class:`fblin_ros.laws.controller.Controller`) and
    implement :meth:`parse_state` (message → ``(t, x)``, raising :class:`StateError`),
    :meth:`publish_command` (publish ``u``), :meth:`publish_safe_command` (the documented command
    for a bad or stale state) and :meth:`publish_telemetry` (reference, error, ξ).

    Time is the state message's header stamp; the reference clock starts at the first valid
    state's stamp (``reference_time: relative``, the default) or at stamp 0 (``absolute``).
    A stale state — nothing valid for ``state_timeout`` seconds of wall time after the first one —
    gives the safe command — first within ``state_timeout`` + ``min(WATCHDOG_TICK,
    state_timeout/10)`` of the last valid state (a steady-clock deadline every valid state
    moves on), then again every
    ``safe_period`` (default ``state_timeout/2``) — and an ERROR diagnostic; the next valid state
    resumes the law. While a lockstep sim is on the graph (paused, or gone) no safe command is
    sent: it holds its state until answered and would take one for the answer to its next state
    (one step of the brake); a repeated state is answered with its own command.
    """

    #: the node's :class:`fblin_ros.ros.telemetry.Telemetry` writer (None: the node overrides
    #: :meth:`publish_telemetry`, or publishes none)
    telemetry = None

    def __init__(self, name: str, state_type, state_topic: str, *, hardware_id: str = "",
                 extra_params: Sequence[Param] = (), **node_kwargs) -> None:
        super().__init__(name, **node_kwargs)
        self._controller = None
        self._compensator: DelayCompensator | None = None
        self.params = Parameters(self, [*CONTROLLER_NODE_PARAMS, *extra_params],
                                 self._on_params_change)
        self.diag = DiagnosticsReporter(self, "controller", hardware_id,
                                        self.params["diagnostics_period"])
        self.t0: float | None = None
        self._telemetry_every = self.params["telemetry_every"]
        self._last_valid_wall = None
        self.n_rejected = 0
        self.n_updates = 0
        self.stale = False
        self.stale_after: float | None = None
        self._safe_start: float | None = None
        self._safe_period = 0.0
        self._last_u: np.ndarray | None = None
        #: persistent saturation (``saturation_timeout``): the state time it began, and whether
        #: the safe command has taken over
        self._saturated_since: float | None = None
        self.saturation_safe = False
        self._saturation_timeout = float(self.params.get("saturation_timeout", 0.0))
        self.stamps = StampMonitor(self.params["stamp_reset"])
        #: ``message_io: cdr``: telemetry and state age go out as CDR bytes; the state comes in
        #: as CDR bytes too when the node reads them (:meth:`parse_state_cdr`)
        self.cdr_io = self.params["message_io"] == "cdr"
        self.raw_state = self.cdr_io and (type(self).parse_state_cdr
                                          is not ControllerNode.parse_state_cdr)
        self.state_sub = self.create_subscription(state_type, state_topic, self._on_state,
                                                  LATEST_QOS, raw=self.raw_state)
        #: the sim's end of run (``run_end``): its last state's stamp [s] once it came (None:
        #: running) — the node stops commanding, without a stale-state ERROR
        self.run_ended: float | None = None
        self.create_subscription(Header, topics.RUN_END, self._on_run_end, CONTROL_QOS)
        self.age_pub = self.create_publisher(TimeReference, topics.STATE_AGE, CONTROL_QOS)
        self._age_msg = TimeReference(source="received")
        self._age_cdr = time_reference_template("received")
        #: the watchdog's stated latency [s] (steady clock: a sim's /clock stops when the sim does)
        self.watchdog_tick = min(WATCHDOG_TICK, self.params["state_timeout"] / 10.0)
        #: while stale, the safe command is sent again every this long [s] (``safe_period``;
        #: default state_timeout/2, not every tick: a lockstep sim paused by its recorder would
        #: take a stray one for the answer to its next state)
        self.safe_refresh = max(self.params["safe_period"] or self.params["state_timeout"] / 2.0,
                                self.watchdog_tick)
        # the watchdog is a deadline, not a poll: a steady-clock timer of period state_timeout,
        # reset by every valid state, fires only when none came for state_timeout (then every
        # safe_refresh while stale). A 2 ms poll woke the executor 500 times a second between
        # states; a reset costs one call to rcl per state.
        self._watchdog_period = self.params["state_timeout"]
        self._watchdog = self.create_timer(self._watchdog_period, self._on_watchdog,
                                           clock=Clock(clock_type=ClockType.STEADY_TIME))
        # the first command waits for the state sender's command reader (first_command_wait)
        self._first_command_wait = self.params["first_command_wait"]
        self._peer_heard = self._first_command_wait <= 0.0
        self._peer_wait_start: float | None = None
        self._deferred_u: np.ndarray | None = None
        self._peer_timer = self.create_timer(0.001, self._on_peer_timer,
                                             clock=Clock(clock_type=ClockType.STEADY_TIME))
        self._peer_timer.cancel()
        #: seconds the first command waited for the state sender's command reader (None: none yet)
        self.peer_wait: float | None = None
        #: dead-reckoned commands for lost states (``fill_in`` > 0; :mod:`fblin_ros.laws.fill_in`)
        self._fill: FillIn | None = None
        self._fill_timer = None
        self._fill_period = 0.0
        #: fill_in given in the params file or on the command line (not the default)
        self._fill_in_given = "fill_in" in getattr(self, "_parameter_overrides", {})
        #: a lockstep sim is on the graph (it advertises ``topics.LOCKSTEP``): no fill-ins;
        #: looked up after a state's command at most once a second (:meth:`_check_lockstep`)
        self.lockstep_link = False
        self._lockstep_next = 0.0
        if self.params["fill_in"] > 0:
            self._fill_timer = self.create_timer(1.0, self._on_fill,
                                                 clock=Clock(clock_type=ClockType.STEADY_TIME))
            self._fill_timer.cancel()
        # a state's work its command does not wait for (the hold's model rate, telemetry, the
        # state age, diagnostics) runs from a zero-period timer armed once the command is out:
        # the executor takes whatever was already ready first — in one process, the command's
        # own reader (the sim) — so the round trip does not wait for it (run_after_command)
        self._after: tuple | None = None
        self._after_timer = self.create_timer(0.0, self.run_after_command,
                                              clock=Clock(clock_type=ClockType.STEADY_TIME))
        self._after_timer.cancel()
        #: the start-up timing probe (``timing_probe``): its tick times, then its verdict
        #: ``(late fraction, worst lateness [s], ticks)`` once done
        self.timing: tuple[float, float, int] | None = None
        self._probe_ticks: list[float] = []
        self._probe_timer = None
        T = self.params["control_period"]
        if self.params["timing_probe"] > 0.0 and T > 0.0:
            self._probe_timer = self.create_timer(T, self._on_probe,
                                                  clock=Clock(clock_type=ClockType.STEADY_TIME))

    @property
    def controller(self):
        """The :class:`fblin_ros.laws.controller.Controller` the node runs (set by the subclass;
        with ``delay_compensation: predict`` its model must predict, else ``ValueError``)."""
        return self._controller

    @controller.setter
    def controller(self, value) -> None:
        if value is not None:
            self._check_start_up(value)
        self._controller = value
        self._compensator = None
        if value is not None and self.params["delay_compensation"] == "predict":
            self._compensator = self._make_compensator()
        self._fill = None
        # by default only where the hold already predicts with the controller's model; given
        # explicitly, with any model (none: FillIn's ValueError)
        if (value is not None and self.params["fill_in"] > 0
                and (value.hold_predictor is not None or self._fill_in_given)):
            self._fill = FillIn(value, self.params["fill_in"],
                                realtime_only=not self._fill_in_given)

    # -- to implement -------------------------------------------------------------------------
    def parse_state(self, msg) -> tuple[float, np.ndarray]:
        raise NotImplementedError

    def parse_state_cdr(self, buf: bytes) -> tuple[float, np.ndarray, tuple[int, int]]:
        """:meth:`parse_state` of the state's CDR bytes, plus its stamp ``(sec, nanosec)``; a node
        that implements it gets its state from a raw subscription under ``message_io: cdr``."""
        raise NotImplementedError

    def publish_command(self, u: np.ndarray) -> None:
        raise NotImplementedError

    def publish_safe_command(self) -> None:
        """The controller's ``safe_command(safe_mode)`` for a bad or stale state."""
        self.publish_command(self.controller.safe_command(self.params.get("safe_mode")))

    def seconds_since_state(self) -> float:
        """Wall-clock seconds since the last valid state was acted on (0 before the first)."""
        t = self._last_valid_wall
        return 0.0 if t is None else time.monotonic() - t

    def safe_timing(self) -> tuple[float, float, float]:
        """``(elapsed, start, period)`` [s] of the safe command being sent: the time since the
        last valid state, when the first safe command after it went out, and how long this one
        will stand (the watchdog's tick; a rejected state's: the measured state period)."""
        elapsed = self.seconds_since_state()
        return elapsed, min(self._safe_start, elapsed), self._safe_period

    def _send_safe(self, period: float) -> None:
        if self._safe_start is None:
            self._safe_start = self.seconds_since_state()
        if self._compensator is not None:
            self._compensator.reset()  # it does not know the safe commands: predict no more
        self._safe_period = period
        self.publish_safe_command()

    def publish_telemetry(self, msg, t: float, ev) -> None:
        """Reference, error and compensator topics through :attr:`telemetry`, if set (``msg``:
        the state message, or its CDR bytes under a raw subscription)."""
        if self.telemetry is not None:
            stamp = HEADER.unpack_from(msg, 4) if self.raw_state else msg.header.stamp
            self.telemetry.publish(stamp, ev, self.controller.xi)

    def on_reference_start(self, t: float, x: np.ndarray) -> None:
        """Called when the reference clock (re)starts — the first state, or after a stamp that
        jumped back — with the controller reset at ``(t, x)``; a node may blend its reference
        from the measured state here (the computed-torque node's ``resume_blend``)."""

    #: a node bringing its robot to rest after a (re)start sets this; while it is set each
    #: state's evaluation goes through :meth:`recovery_evaluation`
    recovering = False

    def recovery_evaluation(self, t: float, x: np.ndarray, ev):
        """The evaluation whose command goes out while :attr:`recovering` (the law's ``ev``
        computed at ``(t, x)``); a node that recovers overrides it."""
        return ev

    def gains_from(self, values: dict[str, Any]):
        """The controller's gains from a candidate set of parameter values (``ValueError`` —
        ``GainError`` included — rejects a change); ``None`` when the node has no live gains."""
        return None

    def candidate_closed_loop(self, gains) -> np.ndarray | None:
        """The designed ``A`` a candidate gain set gives (None: not checked); default
        ``gains.closed_loop_matrix()`` where the gains have one."""
        f = getattr(gains, "closed_loop_matrix", None)
        return np.asarray(f(), dtype=float) if callable(f) else None

    def largest_gains(self, values: dict[str, Any], gains, scale: float) -> str:
        """The largest gains that would hold, in the words of the parameters: ``gains`` (the
        ones refused; None: the controller's) ``scale`` times faster (every closed-loop
        eigenvalue × ``scale``)."""
        return f"these gains {scale:.3g}× faster (every closed-loop eigenvalue × {scale:.3g})"

    def check_loop(self, controller, gains, A: np.ndarray | None, values: dict[str, Any],
                   periods, what: str) -> None:
        """Refuse (:class:`GainError`) gains whose sampled loop does not hold at ``periods``
        [s] (:func:`fblin_ros.laws.sampled_loop.check_sampled_loop`): the spectral radius, the
        period, the hold and the largest gains that would hold, in one sentence."""
        periods = [T for T in periods if T]
        if not periods:
            return
        try:
            check = check_sampled_loop(sampled_loop_of(controller, A), periods)
        except ValueError as exc:  # not integrator chains: this law has no such check
            self.get_logger().info(f"{what}: the sampled loop is not checked ({exc})")
            return
        if not check.holds:
            raise GainError(f"{what} refused: the sampled loop cannot hold them, "
                            f"{check.describe()}; the largest that would hold: "
                            f"{self.largest_gains(values, gains, check.scale)}")
        self._loop_check = check

    def _check_measured_period(self) -> None:
        """Once running: the gains against the measured period, again whenever it moves by
        more than 10 % from the one last checked — an ERROR on /diagnostics (and a log) when
        the sampled loop cannot hold them there (the robot runs slower than control_period)."""
        T = self.controller.hold_period
        last = self.__dict__.get("_period_checked")
        if T is None or (last is not None and abs(T - last) <= 0.1 * last):
            return
        self._period_checked = T
        try:
            self.check_loop(self.controller, getattr(self.controller, "gains", None), None,
                            self.params.values, [T], "the running gains")
        except GainError as exc:
            self.get_logger().error(f"at the measured period: {exc}")
            self.diag.report(ERROR, "the sampled loop cannot hold the gains at the measured "
                             "period", {"measured_period": T})
            self._flags = ()  # the next report goes out at once

    def _check_start_up(self, controller) -> None:
        self.check_loop(controller, getattr(controller, "gains", None), None, self.params.values,
                        [self.params["control_period"]], "the gains")

    # -- parameters ---------------------------------------------------------------------------
    def _on_params_change(self, values: dict[str, Any]) -> None:
        """Validate and apply gains that change at run time (a ValueError rejects the change):
        the sampled loop must hold them at ``control_period`` and at the measured period."""
        if self.controller is None:
            return  # still declaring: the builder validates the start-up values
        gains = self.gains_from(values)
        if gains is None:
            return
        periods = [values.get("control_period"), self.controller.hold_period]
        self.check_loop(self.controller, gains, self.candidate_closed_loop(gains), values,
                        periods, "the new gains")
        self.controller.set_gains(gains)
        self._saturated_since = None
        self.saturation_safe = False  # new gains: the law may hold again
        eig = np.linalg.eigvals(self.controller.closed_loop_matrix)
        self.get_logger().info(f"new gains; closed-loop eigenvalues "
                               f"{np.round(np.unique(eig), 4).tolist()}")

    def status_values(self, ev) -> tuple[int, str, dict[str, Any]]:
        """Diagnostic level, message and values for an evaluation; override to add more."""
        flags = ev.status
        bad = [k for k, v in flags.items() if isinstance(v, bool) and v]
        level = WARN if bad else OK
        msg = ("active: " + ", ".join(bad)) if bad else "tracking"
        values = {"updates": self.n_updates, "rejected_states": self.n_rejected,
                  **self.stamps.values(), **{k: v for k, v in flags.items()}}
        if self._fill is not None:
            values["fill_ins"] = self._fill.total
        if self.saturation_safe:
            level = ERROR
            msg = (f"persistent saturation: saturated for more than saturation_timeout = "
                   f"{self._saturation_timeout:g} s, safe command sent")
        return level, msg, values

    # -- the loop -----------------------------------------------------------------------------
    def _reject(self, reason: str, stamp=None) -> None:
        self.n_rejected += 1
        self._send_safe(getattr(self.controller, "hold_period", None) or 0.0)
        self.diag.report(ERROR, f"state rejected: {reason}", {"rejected_states": self.n_rejected},
                         stamp)
        self.get_logger().warning(f"state rejected, safe command sent: {reason}",
                                  throttle_duration_sec=1.0)

    def _on_state(self, msg) -> None:
        recv_ns = time.time_ns()
        if self._probe_timer is not None:  # the loop begins: the probe stops here
            self._finish_probe()
        if self._after is not None:  # the last state's, if the executor has not run it yet
            self.run_after_command()
        stamp = None
        try:
            if self.raw_state:
                t_abs, x, stamp = self.parse_state_cdr(msg)
            else:
                stamp = getattr(getattr(msg, "header", None), "stamp", None)
                t_abs, x = self.parse_state(msg)
            # a NaN or inf anywhere makes the sum non-finite (plain floats: a numpy reduction
            # costs more than the whole sum on a robot's state)
            if not math.isfinite(sum(x.tolist())):
                raise StateError("the state has NaN or inf values")
            if not math.isfinite(t_abs):
                raise StateError("the state stamp is not finite")
        except StateError as exc:
            self._reject(str(exc), stamp)
            return
        if self.run_ended is not None:
            if self.run_ended - self.stamps.reset_jump < t_abs <= self.run_ended + 1e-9:
                return  # the ended run's last states, in flight: not acted on
            self._resume_run()
        kind = self.stamps.classify(t_abs)
        if kind != NEW:
            if kind == DUPLICATE:
                # not acted on again; answered (a lockstep sim republishes an unanswered state)
                if self._last_u is None or (self.stale and not self.lockstep_link):
                    self._send_safe(self.safe_refresh)
                else:
                    self.publish_command(self._last_u)
                return
            if kind != RESET:
                return  # out of order: dropped (counted)
            self._restart(t_abs)
        now = self._now(recv_ns)  # the receive time: the age is the link's, not the law's
        age = now - t_abs
        self.stamps.accept(t_abs, age)
        if self.t0 is None:
            self.t0 = t_abs if self.params["reference_time"] == "relative" else 0.0
            self.start_controller(t_abs - self.t0, x)
            self.on_reference_start(t_abs - self.t0, x)
        t = t_abs - self.t0
        comp = self._compensator
        late = False
        if comp is not None:
            h = comp.horizon(age, self.controller.hold_period)
            late = h is None
            if h:
                try:
                    x = comp.predict(t, x, self.controller.xi, h)
                    t += h  # the law acts on the state now
                except (ValueError, ArithmeticError) as exc:  # acted on as received, flagged
                    late = True
                    self.get_logger().warning(f"delay not compensated: {exc}",
                                              throttle_duration_sec=1.0)
        try:
            ev = self.controller.update(t, x)
        except (ValueError, ArithmeticError, np.linalg.LinAlgError) as exc:
            self._reject(f"the law failed: {exc}", stamp)
            return
        if not math.isfinite(sum(ev.u.tolist())):
            self._reject("the law returned a non-finite command", stamp)
            return
        if self.recovering:
            ev = self.recovery_evaluation(t, x, ev)
        if self._saturation_timeout > 0.0 and not self.recovering and (self.saturation_safe
                                               or self._saturated_too_long(t, ev)):
            self._send_safe(self.controller.hold_period or 0.0)  # the robot brought to rest
            self._last_u = None
            self._after = (msg, t, ev, stamp, now, self._accepted())
            self._after_timer.reset()
            return
        if self._peer_heard or self._peer_hears_commands():
            self.publish_command(ev.u)  # first: telemetry must not delay the loop
            self._deferred_u = None
        else:
            self._defer_command(ev.u)
        self._last_u = ev.u
        if comp is not None:
            comp.record(t, ev.u)  # sent now (controller time)
        if self._fill is not None:
            self._fill.observe(t, x, self.controller.xi, ev, recv_ns * 1e-9)
            self._arm_fill()
        recovered = self._accepted()
        if late:
            ev.status = {**ev.status, "delay_not_compensated": True}
        self._after = (msg, t, ev, stamp, now, recovered)
        self._after_timer.reset()

    def _saturated_too_long(self, t: float, ev) -> bool:
        """Whether the command has saturated at every state for ``saturation_timeout`` [s] of
        state time; then the safe command takes over (an ERROR on /diagnostics, a log) until
        the gains change or the reference clock restarts."""
        if not ev.status.get("saturated"):
            self._saturated_since = None
            return False
        if self._saturated_since is None:
            self._saturated_since = t
        lasted = t - self._saturated_since
        if lasted < self._saturation_timeout:
            return False
        self.saturation_safe = True
        self._flags = ()  # reported at once (run_after_command)
        self.get_logger().error(
            f"the command saturated at the effort limits for {lasted:.3f} s "
            f"(saturation_timeout {self._saturation_timeout:g} s): the safe command is sent "
            "until the gains change or the reference clock restarts")
        return True

    def _accepted(self, wall: float | None = None) -> bool:
        """A valid state was acted on (its command out at ``wall``, ``time.monotonic()``;
        None: now): the stale-state deadline moves on, the update is counted; whether it ended
        a stale spell."""
        self._last_valid_wall = time.monotonic() if wall is None else wall
        self._safe_start = None
        recovered = self.stale
        self.stale = False
        self._arm_watchdog(self.params["state_timeout"])  # the deadline moves on
        self.n_updates += 1
        return recovered

    def run_after_command(self) -> None:
        """The last state's work that its command did not wait for: the controller's
        :meth:`~fblin_ros.laws.controller.Controller.finish`, telemetry and the state age
        (every ``telemetry_every`` states), warnings and diagnostics. The executor runs it
        just after the state's callback, once the events already waiting have run; a state
        that arrives first runs it before its own work, and :meth:`destroy_node` runs what is
        left — every state gets its telemetry, in order. Call it after ``_on_state`` when
        driving the node without an executor (a bag replay)."""
        self._after_timer.cancel()
        after, self._after = self._after, None
        if after is None:
            return
        msg, t, ev, stamp, now, recovered = after
        self.controller.finish()  # the law's bookkeeping for the next state
        every = self._telemetry_every
        if every and self.n_updates % every == 0:
            self.publish_telemetry(msg, t, ev)
            if stamp is not None:
                self._publish_age(stamp, now)
        if ev.status.get("hold_fallback"):
            self.get_logger().warning(
                f"a gap of more than max_gap = {self.controller.max_gap:g} s between states: "
                "the plain law is held (zoh) for this state", throttle_duration_sec=1.0)
        self._check_measured_period()
        self._check_lockstep()
        changed = self._flags_changed(ev)  # a flag raised or cleared is reported at once
        if changed or recovered or self.diag.due():
            level, text, values = self.status_values(ev)
            self.diag.report(level, text, values, stamp)

    def destroy_node(self) -> None:
        """Run the last state's deferred work (its telemetry, :meth:`run_after_command`), then
        destroy the node."""
        if getattr(self, "_after", None) is not None:
            try:
                self.run_after_command()
            except Exception as exc:  # noqa: BLE001 - going down: say so, finish the teardown
                self.get_logger().warning(f"the last state's telemetry was not published: {exc}")
        super().destroy_node()

    def _publish_age(self, stamp, now: float) -> None:
        """``~/state_age``: header stamp = the state's (a Time message or ``(sec, nanosec)``),
        ``time_ref`` = when it was received (``now`` [s], the node clock)."""
        sec, ns = divmod(int(round(now * 1e9)), 1_000_000_000)
        if self.cdr_io:
            if not isinstance(stamp, tuple):
                stamp = (stamp.sec, stamp.nanosec)
            self.age_pub.publish(self._age_cdr.fill(stamp, (sec, ns)))
            return
        m = self._age_msg  # rclpy messages: the state was a message, its stamp a Time
        m.header.stamp = stamp
        m.time_ref.sec, m.time_ref.nanosec = sec, ns
        self.age_pub.publish(m)

    def _now(self, wall_ns: int | None = None) -> float:
        """The node clock now [s] — or at ``wall_ns`` (a ``time.time_ns()`` taken earlier, the
        state's receive time) unless simulated time is on: the system clock read directly
        (rclpy's ``Clock.now()`` builds two objects per call; ROS time without /clock is the
        system time)."""
        clock = self.get_clock()
        if clock.clock_type == ClockType.ROS_TIME and clock.ros_time_is_active:
            return clock.now().nanoseconds * 1e-9
        return (time.time_ns() if wall_ns is None else wall_ns) * 1e-9

    def _make_compensator(self) -> DelayCompensator:
        try:
            model = self.controller.prediction_model()
        except NotImplementedError as exc:
            raise ValueError(f"delay_compensation predict: {exc}") from None
        return DelayCompensator(model, max_age=self.params["max_state_age"],
                                grid=self.params["delay_grid"])

    def start_controller(self, t: float, x: np.ndarray) -> None:
        """The loop's first state (and the first after a stamp reset): the controller starts
        there (``reset``; a law that enters its reference from the state overrides this)."""
        self.controller.reset(t, x)

    def _restart(self, t_abs: float) -> None:
        """A stamp that jumped back by ``stamp_reset`` or more: the sender's clock restarted."""
        newest = self.controller.t_last
        self.get_logger().warning(
            f"the state stamp jumped back to {t_abs:.6f} s (sim reset or bag looped): the "
            "reference clock and the compensators restart")
        self.diag.report(WARN, "stamp jumped back: reference clock restarted",
                         {"stamp": t_abs, "previous_time": newest,
                          "stamp_resets": self.stamps.counts[RESET]})
        self.t0 = None
        self._saturated_since = None
        self.saturation_safe = False
        # a new sender, perhaps: its command reader is waited for
        self._peer_heard = self._first_command_wait <= 0.0
        self._peer_wait_start = None
        if self._compensator is not None:
            self._compensator.reset()
        if self._fill is not None:
            self._fill.reset()

    # -- the first command: the state sender must hear it -------------------------------------
    def _peer_hears_commands(self) -> bool:
        """Whether this node's graph shows a reader of the command topic in a participant that
        publishes the state topic (:mod:`fblin_ros.ros.graph`); true, and not asked again until
        a stamp reset, once it does or after ``first_command_wait``."""
        pub = getattr(self, "cmd_pub", None)
        now = time.monotonic()
        if self._peer_wait_start is None:
            self._peer_wait_start = now
        heard = pub is None or reads_in_participant_of(self, pub.topic_name,
                                                       self.state_sub.topic_name)
        waited = now - self._peer_wait_start
        if heard or waited >= self._first_command_wait:
            self._peer_heard = True
            self.peer_wait = waited
            if not heard:
                self.get_logger().info(
                    f"no reader of {pub.topic_name} in the participant sending "
                    f"{self.state_sub.topic_name} after {self._first_command_wait:g} s (a relay "
                    "between?): "
                    "commanding anyway")
        return self._peer_heard

    def _defer_command(self, u: np.ndarray) -> None:
        """Hold the first command until the state sender can hear it (checked every ms)."""
        self._deferred_u = u
        if self._peer_timer.is_canceled():
            self._peer_timer.reset()

    def _on_peer_timer(self) -> None:
        if self._deferred_u is None:
            self._peer_timer.cancel()
            return
        if self._peer_heard or self._peer_hears_commands():
            self._peer_timer.cancel()
            u, self._deferred_u = self._deferred_u, None
            if not self.stale:
                self.publish_command(u)

    def _flags_changed(self, ev) -> bool:
        flags = tuple(k for k, v in ev.status.items() if isinstance(v, bool) and v)
        changed = flags != getattr(self, "_flags", ())
        self._flags = flags
        return changed

    def _arm_watchdog(self, period: float) -> None:
        """The watchdog fires ``period`` [s] from now, then every ``period``."""
        self._watchdog_period = _rearm(self._watchdog, period, self._watchdog_period)

    def _check_lockstep(self) -> None:
        """Whether a lockstep sim is on the graph (a publisher of ``topics.LOCKSTEP``), looked
        up at most once a second, after a state's command. While one is, no fill-ins and no
        stale-state safe commands: a lockstep sim paused (by its recorder, or a slow machine)
        holds its state until it is answered, has lost nothing, and would take any command for
        the answer to its next state — one step of the brake at the effort limits."""
        now = time.monotonic()
        if now < self._lockstep_next:
            return
        self._lockstep_next = now + 1.0
        seen = self.count_publishers(topics.LOCKSTEP) > 0
        if seen != self.lockstep_link:
            self.lockstep_link = seen
            self.get_logger().info(
                "a lockstep sim is on the graph: no fill-ins, no safe command while its state "
                "is stale (it holds it until answered)" if seen
                else "no lockstep sim on the graph any more")
            if seen and self._fill_timer is not None:
                self._fill_timer.cancel()

    def _arm_fill(self) -> None:
        """The next fill-in ``FillIn.delay()`` [s] from now (none due, or a lockstep sim on the
        graph: the timer stops)."""
        delay = None if self.lockstep_link else self._fill.delay()
        if delay is None:
            self._fill_timer.cancel()
            return
        self._fill_period = _rearm(self._fill_timer, delay, self._fill_period)

    def _on_fill(self) -> None:
        """No state for 1.5 periods (then one more each period): the law on the predicted
        state, sent as the command; telemetry stays the measured states'. None while the
        node brakes a restart to rest or sends the safe command for persistent saturation."""
        self._fill_timer.cancel()
        fill = self._fill
        if (fill is None or self.stale or self.t0 is None or self.lockstep_link
                or self.recovering or self.saturation_safe):
            return  # (recovering / saturated: what goes out is not the law's, nor predicted by it)
        try:
            ev = fill.step(self.controller)
        except (ValueError, ArithmeticError, np.linalg.LinAlgError) as exc:
            self.get_logger().warning(f"fill-in not possible: {exc}", throttle_duration_sec=1.0)
            return
        if ev is None or not math.isfinite(sum(ev.u.tolist())):
            return
        self.publish_command(ev.u)
        self._last_u = ev.u
        if self._compensator is not None:
            self._compensator.record(self.controller.t_last, ev.u)
        self._arm_fill()

    def _on_probe(self) -> None:
        self._probe_ticks.append(time.monotonic())
        T = self.params["control_period"]
        if (len(self._probe_ticks) - 1) * T >= self.params["timing_probe"]:
            self._finish_probe()

    def _finish_probe(self) -> None:
        """The probe's verdict: the fraction of tick intervals longer than 1.5 periods (a
        wake-up late by over half a period: a state answered after the robot's next tick)."""
        timer, self._probe_timer = self._probe_timer, None
        if timer is None:
            return
        timer.cancel()
        T = self.params["control_period"]
        gaps = np.diff(self._probe_ticks)
        if gaps.size < 10:
            self.get_logger().info(f"timing probe: only {gaps.size} ticks at "
                                   f"T = {T * 1e3:g} ms before the first state: no verdict")
            return
        late = float(np.mean(gaps > 1.5 * T))
        worst = float(gaps.max() - T)
        self.timing = (late, worst, int(gaps.size))
        text = (f"timing probe: {100 * late:.2f} % of {gaps.size} ticks at T = {T * 1e3:g} ms "
                f"late by more than T/2 (worst {worst * 1e3:.2f} ms late)")
        if late > 0.005:
            self.get_logger().warning(
                f"{text}: this machine cannot hold the loop at this priority (goal ≤ 0.5 %); "
                "set realtime_priority, or run fewer processes")
            self.diag.report(WARN, "timing probe: the machine cannot hold the loop",
                             {"late_fraction": late, "worst_late": worst})
        else:
            self.get_logger().info(f"{text}: the machine holds the loop")

    def _on_run_end(self, msg: Header) -> None:
        """The sim ended its run: no more commands, no stale-state ERROR (an OK diagnostic
        says so); a state of a new run (a stamp that jumped back, or one after the end)
        resumes the loop."""
        end = msg.header.stamp if hasattr(msg, "header") else msg.stamp
        self.run_ended = end.sec + end.nanosec * 1e-9
        self._watchdog.cancel()
        self._peer_timer.cancel()
        self._deferred_u = None
        if self._fill_timer is not None:
            self._fill_timer.cancel()
        if self._after is not None:
            self.run_after_command()
        self.get_logger().info(f"the sim ended its run ({msg.frame_id or 'no reason given'}) "
                               f"at t = {self.run_ended:.3f} s: commands stop")
        self.diag.report(OK, f"run ended: the sim finished ({msg.frame_id})",
                         {"updates": self.n_updates, "run_end": self.run_ended})

    def _resume_run(self) -> None:
        self.get_logger().info("a state after the end of the run: the loop resumes")
        self.run_ended = None
        self.stale = False
        self._arm_watchdog(self.params["state_timeout"])

    def _on_watchdog(self) -> None:
        if self.run_ended is not None:
            self._watchdog.cancel()
            return
        if self._last_valid_wall is None:
            self.diag.report(WARN, "waiting for the first state", {"updates": 0})
            return
        now = time.monotonic()
        silent = now - self._last_valid_wall
        timeout = self.params["state_timeout"]
        if silent <= timeout:  # early (the clocks' rounding): fire again at the deadline
            if not self.stale:
                self._arm_watchdog(max(timeout - silent, 1e-4))
            return
        if not self.stale:
            #: seconds from the last valid state to the first stale safe command
            self.stale_after = silent
            self.stale = True
            self.get_logger().error(
                f"stale state: nothing valid for {silent:.3f} s; " + (
                    "a lockstep sim is on the graph: no safe command (it holds its state until "
                    "answered, and would take one for the answer to its next state)"
                    if self.lockstep_link else
                    "safe command sent until the next valid state"))
            self._arm_watchdog(self.safe_refresh)  # then again every safe_refresh
        elif self._watchdog_period != self.safe_refresh:
            self._arm_watchdog(self.safe_refresh)
        if not self.lockstep_link:
            self._send_safe(self.safe_refresh)
        self.diag.report(ERROR, "stale state: no safe command to a lockstep sim"
                         if self.lockstep_link else "stale state: safe command sent",
                         {"seconds_since_state": silent, "stale_after": self.stale_after,
                          **self.stamps.values()})
