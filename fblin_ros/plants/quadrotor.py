"""The quadrotor in 3-D: a rigid body with thrust along body ``z`` and body torques.

The 3-D counterpart of the planar UAV (48)–(49) (docs/theory.md 2.2.2), numbered like it:

    (Q48)  m p̈ = u1 R(q) e3 − m g e3 [− R D Rᵀ ṗ]          position p in the world frame
    (Q49)  J ω̇ = τ − ω × J ω                                 ω, τ in the body frame
    (Q50)  Ṙ = R [ω]×,  i.e.  q̇ = ½ q ⊗ (ω, 0)             R(q) rotates body to world

with ``e3 = (0, 0, 1)``, ``u1`` the collective thrust [N] along body ``+z``, ``τ = (u2, u3, u4)``
the body moments [N·m] and ``J`` the full 3×3 inertia matrix [kg·m²] (symmetric positive definite,
products of inertia allowed). The attitude is a unit quaternion, so the plant has no gimbal lock:
every orientation, upside down included, is a regular state.

State ordering (rotorpy's, and REP-103's scalar-last quaternion)::

    x = (p, v, q, ω) = (px, py, pz, vx, vy, vz, qx, qy, qz, qw, ωx, ωy, ωz)
        [m, m/s, —, rad/s]; p, v in the world (``odom``) frame, ω in the body (``base_link``) frame

Inputs ``u = (u1, τx, τy, τz)`` [N, N·m] — what geometry_msgs/WrenchStamped in ``base_link``
carries as ``force.z`` and ``torque``.

Two effects a real vehicle has are optional and off by default (``QuadrotorParams``):

* first-order motor lag ``T u̇_act = u_cmd − u_act`` on thrust and moments (``motor_time_constant``
  ``T`` [s]); the state then carries the four actual inputs after ``ω`` (``n_x = 17``);
* linear rotor drag ``−R D Rᵀ v`` with ``D = diag(drag)`` [N·s/m] in the body frame (the
  blade-flapping / induced-drag model of Faessler et al., RA-L 2018, linear in the body velocity).

The quaternion is integrated as it is; ``q̇`` carries the term ``κ (1 − |q|²) q`` (κ = 2 /s, as in
rotorpy), zero on the unit sphere, that pulls round-off back onto it.

The Odometry conversions here are plain arrays so that the ROS nodes stay adapters: REP-105 puts
the pose in ``odom`` and the twist in ``base_link``, so ``v_body = Rᵀ v`` and ``ω_body = ω``.
"""
from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass, field

import numpy as np

from fblin_ros.plants.thrust_vectored import (OdometryFields, ThrustVectoredParams, check_hover,
                                              check_scalars, clip_thrust_and_torques,
                                              finite_odometry, thrust_and_torques_saturated)

#: index slices of the state (module docstring)
POS, VEL, QUAT, RATE = slice(0, 3), slice(3, 6), slice(6, 10), slice(10, 13)
STATE_NAMES = ("px", "py", "pz", "vx", "vy", "vz", "qx", "qy", "qz", "qw", "wx", "wy", "wz")
INPUT_NAMES = ("thrust", "torque_x", "torque_y", "torque_z")
#: gain of the term that keeps |q| = 1 under integration [1/s]
QUAT_NORM_GAIN = 2.0


class QuadrotorParamError(ValueError):
    """A quadrotor parameter set that is not physical."""


def _matrix3(value, name: str) -> tuple[tuple[float, ...], ...]:
    arr = np.asarray(value, dtype=float)
    if arr.shape == (3,):
        arr = np.diag(arr)
    if arr.shape == (9,):
        arr = arr.reshape(3, 3)
    if arr.shape != (3, 3) or not np.all(np.isfinite(arr)):
        raise QuadrotorParamError(f"{name} must be 3 diagonal entries or a finite 3×3 matrix "
                                  f"(9 values row-major), got {np.asarray(value).tolist()}")
    return tuple(tuple(float(v) for v in row) for row in arr)


