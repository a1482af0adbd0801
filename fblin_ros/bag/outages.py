"""Where a recorded loop was not running, and how it came back: the outages of its error
telemetry, streamed in numpy blocks.

An **outage** is an interval with no error sample longer than ``max(min_gap, 10 ×`` the
telemetry's nominal period ``)`` — the controller dead or restarting, the link cut, a stall of
the machine — or a **restart**: the stamps jump back by more than ``min_gap`` (a sim restarted
from ``t = 0``, a looped bag). For each one :class:`OutageTracker` keeps

* where it starts on the accumulator's time axis (``t − t0`` [s], the axis of the plots) and on the
  bag's receive clock (seconds from its first message, the axis of ``/diagnostics`` episodes),
* its length (for a restart: how far the stamps jumped back, negative),
* ``max_i |e_i|`` at the last sample before and the first sample after, its peak from there
  until every ``|e_i|`` is back inside its settling band, and how long that took (``None``: not
  before the bag ended or the next outage began).

After a restart the time axis continues from the last sample before it (one nominal period
later), so the metrics and plots of a restarted run read as one run; the report says where.

ROS-free and fed blocks (:meth:`OutageTracker.add_batch`), so a long bag costs bounded memory:
at most :attr:`OutageTracker.MAX` outages are kept, the rest counted.
"""
from __future__ import annotations

from dataclasses import asdict, dataclass, field
from typing import Any

import numpy as np

#: the shortest silence reported as an outage [s] unless told otherwise (``fblin analyze
#: --outage``): a hundred steps of a 1 kHz loop, a second of a 100 Hz one at 10 periods
MIN_GAP = 0.1


@dataclass
class Outage:
    """One outage of the error telemetry (see the module)."""

    kind: str  # "gap" or "restart"
    start: float  # [s] the last sample before, on the time axis t − t0
    length: float  # [s] to the first sample after (restart: the jump back, < 0)
    log_start: float | None  # [s] the last sample's receive time from the bag's first message
    log_length: float | None  # [s] receive time between the two samples
    error_before: float  # max_i |e_i| at the last sample before
    error_after: float  # max_i |e_i| at the first sample after
    peak_error: float  # max_i |e_i| from the first sample after until back in the band
    recovered_after: float | None  # [s] from the first sample after until back in the band
    diagnostics: list[str] = field(default_factory=list)  # ERROR episodes overlapping it

    def to_dict(self) -> dict[str, Any]:
        return asdict(self)


