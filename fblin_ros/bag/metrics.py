"""Tracking metrics of the error telemetry and the commands, streamed in numpy blocks.

Per output ``i`` of the error state ``z`` (:class:`ErrorAccumulator`):

* RMS, max and final tracking error ``e_i``, settling time (the last time ``|e_i|`` left the
  band ``max(settle_abs, settle_fraction · |e_i(t0)|)``), control effort (RMS, max, ``∫u² dt``
  with the command held between samples) when input ``i`` drives output ``i``;
* the prediction of the designed linear error dynamics ``ż = A z`` — (10) for computed torque,
  (47) and (57) for the unicycle and the planar UAV — from the first sample,
  ``z(t) = expm(A (t − t0)) z0``, or for a sampled loop (``hold`` given) the designed ``A``
  discretized with the controller's hold at the data's own period,
  ``z_{k+1} = Φ_hold(Δt_k) z_k`` (:class:`fblin_ros.laws.hold.SampledLoop`): its RMS deviation
  from the measured error and the fit ``1 − ‖e − ê‖ / ‖e‖`` (1 = the loop is exactly the
  designed linear system, ≤ 0 = the prediction explains nothing; a model error, saturation or a
  sampling effect shows here);
* the closed-loop eigenvalues identified from the data (:mod:`fblin_ros.bag.identify`).

Per command input (:class:`EffortStats`): RMS, max ``|u|`` and ``∫u² dt``.

:func:`metrics_from_arrays` / :func:`metrics_from_z` compute the same metrics from in-memory
arrays (a :class:`fblin_ros.sim.Run`), so a bag can be checked against the run that produced it.
"""
from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np
import scipy.linalg

from fblin_ros.bag.identify import Identified, Identifier
from fblin_ros.bag.outages import MIN_GAP, OutageTracker
from fblin_ros.bag.streams import BATCH, CLOCK_JUMP, PLOT_POINTS, Decimated
from fblin_ros.laws.hold import HoldConfig
from fblin_ros.laws.sampled_loop import SampledLoop
from fblin_ros.sim import SETTLE_ABS, SETTLE_FRACTION


@dataclass
class InputMetrics:
    """One command input: RMS and max |u|, ``∫u² dt`` (held between samples), in command units."""

    name: str
    rms: float
    max_abs: float
    integral_u2: float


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
        self.series = Decimated(1 + m, plot_points)  # t − t_first [s], u

    def add_batch(self, t_ns: np.ndarray, u: np.ndarray) -> None:
        """One block: stamps [ns] (N,), commands (N, m)."""
        if u.shape[1] != self.m or not len(u):
            return
        if self.t_base_ns is not None:
            good = np.abs(t_ns - self.t_base_ns) * 1e-9 <= CLOCK_JUMP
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
        self.series.extend(np.column_stack([t - self._t_first, u]))

    def metrics(self, names: list[str]) -> list[InputMetrics]:
        """One :class:`InputMetrics` per input, named ``names``."""
        return [InputMetrics(names[j], float(math.sqrt(self.sum_u2[j] / self.n)),
                             float(self.max_u[j]), float(self.int_u2[j])) for j in range(self.m)]


