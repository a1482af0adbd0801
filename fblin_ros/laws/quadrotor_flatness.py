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

__all__ = ["FeasibilityReport", "FlatState", "FlatnessError", "cross3", "drag_jerk_terms",
           "drag_snap_solve", "flat_state", "flat_state_drag", "heading_rows",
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


def flat_state(derivatives: np.ndarray, params: QuadrotorParams, *, thrust_eps: float = 1e-9,
               drag: bool = True) -> FlatState:
    """The quadrotor's state and inputs on ``y_d`` (module docstring), upright branch.

    Parameters
    ----------
    derivatives : ndarray, shape (≥5, 4)
        ``y_d, ẏ_d, …, y_d⁽⁴⁾`` of ``(x, y, z, ψ)`` (the ψ column used up to row 2).
    params : QuadrotorParams
    thrust_eps : float
        [N]: ``|u1|`` at or below this is free fall, where the map is singular.
    drag : bool
        Use the vehicle's rotor drag ``params.drag`` (:func:`flat_state_drag`) when it is
        non-zero; False: the drag-free map.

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
    if drag and any(params.drag):
        return flat_state_drag(d, params)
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


# -- rotor drag (Faessler, Franchi, Scaramuzza, RA-L 2018) ----------------------------------------
#
# With (Q48) m p̈ = R f_b − m g e3, f_b = u1 e3 − D v_b, v_b = Rᵀ ṗ (body-frame drag linear in the
# body velocity), differentiating in the body frame (v̇_b = −ω × v_b + Rᵀ p̈):
#
#   (Q51d)  m Rᵀ p⃛   = N ω + e3 u̇1 − D Rᵀ p̈,                      N = −[f_b]× − D [v_b]×
#   (Q53d)  m Rᵀ p⁽⁴⁾ = N ω̇ + e3 ü1 + K,
#           K = ω × (ω × f_b) + 2 ω × ḟ_b + D (ω × v̇_b + ω × Rᵀ p̈ − Rᵀ p⃛),  ḟ_b = u̇1 e3 − D v̇_b
#
# so (ω, u̇1) still follow from the jerk and (ω̇, ü1) from the snap by one 4×4 solve each, with the
# heading rows (Q52) and (Q54): the quadrotor stays flat and the extended chain is again the
# designed chain of integrators when the law carries the same D. With D = 0, N ω = ξ1 (ω2, −ω1, 0)
# and (Q51d), (Q53d) are (Q51), (Q53).


def _hat(w: np.ndarray) -> np.ndarray:
    return np.array([[0.0, -w[2], w[1]], [w[2], 0.0, -w[0]], [-w[1], w[0], 0.0]])


def cross3(a, b) -> np.ndarray:
    """``a × b`` of two 3-vectors (``np.cross`` costs ~10× more on one pair)."""
    a0, a1, a2 = float(a[0]), float(a[1]), float(a[2])
    b0, b1, b2 = float(b[0]), float(b[1]), float(b[2])
    return np.array([a1 * b2 - a2 * b1, a2 * b0 - a0 * b2, a0 * b1 - a1 * b0])


def drag_jerk_terms(R: np.ndarray, v: np.ndarray, w: np.ndarray, xi1: float, xi2: float,
                    D: np.ndarray, m: float, g: float, a_extra: np.ndarray | None = None):
    """The body-frame chain of (Q51d): ``(f_b, v_b, p̈, v̇_b, N)``.

    ``R`` body → world, ``v`` world velocity [m/s], ``w`` body rates [rad/s], ``ξ = (u1, u̇1)``
    [N, N/s], ``D`` (3,) body drag [N·s/m]; ``a_extra`` [m/s²] is an estimated acceleration
    added to the model's ``p̈`` (the disturbance observer's ``d̂``).
    """
    v_b = R.T @ v
    f_b = np.array([0.0, 0.0, xi1]) - D * v_b
    acc = R @ f_b / m - np.array([0.0, 0.0, g])
    if a_extra is not None:
        acc = acc + a_extra
    vb_dot = -cross3(w, v_b) + R.T @ acc
    N = -_hat(f_b) - D[:, None] * _hat(v_b)
    return f_b, v_b, acc, vb_dot, N


def heading_rows(R: np.ndarray, w: np.ndarray):
    """``(n², ψ̇, h·ḣ, h × ḧ⁰)`` of (Q52), (Q54): ``h = (R11, R21)``, ``ḣ``, ``ḧ⁰`` (ω̇ = 0)."""
    e1 = np.array([1.0, 0.0, 0.0])
    h = R[:2, 0]
    hd = (R @ cross3(w, e1))[:2]
    hdd0 = (R @ cross3(w, cross3(w, e1)))[:2]
    n2 = float(h @ h)
    psi_dot = float(h[0] * hd[1] - h[1] * hd[0]) / n2
    return n2, psi_dot, float(h @ hd), float(h[0] * hdd0[1] - h[1] * hdd0[0])


def drag_snap_solve(R, w, f_b, v_b, vb_dot, acc, jerk, xi2, N, D, c, n2, psi_dot, hdot,
                    cross0, psi_dd, r33_min: float = 0.0):
    """``(ω̇, ü1)`` from (Q53d) with ``m Rᵀ p⁽⁴⁾ = c`` and (Q54) with ``ψ̈ = psi_dd``."""
    fb_dot = np.array([0.0, 0.0, xi2]) - D * vb_dot
    K = (cross3(w, cross3(w, f_b)) + 2.0 * cross3(w, fb_dot)
         + D * (cross3(w, vb_dot) + cross3(w, R.T @ acc) - R.T @ jerk))
    M = np.zeros((4, 4))
    rhs = np.zeros(4)
    M[:3, :3], M[:3, 3], rhs[:3] = N, (0.0, 0.0, 1.0), c - K
    M[3, 1], M[3, 2] = R[2, 1], max(R[2, 2], r33_min)
    rhs[3] = psi_dd * n2 + 2.0 * psi_dot * hdot - cross0
    sol = np.linalg.solve(M, rhs)
    return sol[:3], float(sol[3])


def flat_state_drag(derivatives: np.ndarray, params: QuadrotorParams, *, iterations: int = 50) -> FlatState:
    """:func:`flat_state` with rotor drag ``D = diag(params.drag)``: ``u1 b3 = m (p̈ + g e3) +
    R D Rᵀ ṗ`` solved for ``R`` by fixed-point iteration from the drag-free attitude (the drag
    force is a small fraction of the thrust), then (Q51d) for ``(ω, u̇1)`` and (Q53d) for
    ``(ω̇, ü1)``."""
    fs = flat_state(derivatives, params, drag=False)
    d = np.asarray(derivatives, dtype=float)
    m, g = params.m, params.g
    D = np.asarray(params.drag, dtype=float)
    R = fs.R
    psi = d[0, 3]
    v = d[1, :3]
    yc = np.array([-math.sin(psi), math.cos(psi), 0.0])
    for _ in range(iterations):
        t = m * (d[2, :3] + np.array([0.0, 0.0, g])) + R @ (D * (R.T @ v))
        norm = float(np.linalg.norm(t))
        if not (norm > 1e-9 and t[2] > 1e-9):
            raise FlatnessError(f"the reference with rotor drag needs a thrust {np.round(t, 6)}"
                                " N that is zero or not upward")
        b3 = t / norm
        b1 = cross3(yc, b3)
        b1 /= np.linalg.norm(b1)
        R_new = np.column_stack([b1, cross3(b3, b1), b3])
        done = np.abs(R_new - R).max() < 1e-15
        R = R_new
        if done:
            break
    u1 = float(b3 @ t)
    # (Q51d) with (Q52): (ω, u̇1)
    zero = np.zeros(3)
    f_b, v_b, acc, _, N = drag_jerk_terms(R, v, zero, u1, 0.0, D, m, g)
    M = np.zeros((4, 4))
    rhs = np.zeros(4)
    M[:3, :3], M[:3, 3] = N, (0.0, 0.0, 1.0)
    rhs[:3] = m * R.T @ d[3, :3] + D * (R.T @ d[2, :3])
    n2 = R[0, 0] ** 2 + R[1, 0] ** 2
    M[3, 1], M[3, 2], rhs[3] = R[2, 1], R[2, 2], d[1, 3] * n2
    sol = np.linalg.solve(M, rhs)
    w, u1_dot = sol[:3], float(sol[3])
    f_b, v_b, acc, vb_dot, N = drag_jerk_terms(R, v, w, u1, u1_dot, D, m, g)
    n2, psi_dot, hdot, cross0 = heading_rows(R, w)
    w_dot, u1_ddot = drag_snap_solve(R, w, f_b, v_b, vb_dot, d[2, :3], d[3, :3], u1_dot, N, D,
                                     m * R.T @ d[4, :3], n2, psi_dot, hdot, cross0, d[2, 3])
    J = params.inertia
    tau = J @ w_dot + cross3(w, J @ w)
    x = np.concatenate([d[0, :3], v, quaternion_from_matrix(R), w])
    return FlatState(x=x, u=np.concatenate([[u1], tau]), xi=np.array([u1, u1_dot]),
                     xi_dot=np.array([u1_dot, u1_ddot]), R=R, angular_acceleration=w_dot)
