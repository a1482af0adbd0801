"""The quadrotor in 3-D: dynamic feedback linearization with snap control.

The 3-D version of the planar UAV's law (51)–(57), numbered like it (``Q`` for quadrotor). The
plant is (Q48)–(Q50) of :mod:`fblin_ros.plants.quadrotor`: ``m p̈ = u1 R e3 − m g e3``,
``J ω̇ = τ − ω × J ω``, ``Ṙ = R [ω]×``. The outputs are the position ``p`` and the heading

    ψ = atan2(R21, R11)                        (the ZYX yaw: body x projected on the horizontal)

Differentiating the position (``b3 = R e3``, ``ḃ3 = R (ω × e3)``) with the thrust's dynamic
extension ``ξ = (u1, u̇1)`` [N, N/s] (the compensator):

    (Q51)  p⃛ = (1/m) R (ξ1 ω2, −ξ1 ω1, ξ2)
    (Q53)  m Rᵀ p⁽⁴⁾ = (ξ1 ω̇2 + 2 ξ2 ω2 + ξ1 ω1 ω3,  −ξ1 ω̇1 − 2 ξ2 ω1 + ξ1 ω2 ω3,  ü1 − ξ1 (ω1² + ω2²))

and the heading (``h = (R11, R21)``, ``n² = |h|²``, ``ḣ``, ``ḧ`` the first two rows of
``ḃ1 = R (ω × e1)`` and ``b̈1 = R (ω × (ω × e1) + ω̇ × e1)``):

    (Q52)  ψ̇ = (h × ḣ)/n²
    (Q54)  ψ̈ = (h × ḧ)/n² − 2 ψ̇ (h · ḣ)/n²,   in which ω̇ enters as  (R32 ω̇2 + R33 ω̇3)/n²

so the new inputs ``(ü1, τ)`` appear in ``(p⁽⁴⁾, ψ̈)``: relative degrees ``(4, 4, 4, 2)``, and
4 + 4 + 4 + 2 = 14 = 12 + 2 — the extended system (12 states + ξ) is fully linearized, no zero
dynamics. With ``v_p`` and ``v_ψ`` the desired snap and yaw acceleration, and ``c = m Rᵀ v_p``,
(Q53)–(Q54) solve for the inputs:

    (Q56a)  ω̇1 = −(c2 + 2 ξ2 ω1 − ξ1 ω2 ω3)/ξ1,   ω̇2 = (c1 − 2 ξ2 ω2 − ξ1 ω1 ω3)/ξ1,
            ü1 = c3 + ξ1 (ω1² + ω2²)
    (Q56b)  ω̇3 = (n² v_ψ + 2 ψ̇ (h · ḣ) − h × ḧ⁰ − R32 ω̇2)/R33   (ḧ⁰: ḧ with ω̇ = 0)
    (Q56c)  τ = J ω̇ + ω × J ω
    (Q57)   v_p = p_d⁽⁴⁾ − Σ_{i=0..3} K_i (p⁽ⁱ⁾ − p_d⁽ⁱ⁾),   v_ψ = ψ̈_d − k_ψ1 ė_ψ − k_ψ0 e_ψ

giving ``p⁽⁴⁾ = v_p``, ``ψ̈ = v_ψ``: the error ``z = (e, ė, ë, e⃛)`` (``e`` and ``ė`` of
``(x, y, z, ψ)``, ``ë`` and ``e⃛`` of ``(x, y, z)``; 14 entries, stacked by derivative) obeys
``ż = A z`` (:class:`QuadrotorGains`). ``e_ψ`` is wrapped to ``(−π, π]``. The plant input is
``u = (ξ1, τ)`` and ``ξ̇ = (ξ2, ü1)``.

Singular set. The decoupling matrix of ``(p⁽⁴⁾, ψ̈)`` in ``(ü1, τ)`` has
``det G = ± ξ1² R33 / (m³ n² det J)``: it is singular where ``u1 = ξ1 = 0`` (no thrust: the
attitude does not reach the acceleration) and where ``R33 = b3 · e3 = 0`` (thrust horizontal).
The heading itself is undefined where ``n = 0`` (body ``x`` vertical — the ZYX parametrization's
gimbal lock, pitch ±90°); since ``n² ≥ R33²`` (Cauchy–Schwarz on the cofactor
``R33 = R11 R22 − R12 R21``), keeping the tilt ``acos(R33)`` below 90° keeps the law away from
both. The plant has no such singularity (its attitude is a quaternion); the parametrization lives
only in the output ``ψ``.

Guards (bounded and reported, never NaN; the loop is not linear while one is active):

* thrust (``ξ1 → 0``): at or below ``thrust_min`` [N] the divisions use ``thrust_min``, ``ξ1``
  may not decrease further (``ξ̇1 = max(ξ2, 0)``, and ``ξ̇2 ≥ 0`` while ``ξ2 ≤ 0``), the controller
  clamps ``ξ1 ≥ thrust_min`` when it integrates; ``status["thrust_guard"]``;
* tilt (``R33 → 0``): below ``cos(tilt_max)`` the division in (Q56b) uses ``cos(tilt_max)``
  instead; ``status["tilt_guard"]``. A reference needing more than ``tilt_max`` is refused by the
  start-up check (:func:`fblin_ros.laws.quadrotor_flatness.reference_feasibility`).

A yaw reference is required: the reference has ``dim == 4`` (``x, y, z, ψ``) and derivatives up to
the 4th (the ψ column is used to its 2nd).

The real air (docs/nodes/quadrotor.md): with rotor drag in the model (``params.drag``) the law
is (Q51d)–(Q53d) of :mod:`fblin_ros.laws.quadrotor_flatness` (:func:`quadrotor_dfl_drag`), and
the error is again ``ż = A z``; a disturbance observer (QD, :class:`ObserverGains`) adds its
estimate of what the model leaves out to ``p̈`` and ``p⃛``, its states in ``ξ``, its augmented
loop proven Hurwitz by :func:`augmented_closed_loop_matrix`; a motor lag
(``params.motor_time_constant``) is led by the command (QL,
:meth:`~fblin_ros.laws.thrust_extension.ThrustVectoredController.update`).

The hot path (:func:`quadrotor_dfl_scalar`) uses ``math``-module scalars only;
:func:`quadrotor_dfl` is the same law in numpy as (Q51)–(Q57) read, and a test checks both agree.
"""
from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass, replace

