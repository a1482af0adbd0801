"""A mobile base behind its velocity loop: the unicycle (42) with a first-order speed response.

A real base does not do ``cmd_vel`` at once: its wheel velocity loop answers a step in about a
tenth of a second and diff_drive_controller bounds the acceleration. Modelled here as::

    ẋ1 = cos x3 · v,   ẋ2 = sin x3 · v,   ẋ3 = w                                 (42)
    v̇ = sat_a((κ_v · sat_v(v_cmd) − v)/τ_v),   ẇ = sat_α((κ_w · sat_w(w_cmd) − w)/τ_w)

State ``x = (x1, x2, x3, v, w)`` [m, m, rad, m/s, rad/s]: the pose of ``base_link`` in ``odom``
(REP-105) and the twist in ``base_link`` (what ``nav_msgs/Odometry`` reports). Input
``u = (v_cmd, w_cmd)`` = ``cmd_vel.linear.x``, ``cmd_vel.angular.z``. ``sat_v``, ``sat_w`` clip the
command to the velocity limits, ``sat_a``, ``sat_α`` clip the acceleration to its limits (the
base cannot accelerate faster, whatever the loop asks); ``κ_v``, ``κ_w`` (1 nominal) are the
base's steady speed per commanded speed: a wheel-radius error of ``ε`` is ``κ = 1 + ε``.
"""
from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np


def _sat(value: float, bound: float) -> float:
    return min(max(value, -bound), bound)


@dataclass(frozen=True)
class BaseResponse:
    """The base's velocity response and limits; ``inf`` means no limit.

    Attributes
    ----------
    tau_v, tau_w : float [s], > 0
        Time constants of the forward speed and the turn rate.
    max_speed, max_turn_rate : float [m/s], [rad/s], > 0
        Velocity limits (diff_drive_controller's ``linear.x.max_velocity``,
        ``angular.z.max_velocity``).
    max_accel, max_angular_accel : float [m/s²], [rad/s²], > 0
        Acceleration limits (``linear.x.max_acceleration``, ``angular.z.max_acceleration``).
    speed_scale, turn_scale : float, > 0
        ``κ_v``, ``κ_w``: the steady speed per commanded speed (1 + the wheel-radius error).
    """

    tau_v: float = 0.1
    tau_w: float = 0.1
    max_speed: float = math.inf
    max_turn_rate: float = math.inf
    max_accel: float = math.inf
    max_angular_accel: float = math.inf
    speed_scale: float = 1.0
    turn_scale: float = 1.0

    def __post_init__(self) -> None:
        for name in ("tau_v", "tau_w", "speed_scale", "turn_scale"):
            value = getattr(self, name)
            if not (isinstance(value, (int, float)) and math.isfinite(value) and value > 0):
                raise ValueError(f"base {name} must be a finite number > 0, got {value!r}")
        for name in ("max_speed", "max_turn_rate", "max_accel", "max_angular_accel"):
            value = getattr(self, name)
            if not (isinstance(value, (int, float)) and not math.isnan(value) and value > 0):
                raise ValueError(f"base limit {name} must be a number > 0 (inf for none), "
                                 f"got {value!r}")


class LaggedUnicycle:
    """Plant for ``sim.py`` and ``unicycle_sim``: ``n_x = 5``, ``n_u = 2`` (module docstring)."""

    n_x = 5
    n_u = 2
    state_names = ("x", "y", "yaw", "linear_x", "angular_z")
    input_names = ("linear_x", "angular_z")
    angle_states = (2,)

    def __init__(self, response: BaseResponse | None = None) -> None:
        self.response = response or BaseResponse()

    def dynamics(self, t: float, x: np.ndarray, u: np.ndarray) -> np.ndarray:
        """``ẋ`` of the module docstring; ``t`` [s] unused."""
        b = self.response
        v, w = float(x[3]), float(x[4])
        v_cmd = b.speed_scale * _sat(float(u[0]), b.max_speed)
        w_cmd = b.turn_scale * _sat(float(u[1]), b.max_turn_rate)
        dv = _sat((v_cmd - v) / b.tau_v, b.max_accel)
        dw = _sat((w_cmd - w) / b.tau_w, b.max_angular_accel)
        th = float(x[2])
        return np.array([math.cos(th) * v, math.sin(th) * v, w, dv, dw])
