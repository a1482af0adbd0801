"""The unicycle loop's parameters and builders: ``unicycle_controller`` (45)–(47), ``unicycle_sim``
(42).

``unicycle_from_params(values)`` is the controller the ``unicycle_controller`` node runs, and
``unicycle_plant_from_params`` / ``unicycle_initial_state`` what ``unicycle_sim`` integrates, each
built from a params-file section (``ros__parameters``, nested or dotted names; what is not given
takes the spec's default) without ROS. Where the law or a reference already has a default (the
poles, ``ξ_min``, the figure-eight's size), the spec reads it from there.
"""
from __future__ import annotations

import math
from collections.abc import Mapping
from typing import Any

import numpy as np

from fblin_ros.laws.unicycle import (DEFAULT_POLES, UnicycleController, UnicycleGains,
                                     UnicycleLimitsConfig)
from fblin_ros.params.common import HOLD_PARAMS, hold_from
from fblin_ros.params.spec import Param, default_of, one_of, resolve
from fblin_ros.plants.unicycle import Unicycle, UnicycleLimits
from fblin_ros.references.planar import Circle, FigureEight, StopAndRestart, StraightLine

REFERENCE_TYPES = ("figure_eight", "circle", "line", "stop_and_restart", "hold")
#: the position axes of the output ``y = (x1, x2)`` (odom x, y) [m]
AXES = ("x", "y")
_LIMITS = UnicycleLimitsConfig()  # the law's defaults


def no_limit_if_zero(value: float) -> float:
    """A limit parameter: 0 means none (``inf``)."""
    return math.inf if value == 0.0 else value


# -- unicycle_controller --------------------------------------------------------------------------
#: (k_p, k_d) of (47), given directly or as closed-loop poles; changeable at run time
UNICYCLE_GAIN_PARAMS = (
    Param("kp", None, "position gain k_p [1/s²]: 1 value (k I), 2 (diagonal) or 4 "
          "(row-major 2×2)", kind="double_array", dynamic=True),
    Param("kd", None, "velocity gain k_d [1/s]: 1, 2 or 4 values, like kp",
          kind="double_array", dynamic=True),
    Param("poles", list(DEFAULT_POLES), "instead of kp, kd: closed-loop poles of each axis "
          "[1/s], 2 for both axes or 4 (x pair, then y pair); real parts < 0",
          kind="double_array", dynamic=True),
)

#: an analytic planar reference, and how a nav_msgs/Path on ``path`` is followed
UNICYCLE_REFERENCE_PARAMS = (
    Param("reference.type", "figure_eight", " | ".join(REFERENCE_TYPES) + " ('hold': stay "
          "at the first odometry pose until a Path arrives)", kind="string",
          check=one_of(*REFERENCE_TYPES)),
    Param("reference.center", list(default_of(FigureEight, "center")), "circle / figure-eight "
          "centre [m]", kind="double_array"),
    Param("reference.radius", default_of(Circle, "radius"), "circle radius [m]", minimum=1e-6),
    Param("reference.omega", default_of(FigureEight, "omega"), "circle / figure-eight angular "
          "rate [rad/s]"),
    Param("reference.phase", default_of(FigureEight, "phase"), "circle / figure-eight phase at "
          "t = 0 [rad]"),
    Param("reference.a", default_of(FigureEight, "a"), "figure-eight half-width along x [m]",
          minimum=1e-6),
    Param("reference.b", default_of(FigureEight, "b"), "figure-eight height: loops reach "
          "y = ±b/2 [m]", minimum=1e-6),
    Param("reference.start", list(default_of(StraightLine, "start")), "line / stop-and-restart "
          "start [m]", kind="double_array"),
    Param("reference.velocity", [0.3, 0.0], "line velocity [m/s]", kind="double_array"),
    Param("reference.heading", default_of(StopAndRestart, "heading"), "stop-and-restart "
          "initial heading [rad]"),
    Param("reference.speed", default_of(StopAndRestart, "speed"), "stop-and-restart cruise "
          "speed [m/s]", minimum=1e-6),
    Param("reference.ramp", default_of(StopAndRestart, "ramp"), "stop-and-restart speed ramp "
          "[s]", minimum=1e-3),
    Param("reference.cruise", default_of(StopAndRestart, "cruise"), "stop-and-restart cruise "
          "time [s]", minimum=0.0),
    Param("reference.dwell", default_of(StopAndRestart, "dwell"), "stop-and-restart time at "
          "rest [s]", minimum=0.0),
    Param("reference.turn_radius", 0.0, "stop-and-restart path radius [m]; 0 is a straight "
          "line, negative turns right"),
    Param("reference.cycles", 0, "stop-and-restart cycles; 0 repeats forever", kind="int",
          minimum=0),
    Param("path.speed", 0.3, "speed [m/s] used to time a Path whose poses carry no stamps",
          minimum=1e-6),
    Param("path.kind", "rest", "rest (quintic, from and to rest) | natural (cubic)",
          kind="string", check=one_of("rest", "natural")),
)