import numpy as np

from fblin_ros.laws.controller import Evaluation
from fblin_ros.laws.gains import ChainGains, GainError
from fblin_ros.laws.hold import HoldConfig
from fblin_ros.laws.quadrotor_flatness import (FeasibilityReport, cross3, drag_jerk_terms,
                                               drag_snap_solve,
                                               flat_state, heading_rows, reference_feasibility)
from fblin_ros.laws.thrust_extension import SAFE_MODES, ThrustVectoredController
from fblin_ros.laws.thrust_vectored import InfeasibleReference
from fblin_ros.plants.quadrotor import Quadrotor, QuadrotorParams, rotation_matrix

__all__ = ["DEFAULT_POLES", "DEFAULT_TILT_MAX", "DEFAULT_YAW_POLES", "GAMMA", "InfeasibleReference",
           "OUTPUT_NAMES", "ObserverGains", "QuadrotorController", "QuadrotorGains", "SAFE_MODES",
           "Z_INDEX", "Z_ORDER", "augmented_closed_loop_matrix", "observer_gains",
           "quadrotor_dfl", "quadrotor_dfl_drag", "quadrotor_dfl_scalar", "quadrotor_gains",
           "wrap_angle"]

OUTPUT_NAMES = ("x", "y", "z", "yaw")
#: relative degrees of (x, y, z, ψ) after the extension
GAMMA = (4, 4, 4, 2)
#: default closed-loop poles [1/s]: each position axis' 4th-order chain, the heading's 2nd-order one
DEFAULT_POLES = (-2.0, -2.5, -3.0, -3.5)
DEFAULT_YAW_POLES = (-3.0, -4.0)
#: default tilt guard [rad] (70°)
DEFAULT_TILT_MAX = math.radians(70.0)
#: the error state's entries: z[Z_INDEX[(output, derivative)]]
Z_ORDER = tuple((i, j) for j in range(4) for i in range(4) if j < GAMMA[i])
Z_INDEX = {key: n for n, key in enumerate(Z_ORDER)}


@dataclass(frozen=True)
class QuadrotorGains:
    """``K0..K3`` of the three position chains and ``k_ψ0, k_ψ1`` of the heading, (Q57).

    Attributes
    ----------
    position : ChainGains, shape (3, 4)
        Row ``i`` (x, y, z): ``(k0, k1, k2, k3)`` [1/s⁴, 1/s³, 1/s², 1/s], Routh–Hurwitz checked.
    yaw : ChainGains, shape (1, 2)
        ``(k_ψ0, k_ψ1)`` [1/s², 1/s].
    """

    position: ChainGains
    yaw: ChainGains

    def __post_init__(self) -> None:
        if self.position.k.shape != (3, 4):
            raise GainError(f"the quadrotor's position gains need shape (3, 4) (K0..K3 per axis), "
                            f"got {self.position.k.shape}")
        if self.yaw.k.shape != (1, 2):
            raise GainError(f"the quadrotor's yaw gains need shape (1, 2) (k_ψ0, k_ψ1), got "
                            f"{self.yaw.k.shape}")

    def rows(self) -> list[np.ndarray]:
        """One gain row per output (x, y, z, ψ), ascending derivative."""
        return [*self.position.k, self.yaw.k[0]]

    def closed_loop_matrix(self) -> np.ndarray:
        """``A`` (14×14) of ``ż = A z``, ``z`` stacked by derivative as :data:`Z_ORDER`:
        ``(e_x, e_y, e_z, e_ψ, ė_x, ė_y, ė_z, ė_ψ, ë_x, ë_y, ë_z, e⃛_x, e⃛_y, e⃛_z)``."""
        n = len(Z_ORDER)
        A = np.zeros((n, n))
        for i, k in enumerate(self.rows()):
            g = GAMMA[i]
            for j in range(g - 1):
                A[Z_INDEX[(i, j)], Z_INDEX[(i, j + 1)]] = 1.0
            for j in range(g):
                A[Z_INDEX[(i, g - 1)], Z_INDEX[(i, j)]] = -k[j]
        return A

    def eigenvalues(self) -> np.ndarray:
        return np.linalg.eigvals(self.closed_loop_matrix())


