"""The thrust extension ``ξ = (u1, u̇1)`` shared by the UAV laws: the planar UAV (lecture (51)) and
the quadrotor in 3-D (``laws/quadrotor.py``).

Both delay the thrust by two integrators so that the snap of the position becomes an input; both
start ``ξ`` on the reference's flat map and keep it above a thrust guard. This mixin holds that
once. A controller using it gives ``feedforward(t)`` (a flat state with ``.xi``), ``params`` with
``hover_thrust`` and ``u1_max``, and ``thrust_min``; it lists the mixin before
:class:`~fblin_ros.laws.controller.Controller`.
"""
from __future__ import annotations

import numpy as np

from fblin_ros.laws.flatness import FlatnessError


class ThrustExtension:
    """``initial_compensator`` and ``constrain_compensator`` of a controller with ``ξ = (u1, u̇1)``."""

    def initial_compensator(self, t0: float, x0: np.ndarray) -> np.ndarray:
        """``ξ(t0) = (u1_d, u̇1_d)`` from the flat map; ``ξ1`` never below ``thrust_min``.

        Where the flat map is singular or asks for less than ``thrust_min``, ``ξ(t0) = (thrust_min
        or hover thrust, 0)`` instead: the hover thrust ``m g`` if it is larger (within
        ``u1_max``).
        """
        try:
            xi = self.feedforward(t0).xi.copy()
        except FlatnessError:
            xi = np.array([self.params.hover_thrust, 0.0])
        if not xi[0] >= self.thrust_min:
            xi = np.array([max(self.thrust_min, min(self.params.hover_thrust, self.params.u1_max)),
                           0.0])
        return xi

    def constrain_compensator(self, xi: np.ndarray) -> np.ndarray:
        """The guard of the sampled loop: ``ξ1 ≥ thrust_min``, and at that bound ``ξ2 ≥ 0``."""
        if xi[0] < self.thrust_min:
            return np.array([self.thrust_min, max(float(xi[1]), 0.0)])
        return xi
