"""One handler per topic role of a bag, for the streaming pass of
:func:`fblin_ros.bag.analysis.analyze_bag`: each takes the messages of its topic,
``add(t_log, data)`` (receive time [ns], CDR bytes), in file order.

* :class:`ErrorRole` — ``<controller>/error`` → :class:`fblin_ros.bag.metrics.ErrorAccumulator`;
* :class:`CommandRole` — the command topic → :class:`fblin_ros.bag.metrics.EffortStats`;
* :class:`ReferenceRole` — ``<controller>/reference`` → a decimated plot series;
* :class:`DiagnosticsRole` — ``/diagnostics`` → :class:`fblin_ros.bag.streams.FlagTimes`;
* :class:`Timing` — the receive times of every topic, a chunk at a time →
  :class:`fblin_ros.bag.streams.TopicStats`.
"""
from __future__ import annotations

from collections.abc import Callable

import numpy as np

from fblin_ros.bag import cdr
from fblin_ros.bag.contracts import ErrorLayout, LoopTopics, array_layout, joint_state_layout
from fblin_ros.bag.metrics import EffortStats, ErrorAccumulator
from fblin_ros.bag.outages import MIN_GAP
from fblin_ros.bag.reader import BagReader
from fblin_ros.bag.streams import BATCH, Decimated, ErrorEpisodes, FlagTimes, TopicStats
from fblin_ros.laws.hold import HoldConfig
from fblin_ros.laws.sampled_loop import SampledLoop
from fblin_ros import topics