def quadrotor_gains(k: Sequence[float] | Sequence[Sequence[float]] | None = None,
                    poles: Sequence[complex] | Sequence[Sequence[complex]] | None = None,
                    k_yaw: Sequence[float] | None = None,
                    yaw_poles: Sequence[complex] | None = None) -> QuadrotorGains:
    """The gains of (Q57) from gains or closed-loop poles, per output chain.

    Parameters
    ----------
    k : array_like, shape (4,) or (3, 4), optional
        ``(k0, k1, k2, k3)`` for the three axes or one row per axis ``(x, y, z)``.
    poles : array_like, shape (4,) or (3, 4), optional
        Four closed-loop poles [1/s] (real or conjugate pairs), for all axes or per axis. Exactly
        one of ``k`` and ``poles``; neither gives :data:`DEFAULT_POLES`.
    k_yaw : array_like, shape (2,), optional
        ``(k_ψ0, k_ψ1)``; or ``yaw_poles`` (2 poles, default :data:`DEFAULT_YAW_POLES`).

    Raises
    ------
    GainError
        Non-Hurwitz gains (Routh–Hurwitz, docs/theory.md), a pole with a non-negative real part, a
        wrong shape, both gains and poles for one chain.
    """
    if k is not None and poles is not None:
        raise GainError("give either the position gains k0..k3 or the closed-loop poles, not both")
    if k_yaw is not None and yaw_poles is not None:
        raise GainError("give either the yaw gains or the yaw poles, not both")
    if k is None:
        arr = np.asarray(DEFAULT_POLES if poles is None else poles, dtype=complex)
        if arr.shape not in ((4,), (3, 4)):
            raise GainError(f"give 4 closed-loop poles (or 3 rows of 4, for x, y and z); got "
                            f"shape {arr.shape}")
        position = ChainGains.from_poles(arr, 3, OUTPUT_NAMES[:3])
    else:
        arr = np.asarray(k, dtype=float)
        if arr.shape == (4,):
            arr = np.vstack([arr] * 3)
        if arr.shape != (3, 4):
            raise GainError(f"position gains must be (k0, k1, k2, k3) or 3 rows of 4 (x, y, z); "
                            f"got shape {arr.shape}")
        position = ChainGains(arr, OUTPUT_NAMES[:3])
    if k_yaw is None:
        arr = np.asarray(DEFAULT_YAW_POLES if yaw_poles is None else yaw_poles, dtype=complex)
        if arr.shape != (2,):
            raise GainError(f"give 2 closed-loop poles for the yaw; got shape {arr.shape}")
        yaw = ChainGains.from_poles(arr, 1, ("yaw",))
    else:
        arr = np.asarray(k_yaw, dtype=float)
        if arr.shape != (2,):
            raise GainError(f"yaw gains must be (k_ψ0, k_ψ1); got shape {arr.shape}")
        yaw = ChainGains(arr[None, :], ("yaw",))
    return QuadrotorGains(position, yaw)


def wrap_angle(a: float) -> float:
    """``a`` wrapped to ``[−π, π]`` [rad]."""
    return math.remainder(a, math.tau)


