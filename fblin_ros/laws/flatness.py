"""Differential flatness of the planar UAV (lecture 2.3, Theorem 2): state and inputs from ``y_d``.

The position ``y = (x1, x2)`` (world ``y, z``) is a flat output of (48)–(49). From ``y_d`` and its
derivatives up to the 4th:

* thrust direction from (48): ``m (ÿ, z̈ + g) = u1 (−sin x3, cos x3)``, so ``x3 = atan2(−ÿ, z̈ + g)``
  and ``u1 = m |(ÿ, z̈ + g)|`` — or, on the ``"upright"`` branch (|x3| ≤ π/2, what a quadrotor that
  must not flip follows), ``u1 = sign(z̈ + g) m |(ÿ, z̈ + g)|``, which is negative when the
  trajectory accelerates down faster than gravity;
* (51): ``m Rᵀ(x3) y⁽³⁾ = (−u1 ẋ3, u̇1)`` gives ``ẋ3`` and ``u̇1``;
* (53)–(54): ``m Rᵀ(x3) y⁽⁴⁾ = (−2 u̇1 ẋ3 − u1 ẍ3, ü1 − u1 ẋ3²)`` gives ``ẍ3`` (so ``u2 = J ẍ3``,
  (49)) and ``ü1``.

Hence the full state ``x = (y, z, x3, ẏ, ż, ẋ3)``, the inputs ``(u1, u2)`` and the compensator
``ξ = (u1, u̇1)`` with its derivative ``ξ̇ = (u̇1, ü1)``: what starts the vehicle exactly on the
trajectory, initialises ``ξ`` and checks the law's feedforward (at zero error the law (56)–(57) must
return exactly these inputs). The map is singular where ``u1 = 0`` (free fall: no attitude is
defined by the thrust direction).
"""
from __future__ import annotations

import math
from dataclasses import dataclass, replace

import numpy as np

from fblin_ros.laws.thrust_vectored import FeasibilityReport, FlatnessError, scan_feasibility
from fblin_ros.plants.planar_uav import PlanarUAVParams

__all__ = ["BRANCHES", "FeasibilityReport", "FlatState", "FlatnessError", "flat_state",
           "planar_uav_dfl_drag_terms", "reference_feasibility"]

BRANCHES = ("upright", "positive")


@dataclass(frozen=True)
class FlatState:
    """State, inputs and compensator of the planar UAV on a reference, at one instant.

    Attributes
    ----------
    x : ndarray, shape (6,)
        ``(y, z, roll, ẏ, ż, roll_rate)`` [m, m, rad, m/s, m/s, rad/s].
    u : ndarray, shape (2,)
        ``(u1, u2)`` = thrust [N], torque [N·m].
    xi : ndarray, shape (2,)
        Compensator ``(u1, u̇1)`` [N, N/s].
    xi_dot : ndarray, shape (2,)
        ``(u̇1, ü1)`` [N/s, N/s²].
    roll_acceleration : float
        ``ẍ3`` [rad/s²].
    """

    x: np.ndarray
    u: np.ndarray
    xi: np.ndarray
    xi_dot: np.ndarray
    roll_acceleration: float

    @property
    def tilt(self) -> float:
        """Angle between body ``z`` and world ``z`` [rad]: ``|roll|`` wrapped to ``[0, π]``."""
        return abs(math.remainder(float(self.x[2]), math.tau))