UNICYCLE_CONTROLLER_PARAMS = (
    *UNICYCLE_GAIN_PARAMS,
    Param("xi_min", _LIMITS.xi_min, "bound kept on |ξ| = |u1| away from the singularity [m/s]",
          minimum=1e-6),
    Param("max_speed", 1.0, "|linear.x| limit [m/s]; 0 for none", minimum=0.0),
    Param("max_turn_rate", 2.0, "|angular.z| limit [rad/s]; 0 for none", minimum=0.0),
    Param("reverse", _LIMITS.reverse, "drive backwards (k = 1 in x3d = atan2(ẏ2d, ẏ1d) + kπ)",
          kind="bool"),
    Param("stop_radius", _LIMITS.stop_radius, "standstill radius around a reference at rest "
          "[m]; 0 disables standstill", minimum=0.0),
    *HOLD_PARAMS,
    Param("use_stamped_cmd_vel", False, "publish geometry_msgs/TwistStamped instead of "
          "Twist", kind="bool"),
    Param("base_frame", "base_link", "frame_id of a TwistStamped command", kind="string"),
    *UNICYCLE_REFERENCE_PARAMS,
)


def unicycle_gains_from(values: Mapping[str, Any]) -> UnicycleGains:
    """UnicycleGains from ``kp``/``kd`` (together; they win over ``poles``) or ``poles``
    (``ValueError`` — ``GainError`` included — for a wrong count or gains that are not Hurwitz)."""
    kp, kd, poles = values.get("kp"), values.get("kd"), values.get("poles")
    if (kp is None) != (kd is None):
        raise ValueError("give kp and kd together (or neither, and poles)")
    if kp is not None:
        for name, v in (("kp", kp), ("kd", kd)):
            if len(v) not in (1, 2, 4):
                raise ValueError(f"{name} needs 1, 2 or 4 values, got {len(v)}")
        return UnicycleGains(np.asarray(kp if len(kp) != 1 else kp[0]),
                             np.asarray(kd if len(kd) != 1 else kd[0]))
    if poles is None or len(poles) not in (2, 4):
        raise ValueError(f"poles needs 2 or 4 values, got {poles}")
    return UnicycleGains.from_poles(poles if len(poles) == 2 else [poles[:2], poles[2:]])