@dataclass(frozen=True)
class QuadrotorParams(ThrustVectoredParams):
    """Physical parameters of (Q48)–(Q50) and the actuator limits applied on the sim side.

    Attributes
    ----------
    m : float
        Mass [kg].
    J : 3×3 tuple (or 3 diagonal entries, or 9 values row-major on creation)
        Inertia about the centre of mass in the body frame [kg·m²]; symmetric positive definite.
    g : float
        Gravitational acceleration [m/s²] along world ``−z``.
    u1_max : float
        Largest collective thrust [N]; rotors only push: ``0 ≤ u1 ≤ u1_max``.
    torque_max : (float, float, float)
        Largest body moment magnitudes [N·m]: ``|τ_i| ≤ torque_max_i``.
    motor_time_constant : float
        First-order lag ``T`` [s] of thrust and moments; 0 (default) is no lag.
    drag : (float, float, float)
        Linear rotor drag ``D = diag(drag)`` [N·s/m] in the body frame; zeros (default) is none.

    The defaults are a generic 1 kg quadrotor: ``J = diag(0.01, 0.01, 0.02)``, thrust up to
    2.5 m g, ±1 N·m roll and pitch, ±0.5 N·m yaw.
    """

    m: float = 1.0
    J: tuple = ((0.01, 0.0, 0.0), (0.0, 0.01, 0.0), (0.0, 0.0, 0.02))
    g: float = 9.81
    u1_max: float = 2.5 * 9.81
    torque_max: tuple = (1.0, 1.0, 0.5)
    motor_time_constant: float = 0.0
    drag: tuple = (0.0, 0.0, 0.0)
    J_inv: tuple = field(init=False, repr=False, compare=False, default=())

    def __post_init__(self) -> None:
        check_scalars(self, QuadrotorParamError, "quadrotor", (("m", "kg"), ("u1_max", "N")))
        J = np.array(_matrix3(self.J, "inertia J"))
        if not np.allclose(J, J.T, rtol=0, atol=1e-12 * max(1.0, np.abs(J).max())):
            raise QuadrotorParamError(f"inertia J must be symmetric, got {J.tolist()}")
        if not np.all(np.linalg.eigvalsh(J) > 0):
            raise QuadrotorParamError(f"inertia J must be positive definite (eigenvalues "
                                      f"{np.linalg.eigvalsh(J).tolist()} kg·m²)")
        object.__setattr__(self, "J", tuple(tuple(r) for r in J.tolist()))
        object.__setattr__(self, "J_inv", tuple(tuple(r) for r in np.linalg.inv(J).tolist()))
        for name, unit, strict in (("torque_max", "N·m", True), ("drag", "N·s/m", False)):
            vals = np.asarray(getattr(self, name), dtype=float).ravel()
            if vals.size == 1:
                vals = np.repeat(vals, 3)
            ok = vals.size == 3 and np.all(np.isfinite(vals)) and (
                np.all(vals > 0) if strict else np.all(vals >= 0))
            if not ok:
                raise QuadrotorParamError(f"{name} needs 3 finite values {'> 0' if strict else '>= 0'}"
                                          f" {unit}, got {np.asarray(getattr(self, name)).tolist()}")
            object.__setattr__(self, name, tuple(float(v) for v in vals))
        T = self.motor_time_constant
        if not (isinstance(T, (int, float)) and math.isfinite(T) and T >= 0):
            raise QuadrotorParamError(f"motor_time_constant must be a finite number >= 0 s, got "
                                      f"{T!r}")
        object.__setattr__(self, "motor_time_constant", float(T))
        check_hover(self, QuadrotorParamError)

    @property
    def inertia(self) -> np.ndarray:
        """``J`` as a (3, 3) array [kg·m²]."""
        return np.array(self.J)


def rotation_matrix(qx: float, qy: float, qz: float, qw: float) -> tuple[float, ...]:
    """``R(q)`` row-major (9 floats) of a quaternion, normalised first (body → world)."""
    n2 = qx * qx + qy * qy + qz * qz + qw * qw
    s = 2.0 / n2
    xx, yy, zz = qx * qx * s, qy * qy * s, qz * qz * s
    xy, xz, yz = qx * qy * s, qx * qz * s, qy * qz * s
    wx, wy, wz = qw * qx * s, qw * qy * s, qw * qz * s
    return (1.0 - yy - zz, xy - wz, xz + wy,
            xy + wz, 1.0 - xx - zz, yz - wx,
            xz - wy, yz + wx, 1.0 - xx - yy)