class ErrorRole:
    """``<controller>/error`` → rows ``(t_ns, z, u)`` → :class:`ErrorAccumulator`, in batches.

    The first message fixes the layout (and ``A``, from ``closed_loop`` when not given: a matrix,
    or a :class:`~fblin_ros.laws.hold.SampledLoop` naming the hold of a sampled loop too); the
    second decides the time base: header stamps, or receive times when the stamps do not
    advance (unstamped telemetry). JointState messages after that are kept undecoded and read a
    block at a time (:meth:`fblin_ros.bag.cdr.JointStateDecoder.decode_batch`); a block with a
    message of another layout is decoded message by message, a malformed one (another size)
    counted in the topic's timing only.
    """

    def __init__(self, topic: str, msg_type: str, roles: LoopTopics, notes: list[str], *,
                 A: np.ndarray | None,
                 closed_loop: Callable[[LoopTopics, list[str]],
                                       np.ndarray | SampledLoop | None] | None,
                 settle_fraction: float, settle_abs: float, plot_points: int,
                 hold: HoldConfig | str | None = None, outage_min: float | None = None
                 ) -> None:
        self.topic = topic
        self.is_array = msg_type == topics.FLOAT_ARRAY_TYPE  # the model controller's [t, z…]
        self.roles, self.notes = roles, notes  # notes: where what is not analysed is said
        self.A, self.closed_loop, self.hold = A, closed_loop, hold
        self.settle = dict(settle_fraction=settle_fraction, settle_abs=settle_abs,
                           plot_points=plot_points)
        if outage_min is not None:
            self.settle["outage_min"] = outage_min
        self.decoder = cdr.JointStateDecoder()
        self.layout: ErrorLayout | None = None
        self.acc: ErrorAccumulator | None = None
        self.active = True
        self.takes_commands = False  # the command topic's effort is wanted (no effort here)
        self.time_base: str | None = None  # "stamp" (header stamps) or "log" (receive times)
        self.first_stamp: int | None = None  # [ns], on the time base
        self.first_log: int | None = None
        self.t_max_stamp: int | None = None
        self.rows_t: list[int] = []  # rows decoded one by one, not yet in a piece
        self.rows_log: list[int] = []  # their receive times
        self.rows: list[tuple] = []
        #: (t_ns, rows, log_ns) of this batch
        self.pieces: list[tuple[np.ndarray, np.ndarray, np.ndarray]] = []
        self.pending = 0  # rows in this batch
        self.raw: list[bytes] | None = None  # undecoded messages (once the time base is known)
        self.raw_t: list[int] = []

    def add(self, t_log: int, data: bytes) -> None:
        """One message received at ``t_log`` [ns]."""
        raw = self.raw
        if raw is not None:
            raw.append(data)
            self.raw_t.append(t_log)
            if len(raw) + self.pending >= BATCH:
                self._decode_raw()
        elif self.active:
            self._one(t_log, data)

    def _start(self) -> bool:
        """At the first message: the accumulator for the layout, or False (no error metrics)."""
        layout = self.layout
        if not isinstance(layout, ErrorLayout):
            self.notes.append(f"{self.topic}: {layout or 'unknown layout'}; no error metrics")
            self.active, self.layout, self.takes_commands = False, None, True
            return False
        A, hold, every = self.A, self.hold, 1
        if A is None and self.closed_loop is not None:
            A = self.closed_loop(self.roles, layout.names)
        if isinstance(A, SampledLoop):
            A, hold, every = A.A, A.hold, A.telemetry_every
        if A is not None and np.shape(A) != (layout.n_z, layout.n_z):
            self.notes.append(f"closed-loop matrix of shape {np.shape(A)} does not fit the error "
                              f"state z of size {layout.n_z}; no prediction")
            A = None
        self.acc = ErrorAccumulator(layout.names, A, hold=hold, telemetry_every=every,
                                    n_z=layout.n_z, out_cols=layout.out_cols,
                                    rate_cols=layout.rate_cols, **self.settle)
        self.takes_commands = layout.n_u == 0
        return True

    def _one(self, t_log: int, data: bytes) -> None:
        """Decode one message and append its row."""
        if self.is_array:
            label, values = cdr.float64_multi_array_labeled(data)
            if self.layout is None:
                self.layout = array_layout(label, len(values))
            if self.acc is None and not self._start():
                return
            stamp = int(round(values[0] * 1e9)) if values else 0
            row = values[1:]
        else:
            stamp, names, pos, vel, eff = self.decoder(data)
            if self.layout is None:
                self.layout = joint_state_layout(names, len(pos), len(vel), len(eff))
            if self.acc is None and not self._start():
                return
            row = self.layout.row(pos, vel, eff)
        if len(row) != self.layout.width:
            return  # a malformed sample (size changed); counted in the topic stats only
        if self.time_base is None and self.first_stamp is not None:
            # unstamped telemetry (stamps that do not advance): use receive times instead
            self.time_base = "log" if stamp == self.rows_t[0] else "stamp"
            if self.time_base == "log":
                self.rows_t[0] = self.first_stamp = self.first_log
                self.notes.append(f"{self.topic}: header stamps do not advance; times are "
                                  "receive times")
            if not self.is_array:
                self.raw = []
        if self.time_base == "log":
            stamp = t_log
        if self.first_log is None:
            self.first_log = t_log
        self.rows_t.append(stamp)
        self.rows_log.append(t_log)
        self.rows.append(row)
        self.pending += 1
        if self.first_stamp is None:
            self.first_stamp = stamp
        if self.t_max_stamp is None or stamp > self.t_max_stamp:
            self.t_max_stamp = stamp
        if self.pending >= BATCH:
            self.flush()

    def _decode_raw(self) -> None:
        """The undecoded messages: as one block when they share the cached layout, else one by
        one."""
        raw, raw_t = self.raw, self.raw_t
        if not raw:
            return
        block = self._block(raw, raw_t)
        if block is None:
            for t_log, data in zip(raw_t, raw):
                self._one(t_log, data)
        else:
            self._piece()
            self.pieces.append(block)
            self.pending += len(block[0])
            top = int(block[0].max())
            if top > self.t_max_stamp:
                self.t_max_stamp = top
            if self.pending >= BATCH:
                self.flush()
        raw.clear()
        raw_t.clear()

    def _block(self, raw: list[bytes], raw_t: list[int]):
        """``(t_ns, rows)`` of messages that all have the layout of the first one, or None."""
        got = self.decoder.decode_batch(raw)
        if got is None:
            return None
        stamps, values = got
        a, b, c = self.decoder.counts
        lay = self.layout
        if a + b + c != lay.width or (lay.perm is not None and a + b != len(lay.perm)):
            return None  # the layout changed: one by one, as the messages come
        if lay.perm is not None:
            values = np.hstack([values[:, :a + b][:, list(lay.perm)], values[:, a + b:]])
        logs = np.array(raw_t, dtype=np.int64)
        if self.time_base == "log":
            stamps = logs
        return stamps, values, logs

    def _piece(self) -> None:
        if self.rows:
            self.pieces.append((np.array(self.rows_t, dtype=np.int64),
                                np.array(self.rows, dtype=float).reshape(len(self.rows), -1),
                                np.array(self.rows_log, dtype=np.int64)))
            self.rows_t, self.rows, self.rows_log = [], [], []

    def flush(self) -> None:
        """Hand the batch's rows to the accumulator."""
        self._piece()
        if not self.pieces:
            return
        t_ns = np.concatenate([p[0] for p in self.pieces])
        rows = np.vstack([p[1] for p in self.pieces])
        logs = np.concatenate([p[2] for p in self.pieces])
        nz = self.layout.n_z
        self.acc.add_batch(t_ns, rows[:, :nz], rows[:, nz:] if rows.shape[1] > nz else None,
                           logs)
        self.pieces, self.pending = [], 0

    def finish(self) -> None:
        """End of the bag: the last rows."""
        if self.raw:
            self._decode_raw()
        if self.acc is not None:
            self.flush()