def unicycle_reference_from(values: Mapping[str, Any]):
    """The analytic reference the ``reference.*`` parameters name (``hold``: a setpoint at the
    origin, which the node replaces by the first odometry pose)."""
    kind = values["reference.type"]
    if kind == "figure_eight":
        return FigureEight(values["reference.center"], values["reference.a"],
                           values["reference.b"], values["reference.omega"],
                           values["reference.phase"])
    if kind == "circle":
        return Circle(values["reference.center"], values["reference.radius"],
                      values["reference.omega"], values["reference.phase"])
    if kind == "line":
        return StraightLine(values["reference.start"], values["reference.velocity"])
    if kind == "stop_and_restart":
        r = values["reference.turn_radius"]
        return StopAndRestart(values["reference.start"], values["reference.heading"],
                              values["reference.speed"], values["reference.ramp"],
                              values["reference.cruise"], values["reference.dwell"],
                              radius=math.inf if r == 0.0 else r,
                              cycles=values["reference.cycles"] or None)
    return hold_reference((0.0, 0.0))


def hold_reference(position) -> StraightLine:
    """``reference.type: hold``: stay at ``position`` [m] (the first odometry's) until a Path."""
    return StraightLine(tuple(position), (0.0, 0.0))


def unicycle_limits_from(values: Mapping[str, Any]) -> UnicycleLimitsConfig:
    """The controller's limits and singularity rules (``max_speed``, ``max_turn_rate``: 0 is
    none)."""
    return UnicycleLimitsConfig(xi_min=values["xi_min"],
                                max_speed=no_limit_if_zero(values["max_speed"]),
                                max_turn_rate=no_limit_if_zero(values["max_turn_rate"]),
                                reverse=values["reverse"], stop_radius=values["stop_radius"])


def unicycle_from_params(values: Mapping[str, Any] | None = None) -> UnicycleController:
    """The controller of a ``unicycle_controller`` params section (defaults for what is not
    given).

    Its reference clock is the ``t`` it is given (``absolute_time``): the node owns the time
    origin (``reference_time``); ``sim.py``'s loops start at ``t = 0``, where both clocks agree.
    """
    v = resolve(UNICYCLE_CONTROLLER_PARAMS, values)
    return UnicycleController(unicycle_reference_from(v), unicycle_gains_from(v),
                              unicycle_limits_from(v), absolute_time=True, hold=hold_from(v))


# -- unicycle_sim ---------------------------------------------------------------------------------
def _check_pose(v) -> None:
    if len(v) != 3:
        raise ValueError(f"needs 3 values [x, y, yaw] (m, m, rad), got {len(v)}")


UNICYCLE_SIM_PARAMS = (
    Param("initial_pose", [0.0, 0.0, 0.0], "x(0) = [x, y, yaw] [m, m, rad]",
          kind="double_array", check=_check_pose),
    Param("max_speed", 0.0, "|u1| limit of the drive [m/s]; 0 for none", minimum=0.0),
    Param("max_turn_rate", 0.0, "|u2| limit of the drive [rad/s]; 0 for none", minimum=0.0),
    Param("max_accel", 0.0, "|du1/dt| limit of the drive [m/s²]; 0 for none", minimum=0.0),
    Param("max_angular_accel", 0.0, "|du2/dt| limit of the drive [rad/s²]; 0 for none",
          minimum=0.0),
    Param("use_stamped_cmd_vel", False, "subscribe geometry_msgs/TwistStamped instead "
          "of Twist", kind="bool"),
    Param("odom_frame", "odom", "header.frame_id of odom", kind="string"),
    Param("base_frame", "base_link", "child_frame_id of odom", kind="string"),
)


def unicycle_plant_from_params(values: Mapping[str, Any] | None = None) -> Unicycle:
    """The kinematic unicycle (42) with the drive limits of a ``unicycle_sim`` section (0: none)."""
    v = resolve(UNICYCLE_SIM_PARAMS, values)
    return Unicycle(UnicycleLimits(*(no_limit_if_zero(v[k]) for k in (
        "max_speed", "max_turn_rate", "max_accel", "max_angular_accel"))))


def unicycle_initial_state(values: Mapping[str, Any] | None = None) -> np.ndarray:
    """``x(0) = initial_pose`` [m, m, rad] of a ``unicycle_sim`` section."""
    return np.asarray(resolve(UNICYCLE_SIM_PARAMS, values)["initial_pose"], dtype=float)
