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

from fblin_ros.laws.gains import ChainGains
from fblin_ros.laws.unicycle import (DEFAULT_POLES, UnicycleController, UnicycleGains,
                                     UnicycleLimitsConfig)
from fblin_ros.laws.unicycle_base import (DEFAULT_OBSERVER_POLES, LaggedUnicycleController,
                                          check_reference)
from fblin_ros.laws.unicycle_base import DEFAULT_POLES as BASE_POLES
from fblin_ros.params.common import HOLD_PARAMS, hold_from
from fblin_ros.params.spec import Param, default_of, flatten, one_of, resolve
from fblin_ros.plants.unicycle import Unicycle, UnicycleLimits
from fblin_ros.plants.unicycle_base import BaseResponse, LaggedUnicycle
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

def _check_base_poles(v) -> None:
    if len(v) not in (3, 6):
        raise ValueError(f"needs 3 poles (both axes) or 6 (x, then y) [1/s], got {len(v)}")


def _check_observer_poles(v) -> None:
    if len(v) < 2:
        raise ValueError(f"needs at least 2 poles [1/s], got {len(v)}")


#: the base behind cmd_vel (laws/unicycle_base.py): its lag, limits, the relative-degree-3 law
UNICYCLE_BASE_PARAMS = (
    Param("base.tau_v", 0.0, "time constant of the base's speed response to cmd_vel [s]: > 0 "
          "runs the relative-degree-3 law through it (ξ = a, third-order chains); 0 the "
          "kinematic law (45)–(47)", minimum=0.0),
    Param("base.tau_w", 0.0, "time constant of the turn rate [s]; 0 takes base.tau_v",
          minimum=0.0),
    Param("base.max_accel", 0.0, "the base's linear.x.max_acceleration [m/s²]; 0 for none",
          minimum=0.0),
    Param("base.max_angular_accel", 0.0, "the base's angular.z.max_acceleration [rad/s²]; 0 "
          "for none", minimum=0.0),
    Param("base.poles", list(BASE_POLES), "poles of each axis' chain e''' + k2 e'' + k1 e' + "
          "k0 e = 0 [1/s]: 3 for both axes or 6 (x, then y); real parts < 0",
          kind="double_array", check=_check_base_poles, dynamic=True),
    Param("base.observer", True, "estimate the base's acceleration error (a mis-set tau, a "
          "wheel-radius error) with a disturbance observer on the measured twist", kind="bool"),
    Param("base.observer_poles", list(DEFAULT_OBSERVER_POLES), "poles of the observer of each "
          "channel [1/s], at least 2 (3: the error may ramp)", kind="double_array",
          check=_check_observer_poles),
    Param("base.measured_twist", True, "use the odometry's twist (REP-105, in base_link); "
          "false: the law integrates its own model of the base", kind="bool"),
    Param("base.check_horizon", 0.0, "the reference is checked against the base's limits "
          "over [0, this] at start-up [s]; 0: one period of a circle or figure-eight, 30 s "
          "otherwise", minimum=0.0),
    Param("base.margin", 0.9, "the reference may use this fraction of each limit (the rest "
          "is the feedback's)", minimum=1e-3, maximum=1.0),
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
    *UNICYCLE_BASE_PARAMS,
)


def lagged_base(values: Mapping[str, Any]) -> bool:
    """Whether a ``unicycle_controller`` section runs the lagged-base law (``base.tau_v > 0``)."""
    return float(values.get("base.tau_v") or 0.0) > 0.0


def base_gains_from(values: Mapping[str, Any]) -> ChainGains:
    """The third-order chains of ``base.poles`` (``ValueError`` when not Hurwitz)."""
    poles = list(values["base.poles"])
    _check_base_poles(poles)
    return ChainGains.from_poles(poles if len(poles) == 3 else [poles[:3], poles[3:]], 2,
                                 names=AXES)


def base_response_from(values: Mapping[str, Any]) -> BaseResponse:
    """The controller's model of the base: ``base.*`` and the velocity limits."""
    tau_v = values["base.tau_v"]
    return BaseResponse(tau_v, values["base.tau_w"] or tau_v,
                        no_limit_if_zero(values["max_speed"]),
                        no_limit_if_zero(values["max_turn_rate"]),
                        no_limit_if_zero(values["base.max_accel"]),
                        no_limit_if_zero(values["base.max_angular_accel"]))


def _check_horizon(values: Mapping[str, Any], reference) -> float:
    horizon = values["base.check_horizon"]
    if horizon > 0.0:
        return horizon
    omega = getattr(reference, "omega", None)
    return 2.0 * math.pi / abs(omega) if omega else 30.0


