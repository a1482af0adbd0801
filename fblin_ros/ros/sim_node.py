"""The base of every sim node: a plant integrated with RK4 in ``realtime`` or ``lockstep`` mode."""
from __future__ import annotations

import time
from collections.abc import Sequence

import numpy as np
from diagnostic_msgs.msg import DiagnosticStatus
from rclpy.node import Node
from rosgraph_msgs.msg import Clock

from fblin_ros.params.common import SIM_NODE_PARAMS
from fblin_ros.params.spec import Param
from fblin_ros.ros import topics
from fblin_ros.ros.conversions import sec_to_stamp
from fblin_ros.ros.diagnostics import ERROR, OK, WARN, DiagnosticsReporter
from fblin_ros.ros.params import Parameters
from fblin_ros.ros.qos import CONTROL_QOS, LATEST_QOS
from fblin_ros.sim import held_input_stepper

#: seconds a lockstep sim waits for a lagging recorder before it runs on without it
RECORDER_SILENCE = 5.0


class SimNode(Node):
    """A plant integrated with RK4 at ``dt``, its state published every ``publish_period``.

    Modes (DESIGN.md):

    * ``realtime`` — a wall-clock timer; the latest command is held (zero-order hold), as hardware.
    * ``lockstep`` — after waiting for ``wait_for_subscribers`` subscribers of the state topic and
      a publisher of the command topic, publish the state, wait for the command that answers it,
      step ``publish_period`` and repeat: deterministic and as fast as the machine allows. A state
      not answered within ``lockstep_timeout`` is published again.

    ``/clock`` carries the sim time in both modes. With ``duration > 0`` the node finishes after
    that much sim time (``self.finished``, which ends ``runner.run``). Subclasses implement
    :meth:`initial_state`, :meth:`state_message`, :meth:`parse_command` and set ``self.plant``.
    A command that cannot be parsed is rejected with a diagnostic and the last valid one is held.
    """

    def __init__(self, name: str, state_type, state_topic: str, command_type, command_topic: str,
                 *, extra_params: Sequence[Param] = (), **node_kwargs) -> None:
        super().__init__(name, **node_kwargs)
        self.params = Parameters(self, [*SIM_NODE_PARAMS, *extra_params])
        p = self.params
        self.dt = p["dt"]
        self.substeps = int(round(p["publish_period"] / self.dt))
        if self.substeps < 1 or abs(self.substeps * self.dt - p["publish_period"]) > 1e-9:
            raise ValueError(f"publish_period {p['publish_period']} must be a multiple of dt "
                             f"{self.dt}")
        self.rng = np.random.default_rng(p["seed"])
        self.state_pub = self.create_publisher(state_type, state_topic, CONTROL_QOS)
        self.clock_pub = self.create_publisher(Clock, topics.CLOCK, CONTROL_QOS)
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

    # -- start (call at the end of the subclass __init__) -------------------------------------
    def start(self) -> None:
        self.x = np.array(self.initial_state(), dtype=float)
        if self.x.shape != (self.plant.n_x,):
            raise ValueError(f"initial state needs {self.plant.n_x} values, got {self.x.size}")
        self.u = self.zero_command()
        self._clip = getattr(self.plant, "clip_input", None)
        self._step = held_input_stepper(self.plant)
        self._waiting = False
        self._t_sent = 0.0
        self._wall0 = time.monotonic()
        self._stamp_offset = time.time() if self.params["stamp_clock"] == "system" else 0.0
        self._started = False
        self._ready_since = None
        if self.params["mode"] == "realtime":
            self._started = True
            self._publish_state()
            self.create_timer(self.params["publish_period"], self._on_realtime_tick)
        else:
            self.create_timer(0.02, self._on_lockstep_tick)

    # -- integration --------------------------------------------------------------------------
    def _advance(self, steps: int) -> None:
        u = self._clip(self.u) if self._clip is not None else self.u
        step = self._step
        for _ in range(steps):
            self.x = step(self.t, self.x, u, self.dt)
            self.k += 1
            self.t = self.k * self.dt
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

    def _done(self) -> bool:
        d = self.params["duration"]
        return d > 0 and self.t >= d - 0.5 * self.dt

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
            self.u = u
        if self.params["mode"] == "lockstep" and self._waiting:
            self._waiting = False
            self._advance(self.substeps)
            if self.finished:
                return
            if self._done():
                self._publish_state()  # the final state, for the record
                self._finish()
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
        target = int((time.monotonic() - self._wall0) / self.dt)
        steps = min(target - self.k, 50 * self.substeps)  # bounded catch-up after a stall
        if steps > 0:
            self._advance(steps)
            self._publish_state()
        if self._done():
            self._finish()

    def _finish(self) -> None:
        """End the run; ``runner.run`` then waits (briefly) for every reliable subscriber to
        acknowledge the last messages before the writers go."""
        self.finished = True

    def _on_recorder_status(self, msg) -> None:
        self._recorder_ready_at = time.monotonic() if msg.level == bytes([OK]) else None
        topic = self.state_pub.topic_name
        for kv in msg.values:
            if kv.key == topic:
                self._recorded_states = int(kv.value)
        if self._paused and self._recorder_keeps_up():
            self._paused = False
            self._send_next_state()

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
            if ready and now - self._ready_since >= self.params["start_delay"]:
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
