"""How well did a recorded loop track, and why not: metrics of a bag, in one streaming pass.

The bag holds a loop's contract topics (DESIGN.md: state and command) and the controller's
telemetry (``<controller>/error``: sensor_msgs/JointState with position ``e = y − y_d``, velocity
``ė`` and effort ``u``, stamped like the state it answers; ``<controller>/reference``: a one-point
JointTrajectory ``y_d, ẏ_d, ÿ_d``; ``/diagnostics``). From them, per output ``i``:

* RMS, max and final tracking error, settling time (the last time ``|e_i|`` left the band
  ``max(settle_abs, settle_fraction · |e_i(t0)|)``), control effort (RMS, max, ``∫u² dt`` with the
  command held between samples);
* the prediction of the designed linear error dynamics ``z(t) = expm(A (t − t0)) z0`` from the first
  sample (``z = (e, ė)`` stacked by derivative, ``A`` from the gains): its RMS deviation from the
  measured error and the fit ``1 − ‖e − ê‖ / ‖e‖`` (1 = the loop is exactly the designed linear
  system, ≤ 0 = the prediction explains nothing) — a model error, saturation or a sampling
  effect shows up here;
* the closed-loop eigenvalues identified from the data (least squares ``z_{k+1} = F z_k`` over
  uniformly spaced samples, ``A_id = log(F) / Δt``), next to the designed ones;
* time with each diagnostic flag set (saturated, singular, ξ at its bound, thrust guard …) and
  in each diagnostic level, the range of numeric diagnostic values (singularity margins such as
  PFL's ``coupling`` or the UAV's thrust ``xi1``), and per topic: message count, rate and gaps;
* per command input: RMS, max and ``∫u² dt`` — from the error telemetry's effort, else from the
  command topic (WrenchStamped ``(force.z, torque.x)``, Twist ``(linear.x, angular.z)``, arrays).

Every controller's telemetry is read (:class:`ErrorLayout`): ``(e, ė)`` JointStates (computed
torque, PFL, unicycle), the planar UAV's ``(e, ë) / (ė, e⃛)`` rows reordered to
``z = (e, ė, ë, e⃛)``, and the model controller's labelled ``[t, z…]`` arrays (output-major, the
order of its ``A``).

Memory does not grow with the bag: samples are processed in fixed-size batches and plot series
are decimated to a bounded length. :func:`metrics_from_arrays` computes the same metrics from
in-memory arrays (a :class:`fblin_ros.sim.Run`), so a bag can be checked against the run that
produced it.
"""
from __future__ import annotations

import math
from collections.abc import Callable, Iterable, Sequence
from dataclasses import asdict, dataclass, field
from pathlib import Path
from typing import Any

import numpy as np
import scipy.linalg

from fblin_ros.bag import cdr
from fblin_ros.bag.reader import BagReader, ReadReport

BATCH = 8192
PLOT_POINTS = 4000
IDENTIFY_FRACTION = 0.05  # identification uses the samples with |z| >= this · |z0|
IDENTIFY_MAX_CONDITION = 1e6  # of the scaled Gram matrix; beyond, the fit is not reported


# -- loop contracts -------------------------------------------------------------------------------
@dataclass(frozen=True)
class Contract:
    """The topics of one loop (DESIGN.md "Topic contracts"), relative names."""

    loop: str
    state: tuple[str, str]
    command: tuple[str, str]
    planar: bool = False  # outputs are a path in the plane (plot y_1 against y_0)


CONTRACTS = (
    Contract("manipulator", ("joint_states", "sensor_msgs/msg/JointState"),
             ("effort_controller/commands", "std_msgs/msg/Float64MultiArray")),
    Contract("unicycle", ("odom", "nav_msgs/msg/Odometry"), ("cmd_vel", "geometry_msgs/msg/Twist")),
    Contract("planar_uav", ("odom", "nav_msgs/msg/Odometry"),
             ("cmd_wrench", "geometry_msgs/msg/WrenchStamped"), planar=True),
    Contract("model", ("state", "std_msgs/msg/Float64MultiArray"),
             ("input", "std_msgs/msg/Float64MultiArray")),
)
CONTRACTS_BY_NAME = {c.loop: c for c in CONTRACTS}
ERROR_TYPE = "sensor_msgs/msg/JointState"
ARRAY_TYPE = "std_msgs/msg/Float64MultiArray"  # the model controller's stamped arrays
REFERENCE_TYPE = "trajectory_msgs/msg/JointTrajectory"


def _match(topics: dict[str, str], name: str) -> str | None:
    """The bag topic ``/name`` or ``/<ns>/name`` (shortest wins)."""
    found = sorted((t for t in topics if t == "/" + name or t.endswith("/" + name)), key=len)
    return found[0] if found else None


@dataclass
class LoopTopics:
    """The topics of a bag that play each role (None when absent)."""

    contract: Contract | None
    state: str | None = None
    command: str | None = None
    error: str | None = None
    reference: str | None = None
    xi: str | None = None
    diagnostics: str | None = None
    clock: str | None = None

    @property
    def controller(self) -> str | None:
        """The controller node's name, from its telemetry namespace (``/computed_torque/error``)."""
        if self.error is None:
            return None
        return self.error.rsplit("/", 2)[-2] or None


def find_loop(topics: dict[str, str], loop: str | None = None,
              controller: str | None = None) -> LoopTopics:
    """Which bag topic plays which role. ``topics``: name → type.

    ``loop`` forces a contract (``manipulator``, ``unicycle``, ``planar_uav``, ``model``);
    ``controller`` picks the telemetry of one controller node when several are recorded.
    """
    if loop is not None and loop not in CONTRACTS_BY_NAME:
        raise ValueError(f"unknown loop {loop!r}; one of {', '.join(CONTRACTS_BY_NAME)}")
    candidates = [CONTRACTS_BY_NAME[loop]] if loop else list(CONTRACTS)
    best, best_score = None, -1
    for c in candidates:
        s, cmd = _match(topics, c.state[0]), _match(topics, c.command[0])
        if c.loop == "unicycle" and cmd is not None and topics[cmd] not in (
                "geometry_msgs/msg/Twist", "geometry_msgs/msg/TwistStamped"):
            cmd = None
        score = (s is not None) + (cmd is not None)
        if score > best_score:
            best, best_score = LoopTopics(c, s, cmd), score
    out = best if best is not None and (best_score > 0 or loop) else LoopTopics(None)

    def telemetry(suffix: str, *msg_types: str) -> str | None:
        found = sorted(t for t, ty in topics.items() if t.endswith(f"/{suffix}") and
                       ty in msg_types and t.count("/") >= 2)
        if controller is not None:
            found = [t for t in found if t.rsplit("/", 2)[-2] == controller]
        return found[0] if found else None

    out.error = telemetry("error", ERROR_TYPE, ARRAY_TYPE)
    out.reference = telemetry("reference", REFERENCE_TYPE)
    out.xi = telemetry("xi", ERROR_TYPE)
    out.diagnostics = "/diagnostics" if "/diagnostics" in topics else None
    out.clock = "/clock" if "/clock" in topics else None
    return out


