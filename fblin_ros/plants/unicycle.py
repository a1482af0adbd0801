"""The kinematic unicycle of lecture 2.2.1, (42), with optional actuator limits on the sim side.

``ẋ1 = cos x3 · u1``, ``ẋ2 = sin x3 · u1``, ``ẋ3 = u2`` (42). State ``x = (x1, x2, x3)``: position
[m] of ``base_link`` in the ``odom`` frame (REP-105) and heading (yaw) [rad] about ``odom``'s ``z``.
Input ``u = (u1, u2)``: forward speed [m/s] along ``base_link``'s ``x`` and turn rate [rad/s] about
its ``z`` — ``cmd_vel.linear.x`` and ``cmd_vel.angular.z``.

The limits model the drive, not the controller: a speed limit clips the command (``clip_input``,
applied by ``sim.py`` and the sim node), an acceleration limit ramps the applied speeds towards the
command at a bounded rate (:func:`rate_limit`, applied by the sim node once per integration step, as
ros2_controllers' diff-drive speed limiter does once per update).
"""
from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np


@dataclass(frozen=True)
class UnicycleLimits:
    """Drive limits; ``inf`` (the default) means unlimited.

    Attributes
    ----------
    max_speed : float
        Bound on ``|u1|`` [m/s].
    max_turn_rate : float
        Bound on ``|u2|`` [rad/s].
    max_accel : float
        Bound on ``|du1/dt|`` of the applied speed [m/s²].
    max_angular_accel : float
        Bound on ``|du2/dt|`` of the applied turn rate [rad/s²].
    """

    max_speed: float = math.inf
    max_turn_rate: float = math.inf
    max_accel: float = math.inf
    max_angular_accel: float = math.inf

    def __post_init__(self) -> None:
        for name in ("max_speed", "max_turn_rate", "max_accel", "max_angular_accel"):
            value = getattr(self, name)
            if not (isinstance(value, (int, float)) and not math.isnan(value) and value > 0):
                raise ValueError(f"unicycle limit {name} must be a number > 0 (inf for none), "
                                 f"got {value!r}")

    @property
    def has_accel_limit(self) -> bool:
        return math.isfinite(self.max_accel) or math.isfinite(self.max_angular_accel)


def unicycle_dynamics(x: np.ndarray, u: np.ndarray) -> np.ndarray:
    """``ẋ`` of (42) for state ``x`` (3,) [m, m, rad] and input ``u`` (2,) [m/s, rad/s]."""
    c, s = math.cos(x[2]), math.sin(x[2])
    u1 = float(u[0])
    return np.array([c * u1, s * u1, float(u[1])])


def rate_limit(u: np.ndarray, u_applied: np.ndarray, dt: float,
               limits: UnicycleLimits) -> np.ndarray:
    """The applied input after one step ``dt`` [s] towards the command ``u`` at bounded rates.

    ``u_applied`` is what the drive applied over the previous step. Speed limits are applied to
    the command first, so the result always respects both.
    """
    u = np.array([min(max(float(u[0]), -limits.max_speed), limits.max_speed),
                  min(max(float(u[1]), -limits.max_turn_rate), limits.max_turn_rate)])
    if not limits.has_accel_limit:
        return u
    d1 = limits.max_accel * dt
    d2 = limits.max_angular_accel * dt
    return np.array([u_applied[0] + min(max(u[0] - u_applied[0], -d1), d1),
                     u_applied[1] + min(max(u[1] - u_applied[1], -d2), d2)])