def quadrotor_dfl_scalar(x, xi, yd, k, m: float, J, Ji, g: float, thrust_min: float,
                         r33_min: float):
    """The law (Q51)–(Q57) on plain floats: the control-cycle hot path.

    Parameters
    ----------
    x : sequence of ≥ 13 floats
        ``(p, v, q, ω)`` (:mod:`fblin_ros.plants.quadrotor`); ``q`` need not be normalised.
    xi : sequence of 2 floats
        ``(ξ1, ξ2) = (u1, u̇1)`` [N, N/s].
    yd : sequence of 20 floats
        ``y_d, ẏ_d, ÿ_d, y_d⁽³⁾, y_d⁽⁴⁾`` of ``(x, y, z, ψ)`` flattened row-major [m/s**k, rad/s**k].
    k : sequence of 14 floats
        ``(k_x0..k_x3, k_y0..k_y3, k_z0..k_z3, k_ψ0, k_ψ1)``.
    m, g : float
        Mass [kg], gravity [m/s²].
    J, Ji : sequence of 9 floats
        ``J`` and ``J⁻¹`` row-major [kg·m², 1/(kg·m²)].
    thrust_min : float
        Thrust guard [N]; ``r33_min``: tilt guard ``cos(tilt_max)`` (module docstring).

    Returns
    -------
    tuple
        ``(u, ξ̇, z, thrust_guard, tilt_guard, r33)``: ``u = (u1, τx, τy, τz)``, ``ξ̇ = (ξ̇1, ξ̇2)``,
        ``z`` the 14 errors in :data:`Z_ORDER`, ``r33 = cos(tilt)``.
    """
    w1, w2, w3 = x[10], x[11], x[12]
    R11, R12, R13, R21, R22, R23, R31, R32, R33 = rotation_matrix(x[6], x[7], x[8], x[9])
    xi1, xi2 = xi
    im = 1.0 / m
    # output derivatives from state and compensator: (Q48), (Q51)
    a = xi1 * im
    ax, ay, az = a * R13, a * R23, a * R33 - g
    s1, s2 = xi1 * w2, -xi1 * w1
    jx = (R11 * s1 + R12 * s2 + R13 * xi2) * im
    jy = (R21 * s1 + R22 * s2 + R23 * xi2) * im
    jz = (R31 * s1 + R32 * s2 + R33 * xi2) * im
    # heading (Q52): h = (R11, R21), ḣ = rows 1-2 of ω3 b2 − ω2 b3
    n2 = R11 * R11 + R21 * R21
    if n2 < r33_min * r33_min:
        n2 = r33_min * r33_min
    hd1 = w3 * R12 - w2 * R13
    hd2 = w3 * R22 - w2 * R23
    psi = math.atan2(R21, R11)
    psid = (R11 * hd2 - R21 * hd1) / n2
    # errors
    ex, ey, ez = x[0] - yd[0], x[1] - yd[1], x[2] - yd[2]
    epsi = math.remainder(psi - yd[3], math.tau)
    dx, dy, dz = x[3] - yd[4], x[4] - yd[5], x[5] - yd[6]
    dpsi = psid - yd[7]
    ax_, ay_, az_ = ax - yd[8], ay - yd[9], az - yd[10]
    jx_, jy_, jz_ = jx - yd[12], jy - yd[13], jz - yd[14]
    # (Q57)
    vx = yd[16] - (k[0] * ex + k[1] * dx + k[2] * ax_ + k[3] * jx_)
    vy = yd[17] - (k[4] * ey + k[5] * dy + k[6] * ay_ + k[7] * jy_)
    vz = yd[18] - (k[8] * ez + k[9] * dz + k[10] * az_ + k[11] * jz_)
    vpsi = yd[11] - (k[12] * epsi + k[13] * dpsi)
    # (Q56a): c = m Rᵀ v_p
    c1 = m * (R11 * vx + R21 * vy + R31 * vz)
    c2 = m * (R12 * vx + R22 * vy + R32 * vz)
    c3 = m * (R13 * vx + R23 * vy + R33 * vz)
    thrust_guard = xi1 <= thrust_min
    d = thrust_min if thrust_guard else xi1
    wd1 = -(c2 + 2.0 * xi2 * w1 - xi1 * w2 * w3) / d
    wd2 = (c1 - 2.0 * xi2 * w2 - xi1 * w1 * w3) / d
    u1dd = c3 + xi1 * (w1 * w1 + w2 * w2)
    # (Q56b): ḧ⁰ = rows 1-2 of R (−(ω2² + ω3²), ω1 ω2, ω1 ω3)
    b1, b2, b3 = -(w2 * w2 + w3 * w3), w1 * w2, w1 * w3
    h01 = R11 * b1 + R12 * b2 + R13 * b3
    h02 = R21 * b1 + R22 * b2 + R23 * b3
    cross0 = R11 * h02 - R21 * h01
    dot = R11 * hd1 + R21 * hd2
    tilt_guard = R33 < r33_min
    wd3 = (n2 * vpsi + 2.0 * psid * dot - cross0 - R32 * wd2) / (r33_min if tilt_guard else R33)
    # (Q56c): τ = J ω̇ + ω × J ω
    hx = J[0] * w1 + J[1] * w2 + J[2] * w3
    hy = J[3] * w1 + J[4] * w2 + J[5] * w3
    hz = J[6] * w1 + J[7] * w2 + J[8] * w3
    t1 = J[0] * wd1 + J[1] * wd2 + J[2] * wd3 + (w2 * hz - w3 * hy)
    t2 = J[3] * wd1 + J[4] * wd2 + J[5] * wd3 + (w3 * hx - w1 * hz)
    t3 = J[6] * wd1 + J[7] * wd2 + J[8] * wd3 + (w1 * hy - w2 * hx)
    if thrust_guard:
        xi1_dot = xi2 if xi2 > 0.0 else 0.0
        xi2_dot = u1dd if (xi2 > 0.0 or u1dd > 0.0) else 0.0
    else:
        xi1_dot, xi2_dot = xi2, u1dd
    z = (ex, ey, ez, epsi, dx, dy, dz, dpsi, ax_, ay_, az_, jx_, jy_, jz_)
    return (xi1, t1, t2, t3), (xi1_dot, xi2_dot), z, thrust_guard, tilt_guard, R33