# -- per-topic timing -----------------------------------------------------------------------------
@dataclass
class TopicStats:
    """Receive timing of one topic: ``count``, ``rate`` [Hz], ``max_gap`` [s], ``gaps``.

    A gap is an interval longer than ``gap_factor`` × the nominal period (the median of the
    first intervals).
    """

    name: str
    type: str
    count: int = 0
    first: int | None = None
    last: int | None = None
    max_gap: float = 0.0
    gaps: int = 0
    nominal_period: float | None = None
    gap_factor: float = 3.0
    _intervals: list[float] = field(default_factory=list, repr=False)

    def add(self, t_ns: int) -> None:
        last = self.last
        self.count += 1
        if last is None:
            self.first = t_ns
        else:
            dt = (t_ns - last) * 1e-9
            if dt > self.max_gap:
                self.max_gap = dt
            if self.nominal_period is None:
                self._intervals.append(dt)
                if len(self._intervals) == 256:
                    self._settle_nominal()
            elif dt > self.gap_factor * self.nominal_period:
                self.gaps += 1
        self.last = t_ns

    def _settle_nominal(self) -> None:
        self.nominal_period = float(np.median(self._intervals))
        self.gaps = sum(dt > self.gap_factor * self.nominal_period for dt in self._intervals)
        self._intervals = []

    def finish(self) -> None:
        if self.nominal_period is None and self._intervals:
            self._settle_nominal()

    @property
    def duration(self) -> float:
        return 0.0 if self.first is None else (self.last - self.first) * 1e-9

    @property
    def rate(self) -> float:
        return (self.count - 1) / self.duration if self.count > 1 and self.duration > 0 else 0.0

    def to_dict(self) -> dict[str, Any]:
        return {"type": self.type, "count": self.count, "rate_hz": self.rate,
                "duration_s": self.duration, "max_gap_s": self.max_gap, "gaps": self.gaps,
                "nominal_period_s": self.nominal_period}


# -- diagnostics flags ----------------------------------------------------------------------------
_LEVELS = {0: "OK", 1: "WARN", 2: "ERROR", 3: "STALE"}
# Stamps further apart than this [s] come from different clocks: a node stamps what answers a
# state with the state's (sim) time and a watchdog message with its wall clock.
_CLOCK_JUMP = 3600.0
# diagnostic values that count events rather than measure the loop (no min/max reported)
_COUNTERS = frozenset({"updates", "rejected_states", "rejected_commands", "seconds_since_state"})


@dataclass
class FlagTimes:
    """Time [s] each diagnostic status spent with each boolean flag true and at each level,
    the state of one message holding until the next message of the same status."""

    seconds: dict[str, float] = field(default_factory=dict)
    activations: dict[str, int] = field(default_factory=dict)
    level_seconds: dict[str, float] = field(default_factory=dict)
    value_range: dict[str, list[float]] = field(default_factory=dict)  # numeric values: [min, max]
    messages: int = 0
    _state: dict[str, tuple[int, int, dict[str, bool]]] = field(default_factory=dict, repr=False)

    def add(self, t_ns: int, statuses) -> None:
        self.messages += 1
        for level, name, message, _hw, values in statuses:
            flags = {k: v == "True" for k, v in values.items() if v in ("True", "False")}
            for k, v in values.items():
                if k in _COUNTERS or v in ("True", "False"):
                    continue
                try:
                    x = float(v)
                except ValueError:
                    continue
                if math.isfinite(x):
                    r = self.value_range.setdefault(f"{name}: {k}", [x, x])
                    if x < r[0]:
                        r[0] = x
                    if x > r[1]:
                        r[1] = x
            prev = self._state.get(name)
            if prev is not None:
                self._close(name, prev, t_ns)
            for k, on in flags.items():
                key = f"{name}: {k}"
                self.seconds.setdefault(key, 0.0)
                was = prev is not None and prev[2].get(k, False)
                if on and not was:
                    self.activations[key] = self.activations.get(key, 0) + 1
                self.activations.setdefault(key, 0)
            self._state[name] = (t_ns, level, flags)

    def _close(self, name: str, prev, t_ns: int) -> None:
        t_prev, level, flags = prev
        dt = (t_ns - t_prev) * 1e-9
        if not 0.0 <= dt <= _CLOCK_JUMP:
            return  # the two messages are stamped on different clocks (sim time / wall time)
        for k, on in flags.items():
            if on:
                key = f"{name}: {k}"
                self.seconds[key] = self.seconds.get(key, 0.0) + dt
        lkey = f"{name}: {_LEVELS.get(level, str(level))}"
        self.level_seconds[lkey] = self.level_seconds.get(lkey, 0.0) + dt

    def finish(self, t_end_ns: int | None) -> None:
        if t_end_ns is None:
            return
        for name, prev in list(self._state.items()):
            if abs(t_end_ns - prev[0]) > 3600 * 10**9:
                continue  # diagnostics stamped on another clock than the telemetry
            self._close(name, prev, max(t_end_ns, prev[0]))
            self._state[name] = (max(t_end_ns, prev[0]), prev[1], prev[2])


# -- bounded plot series --------------------------------------------------------------------------
class Decimated:
    """At most ``2 · max_points`` rows of a stream: every ``stride``-th row, the stride doubling
    (and every other kept row dropped) whenever the buffer fills."""

    def __init__(self, width: int, max_points: int = PLOT_POINTS) -> None:
        self.width = width
        self.max_points = max_points
        self.rows: list[tuple] = []
        self.stride = 1
        self.seen = 0

    def wants(self) -> bool:
        """Whether the next row will be kept (so a caller can skip decoding it)."""
        return self.seen % self.stride == 0

    def add(self, row: tuple) -> None:
        if self.seen % self.stride == 0:
            self.rows.append(row)
            if len(self.rows) >= 2 * self.max_points:
                self.rows = self.rows[::2]
                self.stride *= 2
        self.seen += 1

    def skip(self) -> None:
        self.seen += 1

    def array(self) -> np.ndarray:
        return np.array(self.rows, dtype=float).reshape(-1, self.width)


