"""Differential flatness of the quadrotor (Theorem 2 in 3-D): state and inputs from ``(p_d, ψ_d)``.

``(x, y, z, ψ)`` is a flat output of (Q48)–(Q50) (Mellinger & Kumar, ICRA 2011). From ``p_d`` up
to its 4th derivative and ``ψ_d`` up to its 2nd:

* thrust direction from (Q48): ``m (p̈ + g e3) = u1 b3``. On the ``upright`` branch (what a
  vehicle that must not flip follows) ``b3 · e3 ≥ 0``: ``b3 = σ t/|t|``, ``u1 = σ m |t|`` with
  ``t = p̈ + g e3`` and ``σ = sign(t_z)`` — so a trajectory that accelerates down faster than
  gravity needs a *negative* thrust, which :func:`reference_feasibility` reports;
* the attitude with heading ψ (the ZYX yaw, ``atan2(R21, R11) = ψ``): with
  ``y_c = (−sin ψ, cos ψ, 0)``, ``b1 = y_c × b3 / |y_c × b3|``, ``b2 = b3 × b1``,
  ``R = [b1 b2 b3]`` (``b1`` projects onto ``(cos ψ, sin ψ)``: ``(y_c × b3) · x_c = b3 · e3``);
* (Q51): ``m Rᵀ p⃛ = (u1 ω2, −u1 ω1, u̇1)`` gives ``ω1, ω2, u̇1``; (Q52) gives ``ω3``;
* (Q53)–(Q54) give ``ω̇`` and ``ü1``; ``τ = J ω̇ + ω × J ω`` (Q49).

Hence the full state ``x = (p, v, q, ω)``, the inputs ``u = (u1, τ)`` and the compensator
``ξ = (u1, u̇1)`` with ``ξ̇ = (u̇1, ü1)``: what starts the vehicle exactly on the trajectory,
initialises ``ξ`` and checks the law's feedforward (at zero error the law must return these
inputs). The map is singular where ``u1 = 0`` (free fall) and where ``b3 · e3 = 0`` (thrust
horizontal: the heading's coefficient ``R33`` vanishes).
"""
from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from fblin_ros.laws.thrust_vectored import FeasibilityReport, FlatnessError, scan_feasibility
from fblin_ros.plants.quadrotor import QuadrotorParams, quaternion_from_matrix

__all__ = ["FeasibilityReport", "FlatState", "FlatnessError", "flat_state",
           "reference_feasibility"]


@dataclass(frozen=True)
class FlatState:
    """State, inputs and compensator of the quadrotor on a reference, at one instant.

    Attributes
    ----------
    x : ndarray, shape (13,)
        ``(p, v, q, ω)`` [m, m/s, —, rad/s] (:mod:`fblin_ros.plants.quadrotor`).
    u : ndarray, shape (4,)
        ``(u1, τx, τy, τz)`` [N, N·m].
    xi : ndarray, shape (2,)
        Compensator ``(u1, u̇1)`` [N, N/s].
    xi_dot : ndarray, shape (2,)
        ``(u̇1, ü1)`` [N/s, N/s²].
    R : ndarray, shape (3, 3)
        Attitude (body → world).
    angular_acceleration : ndarray, shape (3,)
        ``ω̇`` [rad/s²] in the body frame.
    """

    x: np.ndarray
    u: np.ndarray
    xi: np.ndarray
    xi_dot: np.ndarray
    R: np.ndarray
    angular_acceleration: np.ndarray

    @property
    def tilt(self) -> float:
        """Angle between body ``z`` and world ``z`` [rad]."""
        return math.acos(max(-1.0, min(1.0, float(self.R[2, 2]))))


