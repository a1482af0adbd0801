"""What a simulated robot does on its own when its commands stop (the sim's ``command_timeout``).

A real drive does not keep the last torque forever: ros2_control's diff_drive_controller zeroes
the twist after ``cmd_vel_timeout``, an arm's driver brakes. The sim node applies one of these
input laws ``u(x)`` from the moment the watchdog fires until a valid command returns:

* :class:`JointBrake` — an arm's ``brake``: a stiff PD on the actuated joints toward the position
  at the moment the brake engaged, ``u = −M_ii (ω_b² (q − q_b) + 2 ζ_b ω_b q̇)`` per joint (the
  diagonal of ``M(q_b)`` scales the gains so each joint alone has the poles of ``s² + 2 ζ_b ω_b s
  + ω_b²``). No gravity model: a joint loaded by ``τ_g`` sags to ``τ_g / (M_ii ω_b²)``.
* a constant input — ``zero`` effort, the unicycle's zero twist, a vehicle's ``hover`` thrust
  ``m g`` with zero torque, or ``zero`` (rotors off).

ROS-free; the sim node clips the result at its input limits as it does every command.
"""
from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np


@dataclass(frozen=True)
class JointBrake:
    """``u = −K_p (q_a − q_b) − K_d q̇_a`` on the actuated joints ``a``.

    Parameters
    ----------
    q_hold : ndarray, shape (n_u,)
        Actuated joint positions to hold [rad or m] (where the brake engaged).
    kp, kd : ndarray, shape (n_u,)
        Stiffness [N·m/rad] and damping [N·m·s/rad] per actuated joint.
    actuated : ndarray of int, shape (n_u,)
        Indices of the actuated joints in ``q`` (the state is ``x = (q, q̇)``, ``n`` joints).
    n : int
        Number of joints.
    """

    q_hold: np.ndarray
    kp: np.ndarray
    kd: np.ndarray
    actuated: np.ndarray
    n: int
    _v: np.ndarray = field(init=False, repr=False)

    def __post_init__(self) -> None:
        object.__setattr__(self, "_v", self.n + np.asarray(self.actuated))

    def __call__(self, x: np.ndarray) -> np.ndarray:
        return -self.kp * (x[self.actuated] - self.q_hold) - self.kd * x[self._v]

    @classmethod
    def engage(cls, model, actuated, x: np.ndarray, frequency: float,
               damping: float) -> JointBrake:
        """The brake of ``model`` (``mass_matrix(q)``, ``n`` joints) engaged at state ``x``:
        per actuated joint ``K_p = M_ii ω_b²``, ``K_d = 2 ζ_b ω_b M_ii`` with ``ω_b =
        frequency`` [rad/s] and ``ζ_b = damping``."""
        if not frequency > 0 or not damping > 0:
            raise ValueError(f"brake frequency and damping must be > 0, got {frequency}, "
                             f"{damping}")
        n = model.n
        a = np.asarray(actuated, dtype=int)
        q = np.asarray(x[:n], dtype=float)
        m = np.diag(model.mass_matrix(q))[a]
        return cls(q_hold=q[a].copy(), kp=m * frequency ** 2, kd=m * 2.0 * damping * frequency,
                   actuated=a, n=n)


def constant_input(u) -> np.ndarray:
    """A constant safe input (``zero``, ``hover``), as a read-only array."""
    out = np.array(u, dtype=float)
    out.setflags(write=False)
    return out