# -- error telemetry layouts ----------------------------------------------------------------------
@dataclass
class ErrorLayout:
    """How one error message maps to the error state ``z`` (in the order ``A`` uses).

    ``JointState`` telemetry (computed torque, PFL, unicycle): ``z = (e, ė)`` = (position,
    velocity); the planar UAV's names ``(y, z, y_ddot, z_ddot)`` carry ``(e, ë)`` in position and
    ``(ė, e⃛)`` in velocity, reordered to the lecture's ``z = (e, ė, ë, e⃛)``. The model
    controller's ``Float64MultiArray`` is ``[t, z…]`` with ``z`` output-major as labelled.
    """

    names: list[str]
    n_z: int
    out_cols: list[int]
    rate_cols: list[int | None]
    n_u: int = 0
    perm: tuple[int, ...] | None = None  # z = (pos + vel)[perm] for JointState telemetry

    @property
    def width(self) -> int:
        return self.n_z + self.n_u

    def row(self, pos: tuple, vel: tuple, eff: tuple) -> tuple:
        pv = pos + vel
        if self.perm is not None:
            pv = tuple(pv[i] for i in self.perm)
        return pv + eff


def joint_state_layout(names: Sequence[str], n_pos: int, n_vel: int, n_eff: int
                       ) -> ErrorLayout | str:
    """The layout of JointState error telemetry, or the reason it has none."""
    names = list(names)
    if not (len(names) == n_pos == n_vel):
        return (f"{len(names)} names, {n_pos} positions, {n_vel} velocities (error telemetry "
                "needs one position and one velocity per name)")
    base = [n for n in names if not n.endswith("_ddot")]
    p = len(base)
    if p == len(names):
        return ErrorLayout(names, 2 * p, list(range(p)), list(range(p, 2 * p)), n_eff)
    if len(names) == 2 * p and names[p:] == [f"{b}_ddot" for b in base]:
        # position = (e, ë), velocity = (ė, e⃛) → z = (e, ė, ë, e⃛), stacked by derivative
        perm = (*range(p), *range(2 * p, 3 * p), *range(p, 2 * p), *range(3 * p, 4 * p))
        return ErrorLayout(base, 4 * p, list(range(p)), list(range(p, 2 * p)), n_eff, perm)
    return f"cannot tell the outputs from the names {names}"


def array_layout(label: str, size: int) -> ErrorLayout | str:
    """The layout of ``[t, y1^(0), y1^(1), …]`` arrays labelled ``t,y1^(0),…``."""
    parts = [x.strip() for x in label.split(",")]
    if len(parts) != size or parts[0] != "t":
        return f"array label {label!r} does not describe its {size} values as 't,name^(k),...'"
    names, out_cols, rate_cols = [], [], []
    for j, part in enumerate(parts[1:]):
        name, _, k = part.partition("^(")
        if k == "0)":
            names.append(name)
            out_cols.append(j)
            rate_cols.append(None)
        elif k == "1)" and names and names[-1] == name:
            rate_cols[-1] = j
    if not names:
        return f"array label {label!r} names no output error ^(0)"
    return ErrorLayout(names, size - 1, out_cols, rate_cols)


_COMMAND_NAMES = {
    "geometry_msgs/msg/WrenchStamped": ["force.z (u1)", "torque.x (u2)"],
    "geometry_msgs/msg/Twist": ["linear.x", "angular.z"],
    "geometry_msgs/msg/TwistStamped": ["linear.x", "angular.z"],
}


def _command_decoder(msg_type: str | None):
    """``data -> (stamp_ns or None, u)`` for the contract command types (DESIGN.md)."""
    if msg_type == ARRAY_TYPE:
        return lambda d: (None, cdr.float64_multi_array(d))
    if msg_type == "geometry_msgs/msg/WrenchStamped":
        def wrench(d):
            stamp, v = cdr.stamped_six(d)
            return stamp, (v[2], v[3])  # force.z = u1 [N], torque.x = u2 [N·m]
        return wrench
    if msg_type == "geometry_msgs/msg/Twist":
        return lambda d: (None, (cdr.twist(d)[0], cdr.twist(d)[5]))
    if msg_type == "geometry_msgs/msg/TwistStamped":
        def twist(d):
            stamp, v = cdr.stamped_six(d)
            return stamp, (v[0], v[5])
        return twist
    return None


def _input_names(roles: LoopTopics, m: int, outputs: list[str]) -> list[str]:
    ctype = None
    if roles.contract is not None and roles.command is not None:
        ctype = roles.contract.command[1]
    names = _COMMAND_NAMES.get(ctype)
    if roles.contract is not None and roles.contract.loop == "manipulator" and m == len(outputs):
        names = outputs
    if names is None or len(names) != m:
        names = [f"u{j}" for j in range(m)]
    return list(names)


@dataclass
class InputMetrics:
    """One command input: RMS and max |u|, ``∫u² dt`` (held between samples)."""

    name: str
    rms: float
    max_abs: float
    integral_u2: float


class EffortStats:
    """Streaming effort metrics of a command stream ``(t, u)`` (ZOH between samples).

    Samples stamped more than an hour from ``t_base_ns`` (the telemetry's clock) are on another
    clock — a watchdog's safe command stamped with wall time in a sim-time run — and are counted
    in :attr:`other_clock` only.
    """

    def __init__(self, m: int, plot_points: int = PLOT_POINTS,
                 t_base_ns: int | None = None) -> None:
        self.m = m
        self.n = 0
        self.other_clock = 0
        self.t_base_ns = t_base_ns
        self.sum_u2 = np.zeros(m)
        self.max_u = np.zeros(m)
        self.int_u2 = np.zeros(m)
        self._last: tuple[float, np.ndarray] | None = None
        self._t_first: float | None = None
        self.series = Decimated(1 + m, plot_points)

    def add_batch(self, t_ns: np.ndarray, u: np.ndarray) -> None:
        if u.shape[1] != self.m or not len(u):
            return
        if self.t_base_ns is not None:
            good = np.abs(t_ns - self.t_base_ns) * 1e-9 <= _CLOCK_JUMP
            self.other_clock += int(len(good) - good.sum())
            t_ns, u = t_ns[good], u[good]
            if not len(u):
                return
        t = t_ns * 1e-9
        if self._t_first is None:
            self._t_first = float(t[0])
        self.sum_u2 += np.einsum("ij,ij->j", u, u)
        np.maximum(self.max_u, np.abs(u).max(axis=0), out=self.max_u)
        if self._last is not None:
            self.int_u2 += self._last[1] ** 2 * max(0.0, t[0] - self._last[0])
        if len(t) > 1:
            self.int_u2 += np.einsum("ij,ij,i->j", u[:-1], u[:-1], np.maximum(np.diff(t), 0))
        self._last = (float(t[-1]), u[-1].copy())
        self.n += len(u)
        for i in range(len(u)):
            if self.series.wants():
                self.series.add((t[i] - self._t_first, *u[i]))
            else:
                self.series.skip()

    def metrics(self, names: list[str], t0_ns: int | None = None) -> list[InputMetrics]:
        return [InputMetrics(names[j], float(math.sqrt(self.sum_u2[j] / self.n)),
                             float(self.max_u[j]), float(self.int_u2[j])) for j in range(self.m)]


