"""The planar-UAV loop's parameters and builders: ``planar_uav_controller`` (56)–(57) and
``planar_uav_sim`` (48)–(49).

``planar_uav_from_params(values)`` is the controller the ``planar_uav_controller`` node runs —
with the start-up check of its reference against the vehicle's limits, so a reference the vehicle
cannot fly is refused here (``refuse_infeasible``), offline as on the robot — and
``planar_uav_plant_from_params`` / ``planar_uav_initial_state`` what ``planar_uav_sim``
integrates; each from a params-file section (nested or dotted names, missing → the spec's
default) without ROS. The vehicle's defaults are :class:`PlanarUAVParams`'s, the poles
:data:`fblin_ros.laws.planar_uav.DEFAULT_POLES`, the reference sizes the factories' of
:mod:`fblin_ros.references.planar_uav_refs`.
"""
from __future__ import annotations

from collections.abc import Mapping
from typing import Any

import numpy as np

from fblin_ros.laws.flatness import flat_state
from fblin_ros.laws.planar_uav import (DEFAULT_POLES, SAFE_MODES, InfeasibleReference,
                                       PlanarUAVController, planar_uav_gains)
from fblin_ros.params.common import HOLD_PARAMS, hold_from
from fblin_ros.params.spec import Param, complex_poles, default_of, one_of, resolve
from fblin_ros.plants.planar_uav import STATE_NAMES, PlanarUAV, PlanarUAVParams
from fblin_ros.references.minsnap import MinimumSnap
from fblin_ros.references.planar_uav_refs import circle, figure_eight, hover, period

REFERENCE_TYPES = ("hover", "circle", "figure_eight", "min_snap")
#: the horizon [s] of the start-up check of a periodic reference is at most this
MAX_CHECK_HORIZON = 120.0


# -- shared by the controller and the sim -----------------------------------------------------
def _vehicle_params() -> tuple[Param, ...]:
    d = PlanarUAVParams()
    return (
        Param("mass", d.m, "vehicle mass m [kg]", minimum=1e-9),
        Param("inertia", d.J, "roll inertia J [kg·m²]", minimum=1e-12),
        Param("gravity", d.g, "gravity g [m/s²]", minimum=0.0),
        Param("thrust_max", d.u1_max, "thrust limit u1_max [N] (0 ≤ u1 ≤ u1_max)", minimum=1e-9),
        Param("torque_max", d.u2_max, "torque limit u2_max [N·m] (|u2| ≤ u2_max)", minimum=1e-12),
    )


#: the vehicle (48)–(49): the controller's model, or the simulated vehicle
VEHICLE_PARAMS = _vehicle_params()


def _pairs(name: str, flat) -> np.ndarray:
    if len(flat) % 2:
        raise ValueError(f"{name} must list y, z pairs (an even count), got {len(flat)} values")
    return np.asarray(flat, dtype=float).reshape(-1, 2)


#: the analytic or minimum-snap reference (the sim's start_on_reference reads it too)
PLANAR_UAV_REFERENCE_PARAMS = (
    Param("reference.type", "figure_eight", " | ".join(REFERENCE_TYPES), kind="string",
          check=one_of(*REFERENCE_TYPES)),
    Param("reference.center", list(default_of(figure_eight, "center")), "hover point / circle "
          "or figure-eight centre (y, z) [m]", kind="double_array",
          check=lambda v: _pairs("center", v)),
    Param("reference.radius", default_of(circle, "radius"), "circle radius [m]", minimum=1e-6),
    Param("reference.a", default_of(figure_eight, "a"), "figure-eight half-width along y [m]",
          minimum=1e-6),
    Param("reference.b", default_of(figure_eight, "b"), "figure-eight lobe height along z [m]",
          minimum=1e-6),
    Param("reference.omega", default_of(figure_eight, "omega"), "circle / figure-eight angular "
          "rate [rad/s]"),
    Param("reference.phase", default_of(figure_eight, "phase"), "circle / figure-eight phase at "
          "t = 0 [rad]"),
    Param("reference.waypoints", [0.0, 1.0, 1.0, 2.0], "min_snap waypoints y0, z0, y1, z1, "
          "... [m]", kind="double_array", check=lambda v: _pairs("waypoints", v)),
    Param("reference.times", None, "min_snap knot times [s], one per waypoint (default: "
          "from average_speed)", kind="double_array"),
    Param("reference.average_speed", 1.0, "min_snap speed along the waypoints [m/s]",
          minimum=1e-6),
)


