"""Planar-UAV tracking by dynamic extension and snap control, lecture 2.2.2, (51)–(57).

Differentiating the position twice more than (48) (``(51)``, ``(53)``) makes the inputs appear
through the compensator ``ξ = (u1, u̇1)`` [N, N/s]:

    (54)  y⁽⁴⁾ = (1/m) R(x3) (−2 ξ2 x6, −ξ1 x6²) + (1/m) R(x3) diag(−ξ1/J, 1) (u2, ü1)

and solving for the new inputs (docs/theory.md erratum 6: the ``u1`` in ``−u1 x6²`` is ``ξ1``)

    (56)  (u2, ü1) = diag(−J/ξ1, 1) (m Rᵀ(x3) v − (−2 ξ2 x6, −ξ1 x6²))
    (57)  v = y_d⁽⁴⁾ − Σ_{i=0..3} K_i (y⁽ⁱ⁾ − y_d⁽ⁱ⁾)

gives ``y⁽⁴⁾ = v`` and the error ``z = (e, ė, ë, e⃛) ∈ R⁸`` obeys ``ż = A z`` (the lecture's A, with
``K_i = diag(k_y,i, k_z,i)``). The output derivatives come from the state and ``ξ``:
``ÿ = R(x3)(0, ξ1)/m − (0, g)`` (48) and ``y⁽³⁾ = R(x3)(−ξ1 x6, ξ2)/m`` (51). The plant input is
``u = (ξ1, u2)`` and ``ξ̇ = (ξ2, ü1)``.

Singularity guard (``ξ1 → 0``): the law divides by ``ξ1``. At or below ``thrust_min`` [N] the division
uses ``thrust_min`` instead, ``ξ1`` is not allowed to decrease further (``ξ̇1 = max(ξ2, 0)``, and
``ξ̇2 ≥ 0`` while ``ξ2 ≤ 0``), the controller clamps ``ξ1 ≥ thrust_min`` when it integrates, and
``status["thrust_guard"]`` is set. While the guard is active the loop is not linear — it is bounded
and reported, never NaN.

The law is written once, on plain floats (:func:`planar_uav_dfl_scalar`: a dozen products,
where numpy's per-call cost would dominate); :func:`planar_uav_dfl` takes and returns arrays.
"""
from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import replace

import numpy as np

from fblin_ros.laws.controller import Evaluation
from fblin_ros.laws.flatness import (FeasibilityReport, flat_state, planar_uav_dfl_drag_terms,
                                     reference_feasibility)
from fblin_ros.laws.gains import ChainGains, GainError
from fblin_ros.laws.thrust_extension import SAFE_MODES, ThrustVectoredController
from fblin_ros.laws.thrust_vectored import InfeasibleReference
from fblin_ros.plants.planar_uav import PlanarUAV, PlanarUAVParams

__all__ = ["DEFAULT_POLES", "InfeasibleReference", "OUTPUT_NAMES", "PlanarUAVController",
           "SAFE_MODES", "planar_uav_dfl", "planar_uav_dfl_scalar", "planar_uav_gains"]

OUTPUT_NAMES = ("y", "z")
#: Default closed-loop poles [1/s] of each axis' 4th-order error chain.
DEFAULT_POLES = (-2.0, -2.5, -3.0, -3.5)