# -- the error metrics ----------------------------------------------------------------------------
@dataclass
class OutputMetrics:
    """Metrics of one output (units of the output: rad, m …; effort in command units)."""

    name: str
    rms_error: float
    max_error: float
    final_error: float
    initial_error: float
    settling_time: float | None  # [s]; None: not settled at the end
    settling_band: float
    rms_effort: float | None = None
    max_effort: float | None = None
    effort_integral: float | None = None  # ∫u² dt [unit² s]
    prediction_rms_deviation: float | None = None
    prediction_fit: float | None = None
    prediction_max_deviation: float | None = None


@dataclass
class Identified:
    """Closed-loop eigenvalues identified from the data."""

    eigenvalues: list[complex]
    sample_period: float
    samples: int
    condition: float


class ErrorAccumulator:
    """Streaming metrics of the error telemetry ``(t, z, u)``, fed in batches.

    Parameters
    ----------
    names : sequence of str
        Output names (``p`` of them).
    A : ndarray (n_z, n_z), optional
        Designed closed-loop matrix of ``ż = A z``; enables the prediction.
    n_z : int, optional
        Size of the error state ``z`` (default ``2 p``: ``z = (e, ė)``, stacked by derivative).
    out_cols, rate_cols : sequence of int, optional
        Columns of ``z`` holding ``e_i`` and ``ė_i`` (default ``0..p−1`` and ``p..2p−1``;
        ``rate_cols`` entries may be ``None`` for a first-order output).
    settle_fraction, settle_abs
        The settling band ``max(settle_abs, settle_fraction · |e_i(t0)|)``.
    """

    def __init__(self, names: Sequence[str], A: np.ndarray | None = None, *,
                 n_z: int | None = None, out_cols: Sequence[int] | None = None,
                 rate_cols: Sequence[int | None] | None = None,
                 settle_fraction: float = 0.02, settle_abs: float = 1e-3,
                 plot_points: int = PLOT_POINTS) -> None:
        self.names = list(names)
        p = self.p = len(self.names)
        nz = self.n_z = 2 * p if n_z is None else int(n_z)
        self.out_cols = np.arange(p) if out_cols is None else np.asarray(out_cols, dtype=int)
        rates = list(range(p, 2 * p)) if rate_cols is None else list(rate_cols)
        self.rate_cols = np.array([-1 if r is None else r for r in rates], dtype=int)
        if len(self.out_cols) != p or len(self.rate_cols) != p or \
                np.any(self.out_cols >= nz) or np.any(self.rate_cols >= nz):
            raise ValueError(f"output/rate columns must name {p} columns of z (size {nz})")
        if A is not None:
            A = np.asarray(A, dtype=float)
            if A.shape != (nz, nz):
                raise ValueError(f"closed-loop matrix must be {nz}x{nz} for the error state z "
                                 f"of {p} outputs, got {A.shape}")
        if not (0 <= settle_fraction < 1) or settle_abs < 0:
            raise ValueError("settle_fraction must be in [0, 1) and settle_abs >= 0")
        self.A = A
        self.settle_fraction = settle_fraction
        self.settle_abs = settle_abs
        self.n = 0
        self.m: int | None = None  # command width
        self.t0: float | None = None
        self.z0: np.ndarray | None = None
        self.band: np.ndarray | None = None
        self.sum_e2 = np.zeros(p)
        self.max_e = np.zeros(p)
        self.last_exceed = np.full(p, -np.inf)
        self.last_row: np.ndarray | None = None
        self.sum_u2 = None
        self.max_u = None
        self.int_u2 = None
        self.sum_dev2 = np.zeros(p)
        self.max_dev = np.zeros(p)
        self.z_pred: np.ndarray | None = None
        self._phi: dict[int, np.ndarray] = {}
        self.t_last_ns: int | None = None
        # identification: z_{k+1} ≈ F z_k over intervals equal to the nominal one
        self._dt_nominal: int | None = None
        self._sxx = np.zeros((nz, nz))
        self._syx = np.zeros((nz, nz))
        self._n_id = 0
        self._z_prev: np.ndarray | None = None
        self._t_prev_ns: int | None = None
        self.series = Decimated(1 + 3 * p, plot_points)  # t, e, ė, ê
        self.u_series: Decimated | None = None

    # one batch: rows of (t_ns, e_1..e_p, ė_1..ė_p, u_1..u_m)
    def add_batch(self, t_ns: np.ndarray, z: np.ndarray, u: np.ndarray | None) -> None:
        """One batch: stamps [ns] (N,), error states ``z`` (N, n_z), commands ``u`` (N, m)."""
        k = len(t_ns)
        if k == 0:
            return
        t_ns = np.asarray(t_ns, dtype=np.int64)
        t = t_ns * 1e-9
        z = np.asarray(z, dtype=float)
        e = z[:, self.out_cols]
        ed = np.where(self.rate_cols >= 0, z[:, np.maximum(self.rate_cols, 0)], np.nan)
        if self.t0 is None:
            self.t0 = float(t[0])
            self.t0_ns = int(t_ns[0])
            self.z0 = z[0].copy()
            self.band = np.maximum(self.settle_abs, self.settle_fraction * np.abs(e[0]))
            self.z_pred = self.z0.copy()
            self._t_pred_ns = int(t_ns[0])
        abs_e = np.abs(e)
        self.sum_e2 += np.einsum("ij,ij->j", e, e)
        np.maximum(self.max_e, abs_e.max(axis=0), out=self.max_e)
        exceed = abs_e > self.band
        any_ex = exceed.any(axis=0)
        if any_ex.any():
            idx = k - 1 - np.argmax(exceed[::-1], axis=0)
            self.last_exceed = np.where(any_ex, t[idx] - self.t0, self.last_exceed)
        if u is not None and u.size:
            if self.m is None:
                self.m = u.shape[1]
                self.sum_u2 = np.zeros(self.m)
                self.max_u = np.zeros(self.m)
                self.int_u2 = np.zeros(self.m)
            if u.shape[1] == self.m:
                self.sum_u2 += np.einsum("ij,ij->j", u, u)
                np.maximum(self.max_u, np.abs(u).max(axis=0), out=self.max_u)
                # ZOH: u_k held from t_k to t_{k+1}; the previous batch's last row ends here
                if self.last_row is not None and self.last_row[1] is not None:
                    self.int_u2 += self.last_row[1] ** 2 * (t[0] - self.last_row[0])
                if k > 1:
                    self.int_u2 += np.einsum("ij,ij,i->j", u[:-1], u[:-1], np.diff(t))
        pred = self._predict(t_ns) if self.A is not None else None
        if pred is not None:
            pred = pred[:, self.out_cols]
            dev = e - pred
            self.sum_dev2 += np.einsum("ij,ij->j", dev, dev)
            np.maximum(self.max_dev, np.abs(dev).max(axis=0), out=self.max_dev)
        self._identify(t_ns, z)
        self.n += k
        self.last_row = (float(t[-1]), None if u is None or not u.size or u.shape[1] != self.m
                         else u[-1].copy(), e[-1].copy())
        self.t_last_ns = int(t_ns[-1])
        # decimated series for plots: t − t0, e, ė, ê ; and t − t0, u
        ser = self.series
        nan = (math.nan,) * self.p
        for i in range(k):
            if ser.wants():
                ser.add((t[i] - self.t0, *e[i], *ed[i],
                         *(pred[i] if pred is not None else nan)))
            else:
                ser.skip()
        if u is not None and u.size and self.m is not None and u.shape[1] == self.m:
            if self.u_series is None:
                self.u_series = Decimated(1 + self.m, ser.max_points)
            us = self.u_series
            for i in range(k):
                if us.wants():
                    us.add((t[i] - self.t0, *u[i]))
                else:
                    us.skip()

    def _phi_of(self, dt_ns: int) -> np.ndarray:
        F = self._phi.get(dt_ns)
        if F is None:
            if len(self._phi) > 4096:
                self._phi.clear()
            F = self._phi[dt_ns] = scipy.linalg.expm(self.A * (dt_ns * 1e-9))
        return F

    def _predict(self, t_ns: np.ndarray) -> np.ndarray:
        """``expm(A (t − t0)) z0`` at every ``t`` of the batch (exact per-step transitions)."""
        out = np.empty((len(t_ns), self.n_z))
        z = self.z_pred
        tp = self._t_pred_ns
        for i, tk in enumerate(t_ns.tolist()):
            dt = tk - tp
            if dt > 0:  # a repeated or out-of-order stamp keeps the prediction
                z = self._phi_of(dt) @ z
                tp = tk
            out[i] = z
        self.z_pred, self._t_pred_ns = z, tp
        return out

    def _identify(self, t_ns: np.ndarray, z: np.ndarray) -> None:
        if self._z_prev is not None:
            t_all = np.concatenate([[self._t_prev_ns], t_ns])
            z_all = np.vstack([self._z_prev, z])
        else:
            t_all, z_all = t_ns, z
        if len(t_all) < 2:
            self._z_prev, self._t_prev_ns = z[-1], int(t_ns[-1])
            return
        dts = np.diff(t_all)
        if self._dt_nominal is None:
            pos = dts[dts > 0]
            if len(pos) == 0:
                self._z_prev, self._t_prev_ns = z[-1], int(t_ns[-1])
                return
            self._dt_nominal = int(np.median(pos))
        ok = np.abs(dts - self._dt_nominal) <= max(1, 0.001 * self._dt_nominal)
        # the transient only: once z has decayed to a few % of z0, what is left is driven (the
        # hold of a sampled loop, noise, model error) rather than the autonomous ż = A z
        big = np.linalg.norm(z_all[:-1], axis=1) >= IDENTIFY_FRACTION * np.linalg.norm(self.z0)
        ok &= big
        X, Y = z_all[:-1][ok], z_all[1:][ok]
        self._sxx += X.T @ X
        self._syx += Y.T @ X
        self._n_id += int(ok.sum())
        self._z_prev, self._t_prev_ns = z[-1], int(t_ns[-1])

    def identified(self) -> Identified | None:
        n = self.n_z
        if self._n_id < 4 * n or self._dt_nominal is None:
            return None
        # scale each component of z to unit RMS: the eigenvalues of F do not change, and the
        # condition number then measures excitation, not units
        d = np.sqrt(np.diag(self._sxx))
        if np.any(d <= 0) or not np.all(np.isfinite(d)):
            return None
        D = np.diag(1.0 / d)
        sxx, syx = D @ self._sxx @ D, D @ self._syx @ D
        cond = float(np.linalg.cond(sxx))
        if not np.isfinite(cond) or cond > IDENTIFY_MAX_CONDITION:
            return None  # some direction of z is not excited on its own: nothing to identify
        F = np.linalg.solve(sxx.T, syx.T).T  # F = Syx Sxx⁻¹ (scaled)
        dt = self._dt_nominal * 1e-9
        mu = np.linalg.eigvals(F)
        if np.any(np.abs(mu) < 1e-300):
            return None
        lam = np.log(mu.astype(complex)) / dt
        order = np.lexsort((lam.imag, lam.real))
        return Identified([complex(x) for x in lam[order]], dt, self._n_id, cond)

    def input_metrics(self, names: list[str]) -> list[InputMetrics]:
        """Effort of each command input carried by the error telemetry."""
        if self.m is None or not self.n:
            return []
        return [InputMetrics(names[j], float(math.sqrt(self.sum_u2[j] / self.n)),
                             float(self.max_u[j]), float(self.int_u2[j])) for j in range(self.m)]

    def metrics(self) -> list[OutputMetrics]:
        if self.n == 0:
            return []
        out = []
        rms = np.sqrt(self.sum_e2 / self.n)
        for i, name in enumerate(self.names):
            # the time of the last sample outside the band; None while outside at the end
            le = self.last_exceed[i]
            final = float(self.last_row[2][i])
            settled = abs(final) <= self.band[i]
            settling = (0.0 if le == -np.inf else float(le)) if settled else None
            om = OutputMetrics(name=name, rms_error=float(rms[i]), max_error=float(self.max_e[i]),
                               final_error=final, initial_error=float(self.z0[self.out_cols[i]]),
                               settling_time=settling, settling_band=float(self.band[i]))
            if self.m is not None and self.m == self.p:  # input i drives output i (arms)
                om.rms_effort = float(math.sqrt(self.sum_u2[i] / self.n))
                om.max_effort = float(self.max_u[i])
                om.effort_integral = float(self.int_u2[i])
            if self.A is not None:
                dev_rms = math.sqrt(self.sum_dev2[i] / self.n)
                om.prediction_rms_deviation = dev_rms
                om.prediction_max_deviation = float(self.max_dev[i])
                om.prediction_fit = float(1.0 - dev_rms / rms[i]) if rms[i] > 0 else (
                    1.0 if dev_rms == 0 else -math.inf)
            out.append(om)
        return out