def vehicle_from(values: Mapping[str, Any]) -> PlanarUAVParams:
    """PlanarUAVParams from parameter values (``PlanarUAVParamError``, a ValueError, if
    unphysical)."""
    return PlanarUAVParams(m=values["mass"], J=values["inertia"], g=values["gravity"],
                           u1_max=values["thrust_max"], u2_max=values["torque_max"])


def planar_uav_reference_from(values: Mapping[str, Any]):
    """The reference of the ``reference.*`` parameters and the horizon [s] to check it over
    (one period; the min-snap duration).

    Raises ``ValueError`` (``TrajectoryError`` included) naming what is wrong.
    """
    kind = values["reference.type"]
    center = tuple(values["reference.center"])
    if len(center) != 2:
        raise ValueError(f"parameter 'reference.center' needs (y, z), got {list(center)}")
    if kind == "hover":
        return hover(*center), 1.0
    if kind in ("circle", "figure_eight"):
        if values["reference.omega"] == 0:
            raise ValueError(f"parameter 'reference.omega' must be nonzero for a {kind}; use "
                             "reference.type: hover to hold a point")
        common = dict(center=center, omega=values["reference.omega"],
                      phase=values["reference.phase"])
        ref = (circle(radius=values["reference.radius"], **common) if kind == "circle" else
               figure_eight(a=values["reference.a"], b=values["reference.b"], **common))
        return ref, period(ref)
    w = _pairs("reference.waypoints", values["reference.waypoints"])
    times = values.get("reference.times")
    ref = (MinimumSnap(w, times) if times else
           MinimumSnap(w, average_speed=values["reference.average_speed"]))
    return ref, ref.t_end


# -- planar_uav_controller ------------------------------------------------------------------------
#: K0..K3 of (57), given directly or as closed-loop poles; changeable at run time
PLANAR_UAV_GAIN_PARAMS = (
    Param("k", None, "K0..K3 of (57): k0, k1, k2, k3 for both axes, or 8 values (y row then "
          "z row) [1/s⁴, 1/s³, 1/s², 1/s]", kind="double_array", dynamic=True),
    Param("poles", list(DEFAULT_POLES), "instead of k: the 4 closed-loop poles' real parts "
          "[1/s], for both axes", kind="double_array", dynamic=True),
    Param("poles_imag", None, "imaginary parts of the poles [1/s] (conjugate pairs)",
          kind="double_array", dynamic=True),
)

PLANAR_UAV_CONTROLLER_PARAMS = (
    *VEHICLE_PARAMS, *PLANAR_UAV_GAIN_PARAMS, *PLANAR_UAV_REFERENCE_PARAMS,
    Param("thrust_min", 0.0, "singularity guard ξ1 ≥ thrust_min [N]; 0 means 0.05 m g",
          minimum=0.0),
    Param("refuse_infeasible", True, "refuse a reference that needs negative thrust or "
          "exceeds the limits (else fly it saturated, reported)", kind="bool"),
    Param("check_horizon", 0.0, "seconds of reference checked at start; 0: one period / "
          f"the min-snap duration (at most {MAX_CHECK_HORIZON:g} s)", minimum=0.0),
    Param("path_average_speed", 1.0, "speed for an unstamped Path [m/s]", minimum=1e-6),
    Param("safe_mode", SAFE_MODES[0], "command on a bad or stale state: hover (m g, 0) | zero",
          kind="string", check=one_of(*SAFE_MODES)),
    Param("base_frame", "base_link", "frame of cmd_wrench", kind="string"),
    *HOLD_PARAMS,
)


def planar_uav_gains_from(values: Mapping[str, Any]):
    """ChainGains (2, 4) from ``k`` or ``poles``/``poles_imag``; GainError (a ValueError) says
    why not."""
    k = values.get("k")
    if k:
        if len(k) not in (4, 8):
            raise ValueError(f"parameter 'k' needs 4 values (k0..k3) or 8 (y row, z row), got "
                             f"{len(k)}")
        return planar_uav_gains(k=np.reshape(k, (-1, 4)) if len(k) == 8 else k)
    return planar_uav_gains(poles=complex_poles(values))


