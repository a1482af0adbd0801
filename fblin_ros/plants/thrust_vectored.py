"""What the thrust-vectored plants share: the planar UAV (48)–(50) and the quadrotor (Q48)–(Q50),
each one thrust ``u1`` [N] along body ``z`` and torques ``u[1:]`` [N·m] about body axes.

Their parameter sets are validated alike (:func:`check_scalars`, :func:`check_hover`: a vehicle
whose thrust limit cannot even hover it is refused), their actuator limits are
``0 ≤ u1 ≤ u1_max``, ``|u_i| ≤ torque_max_i`` (:func:`clip_thrust_and_torques`,
:func:`thrust_and_torques_saturated`), and their REP-105 odometry is 13 finite numbers
(:func:`finite_odometry`).
"""
from __future__ import annotations

import math
from collections.abc import Sequence

import numpy as np

#: REP-105 odometry as plain tuples ``(position, orientation, linear, angular)``: ``(x, y, z)``
#: [m] in ``odom``, the quaternion ``(x, y, z, w)``, the twist ``(x, y, z)`` [m/s] and
#: ``(x, y, z)`` [rad/s] in ``base_link``
OdometryFields = tuple[tuple[float, float, float], tuple[float, float, float, float],
                       tuple[float, float, float], tuple[float, float, float]]


class ThrustVectoredParams:
    """The mixin of a vehicle's frozen parameter dataclass with ``m`` [kg] and ``g`` [m/s²]."""

    @property
    def hover_thrust(self) -> float:
        """``m g`` [N]."""
        return self.m * self.g


def check_scalars(params, error: type[ValueError], vehicle: str,
                  positive: Sequence[tuple[str, str]]) -> None:
    """Each ``(name, unit)`` of ``positive`` a finite number > 0 and ``g`` one ≥ 0, stored as
    floats on the frozen ``params``; else ``error`` naming the ``vehicle``'s parameter."""
    for name, unit in positive:
        value = getattr(params, name)
        if not (isinstance(value, (int, float)) and math.isfinite(value) and value > 0):
            raise error(f"{vehicle} parameter {name} must be a finite number > 0 {unit}, got "
                        f"{value!r}")
        object.__setattr__(params, name, float(value))
    if not (isinstance(params.g, (int, float)) and math.isfinite(params.g) and params.g >= 0):
        raise error(f"gravity g must be a finite number >= 0 m/s², got {params.g!r}")
    object.__setattr__(params, "g", float(params.g))


def check_hover(params, error: type[ValueError]) -> None:
    """``u1_max > m g``, else ``error``: the vehicle cannot even hover."""
    if params.u1_max <= params.m * params.g:
        raise error(f"u1_max = {params.u1_max:g} N cannot even hover a {params.m:g} kg vehicle "
                    f"(needs > m g = {params.m * params.g:g} N)")


def clip_thrust_and_torques(u: np.ndarray, u1_max: float, torque_max: Sequence[float]
                            ) -> np.ndarray:
    """``u`` inside ``0 ≤ u1 ≤ u1_max`` [N], ``|u_i| ≤ torque_max_{i-1}`` [N·m]; a NaN entry
    passes through so that the simulation reports it."""
    u = np.asarray(u, dtype=float)
    out = u.copy()
    if u[0] == u[0]:
        out[0] = min(max(float(u[0]), 0.0), u1_max)
    for i, lim in enumerate(torque_max, start=1):
        if u[i] == u[i]:
            out[i] = min(max(float(u[i]), -lim), lim)
    return out


def thrust_and_torques_saturated(u: np.ndarray, u1_max: float, torque_max: Sequence[float]
                                 ) -> tuple[bool, bool]:
    """Whether the thrust, and whether any torque, of ``u`` lies outside its limit."""
    return (not (0.0 <= u[0] <= u1_max),
            any(not (abs(u[i]) <= lim) for i, lim in enumerate(torque_max, start=1)))


def finite_odometry(position, orientation, linear, angular) -> tuple[float, ...]:
    """The 13 odometry numbers ``(p, q, v, ω)``; ``ValueError`` for a NaN or inf anywhere (or
    values so large they overflow), or a wrong count."""
    vals = (*position, *orientation, *linear, *angular)
    total = sum(vals) if len(vals) == 13 else math.nan
    if not math.isfinite(total):
        raise ValueError(f"odometry must hold 13 finite numbers, got {vals}")
    return vals