# -- the whole analysis ---------------------------------------------------------------------------
@dataclass
class Analysis:
    """The result of :func:`analyze_bag` (or :func:`metrics_from_arrays`)."""

    bag: str
    loop: str | None
    controller: str | None
    topics: dict[str, TopicStats]
    outputs: list[OutputMetrics]
    roles: dict[str, str | None] = field(default_factory=dict)
    inputs: list[InputMetrics] = field(default_factory=list)
    missing: list[str] = field(default_factory=list)
    notes: list[str] = field(default_factory=list)
    flags: FlagTimes | None = None
    designed_eigenvalues: list[complex] | None = None
    identified: Identified | None = None
    read: ReadReport | None = None
    duration: float = 0.0
    series: dict[str, np.ndarray] = field(default_factory=dict, repr=False)
    planar: bool = False

    def metric(self, output: str, name: str) -> Any:
        return getattr(next(o for o in self.outputs if o.name == output), name)

    def to_dict(self) -> dict[str, Any]:
        def cplx(values):
            return None if values is None else [[v.real, v.imag] for v in values]

        d = {
            "bag": self.bag, "loop": self.loop, "controller": self.controller,
            "duration_s": self.duration, "roles": self.roles, "missing_topics": self.missing,
            "notes": self.notes,
            "outputs": [asdict(o) for o in self.outputs],
            "inputs": [asdict(i) for i in self.inputs],
            "topics": {k: v.to_dict() for k, v in self.topics.items()},
            "flags_seconds": dict(self.flags.seconds) if self.flags else {},
            "flags_activations": dict(self.flags.activations) if self.flags else {},
            "diagnostic_levels_seconds": dict(self.flags.level_seconds) if self.flags else {},
            "diagnostic_value_range": dict(self.flags.value_range) if self.flags else {},
            "designed_eigenvalues": cplx(self.designed_eigenvalues),
            "identified": None if self.identified is None else {
                "eigenvalues": cplx(self.identified.eigenvalues),
                "sample_period_s": self.identified.sample_period,
                "samples": self.identified.samples, "condition": self.identified.condition},
        }
        if self.read is not None:
            d["file"] = {"complete": self.read.complete, "error": self.read.error,
                         "readable_bytes": self.read.offset, "file_bytes": self.read.file_size,
                         "messages_read": self.read.messages}
        return _finite(d)

    def markdown(self) -> str:
        return markdown(self)