def quadrotor_dfl(x: np.ndarray, xi: np.ndarray, yd: np.ndarray, gains: QuadrotorGains,
                  params: QuadrotorParams) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """The law (Q51)–(Q57) in matrix form, without the guards (a reference for the hot path).

    Parameters
    ----------
    x : ndarray, shape (≥13,)
        State (see :mod:`fblin_ros.plants.quadrotor`).
    xi : ndarray, shape (2,)
        ``(u1, u̇1)`` [N, N/s]; ``ξ1`` must be non-zero.
    yd : ndarray, shape (≥5, 4)
        ``y_d`` of ``(x, y, z, ψ)`` and its derivatives up to the 4th.

    Returns
    -------
    u : ndarray (4,) ``(ξ1, τ)``;  xi_dot : ndarray (2,) ``(ξ2, ü1)``;  z : ndarray (14,)
    """
    m, g = params.m, params.g
    J = params.inertia
    R = np.array(rotation_matrix(*x[6:10])).reshape(3, 3)
    w = np.asarray(x[10:13], dtype=float)
    xi1, xi2 = xi
    e3 = np.array([0.0, 0.0, 1.0])
    hat = np.array([[0, -w[2], w[1]], [w[2], 0, -w[0]], [-w[1], w[0], 0]])
    acc = xi1 / m * R[:, 2] - g * e3                                            # (Q48)
    jerk = R @ np.array([xi1 * w[1], -xi1 * w[0], xi2]) / m                     # (Q51)
    b1 = R[:, 0]
    b1_dot = R @ hat @ np.array([1.0, 0.0, 0.0])
    h, hd = b1[:2], b1_dot[:2]
    n2 = h @ h
    psi = math.atan2(h[1], h[0])
    psi_dot = (h[0] * hd[1] - h[1] * hd[0]) / n2                                # (Q52)
    e_pos = np.stack([x[0:3], x[3:6], acc, jerk]) - yd[:4, :3]
    e_psi = np.array([wrap_angle(psi - yd[0, 3]), psi_dot - yd[1, 3]])
    v_p = yd[4, :3] - np.einsum("ij,ji->i", gains.position.k, e_pos)           # (Q57)
    v_psi = yd[2, 3] - gains.yaw.k[0] @ e_psi
    # (Q53) and (Q54) are affine in (ü1, ω̇): solve M (ü1, ω̇) = rhs
    c = m * R.T @ v_p
    M = np.zeros((4, 4))
    rhs = np.zeros(4)
    M[0, 2], rhs[0] = xi1, c[0] - 2 * xi2 * w[1] - xi1 * w[0] * w[2]
    M[1, 1], rhs[1] = -xi1, c[1] + 2 * xi2 * w[0] - xi1 * w[1] * w[2]
    M[2, 0], rhs[2] = 1.0, c[2] + xi1 * (w[0] ** 2 + w[1] ** 2)
    # ψ̈ = (h × ḧ)/n² − 2 ψ̇ (h·ḣ)/n², ḧ = rows 1-2 of R (ω × (ω × e1) + ω̇ × e1)
    hdd0 = (R @ np.cross(w, np.cross(w, [1.0, 0.0, 0.0])))[:2]
    Rw = R[:2] @ np.array([[0, 0, 0], [0, 0, 1], [0, -1, 0]])                   # ω̇ ↦ ω̇ × e1
    M[3, 1:] = (h[0] * Rw[1] - h[1] * Rw[0]) / n2
    rhs[3] = v_psi - ((h[0] * hdd0[1] - h[1] * hdd0[0]) / n2 - 2 * psi_dot * (h @ hd) / n2)
    sol = np.linalg.solve(M, rhs)
    u1dd, w_dot = sol[0], sol[1:]
    tau = J @ w_dot + np.cross(w, J @ w)                                        # (Q56c)
    z = np.concatenate([e_pos[0], [e_psi[0]], e_pos[1], [e_psi[1]], e_pos[2], e_pos[3]])
    return np.concatenate([[xi1], tau]), np.array([xi2, u1dd]), z


@dataclass(frozen=True)
class ObserverGains:
    """``l1..ln`` (``n`` = 2 or 3) of the disturbance observer (QD), the same on every axis.

    The unknown acceleration ``d`` [m/s²] (world; mis-set drag, wind, a mass error) enters
    ``p̈ = p̈_model + d``. It is modelled constant (``n = 2``: states ``v̂, d̂``) or a ramp
    (``n = 3``: ``v̂, d̂, r̂ ≈ ḋ``) and estimated from the measured velocity:

        v̂̇ = p̈_model + d̂ + l1 (ṗ − v̂),   d̂̇ = [r̂] + l2 (ṗ − v̂),   [r̂̇ = l3 (ṗ − v̂)]

    The errors ``(ε_v, ε_d[, ε_r])`` obey a companion system with characteristic polynomial
    ``s^n + l1 s^(n−1) + … + ln``: Hurwitz exactly when the chain gains are (Routh–Hurwitz,
    checked on creation). A ramp model leaves ``ε_d ∝ s²`` at low frequency, a constant one
    ``∝ s``: on a drag that turns with the velocity the ramp model is the better one.
    """

    chain: ChainGains

    @property
    def order(self) -> int:
        return int(self.chain.k.shape[1])

    @property
    def l(self) -> tuple[float, ...]:
        """``(l1, …, ln)``: ``l_i`` the coefficient of ``s^(n−i)``."""
        k = self.chain.k[0]
        return tuple(float(k[self.order - i]) for i in range(1, self.order + 1))


