"""Benchmark modules for ``make bench`` (``python -m benchmarks`` from the repository's root):
each exposes ``run() -> list[Row]``. Not part of the installed package.
"""
from __future__ import annotations

import os
import time
from collections.abc import Callable
from dataclasses import dataclass

import numpy as np

#: the repository's root: child processes (``-m benchmarks._echo``) find this package from it
REPO = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))
if REPO not in os.environ.get("PYTHONPATH", "").split(os.pathsep):
    os.environ["PYTHONPATH"] = os.pathsep.join(
        p for p in (REPO, os.environ.get("PYTHONPATH", "")) if p)


@dataclass
class Row:
    """One printed figure: ``name``, ``value`` in ``unit``, and an optional target.

    ``target`` is a number in the same unit; ``better`` says whether lower or higher meets it.
    ``note`` names the baseline measured in the same run, if any.
    """

    name: str
    value: float
    unit: str
    target: float | None = None
    better: str = "lower"
    note: str = ""

    @property
    def met(self) -> bool | None:
        if self.target is None:
            return None
        return self.value <= self.target if self.better == "lower" else self.value >= self.target

    def _target_text(self) -> str:
        if self.target is None:
            return "—"
        return f"{'≤' if self.better == 'lower' else '≥'} {self.target:g} {self.unit}"

    def line(self) -> str:
        met = {True: "met", False: "MISSED", None: ""}[self.met]
        note = f"  ({self.note})" if self.note else ""
        return f"{self.name:<58} {self.value:>12.4g} {self.unit:<10} {self._target_text():<16} {met}{note}"

    def markdown(self) -> str:
        met = {True: "yes", False: "no", None: ""}[self.met]
        note = f" ({self.note})" if self.note else ""
        return f"| {self.name}{note} | {self.value:.4g} {self.unit} | {self._target_text()} | {met} |"


def time_call(fn: Callable[[], object], *, repeat: int = 7, number: int | None = None,
              min_time: float = 0.05) -> float:
    """Median over ``repeat`` batches of the per-call time [s] of ``fn()``.

    ``number`` calls per batch, chosen so a batch lasts at least ``min_time`` if not given.
    """
    if number is None:
        number = 1
        while True:
            t0 = time.perf_counter()
            for _ in range(number):
                fn()
            if time.perf_counter() - t0 >= min_time:
                break
            number *= 2
    samples = []
    for _ in range(repeat):
        t0 = time.perf_counter()
        for _ in range(number):
            fn()
        samples.append((time.perf_counter() - t0) / number)
    return float(np.median(samples))


def interleaved(calls: dict[str, Callable[[], object]], rounds: int = 11,
                number: int = 2000) -> dict[str, float]:
    """Median per-call time [s] of each callable over ``rounds`` interleaved batches of
    ``number`` calls (a shared machine's speed drifts: each round times every callable)."""
    per: dict[str, list[float]] = {k: [] for k in calls}
    for _ in range(rounds):
        for k, fn in calls.items():
            t0 = time.perf_counter()
            for _ in range(number):
                fn()
            per[k].append((time.perf_counter() - t0) / number)
    return {k: float(np.median(v)) for k, v in per.items()}


def hold_rows(label: str, make: Callable[[str], object], t: np.ndarray, x: np.ndarray, *,
              budget: float | None, rounds: int = 5) -> list[Row]:
    """The control cycle (``controller.update``) with each hold (:mod:`fblin_ros.laws.hold`),
    replayed over the states ``(t[k], x[k])`` of a sampled run, and the predictor's cost per
    cycle (predictive − zoh). ``make(hold)`` builds the controller; ``budget`` [µs] is the
    predictive cycle's target (a tenth of the loop's period). Rounds are interleaved (a shared machine's speed drifts); each figure is the median
    of its rounds."""
    holds = ("zoh", "midpoint", "predictive")
    ctls = {h: make(h) for h in holds}
    per: dict[str, list[float]] = {h: [] for h in holds}
    for _ in range(rounds):
        for h in holds:
            ctl = ctls[h]
            ctl.reset(float(t[0]), x[0])
            t0 = time.perf_counter()
            for k in range(len(t)):
                ctl.update(float(t[k]), x[k])
            per[h].append((time.perf_counter() - t0) / len(t) * 1e6)
    med = {h: float(np.median(v)) for h, v in per.items()}
    return [
        Row(f"{label}: control cycle, zoh (controller.update)", med["zoh"], "µs"),
        Row(f"{label}: control cycle, predictive hold", med["predictive"], "µs", target=budget,
            note=f"midpoint hold {med['midpoint']:.1f} µs; target a tenth of the period"),
        Row(f"{label}: the predictor's cost per cycle (predictive − zoh)",
            med["predictive"] - med["zoh"], "µs"),
    ]


def rotorpy_se3() -> Callable[[], object] | None:
    """One call of rotorpy's SE3 controller on the Crazyflie (the UAV laws' yardstick), or None
    when rotorpy is not installed (it is not a dependency of fblin_ros; ``pip install rotorpy``
    into the venv to measure it)."""
    try:
        from rotorpy.controllers.quadrotor_control import SE3Control
        from rotorpy.vehicles.crazyflie_params import quad_params
    except Exception:  # not installed (or broken): no baseline
        return None
    ctl = SE3Control(quad_params)
    state = {"x": np.array([0.1, 0.2, 1.0]), "v": np.array([0.1, 0.0, 0.0]),
             "q": np.array([0.0, 0.0, 0.0, 1.0]), "w": np.zeros(3)}
    flat = {"x": np.array([0.0, 0.0, 1.0]), "x_dot": np.zeros(3), "x_ddot": np.zeros(3),
            "x_dddot": np.zeros(3), "x_ddddot": np.zeros(3), "yaw": 0.0, "yaw_dot": 0.0,
            "yaw_ddot": 0.0}
    return lambda: ctl.update(0.0, state, flat)


def headless_rows(name: str, plant, controller, x0: np.ndarray, *, t_final: float,
                  dt: float = 1e-3, t0: float = 1.0) -> list[Row]:
    """``sim.simulate`` of ``controller`` on ``plant`` from ``x0`` at ``t0`` [s] for ``t_final``
    [s] of RK4 steps ``dt`` [s], continuous and sampled, as times real time; ``name`` with
    ``{mode}`` names each row."""
    from fblin_ros.sim import simulate

    rows = []
    for mode in ("continuous", "sampled"):
        start = time.perf_counter()
        out = simulate(plant=plant, controller=controller, x0=x0, t_final=t_final, dt=dt,
                       mode=mode, t0=t0)
        wall = time.perf_counter() - start
        rows.append(Row(name.format(mode=mode), t_final / wall, "× real time", None,
                        better="higher", note=f"{int(t_final / dt)} steps, {out.status.name}"))
    return rows
