"""The base of every sim node: a plant integrated with RK4 in ``realtime`` or ``lockstep`` mode."""
from __future__ import annotations

import math
import os
import time
from collections.abc import Sequence

import numpy as np
from diagnostic_msgs.msg import DiagnosticStatus
from rclpy.node import Node
from rosgraph_msgs.msg import Clock
from std_msgs.msg import Empty, Header

from fblin_ros.params.common import SIM_NODE_PARAMS
from fblin_ros.params.spec import Param
from fblin_ros.params.validate import sim_substeps
from fblin_ros import topics
from fblin_ros.ros.conversions import sec_to_stamp
from fblin_ros.ros.diagnostics import ERROR, OK, WARN, DiagnosticsReporter
from fblin_ros.ros.graph import reads_in_participant_of
from fblin_ros.ros.params import Parameters
from fblin_ros.ros.qos import CONTROL_QOS, LATEST_QOS
from fblin_ros.integrate import held_input_stepper

#: seconds a lockstep sim waits for a lagging recorder before it runs on without it
RECORDER_SILENCE = 5.0
#: seconds a recorder's last "all matched" status stays valid for a realtime start
RECORDER_FRESH = 1.0
#: log line of the first controlled step, followed by ``wall=<time.time()>`` (fblin run)
FIRST_STEP_MARK = "first controlled step"
#: log line of a sim that has run its duration (fblin run stops the other nodes on it)
FINISHED_MARK = topics.RUN_END_STATUS


#: states a realtime sim publishes per tick when a stall left it more than one period behind: it
#: steps to the present and publishes the newest state only (the skipped periods count as steps
#: without a fresh command in LinkStats). Measured, bare echo at 1 kHz, interleaved, load 4-7 on
#: 2 cores: publishing every caught-up state (up to 50 a tick) 5-51 % fresh commands, the last 3
#: 15-23 %, the newest only 74-77 % — a burst makes the sim fall further behind (its worst tick
#: gap 92-257 ms against 10-52 ms).
CATCH_UP_BURST = 1
#: log line of a realtime sim's link statistics at exit (:meth:`LinkStats.summary`)
LINK_MARK = "link statistics:"
#: a line a supervisor reads (``fblin run``'s progress bar): the controlled run's sim time [s],
#: printed every :data:`PROGRESS_PERIOD` of sim time when the environment sets ``PROGRESS_ENV``
PROGRESS_MARK, PROGRESS_ENV, PROGRESS_PERIOD = "[progress] sim time", "FBLIN_PROGRESS", 0.25


#: the fresh-command fraction a realtime loop is held to, per second in LinkStats
FRESH_TARGET = 0.995


def _nan(v: float | None) -> float:
    return math.nan if v is None else v