class LinearPrediction:
    """``ẑ(t) = expm(A (t − t0)) z0`` along a stream of stamps, by exact per-step transitions
    ``ẑ_{k+1} = expm(A Δt_k) ẑ_k`` (one ``expm`` per distinct ``Δt``, cached).

    With ``sampled`` (and the loop's ``period`` [s]) the transitions are those of the sampled
    loop, ``Φ_hold(Δt_k)`` (:meth:`fblin_ros.laws.hold.SampledLoop.transition`); the first step
    holds the plain command (the controller had no period yet).
    """

    MAX_CACHED = 4096

    def __init__(self, A: np.ndarray, z0: np.ndarray, t0_ns: int, *,
                 sampled: SampledLoop | None = None, period: float | None = None) -> None:
        self.A = A
        self.z = z0.copy()
        self.t_ns = int(t0_ns)
        self.sampled = sampled if period is not None else None
        self.period = period
        self._first = True
        self._phi: dict[tuple[int, bool], np.ndarray] = {}

    def _phi_of(self, dt_ns: int) -> np.ndarray:
        key = (dt_ns, self._first)
        self._first = False
        F = self._phi.get(key)
        if F is None:
            if len(self._phi) > self.MAX_CACHED:
                self._phi.clear()
            dt = dt_ns * 1e-9
            F = self._phi[key] = (scipy.linalg.expm(self.A * dt) if self.sampled is None else
                                  self.sampled.transition(dt, self.period, first=key[1]))
        return F

    def at(self, t_ns: np.ndarray) -> np.ndarray:
        """``ẑ`` at every stamp [ns] of the block, ``(N, n_z)``."""
        out = np.empty((len(t_ns), len(self.z)))
        z, tp = self.z, self.t_ns
        for i, tk in enumerate(t_ns.tolist()):
            dt = tk - tp
            if dt > 0:  # a repeated or out-of-order stamp keeps the prediction
                z = self._phi_of(dt) @ z
                tp = tk
            out[i] = z
        self.z, self.t_ns = z, tp
        return out


def sampling_period(t_ns: np.ndarray, telemetry_every: int = 1) -> float | None:
    """The loop's period [s] from error-telemetry stamps [ns]: the median positive interval over
    ``telemetry_every`` (the controller published every that many states); None without one."""
    dts = np.diff(np.asarray(t_ns, dtype=np.int64))
    dts = dts[dts > 0]
    return None if not len(dts) else float(np.median(dts)) * 1e-9 / max(1, telemetry_every)


