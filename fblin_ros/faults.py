"""What a faulty link does to each message, ROS-free and seeded: the model the ``link_faults``
relay node (:mod:`fblin_ros.ros.link_faults_node`) applies to one topic.

For each message arriving at time ``t`` (seconds since the first one), in this order:

1. **outage** — inside a burst outage every message is lost. Bursts start as a Poisson process of
   ``burst_rate`` [1/s] (exponential gaps measured from the end of the previous burst), each
   ``burst_length`` s long; ``outages`` adds fixed ``(start, length)`` windows.
2. **frozen** — inside a freeze window (Poisson at ``freeze_rate`` [1/s], ``freeze_length`` s)
   the last message forwarded before the window is sent again instead (a sensor whose driver
   hangs and repeats its last reading, stamp included).
3. **drop** — lost with probability ``drop`` (independent, Bernoulli).
4. **delay** — released ``delay + j`` s after arrival, ``j`` the jitter: ``uniform`` on
   ``[−jitter, +jitter]`` (default), ``normal`` with standard deviation ``jitter``, or
   ``exponential`` with mean ``jitter`` (one-sided, a queue's tail); the total is clipped at 0.
   Messages keep their order (a release is never before the previous one) unless
   ``jitter_reorders`` is set, when each goes at its own time.
5. **reorder** — with probability ``reorder`` a message is held back and released just after
   the next one (a swap; released alone if no other message comes within ``reorder_hold`` s).
6. **duplicate** — with probability ``duplicate`` a second copy follows the message.
7. **noise** — Gaussian, standard deviation ``noise_std``, added to the ``noise_fields`` of every
   forwarded message (the node applies :meth:`LinkFaults.noise`).

All random draws come from one ``numpy.random.Generator`` seeded with ``seed``: a run with the
same arrival times makes the same decisions.
"""
from __future__ import annotations

import math
from dataclasses import dataclass, field

import numpy as np

#: jitter distributions (:class:`FaultConfig`)
JITTER_DISTRIBUTIONS = ("uniform", "normal", "exponential")


@dataclass(frozen=True)
class FaultConfig:
    """The faults of one link (module docstring); every default is a perfect link."""

    drop: float = 0.0
    burst_rate: float = 0.0
    burst_length: float = 0.0
    outages: tuple[tuple[float, float], ...] = ()
    freeze_rate: float = 0.0
    freeze_length: float = 0.0
    delay: float = 0.0
    jitter: float = 0.0
    jitter_distribution: str = "uniform"
    jitter_reorders: bool = False
    reorder: float = 0.0
    reorder_hold: float = 0.1
    duplicate: float = 0.0
    noise_std: float = 0.0
    noise_fields: tuple[str, ...] = ()
    seed: int = 0

    def __post_init__(self) -> None:
        for name in ("drop", "reorder", "duplicate"):
            v = getattr(self, name)
            if not (isinstance(v, (int, float)) and 0.0 <= v <= 1.0):
                raise ValueError(f"{name} must be a probability in [0, 1], got {v!r}")
        for name in ("burst_rate", "burst_length", "freeze_rate", "freeze_length", "delay",
                     "jitter", "reorder_hold", "noise_std"):
            v = getattr(self, name)
            if not (isinstance(v, (int, float)) and math.isfinite(v) and v >= 0.0):
                raise ValueError(f"{name} must be a number >= 0, got {v!r}")
        if self.jitter_distribution not in JITTER_DISTRIBUTIONS:
            raise ValueError(f"jitter_distribution must be one of {list(JITTER_DISTRIBUTIONS)}, "
                             f"got {self.jitter_distribution!r}")
        for w in self.outages:
            if len(w) != 2 or w[1] < 0:
                raise ValueError(f"an outage is (start, length >= 0) [s], got {w!r}")
        if self.noise_std > 0 and not self.noise_fields:
            raise ValueError("noise_std > 0 needs noise_fields (the message fields to disturb)")


@dataclass
class Decision:
    """What happens to one arriving message.

    Attributes
    ----------
    fate : str
        ``forward``, ``frozen`` (send the frozen message instead), ``burst`` or ``dropped``.
    release : float
        When to send it [s, the arrival clock] (``forward`` and ``frozen``).
    copies : int
        1, or 2 with a duplicate.
    held : bool
        Held back behind the next message (reordered): the node sends it right after that one.
    """

    fate: str
    release: float = 0.0
    copies: int = 1
    held: bool = False


@dataclass
class _Windows:
    """Poisson windows (bursts or freezes) plus fixed ones, generated as time advances."""

    rate: float
    length: float
    fixed: tuple[tuple[float, float], ...]
    rng: np.random.Generator
    next_start: float = field(default=math.nan)

    def active(self, t: float) -> bool:
        if any(s <= t < s + n for s, n in self.fixed):
            return True
        if self.rate <= 0.0 or self.length <= 0.0:
            return False
        if math.isnan(self.next_start):
            self.next_start = self.rng.exponential(1.0 / self.rate)
        while t >= self.next_start + self.length:  # that window is over: draw the next
            self.next_start += self.length + self.rng.exponential(1.0 / self.rate)
        return t >= self.next_start


class LinkFaults:
    """The stateful fault model of one link (module docstring)."""

    def __init__(self, config: FaultConfig) -> None:
        self.config = config
        self.rng = np.random.default_rng(config.seed)
        c = config
        self._bursts = _Windows(c.burst_rate, c.burst_length, tuple(c.outages), self.rng)
        self._freezes = _Windows(c.freeze_rate, c.freeze_length, (), self.rng)
        self._last_release = -math.inf
        self.counts = {k: 0 for k in ("received", "forwarded", "dropped", "burst", "frozen",
                                      "delayed", "reordered", "duplicated")}

    def decide(self, t: float) -> Decision:
        """The decision for a message arriving at ``t`` [s] (non-decreasing)."""
        c = self.config
        n = self.counts
        n["received"] += 1
        if self._bursts.active(t):
            n["burst"] += 1
            return Decision("burst")
        fate = "forward"
        if self._freezes.active(t):
            fate = "frozen"
        elif c.drop > 0.0 and self.rng.random() < c.drop:
            n["dropped"] += 1
            return Decision("dropped")
        delay = c.delay + self._jitter()
        release = t + max(delay, 0.0)
        if not c.jitter_reorders:
            release = max(release, self._last_release)
        self._last_release = max(self._last_release, release)
        held = c.reorder > 0.0 and self.rng.random() < c.reorder
        copies = 2 if c.duplicate > 0.0 and self.rng.random() < c.duplicate else 1
        n["frozen" if fate == "frozen" else "forwarded"] += 1
        n["delayed"] += release > t
        n["reordered"] += held
        n["duplicated"] += copies - 1
        return Decision(fate, release, copies, held)

    def _jitter(self) -> float:
        c = self.config
        j = c.jitter
        if j <= 0.0:
            return 0.0
        if c.jitter_distribution == "uniform":
            return float(self.rng.uniform(-j, j))
        if c.jitter_distribution == "normal":
            return float(self.rng.normal(0.0, j))
        return float(self.rng.exponential(j))

    def noise(self, size: int) -> np.ndarray:
        """``size`` Gaussian samples of ``noise_std`` (zeros without noise)."""
        s = self.config.noise_std
        return self.rng.normal(0.0, s, size) if s > 0.0 else np.zeros(size)
