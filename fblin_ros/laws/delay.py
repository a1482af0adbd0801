"""Late, repeated and out-of-order states: the stamp monitor, delay compensation, delay margin.

A real link delivers the state late (its age: receive time − header stamp), sometimes twice,
sometimes out of order, and a restarted sim or a looped bag sends stamps that jump back. What a
controller does about it, ROS-free (the node, :mod:`fblin_ros.ros.controller_node`, calls these):

* :class:`StampMonitor` sorts each stamp: ``NEW`` (newer than every accepted one), ``DUPLICATE``
  (equal to the newest: not acted on again), ``OUT_OF_ORDER`` (older, by less than
  ``reset_jump``: dropped) or ``RESET`` (older by ``reset_jump`` or more: the clock was reset —
  restart the reference clock and the compensators). It keeps the age and stamp-gap statistics
  the diagnostics report.
* :class:`DelayCompensator` (``delay_compensation: predict``) predicts the state forward by its
  measured age with the controller's own model — :class:`fblin_ros.laws.hold.Predictor`, the one
  predictor — under the commands actually sent in that interval (piecewise constant, each from
  the time it was sent), so the law acts on the state *now* rather than on the state of
  ``age`` seconds ago. A sampled plant takes a command on its own sample grid, so the horizon
  is the age in whole state periods (``grid``): ``sample`` — rounded down, a plant that
  integrates each period with the newest command (fblin_ros's sims: a command arriving within
  ``[kT, (k+1)T)`` acts over that period); ``next_sample`` — rounded up, a driver that latches
  the command at its next cycle; ``none`` — the age itself. Predicting the raw age against a
  sampled plant misplaces every command by the fraction of a period the link adds (a 2.3 ms age
  for a command that acts from 2 ms: 0.3 ms of feed-forward in the wrong place each state).
* :func:`delayed_transition` / :func:`delay_margin`: the designed error chains ``ż = A z``
  sampled every ``T`` with the command applied ``τ`` late (``τ = (d + f) T``, any real delay:
  the modified z-transform of the held chain), and the largest ``τ`` for which that sampled loop
  stays stable (spectral radius < 1) — the delay margin of a set of gains.
"""
from __future__ import annotations

import math
from collections import deque

import numpy as np

from fblin_ros.laws.hold import chain_split
from fblin_ros.laws.predictor import Predictor

#: the sample grids a delayed command is taken on (:class:`DelayCompensator`)
GRIDS = ("sample", "next_sample", "none")

#: :meth:`StampMonitor.classify` results
NEW, DUPLICATE, OUT_OF_ORDER, RESET = "new", "duplicate", "out_of_order", "reset"


class StampMonitor:
    """Sorts state stamps (module docstring) and keeps the age and gap statistics.

    Parameters
    ----------
    reset_jump : float [s], > 0
        A stamp this far or further behind the newest accepted one is a reset of the sender's
        clock (sim restart, bag looped), not a late message.
    """

    def __init__(self, reset_jump: float = 0.5) -> None:
        if not (math.isfinite(reset_jump) and reset_jump > 0):
            raise ValueError(f"stamp_reset must be a number of seconds > 0, got {reset_jump}")
        self.reset_jump = float(reset_jump)
        self.newest: float | None = None
        self.counts = {DUPLICATE: 0, OUT_OF_ORDER: 0, RESET: 0}
        self.age: float | None = None  # the last accepted state's age [s]
        self.gap: float | None = None  # the last accepted stamp interval [s]
        self.window_reset()

    def classify(self, stamp: float) -> str:
        """``NEW``, ``DUPLICATE``, ``OUT_OF_ORDER`` or ``RESET`` for ``stamp`` [s] (counted; a
        ``NEW`` or ``RESET`` stamp still has to be :meth:`accept`-ed)."""
        newest = self.newest
        if newest is None or stamp > newest:
            return NEW
        kind = DUPLICATE if stamp == newest else (
            RESET if newest - stamp >= self.reset_jump else OUT_OF_ORDER)
        self.counts[kind] += 1
        if kind == RESET:
            self.newest = None
        return kind

    def accept(self, stamp: float, age: float) -> None:
        """A state acted on: its stamp [s] and age [s] (receive time − stamp)."""
        if self.newest is not None:
            gap = stamp - self.newest
            self.gap = gap
            self.gap_max = max(self.gap_max, gap)
        self.newest = stamp
        self.age = age
        self.age_max = max(self.age_max, age)
        self.age_sum += age
        self.n += 1

    def window_reset(self) -> None:
        """Start a new statistics window (after each diagnostics report)."""
        self.age_max = -math.inf
        self.gap_max = 0.0
        self.age_sum = 0.0
        self.n = 0

    def values(self) -> dict[str, float | int]:
        """The diagnostics' key/values: the last age, the window's mean and max age, its largest
        stamp gap [s], and the counters; the window restarts."""
        out = {"state_age": self.age if self.age is not None else math.nan,
               "state_age_mean": self.age_sum / self.n if self.n else math.nan,
               "state_age_max": self.age_max if self.n else math.nan,
               "stamp_gap_max": self.gap_max,
               "duplicate_states": self.counts[DUPLICATE],
               "out_of_order_states": self.counts[OUT_OF_ORDER],
               "stamp_resets": self.counts[RESET]}
        self.window_reset()
        return out