def observer_gains(poles: Sequence[complex] | None = None,
                   l: Sequence[float] | None = None) -> ObserverGains:
    """:class:`ObserverGains` from 2 or 3 poles [1/s] or gains ``l = (l1, …, ln)``
    (``GainError`` if not Hurwitz or of another length)."""
    if (poles is None) == (l is None):
        raise GainError("give either the observer's poles or its gains (l1, l2[, l3])")
    if poles is not None:
        arr = np.asarray(poles, dtype=complex)
        if arr.shape not in ((2,), (3,)):
            raise GainError(f"give 2 or 3 observer poles (a constant or a ramp disturbance), "
                            f"got shape {arr.shape}")
        return ObserverGains(ChainGains.from_poles(arr, 1, ("observer",)))
    arr = np.asarray(l, dtype=float)
    if arr.shape not in ((2,), (3,)):
        raise GainError(f"observer gains must be (l1, l2) or (l1, l2, l3), got shape "
                        f"{arr.shape}")
    return ObserverGains(ChainGains(arr[::-1][None, :].copy(), ("observer",)))


def augmented_closed_loop_matrix(gains: QuadrotorGains, observer: ObserverGains) -> np.ndarray:
    """``A`` of the law with the disturbance observer under the disturbance it models
    (constant, or a ramp): the state ``(z, ε_v, ε_d[, ε_r])``, ``z`` the true errors as
    :data:`Z_ORDER`, then the observer's errors per axis ``x, y, z``.

    The chain sees the observer through what the law feeds back, ``ë − ε_d`` and
    ``e⃛ + l2 ε_v [− ε_r]``: the top rows gain ``k2 ε_d − k3 l2 ε_v [+ k3 ε_r]``, and the
    observer's errors do not see the chain. Block triangular: the eigenvalues are the chain's
    and the observer's, Hurwitz by construction — and checked sampled like every designed ``A``.
    """
    A14 = gains.closed_loop_matrix()
    n, order = A14.shape[0], observer.order
    l = observer.l
    A = np.zeros((n + 3 * order, n + 3 * order))
    A[:n, :n] = A14
    for i in range(3):
        k = gains.position.k[i]
        top = Z_INDEX[(i, 3)]
        idx = [n + 3 * j + i for j in range(order)]        # ε_v, ε_d[, ε_r] of axis i
        A[top, idx[1]] += k[2]
        A[top, idx[0]] -= k[3] * l[1]
        if order == 3:
            A[top, idx[2]] += k[3]
        for j in range(order):                              # the observer's companion
            A[idx[j], idx[0]] = -l[j]
            if j + 1 < order:
                A[idx[j], idx[j + 1]] = 1.0
    return A