def _finite(obj):
    """JSON-safe: inf/nan → None, numpy scalars → Python."""
    if isinstance(obj, dict):
        return {k: _finite(v) for k, v in obj.items()}
    if isinstance(obj, (list, tuple)):
        return [_finite(v) for v in obj]
    if isinstance(obj, (float, np.floating)):
        return float(obj) if math.isfinite(obj) else None
    if isinstance(obj, np.integer):
        return int(obj)
    return obj


def metrics_from_arrays(t: np.ndarray, e: np.ndarray, edot: np.ndarray,
                        u: np.ndarray | None = None, *, names: Sequence[str] | None = None,
                        A: np.ndarray | None = None, settle_fraction: float = 0.02,
                        settle_abs: float = 1e-3) -> list[OutputMetrics]:
    """The per-output metrics of in-memory samples (``t`` [s], ``e``, ``ė`` shape (N, p), ``u``
    shape (N, m)) — what :func:`analyze_bag` computes from a bag's error telemetry.

    ``t`` is rounded to integer nanoseconds, as a message stamp is.
    """
    e = np.atleast_2d(np.asarray(e, float))
    edot = np.atleast_2d(np.asarray(edot, float))
    names = list(names) if names is not None else [f"y{i}" for i in range(e.shape[1])]
    return metrics_from_z(t, np.hstack([e, edot]), u, names=names, A=A,
                          settle_fraction=settle_fraction, settle_abs=settle_abs)


def metrics_from_z(t: np.ndarray, z: np.ndarray, u: np.ndarray | None = None, *,
                   names: Sequence[str], A: np.ndarray | None = None,
                   out_cols: Sequence[int] | None = None,
                   rate_cols: Sequence[int | None] | None = None,
                   settle_fraction: float = 0.02, settle_abs: float = 1e-3
                   ) -> list[OutputMetrics]:
    """:func:`metrics_from_arrays` for any error state ``z`` (N, n_z): ``out_cols`` /
    ``rate_cols`` name the columns of ``e_i`` / ``ė_i`` (default ``z = (e, ė)``)."""
    z = np.atleast_2d(np.asarray(z, float))
    acc = ErrorAccumulator(list(names), A, n_z=z.shape[1], out_cols=out_cols,
                           rate_cols=rate_cols, settle_fraction=settle_fraction,
                           settle_abs=settle_abs)
    t_ns = np.round(np.asarray(t, float) * 1e9).astype(np.int64)
    for s in range(0, len(t_ns), BATCH):
        sl = slice(s, s + BATCH)
        acc.add_batch(t_ns[sl], z[sl], None if u is None else np.asarray(u, float)[sl])
    return acc.metrics()