def planar_uav_gains(k: Sequence[float] | Sequence[Sequence[float]] | None = None,
                     poles: Sequence[complex] | Sequence[Sequence[complex]] | None = None
                     ) -> ChainGains:
    """``K0..K3`` of (57) as :class:`ChainGains` of shape (2, 4), Routh–Hurwitz checked.

    Parameters
    ----------
    k : array_like, shape (4,) or (2, 4), optional
        ``(k0, k1, k2, k3)`` for both axes (``K_i = k_i I``, units 1/s⁴, 1/s³, 1/s², 1/s), or one row
        per axis ``(y, z)`` (``K_i = diag(k_y,i, k_z,i)``).
    poles : array_like, shape (4,) or (2, 4), optional
        Four closed-loop poles [1/s] (real, or complex conjugate pairs) for both axes or per axis.
        Exactly one of ``k`` and ``poles``; neither gives :data:`DEFAULT_POLES`.

    Raises
    ------
    GainError
        Non-Hurwitz gains (docs/theory.md's Routh–Hurwitz conditions: ``k_i > 0``, ``k3 k2 > k1``,
        ``k3 k2 k1 > k1² + k3² k0``), a pole with non-negative real part, a wrong shape.
    """
    if k is not None and poles is not None:
        raise GainError("give either the gains k0..k3 or the closed-loop poles, not both")
    if k is None:
        arr = np.asarray(DEFAULT_POLES if poles is None else poles, dtype=complex)
        if arr.shape not in ((4,), (2, 4)):
            raise GainError(f"give 4 closed-loop poles (or 2 rows of 4, for y and z); got shape "
                            f"{arr.shape}")
        return ChainGains.from_poles(arr, 2, OUTPUT_NAMES)
    arr = np.asarray(k, dtype=float)
    if arr.shape == (4,):
        arr = np.vstack([arr, arr])
    if arr.shape != (2, 4):
        raise GainError(f"gains must be (k0, k1, k2, k3) or 2 rows of 4 (y and z); got shape "
                        f"{arr.shape}")
    return ChainGains(arr, OUTPUT_NAMES)


def planar_uav_dfl_scalar(x, xi, yd, k, m: float, J: float, g: float, thrust_min: float,
                          drag=None):
    """The law (56)–(57) on plain floats: the control-cycle hot path.

    Parameters
    ----------
    x : sequence of 6 floats
        ``(y, z, roll, ẏ, ż, roll_rate)`` [m, m, rad, m/s, m/s, rad/s].
    xi : sequence of 2 floats
        ``(ξ1, ξ2) = (u1, u̇1)`` [N, N/s].
    yd : sequence of 10 floats
        ``y_d, ẏ_d, ÿ_d, y_d⁽³⁾, y_d⁽⁴⁾`` flattened row-major, each ``(y, z)`` [m/s**k].
    k : sequence of 8 floats
        ``(k_y0, k_y1, k_y2, k_y3, k_z0, k_z1, k_z2, k_z3)`` (``ChainGains.k`` flattened).
    m, J, g : float
        Mass [kg], inertia [kg·m²], gravity [m/s²].
    thrust_min : float
        Singularity guard [N] (module docstring).

    Returns
    -------
    tuple
        ``(u1, u2, ξ̇1, ξ̇2, z, guard)`` with ``z`` the 8-tuple ``(e_y, e_z, ė_y, ė_z, ë_y, ë_z,
        e⃛_y, e⃛_z)`` and ``guard`` True when ``ξ1 ≤ thrust_min``.
    """
    if drag is not None:
        return _planar_uav_dfl_drag(x, xi, yd, k, m, J, g, thrust_min, drag)
    x1, x2, x3, x4, x5, x6 = x[:6]
    xi1, xi2 = xi
    s = math.sin(x3)
    c = math.cos(x3)
    im = 1.0 / m
    # output derivatives from state and compensator: (48) and (51)
    a1 = -s * xi1 * im
    a2 = c * xi1 * im - g
    w = xi1 * x6
    j1 = (-c * w - s * xi2) * im
    j2 = (-s * w + c * xi2) * im
    e0y = x1 - yd[0]
    e0z = x2 - yd[1]
    e1y = x4 - yd[2]
    e1z = x5 - yd[3]
    e2y = a1 - yd[4]
    e2z = a2 - yd[5]
    e3y = j1 - yd[6]
    e3z = j2 - yd[7]
    # (57)
    vy = yd[8] - (k[0] * e0y + k[1] * e1y + k[2] * e2y + k[3] * e3y)
    vz = yd[9] - (k[4] * e0z + k[5] * e1z + k[6] * e2z + k[7] * e3z)
    # (56): m Rᵀ v − (−2 ξ2 x6, −ξ1 x6²)
    r1 = m * (c * vy + s * vz) + 2.0 * xi2 * x6
    r2 = m * (-s * vy + c * vz) + w * x6
    guard = xi1 <= thrust_min
    if guard:
        u2 = -J / thrust_min * r1
        xi1_dot = xi2 if xi2 > 0.0 else 0.0
        xi2_dot = r2 if (xi2 > 0.0 or r2 > 0.0) else 0.0
    else:
        u2 = -J / xi1 * r1
        xi1_dot = xi2
        xi2_dot = r2
    return xi1, u2, xi1_dot, xi2_dot, (e0y, e0z, e1y, e1z, e2y, e2z, e3y, e3z), guard