def quadrotor_dfl_drag(x, xi, yd, gains: QuadrotorGains, params: QuadrotorParams, *,
                       observer: ObserverGains | None = None, thrust_min: float = 0.0,
                       r33_min: float = 0.0):
    """The law with rotor drag (Q51d)–(Q53d) and, optionally, the disturbance observer (QD).

    Parameters
    ----------
    x : ndarray (≥13,)
        ``(p, v, q, ω)``.
    xi : ndarray (2,), (8,) or (11,)
        ``(u1, u̇1)`` [N, N/s], then with the observer ``v̂`` [m/s], ``d̂`` [m/s²] and (ramp
        model) ``r̂`` [m/s³] (world).
    yd : ndarray (≥5, 4)
        The reference's derivatives.

    The acceleration and jerk the law feeds back are the model's plus the estimate,
    ``p̈ = p̈_m + d̂``, ``p⃛ = p⃛_m + d̂̇`` (the drag terms of (Q53d) evaluated with them); the
    snap it asks the model for is ``v_p`` (a feedforward of ``d̈̂`` would feed the observer's
    fastest error into the chain). The guards are those of :func:`quadrotor_dfl_scalar`.

    Returns
    -------
    ``(u, ξ̇, z, thrust_guard, tilt_guard, r33)`` as :func:`quadrotor_dfl_scalar`.
    """
    m, g = params.m, params.g
    D = np.asarray(params.drag, dtype=float)
    R = np.array(rotation_matrix(*x[6:10])).reshape(3, 3)
    v = np.asarray(x[3:6], dtype=float)
    w = np.asarray(x[10:13], dtype=float)
    xi1, xi2 = float(xi[0]), float(xi[1])
    thrust_guard = xi1 <= thrust_min
    if observer is not None:
        v_hat, d_hat = np.asarray(xi[2:5], dtype=float), np.asarray(xi[5:8], dtype=float)
        r_hat = np.asarray(xi[8:11], dtype=float) if observer.order == 3 else None
        eps_v = v - v_hat
        l = observer.l
        d_hat_dot = l[1] * eps_v if r_hat is None else r_hat + l[1] * eps_v
    else:
        d_hat = None
    f_b, v_b, acc, vb_dot, N = drag_jerk_terms(R, v, w, max(xi1, thrust_min), xi2, D, m, g,
                                               d_hat)
    jerk = R @ (N @ w + np.array([0.0, 0.0, xi2]) - D * (R.T @ acc)) / m             # (Q51d)
    if observer is not None:
        jerk = jerk + d_hat_dot
    n2, psi_dot, hdot, cross0 = heading_rows(R, w)
    n2 = max(n2, r33_min * r33_min)
    psi = math.atan2(R[1, 0], R[0, 0])
    e_pos = np.stack([x[0:3], v, acc, jerk]) - yd[:4, :3]
    e_psi = (wrap_angle(psi - yd[0, 3]), psi_dot - yd[1, 3])
    v_p = yd[4, :3] - np.einsum("ij,ji->i", gains.position.k, e_pos)                # (Q57)
    kpsi = gains.yaw.k[0]
    v_psi = yd[2, 3] - kpsi[0] * e_psi[0] - kpsi[1] * e_psi[1]
    w_dot, u1dd = drag_snap_solve(R, w, f_b, v_b, vb_dot, acc, jerk, xi2, N, D,
                                  m * R.T @ v_p, n2, psi_dot, hdot, cross0, v_psi, r33_min)
    tau = params.inertia @ w_dot + cross3(w, params.inertia @ w)                 # (Q56c)
    if thrust_guard:
        xi_dot = [max(xi2, 0.0), u1dd if (xi2 > 0.0 or u1dd > 0.0) else 0.0]
    else:
        xi_dot = [xi2, u1dd]
    if observer is not None:
        xi_dot += [*(acc + l[0] * eps_v), *d_hat_dot]          # acc = p̈_model + d̂
        if r_hat is not None:
            xi_dot += [*(l[2] * eps_v)]
    z = (*e_pos[0], e_psi[0], *e_pos[1], e_psi[1], *e_pos[2], *e_pos[3])
    return ((xi1, *tau), xi_dot, z, thrust_guard, bool(R[2, 2] < r33_min), float(R[2, 2]))


