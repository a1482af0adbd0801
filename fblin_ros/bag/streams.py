"""Accumulators of a message stream, in bounded memory: receive timing and gaps per topic
(:class:`TopicStats`), time with each diagnostic flag set (:class:`FlagTimes`) and plot series
thinned to a bounded length (:class:`Decimated`), the ERROR episodes of each diagnostic status
(:class:`ErrorEpisodes`).

Each takes its samples one at a time or in blocks (numpy), with the same result either way; none
needs ROS or a bag, so a :class:`fblin_ros.sim.Run` can be fed to them as well.
"""
from __future__ import annotations

import math
from dataclasses import dataclass, field
from typing import Any

import numpy as np

BATCH = 8192  # samples per block handed to the numpy accumulators
PLOT_POINTS = 4000  # a plot series keeps between this and twice this many rows

# Stamps further apart than this [s] come from different clocks: a node stamps what answers a
# state with the state's (sim) time and a watchdog message with its wall clock.
CLOCK_JUMP = 3600.0
CLOCK_JUMP_NS = 3600 * 10**9


# -- per-topic timing -----------------------------------------------------------------------------
@dataclass
class TopicStats:
    """Receive timing of one topic: ``count``, ``rate`` [Hz], ``max_gap`` [s], ``gaps``.

    A gap is an interval longer than ``gap_factor`` × the nominal period (the median of the
    first 256 intervals).
    """

    name: str
    type: str
    count: int = 0
    first: int | None = None  # [ns]
    last: int | None = None  # [ns]
    max_gap: float = 0.0
    gaps: int = 0
    nominal_period: float | None = None
    gap_factor: float = 3.0
    _intervals: list[float] = field(default_factory=list, repr=False)

    NOMINAL_SAMPLES = 256

    def add(self, t_ns: int) -> None:
        """One receive time [ns]."""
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
                if len(self._intervals) == self.NOMINAL_SAMPLES:
                    self._settle_nominal()
            elif dt > self.gap_factor * self.nominal_period:
                self.gaps += 1
        self.last = t_ns

    def add_batch(self, t_ns) -> None:
        """Receive times [ns] in order (a sequence or int64 array): the same as :meth:`add` on
        each."""
        t = np.asarray(t_ns, dtype=np.int64)
        if not len(t):
            return
        if self.last is None:
            self.first = int(t[0])
            dts = np.diff(t) * 1e-9
        else:
            dts = np.diff(t, prepend=np.int64(self.last)) * 1e-9
        self.count += len(t)
        self.last = int(t[-1])
        if not len(dts):
            return
        top = float(dts.max())
        if top > self.max_gap:
            self.max_gap = top
        if self.nominal_period is None:
            need = self.NOMINAL_SAMPLES - len(self._intervals)
            self._intervals.extend(dts[:need].tolist())
            if len(self._intervals) < self.NOMINAL_SAMPLES:
                return
            self._settle_nominal()
            dts = dts[need:]
        self.gaps += int(np.count_nonzero(dts > self.gap_factor * self.nominal_period))

    def _settle_nominal(self) -> None:
        self.nominal_period = float(np.median(self._intervals))
        self.gaps = sum(dt > self.gap_factor * self.nominal_period for dt in self._intervals)
        self._intervals = []

    def finish(self) -> None:
        """End of the stream: a topic with fewer than 256 intervals gets its nominal period."""
        if self.nominal_period is None and self._intervals:
            self._settle_nominal()

    @property
    def duration(self) -> float:
        """First to last receive time [s]."""
        return 0.0 if self.first is None else (self.last - self.first) * 1e-9

    @property
    def rate(self) -> float:
        """Mean receive rate [Hz]."""
        return (self.count - 1) / self.duration if self.count > 1 and self.duration > 0 else 0.0

    def to_dict(self) -> dict[str, Any]:
        return {"type": self.type, "count": self.count, "rate_hz": self.rate,
                "duration_s": self.duration, "max_gap_s": self.max_gap, "gaps": self.gaps,
                "nominal_period_s": self.nominal_period}


# -- diagnostics flags ----------------------------------------------------------------------------
LEVELS = {0: "OK", 1: "WARN", 2: "ERROR", 3: "STALE"}  # diagnostic_msgs/DiagnosticStatus levels
# diagnostic values that count events rather than measure the loop (no min/max reported)
COUNTERS = frozenset({"updates", "rejected_states", "rejected_commands", "seconds_since_state",
                      "duplicate_states", "out_of_order_states", "stamp_resets", "fill_ins"})