def planar_uav_from_params(values: Mapping[str, Any] | None = None) -> PlanarUAVController:
    """The controller of a ``planar_uav_controller`` params section (defaults for what is not
    given), its reference checked against the vehicle's limits over ``check_horizon`` (or one
    period / the min-snap duration, at most :data:`MAX_CHECK_HORIZON`): an infeasible one raises
    ``ValueError`` when ``refuse_infeasible``, else is kept (``reference_report`` says why)."""
    v = resolve(PLANAR_UAV_CONTROLLER_PARAMS, values)
    vehicle, gains = vehicle_from(v), planar_uav_gains_from(v)
    ref, horizon = planar_uav_reference_from(v)
    ctl = PlanarUAVController(vehicle, gains, ref, thrust_min=v["thrust_min"] or None,
                              hold=hold_from(v))
    horizon = v["check_horizon"] or min(horizon, MAX_CHECK_HORIZON)
    t_begin = getattr(ref, "t_start", 0.0)
    try:
        ctl.set_reference(ref, check=(t_begin, t_begin + horizon),
                          refuse_infeasible=v["refuse_infeasible"])
    except InfeasibleReference as exc:
        raise ValueError(f"reference refused (refuse_infeasible: true): "
                         f"{exc.report.reason}") from None
    return ctl


# -- planar_uav_sim -------------------------------------------------------------------------------
PLANAR_UAV_SIM_PARAMS = (
    *VEHICLE_PARAMS, *PLANAR_UAV_REFERENCE_PARAMS,
    Param("limits", True, "apply 0 ≤ u1 ≤ thrust_max, |u2| ≤ torque_max", kind="bool"),
    Param("initial_state", [0.0, 1.5, 0.0, 0.0, 0.0, 0.0], "x(0) = (y, z, roll, ẏ, ż, "
          "roll_rate) [m, m, rad, m/s, m/s, rad/s]", kind="double_array"),
    Param("start_on_reference", False, "start on the reference's flat state at t = 0 "
          "(plus initial_offset)", kind="bool"),
    Param("initial_offset", [0.0] * 6, "added to the flat start state", kind="double_array"),
    Param("initial_command", "hover", "command held until the first cmd_wrench arrives: "
          "hover (u1 = m g, u2 = 0) | zero (rotors off)", kind="string",
          check=one_of("hover", "zero")),
    Param("safe_action", "hover", "realtime, after command_timeout without a command: hover "
          "(u1 = m g, u2 = 0) | zero (rotors off)", kind="string",
          check=one_of("hover", "zero")),
    Param("odom_frame", "odom", "frame of the pose", kind="string"),
    Param("base_frame", "base_link", "frame of the twist and of cmd_wrench", kind="string"),
)


def planar_uav_plant_from_params(values: Mapping[str, Any] | None = None) -> PlanarUAV:
    """The simulated vehicle (48)–(49) of a ``planar_uav_sim`` section (``limits``: clip the
    input to the actuator limits)."""
    v = resolve(PLANAR_UAV_SIM_PARAMS, values)
    return PlanarUAV(vehicle_from(v), limits=v["limits"])


def planar_uav_initial_state(values: Mapping[str, Any] | None = None) -> np.ndarray:
    """``x(0)`` of a ``planar_uav_sim`` section: ``initial_state``, or with
    ``start_on_reference`` the reference's flat state at its start plus ``initial_offset``."""
    v = resolve(PLANAR_UAV_SIM_PARAMS, values)
    if v["start_on_reference"]:
        ref, _ = planar_uav_reference_from(v)
        offset = np.asarray(v["initial_offset"], dtype=float)
        if offset.shape != (6,):
            raise ValueError(f"parameter 'initial_offset' needs 6 values {STATE_NAMES}, got "
                             f"{offset.size}")
        t0 = getattr(ref, "t_start", 0.0)
        return flat_state(ref.derivatives(t0), vehicle_from(v)).x + offset
    x0 = np.asarray(v["initial_state"], dtype=float)
    if x0.shape != (6,):
        raise ValueError(f"parameter 'initial_state' needs 6 values {STATE_NAMES}, got "
                         f"{x0.size}")
    return x0