def flat_state(derivatives: np.ndarray, params: PlanarUAVParams, *, branch: str = "upright",
               thrust_eps: float = 1e-9) -> FlatState:
    """The planar UAV's state and inputs that realise ``y_d`` exactly (module docstring).

    Parameters
    ----------
    derivatives : array_like, shape (≥5, 2)
        Row ``k`` is ``y_d^(k)`` = ``(y, z)^(k)`` [m/s**k], k = 0..4 (higher rows ignored).
    params : PlanarUAVParams
        ``m`` [kg], ``J`` [kg·m²], ``g`` [m/s²].
    branch : {"upright", "positive"}
        ``"upright"``: ``|x3| ≤ π/2``, ``u1`` may come out negative (reported by the caller);
        ``"positive"``: ``u1 ≥ 0``, ``x3`` anywhere in ``(−π, π]``.
    thrust_eps : float
        ``|u1|`` [N] below which the map is declared singular.

    Raises
    ------
    FlatnessError
        ``|u1| ≤ thrust_eps``: the attitude is undefined (free fall).
    ValueError
        Fewer than 5 derivative rows, a wrong width, a non-finite value or an unknown branch.
    """
    d = np.asarray(derivatives, dtype=float)
    if d.ndim != 2 or d.shape[0] < 5 or d.shape[1] != 2:
        raise ValueError(f"flatness needs y_d and 4 derivatives, shape (5, 2); got {d.shape}")
    if not np.all(np.isfinite(d[:5])):
        raise ValueError("reference derivatives must be finite")
    if branch not in BRANCHES:
        raise ValueError(f"branch must be one of {BRANCHES}, got {branch!r}")
    if any(getattr(params, "drag", ())):
        if branch != "upright":
            raise ValueError("the flat map with rotor drag has the upright branch only")
        return _flat_state_drag(d, params, thrust_eps)
    m, J, g = params.m, params.J, params.g
    ay, az = d[2, 0], d[2, 1] + g
    norm = math.hypot(ay, az)
    if branch == "upright" and az < 0.0:
        u1 = -m * norm
        roll = math.atan2(ay, -az)           # the same line of thrust, pointing up: |roll| ≤ π/2
    else:
        u1 = m * norm
        roll = math.atan2(-ay, az)
    if not abs(u1) > thrust_eps:
        raise FlatnessError(
            f"the reference needs (near) zero thrust (|u1| = {abs(u1):.3g} N: ÿ = {d[2, 0]:.6g}, "
            f"z̈ + g = {az:.6g} m/s²); the attitude, and the law (56), are undefined there")
    s, c = math.sin(roll), math.cos(roll)
    # (51): m Rᵀ y⁽³⁾ = (−u1 ẋ3, u̇1)
    j1 = m * (c * d[3, 0] + s * d[3, 1])
    j2 = m * (-s * d[3, 0] + c * d[3, 1])
    rate = -j1 / u1
    u1_dot = j2
    # (53): m Rᵀ y⁽⁴⁾ = (−2 u̇1 ẋ3 − u1 ẍ3, ü1 − u1 ẋ3²)
    s1 = m * (c * d[4, 0] + s * d[4, 1])
    s2 = m * (-s * d[4, 0] + c * d[4, 1])
    roll_acc = -(s1 + 2.0 * u1_dot * rate) / u1
    u1_ddot = s2 + u1 * rate * rate
    x = np.array([d[0, 0], d[0, 1], roll, d[1, 0], d[1, 1], rate])
    return FlatState(x=x, u=np.array([u1, J * roll_acc]), xi=np.array([u1, u1_dot]),
                     xi_dot=np.array([u1_dot, u1_ddot]), roll_acceleration=float(roll_acc))


def planar_uav_dfl_drag_terms(x, xi1: float, xi2: float, m: float, g: float, drag):
    """The body-frame chain with rotor drag ``f_b = (0, ξ1) − D Rᵀ ẏ`` (the quadrotor's
    (Q51d)/(Q53d) in the plane; ``S = [[0, −1], [1, 0]]``, ``Ṙ = R S ẋ3``):

        ÿ = R f_b/m − (0, g),   m Rᵀ y⁽³⁾ = ẋ3 M + ξ2 e2 − D Rᵀ ÿ,   M = S f_b + D S v_b
        m Rᵀ y⁽⁴⁾ = ẍ3 M + ü1 e2 + K,
        K = −ẋ3² f_b + 2 ẋ3 S ḟ_b + D (ẋ3 S v̇_b + ẋ3 S Rᵀ ÿ − Rᵀ y⁽³⁾)

    Returns ``(ÿ, y⁽³⁾, M, K, s, c)`` (world ``ÿ``, ``y⁽³⁾`` as pairs)."""
    s, c = math.sin(x[2]), math.cos(x[2])
    w = x[5]
    dy, dz = drag
    vb1, vb2 = c * x[3] + s * x[4], -s * x[3] + c * x[4]                  # v_b = Rᵀ ẏ
    fb1, fb2 = -dy * vb1, xi1 - dz * vb2
    ay, az = (c * fb1 - s * fb2) / m, (s * fb1 + c * fb2) / m - g
    ra1, ra2 = c * ay + s * az, -s * ay + c * az                         # Rᵀ ÿ
    vd1, vd2 = w * vb2 + ra1, -w * vb1 + ra2                             # v̇_b
    fd1, fd2 = -dy * vd1, xi2 - dz * vd2                                 # ḟ_b
    jb1, jb2 = -w * fb2 + fd1, w * fb1 + fd2                             # m Rᵀ y⁽³⁾
    jy, jz = (c * jb1 - s * jb2) / m, (s * jb1 + c * jb2) / m
    M = (-fb2 - dy * vb2, fb1 + dz * vb1)
    rj1, rj2 = jb1 / m, jb2 / m                                          # Rᵀ y⁽³⁾
    K = (-w * w * fb1 - 2.0 * w * fd2 + dy * (-w * vd2 - w * ra2 - rj1),
         -w * w * fb2 + 2.0 * w * fd1 + dz * (w * vd1 + w * ra1 - rj2))
    return (ay, az), (jy, jz), M, K, s, c


