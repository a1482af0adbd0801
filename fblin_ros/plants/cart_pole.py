"""The lecture's Example 2 cart-pole in closed form, (38)–(39) as corrected by
docs/theory.md errata 1.

Generalized coordinates in the URDF's joint order ``q = (x, θ)``: ``x`` the cart position [m] along
the track, ``θ`` the pole angle [rad] **from the upright**, positive when the tip moves towards +x
(the pole tip is at ``(x + ℓ sin θ, ℓ cos θ)``; point mass ``m_p`` at distance ``ℓ``):

``(m_c + m_p) ẍ + m_p ℓ cos θ θ̈ − m_p ℓ θ̇² sin θ = F``        (38, corrected)
``m_p ℓ cos θ ẍ + m_p ℓ² θ̈ − m_p ℓ g sin θ = 0``               (39, corrected)

so ``M = [[m_c + m_p, m_p ℓ cos θ], [m_p ℓ cos θ, m_p ℓ²]]``, ``h = (−m_p ℓ θ̇² sin θ, 0)`` and
``φ = (0, −m_p ℓ g sin θ)``. The lecture's standard form (11) takes ``q1 = θ`` (passive) and
``q2 = x`` (actuated): the PFL laws take that split by joint name (``passive=("pole",)``) and
permute; with ``m_c = m_p = ℓ = g = 1`` it is (40)–(41). ``config/robots/cart_pole.urdf`` is the
same robot (a test checks pinocchio and this closed form agree). Same interface as
:class:`fblin_ros.plants.manipulator.ManipulatorModel`, so :class:`ManipulatorPlant` simulates it.
"""
from __future__ import annotations

from dataclasses import dataclass
from math import cos, sin

import numpy as np

from fblin_ros.plants.manipulator import ClosedFormModel, JointLimits, ModelError

#: Joint names, as in ``config/robots/cart_pole.urdf``: the cart slider, then the pole hinge.
CART_JOINT = "cart"
POLE_JOINT = "pole"


@dataclass(frozen=True)
class CartPoleParams:
    """Cart-pole parameters; the defaults are those of ``config/robots/cart_pole.urdf``.

    Attributes
    ----------
    m_c : float
        Cart mass [kg].
    m_p : float
        Pole tip (point) mass [kg].
    l : float
        Pole length ``ℓ``, hinge to the point mass [m].
    g : float
        Gravity [m/s²] (>= 0).
    force_limit : float
        Largest cart force ``|F|`` [N] (the URDF's effort limit); ``inf`` for none.
    """

    m_c: float = 1.0
    m_p: float = 0.5
    l: float = 0.5
    g: float = 9.81
    force_limit: float = 50.0

    def __post_init__(self) -> None:
        for name in ("m_c", "m_p", "l"):
            value = getattr(self, name)
            if not (np.isfinite(value) and value > 0):
                raise ModelError(f"cart-pole parameter {name} must be a finite number > 0, "
                                 f"got {value}")
        if not (np.isfinite(self.g) and self.g >= 0):
            raise ModelError(f"gravity g must be >= 0 m/s², got {self.g}")
        if not self.force_limit > 0:
            raise ModelError(f"force_limit must be > 0 N (inf for none), got {self.force_limit}")


class CartPoleModel(ClosedFormModel):
    """Closed-form ``M(q)``, ``h(q, q̇)``, ``φ(q)`` of the corrected (38)–(39), ``q = (x, θ)``."""

    joint_names = (CART_JOINT, POLE_JOINT)
    n = 2

    def __init__(self, params: CartPoleParams | None = None) -> None:
        self.p = params or CartPoleParams()
        inf = np.inf
        self.limits = JointLimits(position_lower=np.array([-inf, -inf]),
                                  position_upper=np.array([inf, inf]),
                                  velocity=np.array([inf, inf]),
                                  effort=np.array([self.p.force_limit, inf]))

    def mass_matrix(self, q: np.ndarray) -> np.ndarray:
        """``M(q)`` [kg, kg·m, kg·m²], shape (2, 2)."""
        p = self.p
        c = p.m_p * p.l * cos(q[1])
        return np.array([[p.m_c + p.m_p, c], [c, p.m_p * p.l**2]])

    def coriolis(self, q: np.ndarray, v: np.ndarray) -> np.ndarray:
        """``h = (−m_p ℓ θ̇² sin θ, 0)`` [N, N·m]."""
        p = self.p
        return np.array([-p.m_p * p.l * v[1] ** 2 * sin(q[1]), 0.0])

    def gravity(self, q: np.ndarray) -> np.ndarray:
        """``φ = (0, −m_p ℓ g sin θ)`` [N, N·m]: gravity topples the pole away from the upright."""
        p = self.p
        return np.array([0.0, -p.m_p * p.l * p.g * sin(q[1])])


    def energy(self, q: np.ndarray, v: np.ndarray) -> float:
        """Kinetic plus potential energy [J] (zero potential at the hinge height)."""
        p = self.p
        return float(0.5 * v @ self.mass_matrix(q) @ v + p.m_p * p.g * p.l * cos(q[1]))