def flat_state(derivatives: np.ndarray, params: QuadrotorParams, *, thrust_eps: float = 1e-9
               ) -> FlatState:
    """The quadrotor's state and inputs on ``y_d`` (module docstring), upright branch.

    Parameters
    ----------
    derivatives : ndarray, shape (≥5, 4)
        ``y_d, ẏ_d, …, y_d⁽⁴⁾`` of ``(x, y, z, ψ)`` (the ψ column used up to row 2).
    params : QuadrotorParams
    thrust_eps : float
        [N]: ``|u1|`` at or below this is free fall, where the map is singular.

    Raises
    ------
    FlatnessError
        (Near) zero thrust, or thrust horizontal (``b3 · e3 = 0``).
    ValueError
        A wrong shape.
    """
    d = np.asarray(derivatives, dtype=float)
    if d.ndim != 2 or d.shape[0] < 5 or d.shape[1] != 4:
        raise ValueError(f"need y_d of (x, y, z, yaw) up to its 4th derivative, shape (>=5, 4); "
                         f"got {d.shape}")
    m, g = params.m, params.g
    J = params.inertia
    t = d[2, :3] + np.array([0.0, 0.0, g])
    norm = float(np.linalg.norm(t))
    sigma = -1.0 if t[2] < 0.0 else 1.0
    u1 = sigma * m * norm
    if not abs(u1) > thrust_eps:
        raise FlatnessError(
            f"the reference needs (near) zero thrust (|u1| = {abs(u1):.3g} N: p̈ + g e3 = "
            f"{np.round(t, 6).tolist()} m/s²); the attitude, and the law, are undefined there")
    b3 = sigma * t / norm
    if not b3[2] > 1e-9:
        raise FlatnessError(f"the reference needs a horizontal thrust (p̈ + g e3 = "
                            f"{np.round(t, 6).tolist()} m/s²): the heading is undefined there")
    psi, psi_d, psi_dd = d[0, 3], d[1, 3], d[2, 3]
    yc = np.array([-math.sin(psi), math.cos(psi), 0.0])
    b1 = np.cross(yc, b3)
    b1 /= np.linalg.norm(b1)
    b2 = np.cross(b3, b1)
    R = np.column_stack([b1, b2, b3])
    # (Q51): m Rᵀ p⃛ = (u1 ω2, −u1 ω1, u̇1)
    s = m * R.T @ d[3, :3]
    w1, w2, u1_dot = -s[1] / u1, s[0] / u1, s[2]
    # (Q52): ψ̇ n² = ω3 R33 + ω2 R32 (h × ḣ with ḣ = rows 1-2 of ω3 b2 − ω2 b3)
    n2 = R[0, 0] ** 2 + R[1, 0] ** 2
    w3 = (psi_d * n2 - w2 * R[2, 1]) / R[2, 2]
    w = np.array([w1, w2, w3])
    # (Q53): m Rᵀ p⁽⁴⁾ = (u1 ω̇2 + 2 u̇1 ω2 + u1 ω1 ω3, −u1 ω̇1 − 2 u̇1 ω1 + u1 ω2 ω3, ü1 − u1(ω1² + ω2²))
    c = m * R.T @ d[4, :3]
    wd2 = (c[0] - 2 * u1_dot * w2 - u1 * w1 * w3) / u1
    wd1 = -(c[1] + 2 * u1_dot * w1 - u1 * w2 * w3) / u1
    u1_ddot = c[2] + u1 * (w1 ** 2 + w2 ** 2)
    # (Q54): ψ̈ n² = h × ḧ − 2 ψ̇ (h · ḣ), ḧ = rows 1-2 of R (ω × (ω × e1) + ω̇ × e1)
    e1 = np.array([1.0, 0.0, 0.0])
    h = R[:2, 0]
    hd = (R @ np.cross(w, e1))[:2]
    hdd0 = (R @ np.cross(w, np.cross(w, e1)))[:2]
    cross0 = h[0] * hdd0[1] - h[1] * hdd0[0]
    wd3 = (psi_dd * n2 + 2 * psi_d * (h @ hd) - cross0 - R[2, 1] * wd2) / R[2, 2]
    w_dot = np.array([wd1, wd2, wd3])
    tau = J @ w_dot + np.cross(w, J @ w)                                            # (Q49)
    x = np.concatenate([d[0, :3], d[1, :3], quaternion_from_matrix(R), w])
    return FlatState(x=x, u=np.concatenate([[u1], tau]), xi=np.array([u1, u1_dot]),
                     xi_dot=np.array([u1_dot, u1_ddot]), R=R, angular_acceleration=w_dot)


def reference_feasibility(reference, params: QuadrotorParams, t0: float, t1: float, *,
                          dt: float = 0.01, thrust_min: float = 0.0,
                          tilt_max: float = 0.5 * math.pi) -> FeasibilityReport:
    """Sample the flat inputs of ``reference`` every ``dt`` [s] on ``[t0, t1]`` (upright branch).

    A reference that needs negative thrust (or below ``thrust_min`` [N]), more than ``u1_max``, a
    tilt beyond ``tilt_max`` [rad] or a moment beyond ``torque_max`` is reported with the first
    time it does, so a caller can refuse it
    (:func:`fblin_ros.laws.thrust_vectored.scan_feasibility`).
    """
    return scan_feasibility(reference, lambda d: flat_state(d, params), t0, t1, dt=dt,
                            thrust_min=thrust_min, u1_max=params.u1_max, g=params.g, vertical=2,
                            torque_max=params.torque_max, torque_axes="xyz", tilt_max=tilt_max)
