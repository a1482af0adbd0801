"""Where a computed-torque bag's error comes from: the sampling, or the controller's model.

A computed-torque loop on an exact model is the designed ``ż = A z`` (10) up to the sampling:
the held command, the period. So the gap between a bag's error and the designed
``expm(A t) z0`` splits in two (:func:`attribute`):

* **what sampling explains**: the same controller (its URDF, gains, hold and reference, from the
  params file) closing the loop on *its own model* as the plant, sampled at the bag's period from
  the bag's first error ``z0`` (``fblin_ros.sim``, ``mode="sampled"``). Its deviation from
  ``expm(A t) z0`` is the sampling's: the held command, and the arm's own dynamics under it over
  a period. The designed ``A`` discretized alone (:class:`~fblin_ros.laws.sampled_loop.SampledLoop`,
  the report's prediction) misses the second. On the Panda with ``zoh``, an exact-model loop
  departs from it by 11× what it predicts.
* **the remainder**: the bag's error minus that loop's. This is what a right model would not
  have shown: the model's error (masses, inertias, payload, friction), and anything else the
  model lacks, such as saturation at the plant, delays or contacts.

When the remainder exceeds :data:`DOMINATES` times the sampling's part, the report says the
controller's model is off, and says how to identify it (``fblin identify``); unless the
remainder is within :data:`NOISE` times the measurement noise (its white part, from the
sample-to-sample steps: a wrong model's remainder is smooth), which is said instead.

The adaptive node's estimate (``~/xi``, a JointState named by parameter) is summarized by its
first and last values (:func:`estimate_summary`).
"""
from __future__ import annotations

from collections.abc import Mapping
from dataclasses import asdict, dataclass
from pathlib import Path
from typing import Any

import numpy as np
import scipy.linalg

from fblin_ros import topics as tp
from fblin_ros.bag import cdr
from fblin_ros.bag.contracts import telemetry_topic
from fblin_ros.bag.reader import BagReader

#: the longest stretch of a bag replayed on the exact model [s] (the replay costs about half
#: the sim time on a 7-DOF arm at 1 kHz)
WINDOW = 10.0
#: the remainder must exceed this many times the sampling's part to be called the model's
DOMINATES = 2.0
#: below this the remainder is round-off, whatever the ratio [rad or m]
FLOOR = 1e-9
#: a remainder within this many times the measurement noise (estimated from its sample-to-sample
#: steps) is the noise's: the max of thousands of Gaussian samples is about 4 σ
NOISE = 6.0
#: the recorded reference may differ from the params file's by this much [rad or m]
REFERENCE_TOLERANCE = 1e-6

IDENTIFY_HINT = ("record an excitation run (`reference.type: excitation`, "
                 "config/panda_identification.yaml) and `fblin identify` it")


@dataclass
class ModelGap:
    """How far a computed-torque bag's error is from ``expm(A t) z0``, and why (module
    docstring). Errors in the outputs' units (rad, or m for a prismatic joint), maxima over the
    first ``window`` seconds and the outputs."""

    window: float  # [s] of the bag compared
    hold: str
    period: float  # [s]
    gap: float  # max |e − expm(A t) z0|
    sampling: float  # max |e_exact − expm(A t) z0|: the same loop on its own model
    remainder: float  # max |e − e_exact|
    output: str  # the output with the largest remainder
    noise: float = 0.0  # the remainder's white part: max_i std(Δr_i)/√2

    @property
    def noisy(self) -> bool:
        """The remainder is within :data:`NOISE` times the measurement noise."""
        return self.remainder <= NOISE * self.noise

    @property
    def model_error(self) -> bool:
        """The remainder dominates: the controller's model is off."""
        return (self.remainder > FLOOR and self.remainder > DOMINATES * self.sampling
                and not self.noisy)

    @property
    def verdict(self) -> str:
        """``model``, ``noise`` (a remainder beyond the sampling's that is the measurement
        noise) or ``sampling``."""
        if self.model_error:
            return "model"
        return "noise" if self.remainder > DOMINATES * self.sampling else "sampling"

    def sentence(self) -> str:
        """The report's sentence."""
        head = (f"error vs the designed expm(A t) z0 over the first {self.window:.3g} s: max "
                f"{self.gap:.3g}; the same loop on the controller's own model, sampled at "
                f"T = {self.period:.4g} s with its {self.hold} hold, explains {self.sampling:.3g} "
                f"(sampling); the remainder is {self.remainder:.3g} ({self.output})")
        if self.model_error:
            return (f"{head}: **the controller's model is off** ({self.remainder:.3g} beyond "
                    f"what sampling explains): {IDENTIFY_HINT}")
        if self.verdict == "noise":
            return (f"{head}: the remainder is the measurement noise's (σ ≈ {self.noise:.3g} "
                    "from its sample-to-sample steps); a model error, if any, is below it")
        return f"{head}: the error is the sampling's, the model is not what limits it"

    def to_dict(self) -> dict[str, Any]:
        return {**asdict(self), "verdict": self.verdict}


