"""What every fblin_ros node shares: parameters, stamps, diagnostics, and the two node bases.

* :class:`Param` / :func:`declare_parameters` — parameters that declare themselves with a
  description, accept a YAML ``10`` where a float is expected, are validated at start-up (a bad
  value raises ``ValueError`` naming the parameter, which ``runner.run`` turns into a clean exit)
  and on every change (an on-set callback rejecting with the reason).
* :class:`DiagnosticsReporter` — ``/diagnostics`` at a bounded rate, immediately on a change of
  level or message.
* :class:`ControllerNode` — state message → ``controller.update`` → command published first, then
  telemetry; NaN, malformed and stale states give a documented safe command and a diagnostic.
* :class:`SimNode` — a plant integrated with RK4 in ``realtime`` or ``lockstep`` mode, ``/clock``.
"""
from __future__ import annotations

import math
import time
from collections.abc import Callable, Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np
from builtin_interfaces.msg import Time as TimeMsg
from diagnostic_msgs.msg import DiagnosticArray, DiagnosticStatus, KeyValue
from rcl_interfaces.msg import ParameterDescriptor, SetParametersResult
from rclpy.node import Node
from rclpy.qos import QoSProfile, ReliabilityPolicy, HistoryPolicy, DurabilityPolicy
from rosgraph_msgs.msg import Clock

#: QoS of every publisher: reliable, with a deep writer history so that a reader that stalls for
#: a moment (the recorder writing a chunk on a loaded machine) still receives every sample.
CONTROL_QOS = QoSProfile(depth=1000, reliability=ReliabilityPolicy.RELIABLE,
                         history=HistoryPolicy.KEEP_LAST, durability=DurabilityPolicy.VOLATILE)
#: QoS of the loop's own subscriptions (state in the controller, command in the sim): reliable,
#: newest only — a controller that falls behind acts on the latest state, never on a backlog.
LATEST_QOS = QoSProfile(depth=1, reliability=ReliabilityPolicy.RELIABLE,
                        history=HistoryPolicy.KEEP_LAST, durability=DurabilityPolicy.VOLATILE)

#: seconds a lockstep sim waits for a lagging recorder before it runs on without it
RECORDER_SILENCE = 5.0

#: diagnostic_msgs/DiagnosticStatus levels as ints (the message stores them as one byte)
OK, WARN, ERROR, STALE = 0, 1, 2, 3


# -- time stamps ------------------------------------------------------------------------------
def stamp_to_sec(stamp) -> float:
    """``builtin_interfaces/Time`` → seconds (float)."""
    return stamp.sec + stamp.nanosec * 1e-9