class ErrorAccumulator:
    """Streaming metrics of the error telemetry ``(t, z, u)``, fed in batches.

    Parameters
    ----------
    names : sequence of str
        Output names (``p`` of them).
    A : ndarray (n_z, n_z), optional
        Designed closed-loop matrix of ``ż = A z``; enables the prediction.
    hold : HoldConfig or str, optional
        The samples come from a sampled loop with this hold: the prediction is the sampled loop's
        (:class:`LinearPrediction`), at the period of the data's stamps (over
        ``telemetry_every``). None: the continuous ``expm(A t) z0``.
    telemetry_every : int
        The controller's ``telemetry_every`` (the error was published every that many states).
    n_z : int, optional
        Size of the error state ``z`` (default ``2 p``: ``z = (e, ė)``, stacked by derivative).
    out_cols, rate_cols : sequence of int, optional
        Columns of ``z`` holding ``e_i`` and ``ė_i`` (default ``0..p−1`` and ``p..2p−1``;
        ``rate_cols`` entries may be ``None`` for a first-order output).
    settle_fraction, settle_abs
        The settling band ``max(settle_abs, settle_fraction · |e_i(t0)|)``.
    plot_points : int
        Bound of the decimated plot series (:class:`fblin_ros.bag.streams.Decimated`).
    outage_min : float
        The shortest silence of the telemetry [s] reported as an outage
        (:class:`fblin_ros.bag.outages.OutageTracker`, in :attr:`outages`; stamps that jump
        back further are a restart, after which the time axis continues).
    """

    def __init__(self, names: Sequence[str], A: np.ndarray | None = None, *,
                 hold: HoldConfig | str | None = None, telemetry_every: int = 1,
                 n_z: int | None = None, out_cols: Sequence[int] | None = None,
                 rate_cols: Sequence[int | None] | None = None,
                 settle_fraction: float = SETTLE_FRACTION, settle_abs: float = SETTLE_ABS,
                 plot_points: int = PLOT_POINTS, outage_min: float = MIN_GAP) -> None:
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
        self.sampled = None if hold is None or A is None else SampledLoop(
            A, HoldConfig.of(hold), int(telemetry_every))
        #: the loop's period [s] measured from the stamps (sampled prediction only)
        self.period: float | None = None
        self.settle_fraction = settle_fraction
        self.settle_abs = settle_abs
        self.n = 0
        self.m: int | None = None  # command width
        self.t0: float | None = None  # [s]
        self.t0_ns: int | None = None
        self.z0: np.ndarray | None = None
        self.band: np.ndarray | None = None
        self.sum_e2 = np.zeros(p)
        self.max_e = np.zeros(p)
        self.last_exceed = np.full(p, -np.inf)
        self.last_row: tuple | None = None  # (t [s], u or None, e) of the last sample
        self.sum_u2 = None
        self.max_u = None
        self.int_u2 = None
        self.sum_dev2 = np.zeros(p)
        self.max_dev = np.zeros(p)
        self.prediction: LinearPrediction | None = None
        self.t_last_ns: int | None = None
        self.identifier = Identifier(nz)
        self.series = Decimated(1 + 3 * p, plot_points)  # t − t0, e, ė, ê
        self.u_series: Decimated | None = None
        self.outages = OutageTracker(outage_min)

    def add_batch(self, t_ns: np.ndarray, z: np.ndarray, u: np.ndarray | None,
                  log_ns: np.ndarray | None = None) -> None:
        """One batch: stamps [ns] (N,), error states ``z`` (N, n_z), commands ``u`` (N, m),
        and the receive times [ns] (N,) when known (they place the outages on the bag's
        clock)."""
        k = len(t_ns)
        if k == 0:
            return
        t_ns = self.outages.adjust(t_ns)  # continuous across restarts
        t = t_ns * 1e-9
        z = np.asarray(z, dtype=float)
        e = z[:, self.out_cols]
        ed = np.where(self.rate_cols >= 0, z[:, np.maximum(self.rate_cols, 0)], np.nan)
        if self.t0 is None:
            self.t0 = float(t[0])
            self.t0_ns = int(t_ns[0])
            self.z0 = z[0].copy()
            self.band = np.maximum(self.settle_abs, self.settle_fraction * np.abs(e[0]))
            self.identifier.z0 = self.z0
            if self.A is not None:
                if self.sampled is not None:
                    self.period = sampling_period(t_ns, self.sampled.telemetry_every)
                self.prediction = LinearPrediction(self.A, self.z0, self.t0_ns,
                                                   sampled=self.sampled, period=self.period)
        abs_e = np.abs(e)
        self.outages.add_batch(t_ns, t - self.t0, abs_e, self.band, log_ns)
        self.sum_e2 += np.einsum("ij,ij->j", e, e)
        np.maximum(self.max_e, abs_e.max(axis=0), out=self.max_e)
        exceed = abs_e > self.band
        any_ex = exceed.any(axis=0)
        if any_ex.any():
            idx = k - 1 - np.argmax(exceed[::-1], axis=0)
            self.last_exceed = np.where(any_ex, t[idx] - self.t0, self.last_exceed)
        has_u = u is not None and u.size
        if has_u:
            if self.m is None:
                self.m = u.shape[1]
                self.sum_u2 = np.zeros(self.m)
                self.max_u = np.zeros(self.m)
                self.int_u2 = np.zeros(self.m)
            has_u = u.shape[1] == self.m
            if has_u:
                self.sum_u2 += np.einsum("ij,ij->j", u, u)
                np.maximum(self.max_u, np.abs(u).max(axis=0), out=self.max_u)
                # ZOH: u_k held from t_k to t_{k+1}; the previous batch's last row ends here
                if self.last_row is not None and self.last_row[1] is not None:
                    self.int_u2 += self.last_row[1] ** 2 * (t[0] - self.last_row[0])
                if k > 1:
                    self.int_u2 += np.einsum("ij,ij,i->j", u[:-1], u[:-1], np.diff(t))
        pred = None
        if self.prediction is not None:
            pred = self.prediction.at(t_ns)[:, self.out_cols]
            dev = e - pred
            self.sum_dev2 += np.einsum("ij,ij->j", dev, dev)
            np.maximum(self.max_dev, np.abs(dev).max(axis=0), out=self.max_dev)
        self.identifier.add_batch(t_ns, z)
        self.n += k
        self.last_row = (float(t[-1]), u[-1].copy() if has_u else None, e[-1].copy())
        self.t_last_ns = int(t_ns[-1])
        # decimated series for plots: t − t0, e, ė, ê ; and t − t0, u
        rel = t - self.t0
        self.series.extend(np.column_stack(
            [rel, e, ed, pred if pred is not None else np.full((k, self.p), np.nan)]))
        if has_u:
            if self.u_series is None:
                self.u_series = Decimated(1 + self.m, self.series.max_points)
            self.u_series.extend(np.column_stack([rel, u]))

    def identified(self) -> Identified | None:
        """The closed-loop eigenvalues identified from the data (:mod:`.identify`)."""
        return self.identifier.result()

    def input_metrics(self, names: list[str]) -> list[InputMetrics]:
        """Effort of each command input carried by the error telemetry."""
        if self.m is None or not self.n:
            return []
        return [InputMetrics(names[j], float(math.sqrt(self.sum_u2[j] / self.n)),
                             float(self.max_u[j]), float(self.int_u2[j])) for j in range(self.m)]

    def metrics(self) -> list[OutputMetrics]:
        """One :class:`OutputMetrics` per output."""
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