def attribute(series: Mapping[str, np.ndarray], period: float | None, duration: float,
              values: Mapping[str, Any], *, window: float = WINDOW
              ) -> tuple[ModelGap | None, str | None]:
    """``(gap, None)``, or ``(None, why not)``: the attribution of a computed-torque bag's error
    (module docstring) from the analysis' decimated ``series`` (``error``: ``t − t0, e, ė, ê``;
    ``reference``: ``t − t0, q_d``; ``names``), the bag's ``period`` [s] and ``duration`` [s],
    and the ``computed_torque`` params section ``values``."""
    from fblin_ros.laws.adaptive import AdaptiveComputedTorqueController
    from fblin_ros.params.manipulator import computed_torque_from_params
    from fblin_ros.plants.manipulator import ManipulatorPlant
    from fblin_ros.sim import simulate

    err = series.get("error")
    if err is None or len(err) < 2 or not period:
        return None, "no sampled error telemetry to attribute"
    try:
        ctl = computed_torque_from_params(values)
    except (ValueError, FileNotFoundError) as exc:
        return None, f"the params file gives no controller to replay: {exc}"
    if isinstance(ctl, AdaptiveComputedTorqueController):
        return None, ("adaptive computed torque: no fixed model to attribute against (the "
                      "estimate is summarized instead)")
    model = ctl.model
    n = model.n
    names = [str(s) for s in series.get("names", [])]
    if sorted(names) != sorted(model.joint_names) or err.shape[1] < 1 + 2 * n:
        return None, (f"the error telemetry's outputs {names} are not the URDF's joints "
                      f"{list(model.joint_names)}")
    cols = [names.index(j) for j in model.joint_names]
    t = err[:, 0]
    e = err[:, 1:1 + n][:, cols]
    ed = err[:, 1 + n:1 + 2 * n][:, cols]
    ref = series.get("reference")
    if ref is not None and len(ref) and ref.shape[1] == 1 + n:
        qd = np.array([ctl.reference.derivatives(float(s))[0] for s in ref[:, 0]])
        off = float(np.max(np.abs(qd - ref[:, 1:][:, cols])))
        if off > REFERENCE_TOLERANCE:
            return None, (f"the recorded reference is not the params file's (by up to "
                          f"{off:.3g}: a blend, a live change, another reference_time): no "
                          "replay to attribute against")
    span = min(float(duration), float(t[-1]), window)
    keep = t <= span + 1e-12
    t, e, ed = t[keep], e[keep], ed[keep]
    d0 = ctl.reference.derivatives(0.0)
    x0 = np.concatenate([d0[0] + e[0], d0[1] + ed[0]])
    steps = max(1, int(round(span / period)))
    run = simulate(plant=ManipulatorPlant(model, effort_limit=False), controller=ctl, x0=x0,
                   t_final=steps * period, dt=period, mode="sampled", control_period=period)
    if not run.ok:
        return None, f"the replay on the controller's own model failed: {run.message}"
    exact = np.column_stack([np.interp(t, run.t, run.error[:, i]) for i in range(n)])
    A = ctl.closed_loop_matrix
    z0 = np.concatenate([e[0], ed[0]])
    designed = _designed(A, z0, t)[:, :n]
    r = e - exact
    remainder = np.abs(r).max(axis=0)
    worst = int(np.argmax(remainder))
    noise = float(np.max(np.std(np.diff(r, axis=0), axis=0))) / np.sqrt(2.0)
    return ModelGap(window=float(t[-1]), hold=ctl.hold, period=float(period),
                    gap=float(np.abs(e - designed).max()),
                    sampling=float(np.abs(exact - designed).max()),
                    remainder=float(remainder[worst]),
                    output=model.joint_names[worst], noise=noise), None


def _designed(A: np.ndarray, z0: np.ndarray, t: np.ndarray) -> np.ndarray:
    """``expm(A (t_k − t_0)) z0`` at every ``t_k``, by per-step transitions (one ``expm`` per
    distinct step, to the nanosecond)."""
    out = np.empty((t.size, z0.size))
    z = out[0] = z0
    cache: dict[int, np.ndarray] = {}
    for k in range(1, t.size):
        key = int(round((t[k] - t[k - 1]) * 1e9))
        F = cache.get(key)
        if F is None:
            F = cache[key] = scipy.linalg.expm(A * (key * 1e-9))
        z = out[k] = F @ z
    return out


@dataclass
class EstimateSummary:
    """The adaptive estimate ``~/xi`` of a bag: per parameter its first and last values."""

    topic: str
    messages: int
    duration: float  # [s] between the first and the last stamp
    names: list[str]
    first: list[float]
    last: list[float]

    def largest_changes(self, k: int = 8) -> list[tuple[str, float, float]]:
        """The ``k`` parameters that moved most, each change relative to
        ``max(|first|, |last|, 1e-3 · the largest |value|)`` (a parameter that starts at 0
        moved as much as one that doubled; a change far below every value is not a move)."""
        first, last = np.asarray(self.first), np.asarray(self.last)
        both = np.abs(np.concatenate([first, last]))
        floor = 1e-3 * float(np.nanmax(both)) if both.size and np.isfinite(both).any() else 0.0
        scale = np.maximum(np.maximum(np.abs(first), np.abs(last)), max(floor, 1e-300))
        rel = np.nan_to_num(np.abs(last - first) / scale, nan=-1.0)
        order = np.argsort(-rel, kind="stable")[:k]
        return [(self.names[i], float(first[i]), float(last[i])) for i in order]

    def to_dict(self) -> dict[str, Any]:
        return asdict(self)


def estimate_summary(bag: str | Path, controller: str | None) -> EstimateSummary | None:
    """The first and last ``/<controller>/xi`` of the bag, or None without that topic."""
    if not controller:
        return None
    topic = telemetry_topic(controller, tp.XI)
    reader = BagReader(bag)
    if topic not in reader.topics:
        return None
    first = last = None
    count = 0
    for m in reader.messages([topic], decode=False):
        if first is None:
            first = m.data
        last = m.data
        count += 1
    if first is None:
        return None
    s0, names, p0, _, _ = cdr.joint_state(first)
    s1, names1, p1, _, _ = cdr.joint_state(last)
    if list(names1) != list(names):
        p1 = [dict(zip(names1, p1)).get(k, float("nan")) for k in names]
    return EstimateSummary(topic, count, (s1 - s0) * 1e-9, [str(x) for x in names],
                           [float(x) for x in p0], [float(x) for x in p1])