def sec_to_stamp(t: float) -> TimeMsg:
    """Seconds → ``builtin_interfaces/Time`` (rounded to the nanosecond)."""
    ns = int(round(t * 1e9))
    return TimeMsg(sec=ns // 1_000_000_000, nanosec=ns % 1_000_000_000)


# -- files ------------------------------------------------------------------------------------
def package_config_dir() -> Path:
    """``share/fblin_ros/config`` of the installed package, else the source tree's ``config/``."""
    try:
        from ament_index_python.packages import get_package_share_directory

        share = Path(get_package_share_directory("fblin_ros")) / "config"
        if share.is_dir():
            return share
    except Exception:  # not in an ament index (plain venv, editable install)
        pass
    return Path(__file__).resolve().parents[2] / "config"


def resolve_path(path: str, *, what: str = "file") -> Path:
    """An absolute path, a path relative to the working directory, or one relative to the
    package's ``config/`` directory (``robots/two_link.urdf``). Missing → ``FileNotFoundError``."""
    p = Path(path).expanduser()
    candidates = [p] if p.is_absolute() else [Path.cwd() / p, package_config_dir() / p]
    for c in candidates:
        if c.is_file():
            return c.resolve()
    raise FileNotFoundError(f"{what} not found: {path} (looked in "
                            f"{', '.join(str(c.parent) for c in candidates)})")


# -- parameters -------------------------------------------------------------------------------
_KINDS = ("double", "int", "bool", "string", "double_array", "int_array", "string_array")


@dataclass(frozen=True)
class Param:
    """A node parameter.

    ``kind`` is one of ``double, int, bool, string, double_array, int_array, string_array``;
    ``default=None`` makes it optional-unset (``None`` until given). ``check(value)`` raises
    ``ValueError`` with the reason for a bad value. ``dynamic`` parameters may change at run time.
    ``minimum``/``maximum`` bound a number (or each element of an array).
    """

    name: str
    default: Any
    description: str
    kind: str = "double"
    check: Callable[[Any], None] | None = None
    dynamic: bool = False
    minimum: float | None = None
    maximum: float | None = None

    def coerce(self, value: Any) -> Any:
        """The value as ``kind`` (int → float for doubles), or ``ValueError`` saying why not."""
        if value is None:
            return None
        k = self.kind
        try:
            if k == "double":
                if isinstance(value, bool) or not isinstance(value, (int, float)):
                    raise TypeError
                out: Any = float(value)
            elif k == "int":
                if isinstance(value, bool) or not isinstance(value, int):
                    raise TypeError
                out = int(value)
            elif k == "bool":
                if not isinstance(value, bool):
                    raise TypeError
                out = value
            elif k == "string":
                if not isinstance(value, str):
                    raise TypeError
                out = value
            elif k in ("double_array", "int_array"):
                seq = list(value) if not isinstance(value, (str, bytes)) else None
                if seq is None or any(isinstance(v, bool) or not isinstance(v, (int, float))
                                      for v in seq):
                    raise TypeError
                if k == "int_array" and any(not isinstance(v, int) for v in seq):
                    raise TypeError
                out = [float(v) for v in seq] if k == "double_array" else [int(v) for v in seq]
            elif k == "string_array":
                seq = list(value) if not isinstance(value, (str, bytes)) else None
                if seq is None or any(not isinstance(v, str) for v in seq):
                    raise TypeError
                out = seq
            else:
                raise ValueError(f"unknown parameter kind {k!r}; one of {_KINDS}")
        except TypeError:
            raise ValueError(f"parameter '{self.name}' must be {k.replace('_', ' ')}, got "
                             f"{value!r}") from None
        nums = out if isinstance(out, list) else [out]
        if k in ("double", "int", "double_array", "int_array"):
            for v in nums:
                if not math.isfinite(v):
                    raise ValueError(f"parameter '{self.name}' must be finite, got {value!r}")
                if self.minimum is not None and v < self.minimum:
                    raise ValueError(f"parameter '{self.name}' must be >= {self.minimum}, got {v}")
                if self.maximum is not None and v > self.maximum:
                    raise ValueError(f"parameter '{self.name}' must be <= {self.maximum}, got {v}")
        if self.check is not None:
            try:
                self.check(out)
            except ValueError as exc:
                raise ValueError(f"parameter '{self.name}': {exc}") from None
        return out


class Parameters:
    """Declared, validated parameter values of one node: ``params["kp"]``.

    ``on_change(candidate: dict)`` is called with the full set of values a change would produce; it
    raises ``ValueError`` to reject (gains that are not Hurwitz, say) or applies them.
    """

    def __init__(self, node: Node, specs: Sequence[Param],
                 on_change: Callable[[dict[str, Any]], None] | None = None) -> None:
        self.node = node
        self.specs = {s.name: s for s in specs}
        self.values: dict[str, Any] = {}
        self.on_change = on_change
        for s in specs:
            desc = ParameterDescriptor(description=s.description, dynamic_typing=True,
                                       read_only=False)
            p = node.declare_parameter(s.name, s.default, desc)
            self.values[s.name] = s.coerce(p.value)
        node.add_on_set_parameters_callback(self._on_set)

    def __getitem__(self, name: str) -> Any:
        return self.values[name]

    def get(self, name: str, default: Any = None) -> Any:
        v = self.values.get(name)
        return default if v is None else v

    def _on_set(self, params) -> SetParametersResult:
        candidate = dict(self.values)
        try:
            for p in params:
                spec = self.specs.get(p.name)
                if spec is None:
                    continue  # use_sim_time and other rclpy parameters
                if not spec.dynamic:
                    raise ValueError(f"parameter '{p.name}' cannot change at run time; restart")
                candidate[p.name] = spec.coerce(p.value)
            if self.on_change is not None:
                self.on_change(candidate)
        except ValueError as exc:
            self.node.get_logger().warning(f"rejected parameter change: {exc}")
            return SetParametersResult(successful=False, reason=str(exc))
        self.values = candidate
        return SetParametersResult(successful=True)


# -- diagnostics ------------------------------------------------------------------------------
class DiagnosticsReporter:
    """One ``DiagnosticStatus`` on ``/diagnostics``, at most every ``period`` seconds (wall clock),
    but at once when the level or message changes. ``values`` become KeyValue pairs."""

    def __init__(self, node: Node, name: str, hardware_id: str = "", period: float = 0.2) -> None:
        self.pub = node.create_publisher(DiagnosticArray, "/diagnostics", 10)
        self.node = node
        self.name = f"{node.get_name()}: {name}"
        self.hardware_id = hardware_id
        self.period = period
        self._last = (None, None)
        self._t_last = -math.inf
        self.level = OK
        self.message = ""

    def report(self, level: int, message: str, values: dict[str, Any] | None = None,
               stamp: TimeMsg | None = None) -> bool:
        """Publish if due; returns whether a message went out."""
        now = time.monotonic()
        changed = (level, message) != self._last
        if not changed and now - self._t_last < self.period:
            return False
        self._last = (level, message)
        self._t_last = now
        self.level, self.message = level, message
        status = DiagnosticStatus(level=bytes([level]), name=self.name, message=message,
                                  hardware_id=self.hardware_id)
        if values:
            status.values = [KeyValue(key=str(k), value=_fmt(v)) for k, v in values.items()]
        arr = DiagnosticArray(status=[status])
        arr.header.stamp = stamp if stamp is not None else self.node.get_clock().now().to_msg()
        self.pub.publish(arr)
        return True


def _fmt(v: Any) -> str:
    if isinstance(v, float):
        return f"{v:.6g}"
    if isinstance(v, np.ndarray):
        return np.array2string(v, precision=6, separator=", ")
    return str(v)


# -- controller node base ---------------------------------------------------------------------
class StateError(ValueError):
    """A state message the controller cannot use (NaN, a missing joint, a wrong size)."""


class ControllerNode(Node):
    """The thin adapter every controller node is: state in, command out, telemetry after.

    Subclasses set ``self.controller`` (a :class:`fblin_ros.laws.controller.Controller`) and
    implement :meth:`parse_state` (message → ``(t, x)``, raising :class:`StateError`),
    :meth:`publish_command` (publish ``u``), :meth:`publish_safe_command` (the documented command
    for a bad or stale state) and :meth:`publish_telemetry` (reference, error, ξ).

    Time is the state message's header stamp; the reference clock starts at the first valid
    state's stamp (``reference_time: relative``, the default) or at stamp 0 (``absolute``).
    A stale state — nothing valid for ``state_timeout`` seconds of wall time after the first one —
    gives the safe command at every watchdog tick and an ERROR diagnostic.
    """

    def __init__(self, name: str, state_type, state_topic: str, *, hardware_id: str = "",
                 extra_params: Sequence[Param] = (), on_change=None, **node_kwargs) -> None:
        super().__init__(name, **node_kwargs)
        common = [
            Param("state_timeout", 0.5, "seconds without a valid state before the safe command "
                  "is sent [s]", minimum=1e-3),
            Param("reference_time", "relative", "'relative': reference t = stamp − first stamp; "
                  "'absolute': reference t = stamp", kind="string",
                  check=one_of("relative", "absolute")),
            Param("diagnostics_period", 0.2, "seconds between /diagnostics messages when nothing "
                  "changes [s]", minimum=0.0),
            Param("telemetry_every", 1, "publish the reference/error/ξ telemetry every N-th "
                  "control step (1: every step, 0: never)", kind="int", minimum=0),
        ]
        self.params = Parameters(self, [*common, *extra_params], on_change)
        self.diag = DiagnosticsReporter(self, "controller", hardware_id,
                                        self.params["diagnostics_period"])
        self.t0: float | None = None
        self._telemetry_every = self.params["telemetry_every"]
        self._last_valid_wall = None
        self.n_rejected = 0
        self.n_updates = 0
        self.state_sub = self.create_subscription(state_type, state_topic, self._on_state,
                                                  LATEST_QOS)
        period = self.params["state_timeout"] / 2.0
        self._watchdog = self.create_timer(period, self._on_watchdog)

    # -- to implement -------------------------------------------------------------------------
    def parse_state(self, msg) -> tuple[float, np.ndarray]:
        raise NotImplementedError

    def publish_command(self, u: np.ndarray) -> None:
        raise NotImplementedError

    def publish_safe_command(self) -> None:
        raise NotImplementedError

    def publish_telemetry(self, msg, t: float, ev) -> None:
        """Reference, error and compensator topics; default none."""

    def status_values(self, ev) -> tuple[int, str, dict[str, Any]]:
        """Diagnostic level, message and values for an evaluation; override to add more."""
        flags = ev.status
        bad = [k for k, v in flags.items() if isinstance(v, bool) and v]
        level = WARN if bad else OK
        msg = ("active: " + ", ".join(bad)) if bad else "tracking"
        return level, msg, {"updates": self.n_updates, "rejected_states": self.n_rejected,
                            **{k: v for k, v in flags.items()}}

    # -- the loop -----------------------------------------------------------------------------
    def _reject(self, reason: str, stamp=None) -> None:
        self.n_rejected += 1
        self.publish_safe_command()
        self.diag.report(ERROR, f"state rejected: {reason}", {"rejected_states": self.n_rejected},
                         stamp)
        self.get_logger().warning(f"state rejected, safe command sent: {reason}",
                                  throttle_duration_sec=1.0)

    def _on_state(self, msg) -> None:
        stamp = getattr(getattr(msg, "header", None), "stamp", None)
        try:
            t_abs, x = self.parse_state(msg)
            if not math.isfinite(x.sum()):  # a NaN or inf anywhere makes the sum non-finite
                raise StateError("the state has NaN or inf values")
            if not math.isfinite(t_abs):
                raise StateError("the state stamp is not finite")
        except StateError as exc:
            self._reject(str(exc), stamp)
            return
        if self.t0 is None:
            self.t0 = t_abs if self.params["reference_time"] == "relative" else 0.0
            self.controller.reset(t_abs - self.t0, x)
        t = t_abs - self.t0
        try:
            ev = self.controller.update(t, x)
        except (ValueError, ArithmeticError, np.linalg.LinAlgError) as exc:
            self._reject(f"the law failed: {exc}", stamp)
            return
        if not math.isfinite(ev.u.sum()):
            self._reject("the law returned a non-finite command", stamp)
            return
        self.publish_command(ev.u)  # first: telemetry must not delay the loop
        self._last_valid_wall = time.monotonic()
        self.n_updates += 1
        every = self._telemetry_every
        if every and self.n_updates % every == 0:
            self.publish_telemetry(msg, t, ev)
        changed = self._flags_changed(ev)  # a flag raised or cleared is reported at once
        if changed or time.monotonic() - self.diag._t_last >= self.diag.period:
            level, text, values = self.status_values(ev)
            self.diag.report(level, text, values, stamp)

    def _flags_changed(self, ev) -> bool:
        flags = tuple(k for k, v in ev.status.items() if isinstance(v, bool) and v)
        changed = flags != getattr(self, "_flags", ())
        self._flags = flags
        return changed

    def _on_watchdog(self) -> None:
        if self._last_valid_wall is None:
            self.diag.report(WARN, "waiting for the first state", {"updates": 0})
            return
        silent = time.monotonic() - self._last_valid_wall
        if silent > self.params["state_timeout"]:
            self.publish_safe_command()
            self.diag.report(ERROR, f"stale state: nothing valid for {silent:.2f} s, safe "
                             "command sent", {"seconds_since_state": silent})


def one_of(*allowed: str) -> Callable[[Any], None]:
    """A ``Param.check`` accepting only the ``allowed`` strings."""
    def check(v):
        if v not in allowed:
            raise ValueError(f"must be one of {list(allowed)}, got {v!r}")
    return check


# -- sim node base ----------------------------------------------------------------------------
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
        common = [
            Param("mode", "lockstep", "'lockstep' (deterministic, as fast as possible) or "
                  "'realtime' (wall clock, zero-order hold)", kind="string",
                  check=one_of("lockstep", "realtime")),
            Param("dt", 0.001, "integrator step (RK4) [s]", minimum=1e-6, maximum=1.0),
            Param("publish_period", 0.001, "state publication period, a multiple of dt [s]",
                  minimum=1e-6),
            Param("duration", 0.0, "sim time after which the node exits; 0 runs until stopped [s]",
                  minimum=0.0),
            Param("wait_for_subscribers", 1, "lockstep: state-topic subscribers to wait for "
                  "before the first step (controller, recorder, ...)", kind="int", minimum=0),
            Param("lockstep_timeout", 1.0, "lockstep: republish an unanswered state after [s]",
                  minimum=1e-3),
            Param("start_delay", 0.5, "lockstep: wait this long after the peers appear, so every "
                  "subscription (the recorder's too) is matched before the first state [s]",
                  minimum=0.0),
            Param("wait_for_recorder", "", "lockstep: a recorder's status topic (e.g. "
                  "/recorder/status); the first state waits until it reports every publisher "
                  "matched, so the bag starts with the run, and stepping pauses while it lags "
                  "more than recorder_max_lag states behind. Empty: do not wait", kind="string"),
            Param("recorder_max_lag", 200, "lockstep: states the recorder may lag behind",
                  kind="int", minimum=1),
            Param("start_timeout", 30.0, "lockstep: give up waiting for peers after [s]; 0 waits "
                  "forever", minimum=0.0),
            Param("noise_std", 0.0, "std. dev. of Gaussian noise added to published states",
                  minimum=0.0),
            Param("seed", 0, "seed of the measurement noise", kind="int"),
        ]
        self.params = Parameters(self, [*common, *extra_params])
        p = self.params
        self.dt = p["dt"]
        self.substeps = int(round(p["publish_period"] / self.dt))
        if self.substeps < 1 or abs(self.substeps * self.dt - p["publish_period"]) > 1e-9:
            raise ValueError(f"publish_period {p['publish_period']} must be a multiple of dt "
                             f"{self.dt}")
        self.rng = np.random.default_rng(p["seed"])
        self.state_pub = self.create_publisher(state_type, state_topic, CONTROL_QOS)
        self.clock_pub = self.create_publisher(Clock, "/clock", CONTROL_QOS)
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
        from fblin_ros.sim import held_input_stepper

        self._clip = getattr(self.plant, "clip_input", None)
        self._step = held_input_stepper(self.plant)
        self._waiting = False
        self._t_sent = 0.0
        self._wall0 = time.monotonic()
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
        msg = self.state_message(self.t, x)
        self.state_pub.publish(msg)
        self.clock_pub.publish(Clock(clock=sec_to_stamp(self.t)))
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