def metrics_from_arrays(t: np.ndarray, e: np.ndarray, edot: np.ndarray,
                        u: np.ndarray | None = None, *, names: Sequence[str] | None = None,
                        A: np.ndarray | None = None, hold: HoldConfig | str | None = None,
                        settle_fraction: float = SETTLE_FRACTION,
                        settle_abs: float = SETTLE_ABS) -> list[OutputMetrics]:
    """The per-output metrics of in-memory samples (``t`` [s], ``e``, ``ė`` shape (N, p), ``u``
    shape (N, m)) — what :func:`fblin_ros.bag.analysis.analyze_bag` computes from a bag's error
    telemetry.

    ``t`` is rounded to integer nanoseconds, as a message stamp is.
    """
    e = np.atleast_2d(np.asarray(e, float))
    edot = np.atleast_2d(np.asarray(edot, float))
    names = list(names) if names is not None else [f"y{i}" for i in range(e.shape[1])]
    return metrics_from_z(t, np.hstack([e, edot]), u, names=names, A=A, hold=hold,
                          settle_fraction=settle_fraction, settle_abs=settle_abs)


def metrics_from_z(t: np.ndarray, z: np.ndarray, u: np.ndarray | None = None, *,
                   names: Sequence[str], A: np.ndarray | None = None,
                   hold: HoldConfig | str | None = None,
                   out_cols: Sequence[int] | None = None,
                   rate_cols: Sequence[int | None] | None = None,
                   settle_fraction: float = SETTLE_FRACTION, settle_abs: float = SETTLE_ABS
                   ) -> list[OutputMetrics]:
    """:func:`metrics_from_arrays` for any error state ``z`` (N, n_z): ``out_cols`` /
    ``rate_cols`` name the columns of ``e_i`` / ``ė_i`` (default ``z = (e, ė)``); ``hold``: the
    samples are a sampled loop's (a ``sim.Run`` of ``mode="sampled"``)."""
    z = np.atleast_2d(np.asarray(z, float))
    acc = ErrorAccumulator(list(names), A, hold=hold, n_z=z.shape[1], out_cols=out_cols,
                           rate_cols=rate_cols, settle_fraction=settle_fraction,
                           settle_abs=settle_abs)
    t_ns = np.round(np.asarray(t, float) * 1e9).astype(np.int64)
    for s in range(0, len(t_ns), BATCH):
        sl = slice(s, s + BATCH)
        acc.add_batch(t_ns[sl], z[sl], None if u is None else np.asarray(u, float)[sl])
    return acc.metrics()
