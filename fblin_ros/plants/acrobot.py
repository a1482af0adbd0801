"""Acrobot and pendubot: the Example 1 two-link robot with one joint passive.

``u1 = 0`` is the acrobot (passive shoulder ``joint1``, actuated elbow ``joint2``: form (11) as
written) and ``u2 = 0`` the pendubot (passive elbow, docs/theory.md errata 8: the laws permute).
Angles
are from the horizontal (errata 7): hanging down is ``q = (−π/2, 0)``, the upright ``(π/2, 0)``.

:class:`TwoLinkUnderactuated` adds to the closed-form :class:`TwoLinkModel` what
:class:`~fblin_ros.plants.manipulator.ManipulatorPlant` needs (``joint_indices``, ``limits``) plus
the energies the swing-up uses, so the closed form and the pinocchio model
(``config/robots/two_link.urdf``) are interchangeable everywhere.
"""
from __future__ import annotations

from math import pi, sin

import numpy as np

from fblin_ros.paths import config_path
from fblin_ros.plants.manipulator import (JointLimits, ManipulatorModel, ManipulatorPlant,
                                          ModelError)
from fblin_ros.plants.two_link import TwoLinkModel, TwoLinkParams

#: ``(passive, actuated)`` joint names of each robot.
ACROBOT = (("joint1",), ("joint2",))
PENDUBOT = (("joint2",), ("joint1",))

#: Hanging straight down and balanced straight up, ``(q1, q2)`` [rad] from the horizontal.
HANGING = np.array([-pi / 2, 0.0])
UPRIGHT = np.array([pi / 2, 0.0])

#: Spong's acrobot (Spong 1995; Drake's AcrobotPlant defaults without joint damping): a long,
#: heavy second link, strong inertial coupling — the robot of the swing-up.
SPONG = TwoLinkParams(m1=1.0, m2=1.0, l1=1.0, lc1=0.5, lc2=1.0, I1=0.083, I2=0.33)

TWO_LINK_URDF = config_path("robots/two_link.urdf")


class TwoLinkUnderactuated(TwoLinkModel):
    """The closed-form two-link model with per-joint effort limits and its energies.

    Parameters
    ----------
    params : TwoLinkParams, optional
        Example 1's parameters; default those of ``two_link.urdf``.
    effort_limit : (float, float)
        Largest ``|τ_i|`` [N·m] per joint, ``inf`` for none (a passive joint gets zero anyway).
    """

    def __init__(self, params: TwoLinkParams | None = None,
                 effort_limit: tuple[float, float] = (np.inf, np.inf)) -> None:
        super().__init__(params)
        effort = np.asarray(effort_limit, dtype=float)
        if effort.shape != (2,) or np.any(~(effort > 0)):
            raise ModelError(f"effort_limit must be two numbers > 0 N·m (inf for none), got "
                             f"{np.asarray(effort_limit).tolist()}")
        inf = np.full(2, np.inf)
        self.limits = JointLimits(position_lower=-inf, position_upper=inf.copy(),
                                  velocity=inf.copy(), effort=effort)

    def kinetic_energy(self, q: np.ndarray, v: np.ndarray) -> float:
        """``½ q̇ᵀ M(q) q̇`` [J]."""
        return float(0.5 * v @ self.mass_matrix(q) @ v)

    def potential_energy(self, q: np.ndarray) -> float:
        """``(m1 ℓc1 + m2 ℓ1) g sin q1 + m2 ℓc2 g sin(q1 + q2)`` [J], so that ``∂V/∂q = φ``."""
        p = self.p
        return float((p.m1 * p.lc1 + p.m2 * p.l1) * p.g * sin(q[0])
                     + p.m2 * p.lc2 * p.g * sin(q[0] + q[1]))

    def energy(self, q: np.ndarray, v: np.ndarray) -> float:
        """Total mechanical energy [J]; ``Ė = τᵀ q̇`` along the motion."""
        return self.kinetic_energy(q, v) + self.potential_energy(q)

    def upright_energy(self) -> float:
        """``E`` at rest at the upright, ``(m1 ℓc1 + m2 (ℓ1 + ℓc2)) g`` [J]."""
        p = self.p
        return float((p.m1 * p.lc1 + p.m2 * (p.l1 + p.lc2)) * p.g)


def underactuated_plant(passive: str, *, params: TwoLinkParams | None = None,
                        torque_limit: float = np.inf, pinocchio: bool = False
                        ) -> ManipulatorPlant:
    """The acrobot (``passive="joint1"``) or pendubot (``passive="joint2"``) plant for ``sim.py``.

    ``torque_limit`` [N·m] is enforced by the plant's ``clip_input``. ``pinocchio=True`` integrates
    ``two_link.urdf`` through pinocchio instead of the closed form (default parameters only).
    """
    if passive not in ("joint1", "joint2"):
        raise ModelError(f"passive must be 'joint1' (acrobot) or 'joint2' (pendubot), got "
                         f"{passive!r}")
    actuated = "joint2" if passive == "joint1" else "joint1"
    if pinocchio:
        if params is not None and params != TwoLinkParams():
            raise ModelError("pinocchio=True simulates two_link.urdf: give no params")
        model = ManipulatorModel.from_urdf(TWO_LINK_URDF)
        plant = ManipulatorPlant(model, [actuated], effort_limit=False)
        plant.u_max = np.full(1, float(torque_limit))
        return plant
    effort = [np.inf, np.inf]
    effort[0 if actuated == "joint1" else 1] = float(torque_limit)
    return ManipulatorPlant(TwoLinkUnderactuated(params, tuple(effort)), [actuated])
