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
from dataclasses import replace
from typing import Any

import numpy as np

from fblin_ros.laws.flatness import flat_state
from fblin_ros.laws.planar_uav import DEFAULT_POLES, PlanarUAVController, planar_uav_gains
from fblin_ros.params.common import hold_from
from fblin_ros.params.spec import Param, complex_poles, resolve
from fblin_ros.params.thrust_vectored import (MAX_CHECK_HORIZON, REFERENCE_TYPES,
                                              checked_at_start, controller_params, gain_params,
                                              minimum_snap_reference, periodic_reference,
                                              position_k, reference_params, sim_params,
                                              vehicle_params)
from fblin_ros.plants.planar_uav import STATE_NAMES, PlanarUAV, PlanarUAVParams
from fblin_ros.references.planar_uav_refs import circle, figure_eight, hover, period

__all__ = ["MAX_CHECK_HORIZON", "PLANAR_UAV_CONTROLLER_PARAMS", "PLANAR_UAV_GAIN_PARAMS",
           "PLANAR_UAV_REFERENCE_PARAMS", "PLANAR_UAV_SIM_PARAMS", "REFERENCE_TYPES",
           "VEHICLE_PARAMS", "planar_uav_from_params", "planar_uav_gains_from",
           "planar_uav_initial_state", "planar_uav_plant_from_params", "planar_uav_reference_from",
           "vehicle_from"]


# -- shared by the controller and the sim -----------------------------------------------------
def _pairs(name: str, flat) -> np.ndarray:
    if len(flat) % 2:
        raise ValueError(f"{name} must list y, z pairs (an even count), got {len(flat)} values")
    return np.asarray(flat, dtype=float).reshape(-1, 2)


#: the vehicle (48)–(49): the controller's model, or the simulated vehicle
VEHICLE_PARAMS = vehicle_params(
    PlanarUAVParams(),
    Param("inertia", PlanarUAVParams().J, "roll inertia J [kg·m²]", minimum=1e-12),
    Param("torque_max", PlanarUAVParams().u2_max, "torque limit u2_max [N·m] (|u2| ≤ u2_max)",
          minimum=1e-12))

#: the analytic or minimum-snap reference (the sim's start_on_reference reads it too)
PLANAR_UAV_REFERENCE_PARAMS = reference_params(
    circle=circle, figure_eight=figure_eight, center="(y, z)",
    center_check=lambda v: _pairs("center", v), a_along="y", b_lobe="lobe height along z",
    waypoints=Param("reference.waypoints", [0.0, 1.0, 1.0, 2.0], "min_snap waypoints y0, z0, "
                    "y1, z1, ... [m]", kind="double_array",
                    check=lambda v: _pairs("waypoints", v)))


def vehicle_from(values: Mapping[str, Any]) -> PlanarUAVParams:
    """PlanarUAVParams from parameter values (``PlanarUAVParamError``, a ValueError, if
    unphysical)."""
    return PlanarUAVParams(m=values["mass"], J=values["inertia"], g=values["gravity"],
                           u1_max=values["thrust_max"], u2_max=values["torque_max"],
                           drag=values.get("drag") or (0.0, 0.0),
                           motor_time_constant=values.get("motor_time_constant", 0.0))


def _one_or_two(v) -> None:
    if len(v) not in (1, 2):
        raise ValueError(f"needs 1 or 2 values (body y, z), got {len(v)}")


def _effects(whose: str) -> tuple[Param, ...]:
    """``drag`` and ``motor_time_constant``: the plant's (sim) or the law's model of them."""
    return (
        Param("drag", [0.0, 0.0], f"{whose} linear rotor drag D = diag(drag) along body y, z "
              "[N·s/m]; zeros: none", kind="double_array", minimum=0.0,
              check=_one_or_two),
        Param("motor_time_constant", 0.0, f"{whose} first-order lag of thrust and torque [s]"
              + ("; the command leads it (QL)" if whose == "the law's" else "") + "; 0: none",
              minimum=0.0),
    )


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
        return periodic_reference(values, kind, center, circle=circle,
                                  figure_eight=figure_eight, period=period)
    return minimum_snap_reference(values, _pairs("reference.waypoints",
                                                 values["reference.waypoints"]))


# -- planar_uav_controller ------------------------------------------------------------------------
#: K0..K3 of (57), given directly or as closed-loop poles; changeable at run time
PLANAR_UAV_GAIN_PARAMS = gain_params(
    "K0..K3 of (57): k0, k1, k2, k3 for both axes, or 8 values (y row then z row) [1/s⁴, 1/s³, "
    "1/s², 1/s]",
    "instead of k: the 4 closed-loop poles' real parts [1/s], for both axes", DEFAULT_POLES)

PLANAR_UAV_CONTROLLER_PARAMS = controller_params(
    VEHICLE_PARAMS, PLANAR_UAV_GAIN_PARAMS, PLANAR_UAV_REFERENCE_PARAMS,
    (Param("thrust_min", 0.0, "singularity guard ξ1 ≥ thrust_min [N]; 0 means 0.05 m g",
           minimum=0.0), *_effects("the law's")))


def planar_uav_gains_from(values: Mapping[str, Any]):
    """ChainGains (2, 4) from ``k`` or ``poles``/``poles_imag``; GainError (a ValueError) says
    why not."""
    k = position_k(values, 2, "y row, z row")
    if k is not None:
        return planar_uav_gains(k=k)
    return planar_uav_gains(poles=complex_poles(values))


def planar_uav_from_params(values: Mapping[str, Any] | None = None) -> PlanarUAVController:
    """The controller of a ``planar_uav_controller`` params section (defaults for what is not
    given), its reference checked against the vehicle's limits over ``check_horizon`` (or one
    period / the min-snap duration, at most :data:`MAX_CHECK_HORIZON`): an infeasible one raises
    ``ValueError`` when ``refuse_infeasible``, else is kept (``reference_report`` says why)."""
    v = resolve(PLANAR_UAV_CONTROLLER_PARAMS, values)
    ref, horizon = planar_uav_reference_from(v)
    ctl = PlanarUAVController(vehicle_from(v), planar_uav_gains_from(v), ref,
                              thrust_min=v["thrust_min"] or None, hold=hold_from(v))
    return checked_at_start(ctl, ref, horizon, v)


# -- planar_uav_sim -------------------------------------------------------------------------------
PLANAR_UAV_SIM_PARAMS = sim_params(
    VEHICLE_PARAMS, PLANAR_UAV_REFERENCE_PARAMS, torque_limit="|u2| ≤ torque_max",
    torque_zero="u2 = 0", effects=_effects("the vehicle's"),
    initial_state=Param("initial_state", [0.0, 1.5, 0.0, 0.0, 0.0, 0.0], "x(0) = (y, z, roll, "
                        "ẏ, ż, roll_rate) [m, m, rad, m/s, m/s, rad/s]", kind="double_array"),
    initial_offset=Param("initial_offset", [0.0] * 6, "added to the flat start state",
                         kind="double_array"))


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
        fs = flat_state(ref.derivatives(t0), replace(vehicle_from(v), motor_time_constant=0.0))
        x0, u0 = fs.x + offset, fs.u
    else:
        x0 = np.asarray(v["initial_state"], dtype=float)
        if x0.shape != (6,):
            raise ValueError(f"parameter 'initial_state' needs 6 values {STATE_NAMES}, got "
                             f"{x0.size}")
        u0 = np.array([vehicle_from(v).hover_thrust, 0.0])
    if v["motor_time_constant"] > 0:      # the actual input starts at the flat (or hover) one
        x0 = np.concatenate([x0, u0])
    return x0