class LinkStats:
    """The realtime link seen from the sim, in constant memory (a soak runs for hours).

    A controlled step (one ``publish_period`` of sim time) is *fresh* when a valid command arrives after its state was published and
    before the next state is; its round trip is that delay (a command without a stamp cannot be
    matched to the state it answers, so a command later than one period counts for the next
    step). Round trips go to a histogram of 10 µs bins up to 1 s. Also kept: the longest
    interval between two commands and between two timer ticks (the sim's own stalls), and per
    second of control (``window_steps`` steps) the fraction of fresh steps: the first second's
    (start-up), the worst second's and which it was, and how many seconds fell below
    :data:`FRESH_TARGET` — so a soak tells a start-up transient, a stall and a steady shortfall
    apart.
    """

    BIN = 1e-5  # [s]
    NBINS = 100_000

    def __init__(self, window_steps: int = 1000) -> None:
        self.hist = np.zeros(self.NBINS, dtype=np.int64)
        self.window_steps = max(1, int(window_steps))
        self.first_window: float | None = None
        self.worst_window = math.nan
        self.worst_window_index = -1
        self.windows = 0
        self.windows_below = 0
        self._window_start = (0, 0)  # (steps, fresh) at the current window's start
        self.steps = 0
        self.fresh = 0
        self.unpublished = 0
        self.worst_command_gap = 0.0
        self.worst_tick_gap = 0.0
        self._t_pub: float | None = None
        self._answered = True
        self._t_cmd: float | None = None
        self._t_tick: float | None = None

    def published(self, now: float) -> None:
        if self.steps - self._window_start[0] >= self.window_steps:
            self._close_window()
        self.steps += 1
        self._t_pub = now
        self._answered = False

    def skipped(self, periods: int) -> None:
        """Periods stepped in a catch-up without publishing their state: steps never fresh."""
        if self.steps - self._window_start[0] >= self.window_steps:
            self._close_window()
        self.steps += periods
        self.unpublished += periods

    def _close_window(self) -> None:
        """The second of steps that ended with the last one (closed when the next step comes,
        so the last one's answer is in it; a catch-up's skipped steps make a second longer)."""
        s0, f0 = self._window_start
        n = self.steps - s0
        frac = (self.fresh - f0) / n
        if self.first_window is None:
            self.first_window = frac
        if not frac >= self.worst_window:  # NaN at first
            self.worst_window, self.worst_window_index = frac, self.windows
        self.windows_below += frac < FRESH_TARGET
        self.windows += 1
        self._window_start = (self.steps, self.fresh)

    def command(self, now: float) -> None:
        if self._t_cmd is not None:
            self.worst_command_gap = max(self.worst_command_gap, now - self._t_cmd)
        self._t_cmd = now
        if not self._answered:
            self._answered = True
            self.fresh += 1
            self.hist[min(int((now - self._t_pub) / self.BIN), self.NBINS - 1)] += 1

    def tick(self, now: float) -> None:
        if self._t_tick is not None:
            self.worst_tick_gap = max(self.worst_tick_gap, now - self._t_tick)
        self._t_tick = now

    def percentile(self, q: float) -> float:
        """The ``q``-th percentile [s] of the round trips (upper bin edge); NaN if none."""
        n = int(self.hist.sum())
        if n == 0:
            return float("nan")
        k = int(np.searchsorted(np.cumsum(self.hist), q / 100.0 * n))
        return (min(k, self.NBINS - 1) + 1) * self.BIN

    def summary(self) -> str:
        frac = self.fresh / self.steps if self.steps else float("nan")
        p = [self.percentile(q) * 1e3 for q in (50, 99, 99.9)]
        return (f"{LINK_MARK} steps={self.steps} fresh={self.fresh} fresh_fraction={frac:.5f} "
                f"unpublished={self.unpublished} "
                f"rtt_p50_ms={p[0]:.3f} rtt_p99_ms={p[1]:.3f} rtt_p999_ms={p[2]:.3f} "
                f"worst_command_gap_ms={self.worst_command_gap * 1e3:.1f} "
                f"worst_tick_gap_ms={self.worst_tick_gap * 1e3:.1f} "
                f"seconds={self.windows} "
                f"first_second_fraction={_nan(self.first_window):.5f} "
                f"worst_second_fraction={_nan(self.worst_window):.5f} "
                f"worst_second={self.worst_window_index} "
                f"seconds_below_target={self.windows_below}")


