"""Choosing an exciting trajectory (after Swevers et al. 1997): among the Fourier-series
excitations of :meth:`~fblin_ros.references.joint.Excitation.random` (one per seed), the one whose
base regressor over a period is best conditioned, within the velocity and effort limits.

Swevers optimizes the coefficients themselves; a search over seeds of scaled random series is the
cheap version of the same criterion and keeps the result one integer (``reference.seed``)."""
from __future__ import annotations

from collections.abc import Iterable
from dataclasses import dataclass

import numpy as np

from fblin_ros.identify.core import base_parameters
from fblin_ros.plants.inertial import TorqueRegressor
from fblin_ros.plants.manipulator import ManipulatorModel
from fblin_ros.references.joint import Excitation


@dataclass(frozen=True)
class ExcitationDesign:
    """The chosen ``seed``, its ``reference``, the ``condition`` number of its base regressor
    (unit columns), its peak velocity and effort as fractions of the limits."""

    seed: int
    reference: Excitation
    condition: float
    velocity_fraction: float
    effort_fraction: float


def design_excitation(model: ManipulatorModel, *, center, half_span, base_frequency: float = 0.1,
                      harmonics: int = 5, seeds: Iterable[int] = range(20),
                      limit_fraction: float = 0.9, samples: int = 200,
                      friction: str = "viscous") -> ExcitationDesign:
    """The best-conditioned excitation among ``seeds`` whose peak velocity and torque (on
    ``model``) stay within ``limit_fraction`` of the URDF limits; ``ValueError`` when none
    does (narrow the half-span or lower the base frequency)."""
    reg = TorqueRegressor(model, friction=friction)
    base = base_parameters(reg)
    best = None
    for seed in seeds:
        ref = Excitation.random(center=center, half_span=half_span,
                                base_frequency=base_frequency, harmonics=harmonics, seed=seed)
        vel = float(np.max(ref.peak(1) / model.limits.velocity))
        t = np.linspace(0.0, ref.period, samples, endpoint=False)
        rows, peak_tau = [], np.zeros(model.n)
        for s in t:
            d = ref.derivatives(s)
            rows.append(reg(d[0], d[1], d[2])[:, base.independent].copy())
            peak_tau = np.maximum(peak_tau, np.abs(model.inverse_dynamics(d[0], d[1], d[2])))
        eff = float(np.max(peak_tau / model.limits.effort))
        if vel > limit_fraction or eff > limit_fraction:
            continue
        W = np.vstack(rows)
        W = W / np.maximum(np.linalg.norm(W, axis=0), 1e-300)
        sv = np.linalg.svd(W, compute_uv=False)
        cond = float(sv[0] / max(sv[-1], 1e-300))
        if best is None or cond < best.condition:
            best = ExcitationDesign(int(seed), ref, cond, vel, eff)
    if best is None:
        raise ValueError(f"no excitation among the seeds stays within {limit_fraction:g} of the "
                         "velocity and effort limits: narrow half_span or lower base_frequency")
    return best
