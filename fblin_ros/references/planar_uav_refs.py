"""The planar UAV's analytic references: hover, circle, figure-eight in the world ``(y, z)`` plane.

The shapes are those of :mod:`fblin_ros.references.planar` (one place for each fact), which are
exact to any order; the planar UAV law (57) needs them up to snap, so these factories default to
``order=4`` and to sizes and an altitude that suit a 1 kg vehicle. Their two coordinates are the
lecture's ``(x1, x2)`` = world ``(y, z)`` [m] (planar.py calls them ``x, y`` of the ``odom`` plane).

``derivatives(t)`` returns shape ``(order + 1, 2)``, row ``k`` the ``k``-th derivative [m/s**k].
"""
from __future__ import annotations

import math
from collections.abc import Sequence

from fblin_ros.references.planar import Circle, FigureEight, StraightLine

__all__ = ["hover", "circle", "figure_eight", "period", "Circle", "FigureEight", "StraightLine"]


def hover(y: float = 0.0, z: float = 1.5, order: int = 4) -> StraightLine:
    """Hold ``(y, z)`` [m]: every derivative zero."""
    return StraightLine(start=(y, z), velocity=(0.0, 0.0), order=order)


def circle(center: Sequence[float] = (0.0, 1.5), radius: float = 1.0, omega: float = 0.5,
           phase: float = 0.0, order: int = 4) -> Circle:
    """``c + r (cos θ, sin θ)``, ``θ = ω t + φ`` in the vertical plane: ``center`` [m], ``radius``
    [m], ``omega`` [rad/s] (positive: counter-clockwise seen from world ``+x``), ``phase`` [rad]."""
    return Circle(center=center, radius=radius, omega=omega, phase=phase, order=order)


def figure_eight(center: Sequence[float] = (0.0, 1.5), a: float = 1.0, b: float = 0.8,
                 omega: float = 0.6, phase: float = 0.0, order: int = 4) -> FigureEight:
    """Lemniscate of Gerono ``c + (a sin θ, (b/2) sin 2θ)``, ``θ = ω t + φ``: half-width ``a``
    along ``y`` [m], lobes reaching ``z = c_z ± b/2`` [m], one loop every ``2π/|ω|`` s."""
    return FigureEight(center=center, a=a, b=b, omega=omega, phase=phase, order=order)


def period(reference) -> float:
    """``2π/|ω|`` [s] of a circle or figure-eight; ``inf`` for anything without an ``omega``."""
    omega = getattr(reference, "omega", 0.0)
    return 2.0 * math.pi / abs(omega) if omega else math.inf