class SimNode(Node):
    """A plant integrated with RK4 at ``dt``, its state published every ``publish_period``.

    Modes (docs/architecture.md):

    * ``realtime`` — a wall-clock timer; the latest command is held (zero-order hold), as hardware.
      With ``wait_for_command`` (default) the plant holds its initial state — published every
      ``publish_period`` with the running sim time, as a driver that has not enabled torque —
      until the first valid command and (``wait_for_recorder``) the recorder's "all matched";
      after a stall it steps to the present and publishes the newest state
      (:data:`CATCH_UP_BURST`). With ``command_timeout`` > 0, that
      long without a valid command applies :meth:`safe_action` (ERROR on ``/diagnostics``)
      until commands return (OK, "commands resumed").
    * ``lockstep`` — after waiting for ``wait_for_subscribers`` subscribers of the state topic and
      a publisher of the command topic, publish the state, wait for the command that answers it,
      step ``publish_period`` and repeat: deterministic and as fast as the machine allows. A state
      not answered within ``lockstep_timeout`` is published again. The run ends once the
      final state has been answered, so the bag holds as many commands as states.

    ``/clock`` carries the sim time in both modes. With ``duration > 0`` the node finishes after
    that much sim time (``self.finished``, which ends ``runner.run``). Subclasses implement
    :meth:`initial_state`, :meth:`state_message`, :meth:`parse_command` and set ``self.plant``;
    :meth:`safe_action` (default: :meth:`zero_command`) may be overridden.
    The first controlled step is logged with :data:`FIRST_STEP_MARK` and the wall time, and the
    end of a run with :data:`FINISHED_MARK` (``fblin run`` reads both).
    A command that cannot be parsed is rejected with a diagnostic and the last valid one is held.
    """

    #: seconds ``runner.run`` waits at exit for the subscribers (a recorder stalled by a loaded
    #: machine) to acknowledge the last states; a writer destroyed earlier loses them
    flush_timeout = 5.0

    def __init__(self, name: str, state_type, state_topic: str, command_type, command_topic: str,
                 *, extra_params: Sequence[Param] = (), **node_kwargs) -> None:
        super().__init__(name, **node_kwargs)
        self.params = Parameters(self, [*SIM_NODE_PARAMS, *extra_params])
        p = self.params
        self.dt = p["dt"]
        self.substeps = sim_substeps(p.values)
        self.rng = np.random.default_rng(p["seed"])
        self.state_pub = self.create_publisher(state_type, state_topic, CONTROL_QOS)
        self.clock_pub = self.create_publisher(Clock, topics.CLOCK, CONTROL_QOS)
        #: the end of the run (``duration``), for the controllers: they stop commanding
        self.run_end_pub = self.create_publisher(Header, topics.RUN_END, CONTROL_QOS)
        self.cmd_sub = self.create_subscription(command_type, command_topic, self._on_command,
                                                LATEST_QOS)
        self.diag = DiagnosticsReporter(self, "sim")
        self._recorder_ready_at: float | None = None
        self._recorded_states = 0
        self._paused = False
        self._paused_at = 0.0
        self._follow_recorder = bool(self.params["wait_for_recorder"])
        if self.params["wait_for_recorder"]:
            self.create_subscription(DiagnosticStatus, self.params["wait_for_recorder"],
                                     self._on_recorder_status, 10)
        self.finished = False
        self.failed = False  # finished without running: the process exits with status 1
        self.t = 0.0
        self.k = 0  # integrator steps taken
        self.n_bad_commands = 0
        self.n_steps_published = 0
        self._progress_every = (max(1, int(round(PROGRESS_PERIOD / p["publish_period"])))
                                if os.environ.get(PROGRESS_ENV) else 0)
        self.n_safe_actions = 0  # watchdog activations (command_timeout)
        self.safe_active = False
        self.t_control_start: float | None = None  # sim time of the first controlled step
        # realtime, controlled steps only; per second of publish periods
        self.link = LinkStats(round(1.0 / self.params["publish_period"]))

    # -- to implement -------------------------------------------------------------------------
    def initial_state(self) -> np.ndarray:
        raise NotImplementedError

    def state_message(self, t: float, x: np.ndarray):
        raise NotImplementedError

    def parse_command(self, msg) -> np.ndarray:
        """Message → ``u``; raise ``ValueError`` with the reason for a malformed command."""
        raise NotImplementedError

    def zero_command(self) -> np.ndarray:
        return np.zeros(self.plant.n_u)

    def safe_action(self, x: np.ndarray):
        """The input applied after ``command_timeout`` without a valid command, from state ``x``
        at that moment: a constant ``u`` (array) or a law ``u(x)`` evaluated at every RK4 step
        (:mod:`fblin_ros.plants.safe_action`). Default: :meth:`zero_command`."""
        return self.zero_command()

    def safe_action_name(self) -> str:
        return str(self.params.get("safe_action", "zero"))

    # -- start (call at the end of the subclass __init__) -------------------------------------
    def start(self) -> None:
        self.x = np.array(self.initial_state(), dtype=float)
        if self.x.shape != (self.plant.n_x,):
            raise ValueError(f"initial state needs {self.plant.n_x} values, got {self.x.size}")
        self.u = self.zero_command()
        self._clip = getattr(self.plant, "clip_input", None)
        self._step = held_input_stepper(self.plant)
        self._safe_law = None  # u(x) of a state-feedback safe action while it is active
        self._waiting = False
        self._final_sent = False
        self._t_sent = 0.0
        self._wall0 = time.monotonic()
        self._wall_created = self._wall0
        self._stamp_offset = time.time() if self.params["stamp_clock"] == "system" else 0.0
        self._started = False
        self._ready_since = None
        self._have_command = False
        self._last_command_wall = None
        self._realtime = self.params["mode"] == "realtime"
        if self._realtime:
            self._started = True
            self._controlled = not self.params["wait_for_command"]
            if self._controlled:
                self._mark_first_step()
            self._publish_state()
            self.create_timer(self.params["publish_period"], self._on_realtime_tick)
        else:
            self._controlled = False
            # advertised, never published: the controllers send no fill-ins to a lockstep sim
            self.lockstep_pub = self.create_publisher(Empty, topics.LOCKSTEP, 1)
            self.create_timer(0.02, self._on_lockstep_tick)

    # -- integration --------------------------------------------------------------------------
    def _advance(self, steps: int) -> None:
        if self._safe_law is not None:
            self._advance_safe(steps)
            return
        u = self._clip(self.u) if self._clip is not None else self.u
        step = self._step
        for _ in range(steps):
            self.x = step(self.t, self.x, u, self.dt)
            self.k += 1
            self.t = self.k * self.dt
        self._check_finite()

    def _advance_safe(self, steps: int) -> None:
        """RK4 steps under the safe action's ``u(x)``, held over each step."""
        law, step = self._safe_law, self._step
        for _ in range(steps):
            u = law(self.x)
            self.u = self._clip(u) if self._clip is not None else u
            self.x = step(self.t, self.x, self.u, self.dt)
            self.k += 1
            self.t = self.k * self.dt
        self._check_finite()

    def _check_finite(self) -> None:
        if not np.all(np.isfinite(self.x)):
            self.diag.report(ERROR, "the simulated state became non-finite; stopping")
            self.get_logger().error("the simulated state became non-finite; stopping")
            self.finished = True

    def _publish_state(self) -> None:
        x = self.x
        if self.params["noise_std"] > 0:
            x = x + self.rng.normal(0.0, self.params["noise_std"], x.shape)
        ts = self.t + self._stamp_offset  # stamp_clock
        msg = self.state_message(ts, x)
        self.state_pub.publish(msg)
        self.clock_pub.publish(Clock(clock=sec_to_stamp(ts)))
        self.n_steps_published += 1
        if self._controlled and self._realtime:
            self.link.published(time.monotonic())
        if self._progress_every and self.n_steps_published % self._progress_every == 0:
            print(f"{PROGRESS_MARK} {self.t - (self.t_control_start or 0.0):.3f}", flush=True)

    def _done(self) -> bool:
        d = self.params["duration"]  # of the controlled run (a realtime hold comes first)
        return d > 0 and self.t - (self.t_control_start or 0.0) >= d - 0.5 * self.dt

    # -- commands -----------------------------------------------------------------------------
    def _on_command(self, msg) -> None:
        try:
            u = np.asarray(self.parse_command(msg), dtype=float)
            if u.shape != (self.plant.n_u,):
                raise ValueError(f"expected {self.plant.n_u} values, got {u.size}")
            if not np.all(np.isfinite(u)):
                raise ValueError("the command has NaN or inf values")
        except ValueError as exc:
            self.n_bad_commands += 1
            self.diag.report(ERROR, f"command rejected, holding the last valid one: {exc}",
                             {"rejected_commands": self.n_bad_commands})
            self.get_logger().warning(f"command rejected: {exc}", throttle_duration_sec=1.0)
            u = None
        if u is not None:
            self._last_command_wall = time.monotonic()
            if self._controlled and self._realtime:
                self.link.command(self._last_command_wall)
            self._have_command = True
            if self.safe_active:
                self._end_safe_action()
            self.u = u
        if self.params["mode"] == "lockstep" and self._waiting:
            self._waiting = False
            if self._final_sent:  # the final state is answered: the bag holds every step
                self._finish()
                return
            if not self._controlled:
                self._controlled = True
                self._mark_first_step()
            self._advance(self.substeps)
            if self.finished:
                return
            if self._done():
                self._final_sent = True  # the final state, for the record; its answer ends
                self._send_next_state()
                return
            if self._follow_recorder and not self._recorder_keeps_up():
                self._paused = True  # resumed by the recorder's next status
                self._paused_at = time.monotonic()
                return
            self._send_next_state()

    def _send_next_state(self) -> None:
        self._publish_state()
        self._waiting = True
        self._t_sent = time.monotonic()

    # -- timers -------------------------------------------------------------------------------
    def _on_realtime_tick(self) -> None:
        now = time.monotonic()
        self.link.tick(now)
        n = self.substeps
        target = int((now - self._wall0) / self.dt)
        # every publish_period of a catch-up after a stall is stepped and published (bounded)
        periods = min((target - self.k) // n, 50)
        if periods <= 0:
            return
        if not self._controlled:
            if self._may_take_control(now):
                self._controlled = True
                self._mark_first_step()
            else:  # held: the clock runs, the plant does not move
                self.k += n * periods
                self.t = self.k * self.dt
                self._publish_state()
                return
        timeout = self.params["command_timeout"]
        if (timeout > 0 and not self.safe_active and self._last_command_wall is not None
                and now - self._last_command_wall > timeout):
            self._begin_safe_action(now - self._last_command_wall)
        skipped = max(0, periods - CATCH_UP_BURST)
        if skipped:  # a long stall: to the present at once; those states are not published
            self._advance(n * skipped)
            self.link.skipped(skipped)
            if self.finished:
                return
        for _ in range(periods - skipped):
            self._advance(n)
            if self.finished:
                return
            self._publish_state()
        if self.safe_active and self.diag.due():
            self._report_safe_action(now)
        if self._done():
            self._finish()

    def _may_take_control(self, now: float) -> bool:
        """Realtime start: a valid command, and the recorder's "all matched" if one is awaited."""
        if not self._have_command:
            return False
        if not self.params["wait_for_recorder"] or not self._follow_recorder:
            return True
        if self._recorder_ready_at is not None and now - self._recorder_ready_at < RECORDER_FRESH:
            return True
        if now - self._wall_created > self.params["start_timeout"] > 0:
            self.get_logger().warning("realtime: no recorder status after start_timeout; "
                                      "starting without it")
            self._follow_recorder = False
            return True
        return False

    def _mark_first_step(self) -> None:
        self.t_control_start = self.t
        self._last_command_wall = time.monotonic()
        self.get_logger().info(
            f"{FIRST_STEP_MARK} at sim time {self.t:.3f} s, "
            f"{time.monotonic() - self._wall_created:.3f} s after the node started, "
            f"wall={time.time():.6f}")

    # -- the sim-side watchdog (realtime) --------------------------------------------------------
    def _begin_safe_action(self, silent: float) -> None:
        action = self.safe_action(self.x)
        if callable(action):
            self._safe_law = action
        else:
            self.u = np.array(action, dtype=float)
        self.safe_active = True
        self.n_safe_actions += 1
        self._safe_since = time.monotonic() - silent
        self.get_logger().warning(f"no valid command for {silent:.3f} s (command_timeout "
                                  f"{self.params['command_timeout']:g} s): safe action "
                                  f"'{self.safe_action_name()}' at sim time {self.t:.3f} s")
        self._report_safe_action(time.monotonic())

    def _report_safe_action(self, now: float) -> None:
        self.diag.report(ERROR, f"command timeout: safe action {self.safe_action_name()}",
                         {"seconds_without_command": now - self._last_command_wall,
                          "safe_actions": self.n_safe_actions, "sim_time": self.t})

    def _end_safe_action(self) -> None:
        self._safe_law = None
        self.safe_active = False
        gap = time.monotonic() - self._safe_since
        self.get_logger().info(f"commands resumed after {gap:.3f} s without one, at sim time "
                               f"{self.t:.3f} s")
        self.diag.report(OK, "commands resumed", {"last_gap": gap,
                                                  "safe_actions": self.n_safe_actions,
                                                  "sim_time": self.t})

    def close(self) -> None:
        """At exit (``runner.run``): a realtime sim logs its :class:`LinkStats`."""
        if self._realtime and self._controlled:
            self.get_logger().info(f"{self.link.summary()} published={self.n_steps_published}")

    def _finish(self) -> None:
        """End the run; ``runner.run`` then waits (briefly) for every reliable subscriber to
        acknowledge the last messages before the writers go."""
        self.get_logger().info(f"{FINISHED_MARK} at sim time {self.t:.3f} s")
        # the controllers stop commanding on it (no stale-state ERROR after a normal end), and
        # a bag's analysis tells this end from a lost link by the sim's OK status
        self.run_end_pub.publish(Header(stamp=sec_to_stamp(self.t + self._stamp_offset),
                                        frame_id="duration"))
        self.diag.report(OK, f"{topics.RUN_END_STATUS}: duration reached", {"sim_time": self.t})
        self.finished = True

    def _on_recorder_status(self, msg) -> None:
        ok = msg.level == bytes([OK])
        running = self._controlled if self._realtime else self._started
        if ok and not running:
            ok = self._recorder_hears_states()  # before the start only: graph queries cost
        self._recorder_ready_at = time.monotonic() if ok else None
        topic = self.state_pub.topic_name
        for kv in msg.values:
            if kv.key == topic:
                self._recorded_states = int(kv.value)
        if self._paused and self._recorder_keeps_up():
            self._paused = False
            self._send_next_state()

    def _recorder_hears_states(self) -> bool:
        """Whether this node's graph shows a state reader in the recorder's participant (the one
        that publishes its status, :mod:`fblin_ros.ros.graph`) and its state writer has matched
        every state reader the graph shows. The recorder's "every publisher matched" is its
        readers' side: DDS matches the writer's side in this participant on its own, and
        states sent before it would reach the recorder only from the writer's transient-local
        history."""
        topic = self.state_pub.topic_name
        if not reads_in_participant_of(self, topic, self.params["wait_for_recorder"]):
            return False
        return self.state_pub.get_subscription_count() >= self.count_subscribers(topic)

    def _recorder_keeps_up(self) -> bool:
        lag = self.n_steps_published - self._recorded_states
        return lag <= self.params["recorder_max_lag"]

    def _on_lockstep_tick(self) -> None:
        now = time.monotonic()
        if self._paused and now - self._paused_at > RECORDER_SILENCE:
            # the recorder stopped reporting (killed, or hopelessly behind): run on without it
            self.get_logger().warning(f"the recorder has not caught up for {RECORDER_SILENCE:.0f}"
                                      " s; continuing without waiting for it")
            self.diag.report(WARN, "recorder lost: no longer paced by it")
            self._follow_recorder = False
            self._paused = False
            self._send_next_state()
            return
        if not self._started:
            subs = self.state_pub.get_subscription_count()
            pubs = self.cmd_sub.get_publisher_count() if hasattr(
                self.cmd_sub, "get_publisher_count") else self.count_publishers(
                self.cmd_sub.topic_name)
            peers = subs >= self.params["wait_for_subscribers"] and pubs >= 1
            if not peers:
                self._ready_since = None
            elif self._ready_since is None:
                self._ready_since = now
            # with a recorder: its "all matched" must be newer than our peers' appearance
            recorder_ok = not self.params["wait_for_recorder"] or (
                peers and self._recorder_ready_at is not None
                and self._recorder_ready_at > self._ready_since)
            ready = peers and recorder_ok
            delay = self.params["recorder_start_delay" if self.params["wait_for_recorder"]
                                else "start_delay"]
            if ready and now - self._ready_since >= delay:
                self._started = True
                self.get_logger().info(f"lockstep start: {subs} subscriber(s), {pubs} "
                                       "command publisher(s)")
                self._publish_state()
                self._waiting = True
                self._t_sent = now
            elif self.params["start_timeout"] > 0 and now - self._wall0 > self.params[
                    "start_timeout"]:
                self.get_logger().error(
                    f"lockstep: gave up after start_timeout: {subs} of "
                    f"{self.params['wait_for_subscribers']} state subscriber(s), {pubs} command "
                    "publisher(s)" + (", recorder not ready" if self.params["wait_for_recorder"]
                                      and peers else ""))
                self.failed = True
                self.finished = True
            return
        if self._waiting and now - self._t_sent > self.params["lockstep_timeout"]:
            self.get_logger().warning("lockstep: state not answered, publishing it again",
                                      throttle_duration_sec=5.0)
            self._publish_state()
            self._t_sent = now