def quaternion_from_matrix(R: np.ndarray) -> np.ndarray:
    """The unit quaternion ``(qx, qy, qz, qw)`` of a rotation matrix, ``qw ≥ 0``."""
    from scipy.spatial.transform import Rotation

    q = Rotation.from_matrix(np.asarray(R, dtype=float)).as_quat()
    return -q if q[3] < 0 else q


def yaw_of(R: Sequence[float]) -> float:
    """The heading ``ψ = atan2(R21, R11)`` [rad] of a row-major ``R``: the ZYX-Euler yaw, the
    direction of the body ``x`` axis projected on the horizontal plane."""
    return math.atan2(R[3], R[0])


class Quadrotor:
    """The plant (Q48)–(Q50) for ``sim.py`` and the sim node: ``ẋ = f(x, u)``.

    ``clip_input`` applies the actuator limits (sim side); ``dynamics`` applies whatever ``u`` it
    is given. With ``motor_time_constant > 0`` the state has 17 entries (module docstring) and
    ``u`` is the *commanded* input; the actual one is ``x[13:17]``.
    """

    n_u = 4
    input_names = INPUT_NAMES

    def __init__(self, params: QuadrotorParams | None = None, *, limits: bool = True) -> None:
        self.params = p = params or QuadrotorParams()
        self.limits = bool(limits)
        self.lag = p.motor_time_constant > 0.0
        self.n_x = 17 if self.lag else 13
        self.state_names = STATE_NAMES + (("u1_act", "tx_act", "ty_act", "tz_act")
                                          if self.lag else ())
        self._J = [v for row in p.J for v in row]
        self._Ji = [v for row in p.J_inv for v in row]
        self._drag = p.drag if any(p.drag) else None
        self._tau_max = p.torque_max

    def dynamics(self, t: float, x: np.ndarray, u: np.ndarray) -> np.ndarray:
        """``ẋ`` of (Q48)–(Q50), shape ``(n_x,)``; ``x``, ``u`` as in the module docstring."""
        p = self.params
        vx, vy, vz = float(x[3]), float(x[4]), float(x[5])
        qx, qy, qz, qw = float(x[6]), float(x[7]), float(x[8]), float(x[9])
        wx, wy, wz = float(x[10]), float(x[11]), float(x[12])
        if self.lag:
            u1, t1, t2, t3 = float(x[13]), float(x[14]), float(x[15]), float(x[16])
        else:
            u1, t1, t2, t3 = float(u[0]), float(u[1]), float(u[2]), float(u[3])
        R = rotation_matrix(qx, qy, qz, qw)
        a = u1 / p.m
        ax, ay, az = a * R[2], a * R[5], a * R[8] - p.g                     # (Q48)
        if self._drag is not None:
            dx, dy, dz = self._drag
            bx = R[0] * vx + R[3] * vy + R[6] * vz                          # Rᵀ v
            by = R[1] * vx + R[4] * vy + R[7] * vz
            bz = R[2] * vx + R[5] * vy + R[8] * vz
            fx, fy, fz = dx * bx, dy * by, dz * bz                          # D Rᵀ v
            ax -= (R[0] * fx + R[1] * fy + R[2] * fz) / p.m
            ay -= (R[3] * fx + R[4] * fy + R[5] * fz) / p.m
            az -= (R[6] * fx + R[7] * fy + R[8] * fz) / p.m
        # (Q50): q̇ = ½ q ⊗ (ω, 0), plus the pull back onto |q| = 1
        k = QUAT_NORM_GAIN * (1.0 - (qx * qx + qy * qy + qz * qz + qw * qw))
        dqx = 0.5 * (qw * wx + qy * wz - qz * wy) + k * qx
        dqy = 0.5 * (qw * wy + qz * wx - qx * wz) + k * qy
        dqz = 0.5 * (qw * wz + qx * wy - qy * wx) + k * qz
        dqw = -0.5 * (qx * wx + qy * wy + qz * wz) + k * qw
        # (Q49): ω̇ = J⁻¹ (τ − ω × J ω)
        J, Ji = self._J, self._Ji
        hx = J[0] * wx + J[1] * wy + J[2] * wz
        hy = J[3] * wx + J[4] * wy + J[5] * wz
        hz = J[6] * wx + J[7] * wy + J[8] * wz
        mx = t1 - (wy * hz - wz * hy)
        my = t2 - (wz * hx - wx * hz)
        mz = t3 - (wx * hy - wy * hx)
        out = [vx, vy, vz, ax, ay, az, dqx, dqy, dqz, dqw,
               Ji[0] * mx + Ji[1] * my + Ji[2] * mz,
               Ji[3] * mx + Ji[4] * my + Ji[5] * mz,
               Ji[6] * mx + Ji[7] * my + Ji[8] * mz]
        if self.lag:
            T = p.motor_time_constant
            out += [(float(u[0]) - u1) / T, (float(u[1]) - t1) / T, (float(u[2]) - t2) / T,
                    (float(u[3]) - t3) / T]
        return np.array(out)

    def clip_input(self, u: np.ndarray) -> np.ndarray:
        """``u`` inside ``0 ≤ u1 ≤ u1_max``, ``|τ_i| ≤ torque_max_i`` (unchanged with
        ``limits=False``). A NaN command passes through so that the simulation reports it."""
        if not self.limits:
            return np.asarray(u, dtype=float)
        return clip_thrust_and_torques(u, self.params.u1_max, self._tau_max)

    def input_saturated(self, u: np.ndarray) -> tuple[bool, bool]:
        """Whether the thrust and any moment of ``u`` lie outside the limits."""
        return thrust_and_torques_saturated(u, self.params.u1_max, self.params.torque_max)

    def hover_state(self, position: Sequence[float] = (0.0, 0.0, 1.0), yaw: float = 0.0
                    ) -> np.ndarray:
        """At rest at ``position`` [m], level, heading ``yaw`` [rad]; hovering needs
        ``u = (m g, 0, 0, 0)`` (with a motor lag the actual input starts there too)."""
        x = np.zeros(self.n_x)
        x[POS] = position
        x[QUAT] = (0.0, 0.0, math.sin(0.5 * yaw), math.cos(0.5 * yaw))
        if self.lag:
            x[13] = self.params.hover_thrust
        return x