@dataclass
class FlagTimes:
    """Time [s] each diagnostic status spent with each boolean flag true and at each level,
    the state of one message holding until the next message of the same status."""

    seconds: dict[str, float] = field(default_factory=dict)
    activations: dict[str, int] = field(default_factory=dict)
    level_seconds: dict[str, float] = field(default_factory=dict)
    value_range: dict[str, list[float]] = field(default_factory=dict)  # numeric values: [min, max]
    messages: int = 0
    #: receive time [ns] of the sim's end-of-run status (``topics.RUN_END_STATUS``; None: none)
    run_end_ns: int | None = None
    _state: dict[str, tuple[int, int, dict[str, bool]]] = field(default_factory=dict, repr=False)

    def add(self, t_ns: int, statuses) -> None:
        """One DiagnosticArray stamped ``t_ns``: ``(level, name, message, hardware_id, values)``
        per status (:func:`fblin_ros.bag.cdr.diagnostic_array`)."""
        self.messages += 1
        for level, name, _message, _hw, values in statuses:
            flags = {k: v == "True" for k, v in values.items() if v in ("True", "False")}
            for k, v in values.items():
                if k in COUNTERS or v in ("True", "False"):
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
        if not 0.0 <= dt <= CLOCK_JUMP:
            return  # the two messages are stamped on different clocks (sim time / wall time)
        for k, on in flags.items():
            if on:
                key = f"{name}: {k}"
                self.seconds[key] = self.seconds.get(key, 0.0) + dt
        lkey = f"{name}: {LEVELS.get(level, str(level))}"
        self.level_seconds[lkey] = self.level_seconds.get(lkey, 0.0) + dt

    def finish(self, t_end_ns: int | None) -> None:
        """The last state of each status holds until ``t_end_ns`` (the telemetry's last stamp)."""
        if t_end_ns is None:
            return
        for name, prev in list(self._state.items()):
            if abs(t_end_ns - prev[0]) > CLOCK_JUMP_NS:
                continue  # diagnostics stamped on another clock than the telemetry
            self._close(name, prev, max(t_end_ns, prev[0]))
            self._state[name] = (max(t_end_ns, prev[0]), prev[1], prev[2])


class ErrorEpisodes:
    """The ERROR episodes of each diagnostic status on the bag's receive clock: from the first
    message at level ERROR (or STALE) to the next one of the same status below it, as
    ``(name, message, start, length)`` — the first ERROR message's text, seconds from the bag's
    first message, ``None`` for an episode still open at the end. At most :attr:`MAX` kept
    (the rest counted in :attr:`dropped`)."""

    MAX = 1000

    def __init__(self) -> None:
        self.episodes: list[tuple[str, str, float, float | None]] = []
        self.dropped = 0
        self._open: dict[str, tuple[str, int]] = {}  # name -> (message, start log ns)

    def add(self, t_log: int, statuses) -> None:
        """One DiagnosticArray received at ``t_log`` [ns] (statuses as :class:`FlagTimes`)."""
        for level, name, message, _hw, _values in statuses:
            bad = level >= 2
            open_ = self._open.get(name)
            if bad and open_ is None:
                self._open[name] = (message, t_log)
            elif not bad and open_ is not None:
                del self._open[name]
                self._keep(name, open_[0], open_[1], t_log)

    def _keep(self, name: str, message: str, start: int, end: int | None) -> None:
        if len(self.episodes) >= self.MAX:
            self.dropped += 1
            return
        self.episodes.append((name, message, start, end))

    def finish(self, t0_ns: int | None) -> list[tuple[str, str, float, float | None]]:
        """Close the open episodes; the episodes in seconds from ``t0_ns`` (the bag's first
        receive time), in order of start."""
        for name, (message, start) in self._open.items():
            self._keep(name, message, start, None)
        self._open = {}
        base = t0_ns or 0
        out = [(n, m, (a - base) * 1e-9, None if b is None else (b - a) * 1e-9)
               for n, m, a, b in self.episodes]
        self.episodes = []
        return sorted(out, key=lambda e: e[2])


# -- bounded plot series --------------------------------------------------------------------------
class Decimated:
    """At most ``2 · max_points`` rows of a stream: every ``stride``-th row, the stride doubling
    (and every other kept row dropped) whenever the buffer fills.

    Rows come one at a time (:meth:`add`; :meth:`wants` or :meth:`skip_if_unwanted` first, so
    that a row not kept need not be built) or as blocks (:meth:`extend`); the kept rows are the
    same either way.
    """

    def __init__(self, width: int, max_points: int = PLOT_POINTS) -> None:
        self.width = width
        self.max_points = max_points
        self.rows: list = []
        self.stride = 1
        self.seen = 0

    def wants(self) -> bool:
        """Whether the next row will be kept (so a caller can skip decoding it)."""
        return self.seen % self.stride == 0

    def skip_if_unwanted(self) -> bool:
        """True, the next row counted as :meth:`skip`-ped, when it would not be kept; False
        (nothing counted) when it would."""
        if self.seen % self.stride:
            self.seen += 1
            return True
        return False

    def add(self, row) -> None:
        """The next row of the stream (kept or not)."""
        if self.seen % self.stride == 0:
            self.rows.append(row)
            if len(self.rows) >= 2 * self.max_points:
                self.rows = self.rows[::2]
                self.stride *= 2
        self.seen += 1

    def skip(self) -> None:
        """The next row of the stream, not kept (:meth:`wants` said so)."""
        self.seen += 1

    def extend(self, block: np.ndarray) -> None:
        """The next ``len(block)`` rows of the stream, as an array ``(k, width)``."""
        k, i = len(block), 0
        while i < k:
            off = (-self.seen) % self.stride  # rows before the next one kept
            if off >= k - i:
                break
            room = max(1, 2 * self.max_points - len(self.rows))
            idx = np.arange(i + off, k, self.stride)[:room]
            self.rows.extend(block[idx].tolist())
            if len(self.rows) < 2 * self.max_points:
                break
            self.rows = self.rows[::2]  # the buffer filled at row idx[-1]
            self.stride *= 2
            used = int(idx[-1]) + 1 - i
            self.seen += used
            i += used
        self.seen += k - i

    def array(self) -> np.ndarray:
        """The kept rows, ``(n, width)``."""
        return np.array(self.rows, dtype=float).reshape(-1, self.width)