class CommandRole:
    """The command topic → :class:`EffortStats`, while the error telemetry wants it (none
    recorded, or one without effort). ``unwanted()`` is called once the error telemetry is known
    to carry the effort (the command topic's payloads are not needed any more)."""

    def __init__(self, decode: Callable, error: ErrorRole | None, plot_points: int,
                 unwanted: Callable[[], None] | None = None) -> None:
        self.decode = decode
        self.error = error
        self.plot_points = plot_points
        self.unwanted = unwanted
        self.effort: EffortStats | None = None
        self.stamped = False
        self.rows_t: list[int] = []
        self.rows: list[tuple] = []

    def add(self, t_log: int, data: bytes) -> None:
        """One command message received at ``t_log`` [ns]."""
        if self.error is not None and not self.error.takes_commands:
            if self.error.acc is not None and self.unwanted is not None:
                self.unwanted()  # the telemetry carries the effort: for good
                self.unwanted = None
            return
        stamp, u = self.decode(data)
        self.stamped = stamp is not None
        self.rows_t.append(stamp if self.stamped else t_log)
        self.rows.append(u)
        if len(self.rows) >= BATCH:
            self.flush()

    def flush(self) -> None:
        """Hand the batch's commands to the effort statistics."""
        if not self.rows:
            return
        arr = np.array(self.rows, dtype=float)
        if self.effort is None:
            # stamped commands share the telemetry's clock; unstamped ones carry receive times
            first = self.error.first_stamp if self.error is not None else None
            self.effort = EffortStats(arr.shape[1], self.plot_points,
                                      t_base_ns=first if self.stamped else None)
        self.effort.add_batch(np.array(self.rows_t, dtype=np.int64), arr)
        self.rows_t, self.rows = [], []


class ReferenceRole:
    """``<controller>/reference`` (one-point JointTrajectory) → the decimated series
    ``(stamp_ns, y_d…)``; only the points the series keeps are decoded."""

    def __init__(self, plot_points: int) -> None:
        self.plot_points = plot_points
        self.series = Decimated(1, plot_points)  # resized when the first reference arrives
        self.width: int | None = None
        self.decode = cdr.TrajectoryPositionsDecoder()
        # stamps that jump back (a restart) continue from the last kept one, as the error
        # telemetry's do (fblin_ros.bag.outages), to within the series' decimation
        self.min_jump_ns = int(round(MIN_GAP * 1e9))
        self.offset_ns = 0
        self.last_ns: int | None = None

    def add(self, t_log: int, data: bytes) -> None:
        """One reference message."""
        if self.width is not None and self.series.skip_if_unwanted():
            return
        stamp, pos = self.decode(data)
        if self.width is None:
            self.width = len(pos)
            self.series = Decimated(1 + self.width, self.plot_points)
        if len(pos) == self.width:
            stamp += self.offset_ns
            if self.last_ns is not None and stamp < self.last_ns - self.min_jump_ns:
                self.offset_ns += self.last_ns - stamp
                stamp = self.last_ns
            self.last_ns = stamp
            self.series.add((stamp, *pos))


class DiagnosticsRole:
    """``/diagnostics`` → :class:`FlagTimes` (flag and level times, diagnostic value ranges)
    and :class:`ErrorEpisodes`."""

    def __init__(self) -> None:
        self.flags = FlagTimes()
        self.episodes = ErrorEpisodes()

    def add(self, t_log: int, data: bytes) -> None:
        """One DiagnosticArray (its header stamp is the time of the flags; its receive time
        that of the ERROR episodes)."""
        stamp, statuses = cdr.diagnostic_array(data)
        self.flags.add(stamp, statuses)
        self.episodes.add(t_log, statuses)
        if self.flags.run_end_ns is None and any(
                s[2].startswith(topics.RUN_END_STATUS) and s[0] == 0 for s in statuses):
            self.flags.run_end_ns = t_log


class Timing:
    """Receive times of every topic → its :class:`TopicStats` (and the progress bar)."""

    def __init__(self, stats: dict[str, TopicStats], reader: BagReader, bar=None) -> None:
        self.stats, self.reader, self.bar = stats, reader, bar

    def add(self, topic: str, times: list[int]) -> None:
        """The log times [ns] of ``topic`` in one chunk."""
        st = self.stats.get(topic)
        if st is None:
            st = self.stats[topic] = TopicStats(topic, self.reader.topics[topic].type)
        st.add_batch(times)
        if self.bar is not None:
            self.bar.update(len(times))