def analyze_bag(path: str | Path, *, A: np.ndarray | None = None,
                closed_loop: Callable[[LoopTopics, list[str]], np.ndarray | None] | None = None,
                loop: str | None = None, controller: str | None = None,
                settle_fraction: float = 0.02, settle_abs: float = 1e-3,
                progress: bool = False, plot_points: int = PLOT_POINTS) -> Analysis:
    """Analyze a bag directory or ``.mcap`` in one streaming pass.

    ``A`` is the designed closed-loop matrix of ``z = (e, ė)``, or ``closed_loop(roles, names)``
    returns it once the outputs are known (e.g. from the controller's parameter file). Missing
    topics and a truncated file are reported in :attr:`Analysis.missing` / :attr:`Analysis.notes`
    / :attr:`Analysis.read`, not raised.
    """
    reader = BagReader(path)
    types = {name: info.type for name, info in reader.topics.items()}
    roles = find_loop(types, loop, controller)
    analysis = Analysis(bag=str(path), loop=roles.contract.loop if roles.contract else None,
                        controller=roles.controller, topics={}, outputs=[],
                        planar=bool(roles.contract and roles.contract.planar))
    analysis.roles = {k: getattr(roles, k) for k in
                      ("state", "command", "error", "reference", "xi", "diagnostics", "clock")}
    if roles.contract is None:
        analysis.notes.append("no loop contract found (joint_states + effort_controller/commands, "
                              "odom + cmd_vel, odom + cmd_wrench, state + input)")
    else:
        c = roles.contract
        if roles.state is None:
            analysis.missing.append(f"{c.state[0]} [{c.state[1]}] (state)")
        if roles.command is None:
            analysis.missing.append(f"{c.command[0]} [{c.command[1]}] (command)")
    if roles.error is None:
        analysis.missing.append("<controller>/error [sensor_msgs/msg/JointState] (error "
                                "telemetry: no tracking metrics without it)")
    if roles.reference is None:
        analysis.missing.append("<controller>/reference [trajectory_msgs/msg/JointTrajectory] "
                                "(reference telemetry: no reference plot)")
    if roles.diagnostics is None:
        analysis.missing.append("/diagnostics (no saturation / singularity times)")
    for t, info in reader.topics.items():
        analysis.topics[t] = TopicStats(t, info.type)

    acc: ErrorAccumulator | None = None
    layout: ErrorLayout | None = None
    err_decoder = cdr.JointStateDecoder()
    ref_series = Decimated(1, plot_points)  # resized when the first reference arrives
    ref_width = None
    flags = FlagTimes() if roles.diagnostics else None
    rows_t: list[int] = []
    rows: list[tuple] = []
    t_max_stamp = None
    bar = _progress(progress, reader.message_count)
    cmd_rows_t: list[int] = []
    cmd_rows: list[tuple] = []
    effort: EffortStats | None = None
    first_stamp: int | None = None
    first_log: int | None = None
    time_base: str | None = None  # "stamp" (header stamps) or "log" (receive times)
    cmd_stamped = False

    def flush():
        nonlocal rows_t, rows
        if not rows:
            return
        arr = np.array(rows, dtype=float)
        nz = layout.n_z
        u = arr[:, nz:] if arr.shape[1] > nz else None
        acc.add_batch(np.array(rows_t, dtype=np.int64), arr[:, :nz], u)
        rows_t, rows = [], []

    def flush_cmd():
        nonlocal cmd_rows_t, cmd_rows, effort, cmd_stamped
        if not cmd_rows:
            return
        arr = np.array(cmd_rows, dtype=float)
        if effort is None:
            # stamped commands share the telemetry's clock; unstamped ones carry receive times
            effort = EffortStats(arr.shape[1], plot_points,
                                 t_base_ns=first_stamp if cmd_stamped else None)
        effort.add_batch(np.array(cmd_rows_t, dtype=np.int64), arr)
        cmd_rows_t, cmd_rows = [], []

    error_topic, ref_topic, diag_topic = roles.error, roles.reference, roles.diagnostics
    error_is_array = error_topic is not None and types.get(error_topic) == ARRAY_TYPE
    cmd_topic = roles.command
    cmd_decode = _command_decoder(types.get(cmd_topic)) if cmd_topic else None
    use_cmd = cmd_decode is not None  # decided at the first error message (effort or not)
    stats = analysis.topics
    n_seen = 0
    data_topics = {t for t in (error_topic, ref_topic, diag_topic, cmd_topic) if t}
    for topic, t_log, data in reader.iter_raw(data_topics):
        st = stats.get(topic)
        if st is None:
            st = stats[topic] = TopicStats(topic, reader.topics[topic].type)
        st.add(t_log)
        n_seen += 1
        if bar is not None and not n_seen & 4095:
            bar.update(4096)
        if data is None:
            continue
        if topic == error_topic:
            if error_is_array:
                label, values = cdr.float64_multi_array_labeled(data)
                if layout is None:
                    layout = array_layout(label, len(values))
                stamp = int(round(values[0] * 1e9)) if layout is not None else 0
                row = values[1:]
            else:
                stamp, names, pos, vel, eff = err_decoder(data)
                if layout is None:
                    layout = joint_state_layout(names, len(pos), len(vel), len(eff))
                row = layout.row(pos, vel, eff) if layout is not None else None
            if acc is None:
                if layout is None or isinstance(layout, str):
                    analysis.notes.append(f"{topic}: {layout or 'unknown layout'}; no error "
                                          "metrics")
                    error_topic, layout = None, None
                    continue
                A_use = A
                if A_use is None and closed_loop is not None:
                    A_use = closed_loop(roles, layout.names)
                if A_use is not None and np.shape(A_use) != (layout.n_z, layout.n_z):
                    analysis.notes.append(f"closed-loop matrix of shape {np.shape(A_use)} does "
                                          f"not fit the error state z of size {layout.n_z}; "
                                          "no prediction")
                    A_use = None
                acc = ErrorAccumulator(layout.names, A_use, n_z=layout.n_z,
                                       out_cols=layout.out_cols, rate_cols=layout.rate_cols,
                                       settle_fraction=settle_fraction, settle_abs=settle_abs,
                                       plot_points=plot_points)
                use_cmd = use_cmd and layout.n_u == 0
            if row is None or len(row) != layout.width:
                continue  # a malformed sample (size changed); counted in the topic stats only
            if time_base is None and rows_t:
                # unstamped telemetry (stamps that do not advance): use receive times instead
                time_base = "log" if stamp == rows_t[0] else "stamp"
                if time_base == "log":
                    rows_t[0] = first_stamp = first_log
                    analysis.notes.append(f"{topic}: header stamps do not advance; times are "
                                          "receive times")
            if time_base == "log":
                stamp = t_log
            first_log = t_log if first_log is None else first_log
            rows_t.append(stamp)
            rows.append(row)
            if first_stamp is None:
                first_stamp = stamp
            if t_max_stamp is None or stamp > t_max_stamp:
                t_max_stamp = stamp
            if len(rows) >= BATCH:
                flush()
        elif topic == cmd_topic:
            if use_cmd and (acc is not None or error_topic is None):
                stamp, u = cmd_decode(data)
                cmd_stamped = stamp is not None
                cmd_rows_t.append(stamp if cmd_stamped else t_log)
                cmd_rows.append(u)
                if len(cmd_rows) >= BATCH:
                    flush_cmd()
        elif topic == ref_topic:
            if ref_width is None or ref_series.wants():
                stamp, _names, pos, _vel, _acc = cdr.joint_trajectory_point(data)
                if ref_width is None:
                    ref_width = len(pos)
                    ref_series = Decimated(1 + ref_width, plot_points)
                if len(pos) == ref_width:
                    ref_series.add((stamp, *pos))
            else:
                ref_series.skip()
        elif topic == diag_topic:
            stamp, statuses = cdr.diagnostic_array(data)
            flags.add(stamp, statuses)
    flush_cmd()
    if acc is not None:
        flush()
    if bar is not None:
        bar.update(n_seen & 4095)
        bar.close()
    for st in stats.values():
        st.finish()
    analysis.read = reader.report
    if not reader.report.complete:
        analysis.notes.append(f"file truncated: {reader.report.summary()}; the metrics cover the "
                              "readable part")
    if reader.message_count is not None and reader.report.complete and \
            reader.report.messages != reader.message_count:
        analysis.notes.append(f"metadata.yaml counts {reader.message_count} messages, the file "
                              f"holds {reader.report.messages}")
    for t, st in stats.items():
        if st.count == 0:
            analysis.notes.append(f"{t}: declared but no message recorded")
    if flags is not None:
        flags.finish(t_max_stamp)
        analysis.flags = flags
    if acc is not None and acc.n:
        analysis.outputs = acc.metrics()
        if acc.m is not None:
            analysis.inputs = acc.input_metrics(_input_names(roles, acc.m, layout.names))
        elif effort is not None and effort.n:
            analysis.inputs = effort.metrics(_input_names(roles, effort.m, layout.names),
                                             acc.t0_ns)
            if effort.series is not None:
                analysis.series["command"] = effort.series.array()
            if effort.other_clock:
                analysis.notes.append(f"{roles.command}: {effort.other_clock} command(s) stamped "
                                      "on another clock (safe commands?) left out of the effort")
        analysis.duration = (acc.t_last_ns - acc.t0_ns) * 1e-9
        if acc.A is not None:
            analysis.designed_eigenvalues = sorted(
                (complex(v) for v in np.linalg.eigvals(acc.A)), key=lambda v: (v.real, v.imag))
        else:
            analysis.notes.append("no closed-loop matrix (pass the controller's parameter file): "
                                  "no expm(A t) z0 prediction")
        analysis.identified = acc.identified()
        analysis.series["error"] = acc.series.array()
        if acc.u_series is not None:
            analysis.series["command"] = acc.u_series.array()
        analysis.series["names"] = np.array(acc.names)
        if ref_width:
            ref = ref_series.array()
            ref[:, 0] = ref[:, 0] * 1e-9 - acc.t0
            analysis.series["reference"] = ref
    return analysis