def _planar_uav_dfl_drag(x, xi, yd, k, m, J, g, thrust_min, drag):
    """(56)–(57) with rotor drag: ``ẍ3 = (c1 − K1)/M1``, ``ü1 = c2 − K2 − ẍ3 M2`` with
    ``c = m Rᵀ v`` (:func:`planar_uav_dfl_drag_terms`); the guard as without drag (``ξ1`` in
    ``M`` never below ``thrust_min``)."""
    xi1, xi2 = xi
    guard = xi1 <= thrust_min
    (ay, az), (jy, jz), M, K, s, c = planar_uav_dfl_drag_terms(
        x, thrust_min if guard else xi1, xi2, m, g, drag)
    e = (x[0] - yd[0], x[1] - yd[1], x[3] - yd[2], x[4] - yd[3], ay - yd[4], az - yd[5],
         jy - yd[6], jz - yd[7])
    vy = yd[8] - (k[0] * e[0] + k[1] * e[2] + k[2] * e[4] + k[3] * e[6])
    vz = yd[9] - (k[4] * e[1] + k[5] * e[3] + k[6] * e[5] + k[7] * e[7])
    c1, c2 = m * (c * vy + s * vz), m * (-s * vy + c * vz)
    roll_acc = (c1 - K[0]) / M[0]
    r2 = c2 - K[1] - roll_acc * M[1]
    if guard:
        xi1_dot = xi2 if xi2 > 0.0 else 0.0
        xi2_dot = r2 if (xi2 > 0.0 or r2 > 0.0) else 0.0
    else:
        xi1_dot, xi2_dot = xi2, r2
    return xi1, J * roll_acc, xi1_dot, xi2_dot, e, guard


def planar_uav_dfl(x: np.ndarray, xi: np.ndarray, yd: np.ndarray, gains: ChainGains,
                   params: PlanarUAVParams, thrust_min: float = 0.0
                   ) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """:func:`planar_uav_dfl_scalar` on arrays (the same law, its guard included).

    Parameters
    ----------
    x : ndarray, shape (6,)
        State (see :mod:`fblin_ros.plants.planar_uav`).
    xi : ndarray, shape (2,)
        ``(u1, u̇1)`` [N, N/s].
    yd : ndarray, shape (≥5, 2)
        ``y_d`` and its derivatives up to the 4th.
    gains : ChainGains
        Shape (2, 4), ``K_i = diag(gains.k[:, i])``.
    thrust_min : float
        Singularity guard [N] (module docstring); default 0: none.

    Returns
    -------
    u : ndarray, shape (2,)
        ``(u1, u2) = (ξ1, u2)`` [N, N·m].
    xi_dot : ndarray, shape (2,)
        ``(ξ2, ü1)``.
    z : ndarray, shape (8,)
        ``(e, ė, ë, e⃛)``, each ``(y, z)``.
    """
    u1, u2, d1, d2, z, _ = planar_uav_dfl_scalar(
        np.asarray(x, dtype=float).tolist(), np.asarray(xi, dtype=float).tolist(),
        np.asarray(yd, dtype=float)[:5].ravel().tolist(), gains.k.reshape(-1).tolist(),
        params.m, params.J, params.g, thrust_min)
    return np.array((u1, u2)), np.array((d1, d2)), np.array(z)