class OutageTracker:
    """The outages of one stream of error samples (see the module).

    Parameters
    ----------
    min_gap : float
        The shortest silence [s] reported (see :data:`MIN_GAP`); also the smallest jump back
        taken as a restart (a smaller one is a reordered sample, counted in
        :attr:`out_of_order`).
    """

    MAX = 1000

    def __init__(self, min_gap: float = MIN_GAP) -> None:
        if not min_gap > 0:
            raise ValueError(f"min_gap must be > 0 s, got {min_gap}")
        self.min_gap_ns = int(round(min_gap * 1e9))
        self.threshold_ns: int | None = None  # max(min_gap, 10 nominal periods), once known
        self.step_ns: int | None = None  # the nominal period [ns]
        self.outages: list[Outage] = []
        self.dropped = 0  # outages beyond MAX, counted only
        self.out_of_order = 0  # samples stamped before the one before them (not a restart)
        self.offset_ns = 0  # added to the stamps after the restarts so far
        self._last_raw: int | None = None
        self._last_t: float | None = None
        self._last_log: int | None = None
        self._last_emax = 0.0
        self._open: tuple[Outage, float] | None = None  # (outage, t of its first sample after)
        self._prev_ns: int | None = None  # the last adjusted stamp
        self._jumps = np.empty(0, dtype=np.int64)  # rows of the block that jumped back
        self._raw_d = np.empty(0, dtype=np.int64)  # the block's raw stamp intervals

    def adjust(self, t_ns: np.ndarray) -> np.ndarray:
        """The block's stamps [ns] on the continuous time axis: after a jump back by more than
        ``min_gap`` the stamps continue one nominal period after the last one. Call once per
        block, before :meth:`add_batch` with the same block."""
        t_ns = np.asarray(t_ns, dtype=np.int64)
        k = len(t_ns)
        if not k:
            return t_ns
        prev = self._last_raw if self._last_raw is not None else int(t_ns[0])
        d = np.diff(t_ns, prepend=np.int64(prev))
        if self.step_ns is None:
            pos = d[d > 0]
            self.step_ns = int(np.median(pos)) if len(pos) else 1_000_000
            self.threshold_ns = max(self.min_gap_ns, 10 * self.step_ns)
        self.out_of_order += int(np.count_nonzero((d < 0) & (d >= -self.min_gap_ns)))
        jumps = np.flatnonzero(d < -self.min_gap_ns)
        self._jumps = jumps
        self._raw_d = d
        self._last_raw = int(t_ns[-1])
        if not len(jumps):
            return t_ns + self.offset_ns if self.offset_ns else t_ns
        add = np.zeros(k, dtype=np.int64)
        add[jumps] = -d[jumps] + self.step_ns
        offsets = self.offset_ns + np.cumsum(add)
        self.offset_ns = int(offsets[-1])
        return t_ns + offsets

    def add_batch(self, t_ns: np.ndarray, t_rel: np.ndarray, abs_e: np.ndarray,
                  band: np.ndarray, log_ns: np.ndarray | None = None) -> None:
        """One block: the adjusted stamps [ns] (:meth:`adjust`), the same as ``t − t0`` [s],
        ``|e|`` (N, p), the settling band (p,), and the receive times [ns] when known
        (:attr:`Outage.log_start` is then the receive time [s] until :meth:`rebase`)."""
        k = len(t_ns)
        if not k:
            return
        prev_t = self._last_t
        d = np.diff(t_ns, prepend=np.int64(t_ns[0] if prev_t is None else self._prev_ns))
        gaps = np.flatnonzero(d > self.threshold_ns)
        jumps = set(self._jumps.tolist())
        events = sorted(set(gaps.tolist()) | jumps)
        if prev_t is None:
            events = [j for j in events if j > 0]
        emax = abs_e.max(axis=1) if abs_e.shape[1] else np.zeros(k)
        inside = (abs_e <= band).all(axis=1)
        pos = 0
        for j in events + [k]:
            if self._open is not None:
                self._follow(pos, j, inside, emax, t_rel)
            if j == k:
                break
            before_t = float(t_rel[j - 1]) if j else prev_t
            before_e = float(emax[j - 1]) if j else self._last_emax
            log_start = log_len = None
            if log_ns is not None:
                lb = int(log_ns[j - 1]) if j else self._last_log
                if lb is not None:
                    log_start = lb * 1e-9
                    log_len = (int(log_ns[j]) - lb) * 1e-9
            restart = j in jumps
            out = Outage(kind="restart" if restart else "gap", start=before_t,
                         length=float(self._raw_d[j]) * 1e-9 if restart else
                         float(t_rel[j]) - before_t,
                         log_start=log_start, log_length=log_len, error_before=before_e,
                         error_after=float(emax[j]), peak_error=0.0, recovered_after=None)
            if len(self.outages) < self.MAX:
                self.outages.append(out)
                self._open = (out, float(t_rel[j]))
            else:
                self.dropped += 1
                self._open = None
            pos = j
        self._last_t = float(t_rel[-1])
        self._prev_ns = int(t_ns[-1])
        self._last_emax = float(emax[-1])
        if log_ns is not None:
            self._last_log = int(log_ns[-1])

    def rebase(self, log0_ns: int | None) -> None:
        """Receive times from the bag's first message (``log0_ns``) rather than the epoch."""
        if log0_ns is None:
            return
        for o in self.outages:
            if o.log_start is not None:
                o.log_start = (round(o.log_start * 1e9) - log0_ns) * 1e-9

    def _follow(self, a: int, b: int, inside: np.ndarray, emax: np.ndarray,
                t_rel: np.ndarray) -> None:
        """The open outage over rows ``a..b−1``: its peak, and whether it recovered there."""
        if b <= a:
            return
        out, t_after = self._open
        seg = inside[a:b]
        if seg.any():
            i = int(np.argmax(seg))
            out.peak_error = max(out.peak_error, float(emax[a:a + i + 1].max()))
            out.recovered_after = float(t_rel[a + i]) - t_after
            self._open = None
        else:
            out.peak_error = max(out.peak_error, float(emax[a:b].max()))


def attach_episodes(outages: list[Outage], episodes, margin: float = 0.05) -> None:
    """Name, on each outage, the ``/diagnostics`` ERROR episodes (``(name, message, start,
    length)``, receive time from the bag's first message [s]; length None while open at the end)
    that overlap it on the receive clock, ``margin`` [s] either side (a watchdog acts at the
    end of its timeout, inside the silence it reports)."""
    for o in outages:
        if o.log_start is None:
            continue
        a, b = o.log_start - margin, o.log_start + max(o.log_length or 0.0, 0.0) + margin
        for name, message, start, length in episodes:
            end = float("inf") if length is None else start + length
            if start <= b and end >= a:
                o.diagnostics.append(f"{name}: {message}")
