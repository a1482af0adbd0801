"""The lecture's Example 1 two-link robot in closed form, (36)–(37).

``m11 q̈1 + m12 q̈2 + h1 + φ1 = u1``, ``m21 q̈1 + m22 q̈2 + h2 + φ2 = u2``; angles from the
horizontal (docs/theory.md errata 7: ``ℓ_{2c}`` is ``ℓ_{c2}``, gravity terms in ``cos``). The
default
parameters are those of ``config/robots/two_link.urdf``; a test checks both agree with pinocchio.
Same interface as :class:`fblin_ros.plants.manipulator.ManipulatorModel`.
"""
from __future__ import annotations

from dataclasses import dataclass
from math import cos, sin

import numpy as np

from fblin_ros.plants.manipulator import ClosedFormModel, JointLimits, ModelError


@dataclass(frozen=True)
class TwoLinkParams:
    """Link masses [kg], lengths and centre-of-mass distances [m], inertias about the COM [kg·m²]."""

    m1: float = 1.0
    m2: float = 1.0
    l1: float = 1.0
    lc1: float = 0.5
    lc2: float = 0.5
    I1: float = 1.0 / 12.0
    I2: float = 1.0 / 12.0
    g: float = 9.81

    def __post_init__(self) -> None:
        for name in ("m1", "m2", "l1", "lc1", "lc2", "I1", "I2"):
            value = getattr(self, name)
            if not (np.isfinite(value) and value > 0):
                raise ModelError(f"two-link parameter {name} must be > 0, got {value}")
        if not np.isfinite(self.g) or self.g < 0:
            raise ModelError(f"gravity g must be >= 0 m/s², got {self.g}")


class TwoLinkModel(ClosedFormModel):
    """Closed-form ``M(q)``, ``h(q, q̇)`` (Coriolis/centrifugal) and ``φ(q)`` (gravity) of (36)–(37)."""

    joint_names = ("joint1", "joint2")
    n = 2

    def __init__(self, params: TwoLinkParams | None = None) -> None:
        self.p = params or TwoLinkParams()
        inf = np.full(2, np.inf)
        self.limits = JointLimits(-inf, inf, inf, inf)  # the closed form has no limits

    def mass_matrix(self, q: np.ndarray) -> np.ndarray:
        p = self.p
        c2 = cos(q[1])
        m11 = p.m1 * p.lc1**2 + p.m2 * (p.l1**2 + p.lc2**2 + 2 * p.l1 * p.lc2 * c2) + p.I1 + p.I2
        m12 = p.m2 * (p.lc2**2 + p.l1 * p.lc2 * c2) + p.I2
        m22 = p.m2 * p.lc2**2 + p.I2
        return np.array([[m11, m12], [m12, m22]])

    def coriolis(self, q: np.ndarray, v: np.ndarray) -> np.ndarray:
        """``h = (h1, h2)`` of Example 1 [N·m]."""
        p = self.p
        s2 = sin(q[1])
        a = p.m2 * p.l1 * p.lc2 * s2
        return np.array([-a * v[1] ** 2 - 2 * a * v[1] * v[0], a * v[0] ** 2])

    def gravity(self, q: np.ndarray) -> np.ndarray:
        """``φ = (φ1, φ2)`` of Example 1 [N·m]."""
        p = self.p
        c12 = cos(q[0] + q[1])
        return np.array([(p.m1 * p.lc1 + p.m2 * p.l1) * p.g * cos(q[0]) + p.m2 * p.lc2 * p.g * c12,
                         p.m2 * p.lc2 * p.g * c12])