class Unicycle:
    """Plant for ``sim.py`` and the sim node: ``n_x = 3``, ``n_u = 2``.

    Parameters
    ----------
    limits : UnicycleLimits, optional
        ``clip_input`` enforces the speed limits. Acceleration limits need the previous applied
        input and are applied by the caller with :func:`rate_limit` (the sim node does).
    """

    n_x = 3
    n_u = 2
    state_names = ("x", "y", "yaw")
    input_names = ("linear_x", "angular_z")
    #: the yaw wraps at ±π (odometry reports it in (−π, π])
    angle_states = (2,)

    def __init__(self, limits: UnicycleLimits | None = None) -> None:
        self.limits = limits or UnicycleLimits()
        #: whether ``clip_input`` changes anything (a finite speed or turn-rate limit)
        self.clips = math.isfinite(self.limits.max_speed) or math.isfinite(
            self.limits.max_turn_rate)

    def dynamics(self, t: float, x: np.ndarray, u: np.ndarray) -> np.ndarray:
        """(42): ``ẋ = (cos x3 · u1, sin x3 · u1, u2)``; ``t`` [s] is unused (time-invariant)."""
        return unicycle_dynamics(x, u)

    def clip_input(self, u: np.ndarray) -> np.ndarray:
        """``u`` with ``|u1| ≤ max_speed`` and ``|u2| ≤ max_turn_rate``."""
        if not self.clips:
            return u
        lim = self.limits
        return np.array([min(max(float(u[0]), -lim.max_speed), lim.max_speed),
                         min(max(float(u[1]), -lim.max_turn_rate), lim.max_turn_rate)])

    @staticmethod
    def exact_step(x: np.ndarray, u: np.ndarray, dt: float) -> np.ndarray:
        """The exact solution of (42) over ``dt`` [s] for a constant ``u`` (an arc or a line);
        ``yaw`` is not wrapped. See :func:`arc_step`."""
        return np.array(arc_step(float(x[0]), float(x[1]), float(x[2]), float(u[0]),
                                 float(u[1]), dt))


def arc_step(x1: float, x2: float, x3: float, u1: float, u2: float,
             dt: float) -> tuple[float, float, float]:
    """The pose after ``dt`` [s] of (42) with ``u = (u1, u2)`` held: an arc of radius
    ``u1/u2``, or a line (second-order expansion where ``|u2 dt| < 1e-9``)."""
    if abs(u2 * dt) < 1e-9:
        th_mid = x3 + 0.5 * u2 * dt
        return x1 + u1 * dt * math.cos(th_mid), x2 + u1 * dt * math.sin(th_mid), x3 + u2 * dt
    r = u1 / u2
    th1 = x3 + u2 * dt
    return (x1 + r * (math.sin(th1) - math.sin(x3)), x2 - r * (math.cos(th1) - math.cos(x3)),
            th1)


def wrap_angle(a: float) -> float:
    """``a`` wrapped into ``[−π, π)`` [rad]."""
    return (a + math.pi) % (2.0 * math.pi) - math.pi


def yaw_from_quaternion(qx: float, qy: float, qz: float, qw: float) -> float:
    """Heading [rad] of ``base_link``'s ``x`` axis projected on the ``odom`` plane.

    ``atan2(R10, R00)`` of the rotation matrix, written so that a quaternion that is not of unit
    norm gives the same angle (the ZYX yaw). Raises ``ValueError`` for a zero or non-finite
    quaternion, and when ``x`` points straight up or down (no heading).
    """
    n2 = qx * qx + qy * qy + qz * qz + qw * qw
    if not (math.isfinite(n2) and n2 > 1e-12):
        raise ValueError(f"orientation quaternion ({qx}, {qy}, {qz}, {qw}) is zero or not finite")
    r10 = 2.0 * (qx * qy + qw * qz)
    r00 = qw * qw + qx * qx - qy * qy - qz * qz
    if r10 * r10 + r00 * r00 < 1e-12 * n2 * n2:
        raise ValueError("orientation has base_link's x axis vertical: no heading")
    return math.atan2(r10, r00)


def quaternion_from_yaw(yaw: float) -> tuple[float, float, float, float]:
    """``(x, y, z, w)`` of a rotation by ``yaw`` [rad] about ``z``."""
    h = 0.5 * yaw
    return 0.0, 0.0, math.sin(h), math.cos(h)