class PlanarUAVController(ThrustVectoredController):
    """Dynamic feedback linearization of the planar UAV around a reference (module docstring).

    Parameters
    ----------
    params : PlanarUAVParams
        The controller's model (``m``, ``J``, ``g``) and the limits it reports against.
    gains : ChainGains
        From :func:`planar_uav_gains`.
    reference : Reference
        ``dim == 2`` (world ``y, z``), ``order ≥ 4``.
    thrust_min : float, optional
        Singularity guard [N]; default ``0.05 m g``. Must lie in ``(0, u1_max)``.
    hold : HoldConfig or str
        The command held between states in a sampled loop (:mod:`fblin_ros.laws.hold`); the
        prediction integrates (48)–(49) of ``params`` (its actuator limits applied) with ``ξ``.

    ``evaluate`` returns ``Evaluation.error = z = (e, ė, ë, e⃛)`` stacked as ``ChainGains``
    stacks it, so ``closed_loop_matrix`` is the lecture's ``A`` and ``ż = A z`` while no guard or limit
    is active. ``status`` holds ``thrust_guard`` (``ξ1 ≤ thrust_min``), ``thrust_saturated``
    (``u1`` outside ``[0, u1_max]``), ``torque_saturated`` (``|u2| > u2_max``), ``inverted``
    (``|x3| > π/2`` mod 2π: the vehicle flipped to follow the reference) and ``xi1`` [N].
    """

    n_u = 2
    reference_dim = 2
    reference_needs = "the planar UAV needs a 2-D reference (y, z)"

    def prediction_model(self) -> PlanarUAV:
        """(48)–(49) with the controller's ``m``, ``J``, ``g``, drag and actuator limits,
        commanded directly (a motor lag is led by the command, :meth:`update`)."""
        return PlanarUAV(replace(self.params, motor_time_constant=0.0), limits=True)

    def set_gains(self, gains: ChainGains) -> None:
        """Use new ``K0..K3`` (shape (2, 4), already Hurwitz-checked by :class:`ChainGains`)."""
        if gains.k.shape != (2, 4):
            raise GainError(f"the planar UAV needs gains of shape (2, 4) (K0..K3 per axis), got "
                            f"{gains.k.shape}")
        self.gains = gains
        self._k = tuple(float(v) for v in gains.k.reshape(-1))
        self._A = gains.closed_loop_matrix()

    def feedforward(self, t: float, reference=None):
        """The flat state and inputs of the reference (or ``reference``) at ``t``
        (:func:`flat_state`, upright)."""
        ref = self.reference if reference is None else reference
        return flat_state(ref.derivatives(t), self.params, branch="upright")

    def feasibility(self, reference, t0: float, t1: float, dt: float = 0.01
                    ) -> FeasibilityReport:
        """:func:`reference_feasibility` of ``reference`` on ``[t0, t1]`` [s] (upright branch,
        the thrust guard ``thrust_min``)."""
        return reference_feasibility(reference, self.params, t0, t1, dt=dt,
                                     thrust_min=self.thrust_min)

    def evaluate(self, t: float, x: np.ndarray, xi: np.ndarray) -> Evaluation:
        ref = self.reference.derivatives(t)
        p = self.params
        u1, u2, d1, d2, z, guard = planar_uav_dfl_scalar(
            x.tolist(), xi.tolist(), ref[:5].ravel().tolist(), self._k, p.m, p.J, p.g,
            self.thrust_min, p.drag if any(p.drag) else None)
        return Evaluation(
            u=np.array((u1, u2)), xi_dot=np.array((d1, d2)), error=np.array(z), reference=ref,
            status={"thrust_guard": guard, "thrust_saturated": not (0.0 <= u1 <= p.u1_max),
                    "torque_saturated": not (abs(u2) <= p.u2_max),
                    "inverted": math.cos(x[2]) < 0.0, "xi1": u1})
