"""The lecture's planar UAV, (48)–(50): a rigid body in the world ``y``–``z`` plane.

``m (ẍ1, ẍ2) = R(x3) (0, u1) + (0, −m g)`` (48), ``J ẍ3 = u2`` (49), with
``R(x3) = [[cos x3, −sin x3], [sin x3, cos x3]]`` (50) rotating body to world.

Frames (docs/architecture.md):
the lecture's ``(x1, x2)`` are world ``(y, z)`` [m] and ``x3`` is the roll about
the world (and body) ``x`` axis [rad], so the 3-D rotation ``R_x(x3)`` restricted to ``(y, z)`` is
exactly (50). The body ``z`` axis is the thrust axis: ``u1`` [N] pushes along body ``+z``, ``u2``
[N·m] is the torque about body ``x``.

State ordering — the lecture's ``x = (q, q̇)``::

    x = (x1, x2, x3, x4, x5, x6) = (y, z, roll, ẏ, ż, roll_rate)   [m, m, rad, m/s, m/s, rad/s]

so ``x6 = ẋ3`` as docs/theory.md erratum 6 reads it.
Inputs ``u = (u1, u2)`` = (thrust [N], torque [N·m]).

The Odometry conversions here (``state_to_odometry`` / ``odometry_to_state``) are plain arrays so
that the ROS nodes stay adapters: REP-105 puts the pose in the world (``odom``) frame and the twist
in the body (``base_link``) frame, so ``v_body = R_x(x3)ᵀ (0, ẏ, ż)`` and ``ω_body = (x6, 0, 0)``.
"""
from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from fblin_ros.plants.thrust_vectored import (OdometryFields, ThrustVectoredParams, check_hover,
                                              check_scalars, clip_thrust_and_torques,
                                              finite_odometry, thrust_and_torques_saturated)

#: Index of each state component in ``x`` (the lecture's ordering).
Y, Z, ROLL, VY, VZ, ROLL_RATE = range(6)
STATE_NAMES = ("y", "z", "roll", "vy", "vz", "roll_rate")
STATE_UNITS = ("m", "m", "rad", "m/s", "m/s", "rad/s")


class PlanarUAVParamError(ValueError):
    """A planar-UAV parameter set that is not physical."""


@dataclass(frozen=True)
class PlanarUAVParams(ThrustVectoredParams):
    """Physical parameters of (48)–(49) and the actuator limits applied on the sim side.

    Attributes
    ----------
    m : float
        Mass [kg].
    J : float
        Moment of inertia about the roll (body ``x``) axis [kg·m²].
    g : float
        Gravitational acceleration [m/s²], acting along world ``−z``.
    u1_max : float
        Largest thrust [N]; the thrust is also never negative (rotors push only): ``0 ≤ u1 ≤ u1_max``.
    u2_max : float
        Largest torque magnitude [N·m]: ``|u2| ≤ u2_max``.

    The defaults are a generic 1 kg quadrotor seen side-on: thrust up to 2.5 m g, ±2 N·m.
    """

    m: float = 1.0
    J: float = 0.01
    g: float = 9.81
    u1_max: float = 2.5 * 9.81
    u2_max: float = 2.0
    motor_time_constant: float = 0.0
    drag: tuple = (0.0, 0.0)

    def __post_init__(self) -> None:
        check_scalars(self, PlanarUAVParamError, "planar UAV",
                      (("m", "kg"), ("J", "kg·m²"), ("u1_max", "N"), ("u2_max", "N·m")))
        check_hover(self, PlanarUAVParamError)
        vals = np.asarray(self.drag, dtype=float).ravel()
        if vals.size == 1:
            vals = np.repeat(vals, 2)
        if not (vals.size == 2 and np.all(np.isfinite(vals)) and np.all(vals >= 0)):
            raise PlanarUAVParamError(f"drag needs 2 finite values >= 0 N·s/m (body y, body z), "
                                      f"got {np.asarray(self.drag).tolist()}")
        object.__setattr__(self, "drag", tuple(float(v) for v in vals))
        T = self.motor_time_constant
        if not (isinstance(T, (int, float)) and math.isfinite(T) and T >= 0):
            raise PlanarUAVParamError(f"motor_time_constant must be a finite number >= 0 s, got "
                                      f"{T!r}")
        object.__setattr__(self, "motor_time_constant", float(T))

    @property
    def torque_max(self) -> tuple[float]:
        """``(u2_max,)`` [N·m]: the torque limit as the quadrotor lists its three."""
        return (self.u2_max,)