def _progress(enabled: bool, total: int | None):
    if not enabled:
        return None
    try:
        from tqdm import tqdm
    except ImportError:
        return None
    return tqdm(total=total, unit="msg", unit_scale=True, desc="analyze", leave=False)


def analyze_many(paths: Iterable[str | Path], **kwargs) -> list[Analysis]:
    return [analyze_bag(p, **kwargs) for p in paths]


# -- Markdown -------------------------------------------------------------------------------------
def _fmt(v, unit: str = "", digits: int = 4) -> str:
    if v is None:
        return "—"
    if isinstance(v, float) and not math.isfinite(v):
        return "∞" if v > 0 else ("−∞" if v < 0 else "nan")
    return f"{v:.{digits}g}{unit}"


def _eigs(values) -> str:
    if not values:
        return "—"
    out = []
    for v in values:
        out.append(f"{v.real:.4g}" if abs(v.imag) < 1e-9 * max(1.0, abs(v)) else
                   f"{v.real:.4g}{v.imag:+.4g}j")
    return ", ".join(out)


def markdown(a: Analysis) -> str:
    """The report of one bag as Markdown: outputs table, flags, topics, notes."""
    lines = [f"## {Path(a.bag).name}", ""]
    lines.append(f"loop: **{a.loop or 'unknown'}**, controller: **{a.controller or '—'}**, "
                 f"duration {a.duration:.3f} s")
    lines.append("")
    if a.outputs:
        lines += ["| output | RMS error | max error | final error | settling time [s] | "
                  "RMS effort | max effort | ∫u² dt | prediction RMS dev. | prediction fit |",
                  "|---|---|---|---|---|---|---|---|---|---|"]
        for o in a.outputs:
            settle = "not settled" if o.settling_time is None else _fmt(o.settling_time)
            lines.append(f"| {o.name} | {_fmt(o.rms_error)} | {_fmt(o.max_error)} | "
                         f"{_fmt(o.final_error)} | {settle} | {_fmt(o.rms_effort)} | "
                         f"{_fmt(o.max_effort)} | {_fmt(o.effort_integral)} | "
                         f"{_fmt(o.prediction_rms_deviation)} | {_fmt(o.prediction_fit, '', 3)} |")
        lines.append("")
    if a.inputs and not all(o.rms_effort is not None for o in a.outputs):
        lines += ["| input | RMS | max abs | ∫u² dt |", "|---|---|---|---|"]
        for i in a.inputs:
            lines.append(f"| {i.name} | {_fmt(i.rms)} | {_fmt(i.max_abs)} | "
                         f"{_fmt(i.integral_u2)} |")
        lines.append("")
    ident = "—"
    if a.identified:
        ident = (f"{_eigs(a.identified.eigenvalues)} (least squares over "
                 f"{a.identified.samples} steps of {a.identified.sample_period:.4g} s, "
                 f"condition {a.identified.condition:.1e})")
    lines.append(f"closed-loop eigenvalues: designed {_eigs(a.designed_eigenvalues)}; "
                 f"identified from the data {ident}")
    lines.append("")
    if a.flags and a.flags.seconds:
        lines += ["| diagnostic flag | time set [s] | activations |", "|---|---|---|"]
        for k, v in sorted(a.flags.seconds.items()):
            lines.append(f"| {k} | {v:.3f} | {a.flags.activations.get(k, 0)} |")
        lines.append("")
    if a.flags and a.flags.value_range:
        lines += ["| diagnostic value | min | max |", "|---|---|---|"]
        for k, (lo, hi) in sorted(a.flags.value_range.items()):
            lines.append(f"| {k} | {lo:.4g} | {hi:.4g} |")
        lines.append("")
    if a.flags and a.flags.level_seconds:
        lines.append("diagnostic levels: " + ", ".join(
            f"{k} {v:.3f} s" for k, v in sorted(a.flags.level_seconds.items())))
        lines.append("")
    lines += ["| topic | type | messages | rate [Hz] | max gap [s] | gaps |",
              "|---|---|---|---|---|---|"]
    for t, st in sorted(a.topics.items()):
        lines.append(f"| {t} | {st.type} | {st.count} | {st.rate:.1f} | {st.max_gap:.4f} | "
                     f"{st.gaps} |")
    lines.append("")
    if a.missing:
        lines.append("missing topics: " + "; ".join(a.missing))
        lines.append("")
    if a.read is not None and not a.read.complete:
        lines.append(f"**file truncated**: {a.read.summary()}")
        lines.append("")
    for note in a.notes:
        lines.append(f"- {note}")
    return "\n".join(lines).rstrip() + "\n"