class DelayCompensator:
    """The state predicted forward by its age with the controller's model (module docstring).

    Parameters
    ----------
    model
        The controller's ``prediction_model()`` (a ``sim.py`` plant interface).
    max_age : float [s], > 0
        Older states are not predicted (:meth:`predict` returns them as they are and says so):
        an age beyond it means the stamps are not on the receiver's clock, or the link is lost.
    stages : {1, 2, 4}
        Runge–Kutta stages of each step (constant-command segments, split into steps of at
        most :attr:`MAX_STEP`).
    """

    #: commands remembered (each predicted segment is one)
    HISTORY = 64
    #: the longest Runge–Kutta step of a prediction [s]
    MAX_STEP = 0.002
    #: ages whose median places a grid horizon (:meth:`horizon`)
    AGE_WINDOW = 15

    def __init__(self, model, max_age: float = 0.5, stages: int = 2,
                 grid: str = "sample") -> None:
        if grid not in GRIDS:
            raise ValueError(f"grid must be one of {list(GRIDS)}, got {grid!r}")
        self.predictor = Predictor(model, stages=stages, max_horizon=max_age)
        self.max_age = float(max_age)
        self.grid = grid
        self._sent: deque[tuple[float, np.ndarray]] = deque(maxlen=self.HISTORY)
        self._ages: deque[float] = deque(maxlen=self.AGE_WINDOW)

    def reset(self) -> None:
        self._sent.clear()
        self._ages.clear()

    def record(self, t_sent: float, u: np.ndarray) -> None:
        """A command sent at controller time ``t_sent`` [s] (it acts from then on)."""
        self._sent.append((float(t_sent), np.array(u, dtype=float)))

    def horizon(self, age: float, period: float | None = None) -> float | None:
        """How far to predict a state of this age [s]: ``max(age, 0)``, or on a grid the median
        of the last :attr:`AGE_WINDOW` ages in whole periods (``period``) as :attr:`grid` says
        (the age itself while the period is not known), or None beyond ``max_age`` (not
        compensated)."""
        if not math.isfinite(age) or age > self.max_age:
            return None
        h = max(age, 0.0)
        if self.grid != "none":
            ages = self._ages
            ages.append(h)
            if period:
                # the slot from the median of the recent ages: the link's jitter moves single
                # ages across a period boundary where the commands' arrival does not follow
                s = sorted(ages)
                k = s[len(s) // 2] / period
                # a stamp's round-off must not move a whole-period age to the period before
                k = math.floor(k + 1e-6) if self.grid == "sample" else math.ceil(k - 1e-6)
                h = k * period
        return h

    def predict(self, t: float, x: np.ndarray, xi: np.ndarray, h: float) -> np.ndarray:
        """The state at ``t + h`` [s] from the state ``x`` at ``t``, under the commands sent.

        Before any command has been sent the state is returned unchanged (nothing is known of
        what acts on the plant)."""
        sent = self._sent
        if h <= 0.0 or not sent:
            return x
        end = t + h
        # the commands in time order: a horizon on a sample grid moves by whole periods, so a
        # newer command may be recorded at an earlier time than the one before (the newer one
        # then acts from its time on)
        prior, later = None, []
        for ts, us in sent:
            if ts <= t:
                if prior is None or ts >= prior[0]:
                    prior = (ts, us)
            elif ts < end:
                later.append((ts, us))
        u = sent[0][1] if prior is None else prior[1]
        later.sort(key=lambda c: c[0])  # stable: of two at one time, the newer acts
        tc = t
        for ts, us in later:
            if ts > tc:
                x = self._segment(tc, x, xi, u, ts - tc)
                tc = ts
            u = us
        return self._segment(tc, x, xi, u, end - tc)

    def _segment(self, t, x, xi, u, h):
        """``u`` held over ``h``, in steps of at most :attr:`MAX_STEP`."""
        k = max(1, math.ceil(h / self.MAX_STEP - 1e-9))
        step = h / k
        pred = self.predictor
        for i in range(k):
            x, _ = pred.predict(t + i * step, x, xi, u, step)
        return x


# -- the delay margin of the sampled loop --------------------------------------------------------
def delayed_transition(A: np.ndarray, period: float, delay: float) -> np.ndarray:
    """The sampled loop of ``ż = A z`` (``A = A0 − B0 K``, :func:`~fblin_ros.laws.hold.chain_split`)
    with the command ``v_k = −K z_k`` computed from the state sampled at ``k T`` and applied from
    ``k T + delay`` until the next command arrives (zero-order hold).

    With ``delay = (d + f) T`` (``d`` whole periods, ``0 ≤ f < 1``) the interval
    ``[kT, (k+1)T)`` holds ``v_{k−d−1}`` for ``f T``, then ``v_{k−d}``; the state is
    ``(z_k, v_{k−1}, …, v_{k−d−1})`` and the matrix returned maps it one period on.
    ``delay = 0`` is the plain zero-order hold, ``E − Γ K``.
    """
    if not (math.isfinite(delay) and delay >= 0):
        raise ValueError(f"delay must be a number of seconds >= 0, got {delay}")
    A0, B0, K = chain_split(A)
    n, m = B0.shape
    d = int(math.floor(delay / period + 1e-12))
    f = delay / period - d

    import scipy.linalg  # the delay margin's analysis, not a node's start-up

    def held(step):
        aug = np.zeros((n + m, n + m))
        aug[:n, :n] = A0 * step
        aug[:n, n:] = B0 * step
        e = scipy.linalg.expm(aug)
        return e[:n, :n], e[:n, n:]

    E, G = held(period)
    E2, G_late = held((1.0 - f) * period)  # the newer command, over the end of the interval
    G_early = G - G_late  # the older command, over the first f T (∫ expm(A0 s) B0 over the rest)
    slots = d + 1  # v_{k-1} … v_{k-d-1}
    N = n + slots * m
    Phi = np.zeros((N, N))
    Phi[:n, :n] = E
    # z_{k+1} = E z_k + Γ_late v_{k−d} + Γ_early v_{k−d−1}
    if d == 0:
        Phi[:n, :n] += -G_late @ K  # v_k = −K z_k, applied from f T
    else:
        Phi[:n, n + (d - 1) * m:n + d * m] += G_late
    Phi[:n, n + d * m:n + (d + 1) * m] += G_early
    # shift: new v_k = −K z_k into slot 0, v_{k−j} → slot j
    Phi[n:n + m, :n] = -K
    for j in range(1, slots):
        Phi[n + j * m:n + (j + 1) * m, n + (j - 1) * m:n + j * m] = np.eye(m)
    return Phi


def delayed_spectral_radius(A: np.ndarray, period: float, delay: float) -> float:
    """Spectral radius of :func:`delayed_transition` (< 1: the delayed sampled loop is stable)."""
    return float(np.max(np.abs(np.linalg.eigvals(delayed_transition(A, period, delay)))))


def delay_margin(A: np.ndarray, period: float, *, tol: float = 1e-6,
                 max_delay: float = 10.0) -> float:
    """The largest delay [s] for which the sampled loop of :func:`delayed_transition` is stable,
    to ``tol`` [s] (bisection from the first unstable delay found scanning upwards; ``inf`` when
    stable up to ``max_delay``). ``ValueError`` if the loop is unstable without delay.

    Independent blocks of ``A`` (decoupled chains: one per joint) are analysed one at a time and
    the smallest margin returned; equal blocks once."""
    A = np.asarray(A, dtype=float)
    seen: dict[bytes, float] = {}
    for idx in _blocks(A):
        block = A[np.ix_(idx, idx)]
        key = block.tobytes()
        if key not in seen:
            seen[key] = _block_margin(block, period, tol, max_delay)
    return min(seen.values())


def _blocks(A: np.ndarray) -> list[np.ndarray]:
    """Index sets of the independent diagonal blocks of ``A`` (connected components of its
    nonzero pattern)."""
    n = A.shape[0]
    parent = list(range(n))

    def find(i):
        while parent[i] != i:
            parent[i] = parent[parent[i]]
            i = parent[i]
        return i

    for i, j in zip(*np.nonzero(A)):
        ri, rj = find(int(i)), find(int(j))
        if ri != rj:
            parent[ri] = rj
    groups: dict[int, list[int]] = {}
    for i in range(n):
        groups.setdefault(find(i), []).append(i)
    return [np.array(g) for g in groups.values()]


def _block_margin(A, period, tol, max_delay) -> float:
    if delayed_spectral_radius(A, period, 0.0) >= 1.0:
        raise ValueError("the sampled loop is unstable without delay: no delay margin")
    lo, step = 0.0, period
    hi = None
    while lo < max_delay:
        cand = lo + step
        if delayed_spectral_radius(A, period, cand) >= 1.0:
            hi = cand
            break
        lo = cand
        step = min(step * 2.0, 0.01)
    if hi is None:
        return math.inf
    while hi - lo > tol:
        mid = 0.5 * (lo + hi)
        if delayed_spectral_radius(A, period, mid) >= 1.0:
            hi = mid
        else:
            lo = mid
    return lo


def continuous_delay_margin(kp: float, kd: float) -> tuple[float, float]:
    """``(τ, ω_c)``: the delay margin [s] of one joint's continuous loop ``ë = −k_p e(t − τ) −
    k_d ė(t − τ)`` — its phase margin ``atan(k_d ω_c / k_p)`` over the crossover
    ``ω_c² = (k_d² + sqrt(k_d⁴ + 4 k_p²))/2`` [rad/s] — the limit of :func:`delay_margin` as
    ``T → 0``."""
    wc = math.sqrt(0.5 * (kd * kd + math.sqrt(kd ** 4 + 4.0 * kp * kp)))
    return math.atan2(kd * wc, kp) / wc, wc