class PlanarUAV:
    """The plant (48)–(49) for ``sim.py`` and the sim node: ``ẋ = f(x, u)``.

    ``clip_input`` applies the actuator limits ``0 ≤ u1 ≤ u1_max``, ``|u2| ≤ u2_max`` (sim side);
    ``dynamics`` itself applies whatever ``u`` it is given.
    """

    n_x = 6
    n_u = 2
    state_names = STATE_NAMES
    input_names = ("thrust", "torque")
    #: the roll wraps at ±π (odometry reports it in (−π, π])
    angle_states = (ROLL,)

    def __init__(self, params: PlanarUAVParams | None = None, *, limits: bool = True) -> None:
        self.params = params or PlanarUAVParams()
        self.limits = bool(limits)
        p = self.params
        self._inv_m = 1.0 / p.m
        self._inv_J = 1.0 / p.J
        self.lag = p.motor_time_constant > 0.0
        if self.lag:       # the actual (u1, u2) after the state (an instance's n_x)
            self.n_x = 8
            self.state_names = STATE_NAMES + ("u1_act", "u2_act")
        self._drag = p.drag if any(p.drag) else None

    def dynamics(self, t: float, x: np.ndarray, u: np.ndarray) -> np.ndarray:
        """``ẋ`` of (48)–(49), shape ``(n_x,)``; ``x`` as in the module docstring,
        ``u = (u1, u2)`` (with a motor lag the command; the actual input is ``x[6:8]``).

        Optional, off by default: linear rotor drag ``−R D Rᵀ (ẏ, ż)``, ``D = diag(drag)``
        [N·s/m] in the body frame (the quadrotor's model restricted to the plane), and the
        first-order lag ``T u̇_act = u − u_act`` (``motor_time_constant``)."""
        s, c = math.sin(x[ROLL]), math.cos(x[ROLL])
        u1, u2 = (float(x[6]), float(x[7])) if self.lag else (float(u[0]), float(u[1]))
        a = u1 * self._inv_m
        ay, az = -s * a, c * a - self.params.g        # (48)
        if self._drag is not None:
            vy, vz = float(x[VY]), float(x[VZ])
            fy = self._drag[0] * (c * vy + s * vz)    # D Rᵀ v
            fz = self._drag[1] * (-s * vy + c * vz)
            ay -= (c * fy - s * fz) * self._inv_m
            az -= (s * fy + c * fz) * self._inv_m
        out = [x[VY], x[VZ], x[ROLL_RATE], ay, az, u2 * self._inv_J]   # (49)
        if self.lag:
            T = self.params.motor_time_constant
            out += [(float(u[0]) - u1) / T, (float(u[1]) - u2) / T]
        return np.array(out)

    def clip_input(self, u: np.ndarray) -> np.ndarray:
        """``u`` inside ``0 ≤ u1 ≤ u1_max``, ``|u2| ≤ u2_max`` (unchanged with ``limits=False``).

        A NaN command is passed through unchanged so that the simulation reports it.
        """
        if not self.limits:
            return np.asarray(u, dtype=float)
        return clip_thrust_and_torques(u, self.params.u1_max, self.params.torque_max)

    def input_saturated(self, u: np.ndarray) -> tuple[bool, bool]:
        """Whether the thrust and the torque of ``u`` lie outside the limits."""
        return thrust_and_torques_saturated(u, self.params.u1_max, self.params.torque_max)

    def hover_state(self, y: float = 0.0, z: float = 0.0) -> np.ndarray:
        """Rest at ``(y, z)`` [m], level; hovering needs ``u = (m g, 0)``."""
        return np.array([y, z, 0.0, 0.0, 0.0, 0.0])


# -- Odometry (REP-105) <-> state, as plain arrays --------------------------------------------------

def state_to_odometry(x: np.ndarray) -> OdometryFields:
    """Odometry fields of the state ``x`` (module docstring).

    Returns
    -------
    position : (x, y, z) [m] in the world frame; world ``x`` is 0 (the motion is planar).
    orientation : quaternion (x, y, z, w) of the roll ``x3`` about ``x``: ``(sin(x3/2), 0, 0, cos(x3/2))``.
    linear : body-frame velocity [m/s], ``R_x(x3)ᵀ (0, ẏ, ż) = (0, c ẏ + s ż, −s ẏ + c ż)``.
    angular : body-frame angular velocity [rad/s], ``(x6, 0, 0)``.
    """
    roll = float(x[ROLL])
    s, c = math.sin(roll), math.cos(roll)
    vy, vz = float(x[VY]), float(x[VZ])
    half = 0.5 * roll
    return ((0.0, float(x[Y]), float(x[Z])),
            (math.sin(half), 0.0, 0.0, math.cos(half)),
            (0.0, c * vy + s * vz, -s * vy + c * vz),
            (float(x[ROLL_RATE]), 0.0, 0.0))


def roll_from_quaternion(qx: float, qy: float, qz: float, qw: float) -> float:
    """Roll [rad] (rotation about ``x`` of the ZYX Euler decomposition) of a quaternion.

    ``atan2(2(w x + y z), 1 − 2(x² + y²))``; for a pure roll quaternion this is exactly ``x3``
    (wrapped to ``(−π, π]``). The quaternion need not be normalised. Raises ``ValueError`` for a zero
    or non-finite quaternion.
    """
    n2 = qx * qx + qy * qy + qz * qz + qw * qw
    if not (math.isfinite(n2) and n2 > 1e-12):
        raise ValueError(f"orientation quaternion must be finite and non-zero, got "
                         f"({qx}, {qy}, {qz}, {qw})")
    return math.atan2(2.0 * (qw * qx + qy * qz), n2 - 2.0 * (qx * qx + qy * qy))


def odometry_to_state(position, orientation, linear, angular) -> np.ndarray:
    """The state ``x`` from Odometry fields (the inverse of :func:`state_to_odometry`).

    Parameters
    ----------
    position : (x, y, z) [m], world frame; ``x`` is ignored.
    orientation : quaternion (x, y, z, w); its roll is ``x3`` (pitch and yaw, if a real vehicle
        reports any, are ignored: the model is planar).
    linear : (vx, vy, vz) [m/s] in the body frame (REP-105 ``child_frame_id = base_link``).
    angular : (wx, wy, wz) [rad/s] in the body frame; ``wx`` is ``x6``.

    Raises
    ------
    ValueError
        A NaN or inf anywhere, or a zero quaternion.
    """
    finite_odometry(position, orientation, linear, angular)
    roll = roll_from_quaternion(*orientation)
    s, c = math.sin(roll), math.cos(roll)
    by, bz = float(linear[1]), float(linear[2])
    # world = R_x(roll) body, restricted to (y, z): (c by − s bz, s by + c bz)
    return np.array([float(position[1]), float(position[2]), roll,
                     c * by - s * bz, s * by + c * bz, float(angular[0])])