def lagged_unicycle_from_params(values: Mapping[str, Any], control_period: float = 0.0
                                ) -> LaggedUnicycleController:
    """The lagged-base controller of a resolved section; the reference checked against the
    base's limits (:class:`~fblin_ros.laws.unicycle_base.InfeasibleReference` names the one it
    breaks) and the observer's sampled map at ``control_period`` [s] (``GainError``)."""
    kind = values["reference.type"]
    if kind not in ("figure_eight", "circle", "line"):
        raise ValueError(f"reference.type {kind} stops the robot, where the lagged-base law "
                         "(base.tau_v > 0) is singular: use figure_eight, circle or line, or "
                         "base.tau_v: 0 for the kinematic law")
    reference = unicycle_reference_from(values, order=3)
    base = base_response_from(values)
    check_reference(reference, base, 0.0, _check_horizon(values, reference),
                    margin=values["base.margin"], v_min=values["xi_min"])
    controller = LaggedUnicycleController(
        reference, base_gains_from(values), base,
        observer_poles=values["base.observer_poles"] if values["base.observer"] else None,
        measured_twist=values["base.measured_twist"], v_min=values["xi_min"],
        reverse=values["reverse"], absolute_time=True, hold=hold_from(values))
    controller.check_observer(control_period)
    return controller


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


def unicycle_reference_from(values: Mapping[str, Any], order: int = 2):
    """The analytic reference the ``reference.*`` parameters name (``hold``: a setpoint at the
    origin, which the node replaces by the first odometry pose), with derivatives to ``order``
    (figure-eight, circle, line)."""
    kind = values["reference.type"]
    if kind == "figure_eight":
        return FigureEight(values["reference.center"], values["reference.a"],
                           values["reference.b"], values["reference.omega"],
                           values["reference.phase"], order=order)
    if kind == "circle":
        return Circle(values["reference.center"], values["reference.radius"],
                      values["reference.omega"], values["reference.phase"], order=order)
    if kind == "line":
        return StraightLine(values["reference.start"], values["reference.velocity"],
                            order=order)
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


def unicycle_from_params(values: Mapping[str, Any] | None = None
                         ) -> UnicycleController | LaggedUnicycleController:
    """The controller of a ``unicycle_controller`` params section (defaults for what is not
    given): the kinematic DFL (45)–(47), or with ``base.tau_v > 0`` the lagged-base law
    (:func:`lagged_unicycle_from_params`).

    Its reference clock is the ``t`` it is given (``absolute_time``): the node owns the time
    origin (``reference_time``); ``sim.py``'s loops start at ``t = 0``, where both clocks agree.
    """
    v = resolve(UNICYCLE_CONTROLLER_PARAMS, values)
    if lagged_base(v):
        # the common control_period (1 ms by default) is not one of this section's specs
        period = flatten(values or {}).get("control_period", 0.001)
        return lagged_unicycle_from_params(v, float(period))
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
    Param("base.tau_v", 0.0, "time constant of the base's speed response [s]: > 0 "
          "integrates the lagged base (v̇ = (κ_v v_cmd − v)/τ_v, the twist a state; the "
          "acceleration limits bound v̇, ẇ); 0 the kinematic unicycle", minimum=0.0),
    Param("base.tau_w", 0.0, "time constant of the turn rate [s]; 0 takes base.tau_v",
          minimum=0.0),
    Param("base.speed_scale", 1.0, "κ_v: the base's steady speed per commanded speed (1 + "
          "the wheel-radius error; lagged base only)", minimum=1e-3),
    Param("base.turn_scale", 1.0, "κ_w: likewise for the turn rate", minimum=1e-3),
    Param("odom_noise.position", 0.0, "standard deviation of the reported x, y [m]",
          minimum=0.0),
    Param("odom_noise.yaw", 0.0, "standard deviation of the reported yaw [rad]", minimum=0.0),
    Param("odom_noise.twist", 0.0, "standard deviation of the reported linear.x [m/s] and "
          "angular.z [rad/s]", minimum=0.0),
    Param("odom_noise.seed", 0, "seed of the odometry noise", kind="int", minimum=0),
    Param("use_stamped_cmd_vel", False, "subscribe geometry_msgs/TwistStamped instead "
          "of Twist", kind="bool"),
    Param("odom_frame", "odom", "header.frame_id of odom", kind="string"),
    Param("base_frame", "base_link", "child_frame_id of odom", kind="string"),
)


def unicycle_plant_from_params(values: Mapping[str, Any] | None = None
                               ) -> Unicycle | LaggedUnicycle:
    """The kinematic unicycle (42) with the drive limits of a ``unicycle_sim`` section (0: none),
    or with ``base.tau_v > 0`` the lagged base with those limits."""
    v = resolve(UNICYCLE_SIM_PARAMS, values)
    if v["base.tau_v"] > 0.0:
        return LaggedUnicycle(BaseResponse(
            v["base.tau_v"], v["base.tau_w"] or v["base.tau_v"],
            *(no_limit_if_zero(v[k]) for k in ("max_speed", "max_turn_rate", "max_accel",
                                               "max_angular_accel")),
            speed_scale=v["base.speed_scale"], turn_scale=v["base.turn_scale"]))
    return Unicycle(UnicycleLimits(*(no_limit_if_zero(v[k]) for k in (
        "max_speed", "max_turn_rate", "max_accel", "max_angular_accel"))))


def unicycle_initial_state(values: Mapping[str, Any] | None = None) -> np.ndarray:
    """``x(0) = initial_pose`` [m, m, rad] of a ``unicycle_sim`` section (and the base at
    rest, ``v = w = 0``, with ``base.tau_v > 0``)."""
    v = resolve(UNICYCLE_SIM_PARAMS, values)
    pose = np.asarray(v["initial_pose"], dtype=float)
    return np.concatenate([pose, np.zeros(2)]) if v["base.tau_v"] > 0.0 else pose