def _flat_state_drag(d: np.ndarray, params: PlanarUAVParams, thrust_eps: float,
                     iterations: int = 50) -> FlatState:
    """The upright flat map with rotor drag ``D = diag(params.drag)`` (body ``y``, ``z``):
    ``u1 b3 = m (ÿ + g e2) + R D Rᵀ ẏ`` solved for the roll by fixed-point iteration from the
    drag-free roll, then ``m Rᵀ y⁽³⁾ = ẋ3 M + u̇1 e2 − D Rᵀ ÿ`` for ``(ẋ3, u̇1)`` and the law at
    zero error for ``(ẍ3, ü1)`` (:func:`planar_uav_dfl_drag_terms`)."""
    m, J, g = params.m, params.J, params.g
    dy, dz = params.drag
    vy, vz = d[1, 0], d[1, 1]
    roll = flat_state(d, replace(params, drag=(0.0, 0.0)), thrust_eps=thrust_eps).x[2]
    for _ in range(iterations):
        s, c = math.sin(roll), math.cos(roll)
        fy, fz = dy * (c * vy + s * vz), dz * (-s * vy + c * vz)
        ty = m * d[2, 0] + (c * fy - s * fz)
        tz = m * (d[2, 1] + g) + (s * fy + c * fz)
        if not tz > thrust_eps:
            raise FlatnessError(f"the reference with rotor drag needs a thrust ({ty:.6g}, "
                                f"{tz:.6g}) N that is zero or not upward")
        new = math.atan2(-ty, tz)
        done = abs(new - roll) < 1e-15
        roll = new
        if done:
            break
    u1 = math.hypot(ty, tz)
    x = np.array([d[0, 0], d[0, 1], roll, vy, vz, 0.0])
    (ay, az), _, M, _, s, c = planar_uav_dfl_drag_terms(x, u1, 0.0, m, g, params.drag)
    ra1, ra2 = c * d[2, 0] + s * d[2, 1], -s * d[2, 0] + c * d[2, 1]
    rj1, rj2 = m * (c * d[3, 0] + s * d[3, 1]), m * (-s * d[3, 0] + c * d[3, 1])
    rate = (rj1 + dy * ra1) / M[0]
    u1_dot = rj2 + dz * ra2 - rate * M[1]
    x[5] = rate
    _, _, M, K, s, c = planar_uav_dfl_drag_terms(x, u1, u1_dot, m, g, params.drag)
    s1, s2 = m * (c * d[4, 0] + s * d[4, 1]), m * (-s * d[4, 0] + c * d[4, 1])
    roll_acc = (s1 - K[0]) / M[0]
    u1_ddot = s2 - K[1] - roll_acc * M[1]
    return FlatState(x=x, u=np.array([u1, J * roll_acc]), xi=np.array([u1, u1_dot]),
                     xi_dot=np.array([u1_dot, u1_ddot]), roll_acceleration=float(roll_acc))


def reference_feasibility(reference, params: PlanarUAVParams, t0: float, t1: float, *,
                          dt: float = 0.01, thrust_min: float = 0.0) -> FeasibilityReport:
    """Sample the flat inputs of ``reference`` every ``dt`` [s] on ``[t0, t1]`` (upright branch).

    A reference that needs negative (or below ``thrust_min`` [N]) thrust, more than ``u1_max`` or a
    torque beyond ``u2_max`` is reported with the first time it does — so a caller can refuse it
    (:func:`fblin_ros.laws.thrust_vectored.scan_feasibility`; ``torque_peak`` is the largest
    ``|u2|`` [N·m], ``tilt_peak`` the largest ``|roll|`` [rad]).
    """
    return scan_feasibility(reference, lambda d: flat_state(d, params, branch="upright"), t0, t1,
                            dt=dt, thrust_min=thrust_min, u1_max=params.u1_max, g=params.g,
                            vertical=1, torque_max=(params.u2_max,))