# -- Odometry (REP-105) <-> state, as plain arrays --------------------------------------------------

def state_to_odometry(x: np.ndarray) -> OdometryFields:
    """Odometry fields of the state ``x`` (its first 13 entries).

    Returns
    -------
    position : (x, y, z) [m] in ``odom``.
    orientation : the unit quaternion (x, y, z, w) of ``R`` (normalised).
    linear : body-frame velocity ``Rᵀ v`` [m/s] (REP-105: twist in ``base_link``).
    angular : body-frame angular velocity ``ω`` [rad/s].
    """
    qx, qy, qz, qw = (float(v) for v in x[QUAT])
    n = math.sqrt(qx * qx + qy * qy + qz * qz + qw * qw)
    R = rotation_matrix(qx, qy, qz, qw)
    vx, vy, vz = float(x[3]), float(x[4]), float(x[5])
    return ((float(x[0]), float(x[1]), float(x[2])),
            (qx / n, qy / n, qz / n, qw / n),
            (R[0] * vx + R[3] * vy + R[6] * vz, R[1] * vx + R[4] * vy + R[7] * vz,
             R[2] * vx + R[5] * vy + R[8] * vz),
            (float(x[10]), float(x[11]), float(x[12])))


def odometry_to_state(position, orientation, linear, angular) -> np.ndarray:
    """The state ``x`` (13) from Odometry fields (the inverse of :func:`state_to_odometry`).

    The quaternion is normalised; the body-frame twist is rotated into the world:
    ``v = R v_body``. Raises ``ValueError`` for a NaN or inf anywhere, or a zero quaternion.
    """
    finite_odometry(position, orientation, linear, angular)
    qx, qy, qz, qw = (float(v) for v in orientation)
    n2 = qx * qx + qy * qy + qz * qz + qw * qw
    if not n2 > 1e-12:
        raise ValueError(f"orientation quaternion must be non-zero, got {tuple(orientation)}")
    n = math.sqrt(n2)
    qx, qy, qz, qw = qx / n, qy / n, qz / n, qw / n
    R = rotation_matrix(qx, qy, qz, qw)
    bx, by, bz = (float(v) for v in linear)
    return np.array([float(position[0]), float(position[1]), float(position[2]),
                     R[0] * bx + R[1] * by + R[2] * bz, R[3] * bx + R[4] * by + R[5] * bz,
                     R[6] * bx + R[7] * by + R[8] * bz, qx, qy, qz, qw,
                     float(angular[0]), float(angular[1]), float(angular[2])])