class QuadrotorController(ThrustVectoredController):
    """Dynamic feedback linearization of the quadrotor around a reference (module docstring).

    Parameters
    ----------
    params : QuadrotorParams
        The controller's model (``m``, ``J``, ``g``) and the limits it reports against.
    gains : QuadrotorGains
        From :func:`quadrotor_gains`.
    reference : Reference
        ``dim == 4`` (world ``x, y, z`` and the heading ``ψ``), ``order ≥ 4``.
    thrust_min : float, optional
        Thrust guard [N]; default ``0.05 m g``; in ``(0, u1_max)``.
    tilt_max : float, optional
        Tilt guard [rad], in ``(0, π/2)``; default :data:`DEFAULT_TILT_MAX`.
    hold : HoldConfig or str
        The command held between states in a sampled loop (:mod:`fblin_ros.laws.hold`); the
        prediction integrates the rigid body (Q48)–(Q50) with ``params``' ``m``, ``J``, ``g``
        (the law's own model, its rotor drag included; a motor lag is led, not predicted)
        under this law.
    observer : ObserverGains, optional
        The disturbance observer (QD); ``ξ`` then carries ``v̂, d̂[, r̂]``.

    ``evaluate`` returns ``Evaluation.error = z`` in :data:`Z_ORDER`, so ``closed_loop_matrix`` is
    ``A`` and ``ż = A z`` while no guard or limit is active. ``status`` holds ``thrust_guard``,
    ``tilt_guard``, ``thrust_saturated`` (``u1`` outside ``[0, u1_max]``), ``torque_saturated``
    (a moment beyond ``torque_max``), ``inverted`` (``R33 < 0``), ``xi1`` [N] and ``tilt`` [rad].
    """

    n_u = 4
    reference_dim = 4
    reference_needs = "the quadrotor needs a reference of (x, y, z, yaw)"

    def __init__(self, params: QuadrotorParams, gains: QuadrotorGains, reference, *,
                 thrust_min: float | None = None, tilt_max: float | None = None,
                 hold: HoldConfig | str = HoldConfig(),
                 observer: ObserverGains | None = None) -> None:
        if observer is not None and not isinstance(observer, ObserverGains):
            raise GainError(f"observer must be ObserverGains (observer_gains()), got "
                            f"{type(observer).__name__}")
        self.observer = observer
        #: ξ = (u1, u̇1) and, with the observer, (v̂, d̂[, r̂])
        self.n_xi = 2 if observer is None else 2 + 3 * observer.order
        #: the drag-aware law (Q51d)–(Q53d) runs when the model has drag or an observer
        self._matrix_law = observer is not None or any(params.drag)
        tilt = DEFAULT_TILT_MAX if tilt_max is None else float(tilt_max)
        if not (math.isfinite(tilt) and 0.0 < tilt < 0.5 * math.pi):
            raise ValueError(f"tilt_max must lie in (0, π/2) rad, got {tilt}")
        self.tilt_max = tilt
        self._r33_min = math.cos(tilt)
        self._J = tuple(v for row in params.J for v in row)
        self._Ji = tuple(v for row in params.J_inv for v in row)
        super().__init__(params, gains, reference, thrust_min=thrust_min, hold=hold)

    def prediction_model(self) -> Quadrotor:
        """(Q48)–(Q50) as the law models it: the controller's ``m``, ``J``, ``g``, rotor drag and
        actuator limits, commanded directly (a motor lag is led by the command instead)."""
        return Quadrotor(replace(self.params, motor_time_constant=0.0), limits=True)

    def initial_compensator(self, t0: float, x0: np.ndarray) -> np.ndarray:
        """``ξ(t0)`` of the thrust extension, then (observer) ``v̂ = ṗ(t0)``, ``d̂ = r̂ = 0``."""
        xi = super().initial_compensator(t0, x0)
        if self.observer is None:
            return xi
        return np.concatenate([xi, np.asarray(x0[3:6], dtype=float),
                               np.zeros(3 * (self.observer.order - 1))])

    def constrain_compensator(self, xi: np.ndarray) -> np.ndarray:
        """The thrust guard on ``ξ[:2]``; the observer's states pass unchanged."""
        if len(xi) == 2:
            return super().constrain_compensator(xi)
        if xi[0] >= self.thrust_min:
            return xi
        return np.concatenate([super().constrain_compensator(xi[:2]), xi[2:]])

    @property
    def augmented_closed_loop_matrix(self) -> np.ndarray:
        """``A`` with the observer's errors (:func:`augmented_closed_loop_matrix`); without an
        observer the designed ``A``."""
        if self.observer is None:
            return self._A
        return augmented_closed_loop_matrix(self.gains, self.observer)

    def set_gains(self, gains: QuadrotorGains) -> None:
        """Use new gains (already Hurwitz-checked by :class:`QuadrotorGains`)."""
        if not isinstance(gains, QuadrotorGains):
            raise GainError(f"the quadrotor needs QuadrotorGains (quadrotor_gains()), got "
                            f"{type(gains).__name__}")
        self.gains = gains
        self._k = tuple(float(v) for v in gains.position.k.reshape(-1)) + tuple(
            float(v) for v in gains.yaw.k.reshape(-1))
        self._A = gains.closed_loop_matrix()

    @property
    def error_layout(self) -> tuple[tuple[int, int], ...]:
        """:data:`Z_ORDER`: ``(output, derivative)`` of each entry of ``z``."""
        return Z_ORDER

    def feedforward(self, t: float, reference=None):
        """The flat state and inputs of the reference (or ``reference``) at ``t``
        (:func:`flat_state`, upright)."""
        ref = self.reference if reference is None else reference
        return flat_state(ref.derivatives(t), self.params)

    def feasibility(self, reference, t0: float, t1: float, dt: float = 0.01
                    ) -> FeasibilityReport:
        """:func:`reference_feasibility` of ``reference`` on ``[t0, t1]`` [s] with the guards
        ``thrust_min`` and ``tilt_max``."""
        return reference_feasibility(reference, self.params, t0, t1, dt=dt,
                                     thrust_min=self.thrust_min, tilt_max=self.tilt_max)

    def evaluate(self, t: float, x: np.ndarray, xi: np.ndarray) -> Evaluation:
        ref = self.reference.derivatives(t)
        p = self.params
        if self._matrix_law:
            u, xi_dot, z, tg, tilt_g, r33 = quadrotor_dfl_drag(
                x, xi, ref, self.gains, p, observer=self.observer, thrust_min=self.thrust_min,
                r33_min=self._r33_min)
        else:
            u, xi_dot, z, tg, tilt_g, r33 = quadrotor_dfl_scalar(
                x.tolist(), xi.tolist(), ref[:5].ravel().tolist(), self._k, p.m, self._J,
                self._Ji, p.g, self.thrust_min, self._r33_min)
        tm = p.torque_max
        return Evaluation(
            u=np.array(u), xi_dot=np.array(xi_dot), error=np.array(z), reference=ref,
            status={"thrust_guard": tg, "tilt_guard": tilt_g,
                    "thrust_saturated": not (0.0 <= u[0] <= p.u1_max),
                    "torque_saturated": not (abs(u[1]) <= tm[0] and abs(u[2]) <= tm[1]
                                             and abs(u[3]) <= tm[2]),
                    "inverted": r33 < 0.0, "xi1": u[0],
                    "tilt": math.acos(max(-1.0, min(1.0, r33)))})
