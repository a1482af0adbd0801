"""The quadrotor loop's parameters and builders: ``quadrotor_controller`` (Q51)–(Q57) and
``quadrotor_sim`` (Q48)–(Q50).

``quadrotor_from_params(values)`` is the controller the ``quadrotor_controller`` node runs — with
the start-up check of its reference against the vehicle's limits (negative or excess thrust, tilt,
moments), so a reference the vehicle cannot fly is refused here (``refuse_infeasible``), offline
as on the robot — and ``quadrotor_plant_from_params`` / ``quadrotor_initial_state`` what
``quadrotor_sim`` integrates; each from a params-file section (nested or dotted names, missing →
the spec's default) without ROS. The vehicle's defaults are :class:`QuadrotorParams`'s, the poles
:data:`fblin_ros.laws.quadrotor.DEFAULT_POLES` / ``DEFAULT_YAW_POLES``, the reference sizes the
factories' of :mod:`fblin_ros.references.quadrotor_refs`.
"""
from __future__ import annotations

import math
from collections.abc import Mapping
from typing import Any

import numpy as np
from scipy.spatial.transform import Rotation

from fblin_ros.laws.quadrotor import (DEFAULT_POLES, DEFAULT_TILT_MAX, DEFAULT_YAW_POLES,
                                      QuadrotorController, observer_gains, quadrotor_gains)
from fblin_ros.laws.quadrotor_flatness import flat_state
from fblin_ros.params.common import hold_from
from fblin_ros.params.spec import Param, complex_poles, one_of, resolve
from fblin_ros.params.thrust_vectored import (MAX_CHECK_HORIZON, REFERENCE_TYPES,
                                              checked_at_start, controller_params, gain_params,
                                              minimum_snap_reference, periodic_reference,
                                              position_k, reference_params, sim_params,
                                              vehicle_params)
from fblin_ros.plants.quadrotor import STATE_NAMES, Quadrotor, QuadrotorParams
from fblin_ros.references.minsnap import unwrap_yaw
from fblin_ros.references.quadrotor_refs import YAW_MODES, circle, figure_eight, hover, period

__all__ = ["MAX_CHECK_HORIZON", "QUADROTOR_CONTROLLER_PARAMS", "QUADROTOR_GAIN_PARAMS",
           "QUADROTOR_REFERENCE_PARAMS", "QUADROTOR_SIM_PARAMS", "REFERENCE_TYPES",
           "VEHICLE_PARAMS", "offset_state", "quadrotor_from_params", "quadrotor_gains_from",
           "quadrotor_initial_state", "quadrotor_plant_from_params", "quadrotor_reference_from",
           "vehicle_from"]


def _n_of(name: str, n: int | tuple[int, ...]):
    sizes = (n,) if isinstance(n, int) else n

    def check(v):
        if len(v) not in sizes:
            raise ValueError(f"needs {' or '.join(map(str, sizes))} values, got {len(v)}")
    return check


def _poses(name: str, flat) -> np.ndarray:
    if len(flat) % 4 or not flat:
        raise ValueError(f"{name} must list x, y, z, yaw quadruples (a multiple of 4), got "
                         f"{len(flat)} values")
    arr = np.asarray(flat, dtype=float).reshape(-1, 4)
    arr[:, 3] = unwrap_yaw(arr[:, 3])
    return arr


# -- shared by the controller and the sim -----------------------------------------------------
#: the vehicle (Q48)–(Q50): the controller's model, or the simulated vehicle
VEHICLE_PARAMS = vehicle_params(
    QuadrotorParams(),
    Param("inertia", [v for row in QuadrotorParams().J for v in row], "inertia J [kg·m²]: 3 "
          "diagonal entries or 9 values row-major (symmetric positive definite)",
          kind="double_array", check=_n_of("inertia", (3, 9))),
    Param("torque_max", list(QuadrotorParams().torque_max), "body moment limits [N·m] "
          "(|τ_i| ≤ torque_max_i)", kind="double_array", minimum=1e-12,
          check=_n_of("torque_max", (1, 3))))

#: the analytic or minimum-snap reference (the sim's start_on_reference reads it too)
QUADROTOR_REFERENCE_PARAMS = reference_params(
    circle=circle, figure_eight=figure_eight, center="(x, y, z)",
    center_check=_n_of("center", 3), a_along="x", b_lobe="lobe width along y",
    heading=(
        Param("reference.yaw", 0.0, "heading ψ [rad] (hover; fixed or initial for circle / "
              "figure-eight)"),
        Param("reference.yaw_mode", "fixed", "circle / figure-eight heading: "
              + " | ".join(YAW_MODES), kind="string", check=one_of(*YAW_MODES)),
        Param("reference.yaw_rate", 0.0, "heading rate for yaw_mode: rate [rad/s]"),
    ),
    waypoints=Param("reference.waypoints", [0.0, 0.0, 1.0, 0.0, 1.0, 1.0, 1.5, 1.57],
                    "min_snap poses x0, y0, z0, yaw0, x1, ... [m, rad]", kind="double_array",
                    check=lambda v: _poses("reference.waypoints", v)))


def vehicle_from(values: Mapping[str, Any], **extra) -> QuadrotorParams:
    """QuadrotorParams from parameter values (``QuadrotorParamError``, a ValueError, if
    unphysical)."""
    return QuadrotorParams(m=values["mass"], J=values["inertia"], g=values["gravity"],
                           u1_max=values["thrust_max"], torque_max=values["torque_max"], **extra)


def quadrotor_reference_from(values: Mapping[str, Any]):
    """The reference of the ``reference.*`` parameters and the horizon [s] to check it over
    (one period; the min-snap duration). Raises ``ValueError`` naming what is wrong."""
    kind = values["reference.type"]
    center = tuple(values["reference.center"])
    yaw = values["reference.yaw"]
    if kind == "hover":
        return hover(center, yaw), 1.0
    if kind in ("circle", "figure_eight"):
        return periodic_reference(values, kind, center, circle=circle,
                                  figure_eight=figure_eight, period=period, yaw=yaw,
                                  yaw_mode=values["reference.yaw_mode"],
                                  yaw_rate=values["reference.yaw_rate"])
    return minimum_snap_reference(values, _poses("reference.waypoints",
                                                 values["reference.waypoints"]), speed_dims=3)


# -- quadrotor_controller ---------------------------------------------------------------------
#: the gains of (Q57), given directly or as closed-loop poles; changeable at run time
QUADROTOR_GAIN_PARAMS = (
    *gain_params("position K0..K3 of (Q57): k0, k1, k2, k3 for all axes, or 12 values (x, y, "
                 "z rows) [1/s⁴, 1/s³, 1/s², 1/s]",
                 "instead of k: the 4 closed-loop poles' real parts [1/s] of each position axis",
                 DEFAULT_POLES),
    Param("k_yaw", None, "heading gains k_ψ0, k_ψ1 [1/s², 1/s]", kind="double_array",
          dynamic=True),
    Param("yaw_poles", list(DEFAULT_YAW_POLES), "instead of k_yaw: the heading's 2 closed-loop "
          "poles [1/s] (real)", kind="double_array", dynamic=True),
)

QUADROTOR_CONTROLLER_PARAMS = controller_params(
    VEHICLE_PARAMS, QUADROTOR_GAIN_PARAMS, QUADROTOR_REFERENCE_PARAMS, (
        Param("thrust_min", 0.0, "thrust guard ξ1 ≥ thrust_min [N]; 0 means 0.05 m g",
              minimum=0.0),
        Param("tilt_max", DEFAULT_TILT_MAX, "tilt guard and the reference check's limit [rad], "
              "below π/2", minimum=1e-6, maximum=0.5 * math.pi - 1e-6),
        Param("drag", [0.0, 0.0, 0.0], "the law's rotor drag D = diag(drag) in base_link "
              "[N·s/m] (Q51d)-(Q53d); zeros: none", kind="double_array", minimum=0.0,
              check=_n_of("drag", (1, 3))),
        Param("motor_time_constant", 0.0, "the law's first-order motor lag [s]: the command "
              "leads it (QL); 0: none", minimum=0.0),
        Param("observer_poles", None, "the disturbance observer's 2 (constant) or 3 (ramp) "
              "poles [1/s] (QD); empty: no observer", kind="double_array",
              check=_n_of("observer_poles", (0, 2, 3))),
    ))


def quadrotor_gains_from(values: Mapping[str, Any]):
    """QuadrotorGains from ``k`` / ``poles`` (+ ``poles_imag``) and ``k_yaw`` / ``yaw_poles``;
    GainError (a ValueError) says why not."""
    k, k_yaw = position_k(values, 3, "x, y, z rows"), values.get("k_yaw")
    yaw = dict(k_yaw=k_yaw) if k_yaw else dict(yaw_poles=values.get("yaw_poles") or None)
    if k is not None:
        return quadrotor_gains(k=k, **yaw)
    return quadrotor_gains(poles=complex_poles(values), **yaw)


def quadrotor_from_params(values: Mapping[str, Any] | None = None) -> QuadrotorController:
    """The controller of a ``quadrotor_controller`` params section (defaults for what is not
    given), its reference checked against the vehicle's limits over ``check_horizon`` (or one
    period / the min-snap duration, at most :data:`MAX_CHECK_HORIZON`): an infeasible one raises
    ``ValueError`` with the time and reason when ``refuse_infeasible``, else is kept
    (``reference_report`` says why)."""
    v = resolve(QUADROTOR_CONTROLLER_PARAMS, values)
    ref, horizon = quadrotor_reference_from(v)
    observer = observer_gains(v["observer_poles"]) if v.get("observer_poles") else None
    ctl = QuadrotorController(vehicle_from(v, drag=v["drag"],
                                           motor_time_constant=v["motor_time_constant"]),
                              quadrotor_gains_from(v), ref,
                              thrust_min=v["thrust_min"] or None, tilt_max=v["tilt_max"],
                              hold=hold_from(v), observer=observer)
    return checked_at_start(ctl, ref, horizon, v)


# -- quadrotor_sim ------------------------------------------------------------------------------
QUADROTOR_SIM_PARAMS = sim_params(
    VEHICLE_PARAMS, QUADROTOR_REFERENCE_PARAMS, torque_limit="|τ_i| ≤ torque_max_i",
    torque_zero="τ = 0",
    effects=(
        Param("motor_time_constant", 0.0, "first-order lag of thrust and moments [s]; 0: none",
              minimum=0.0),
        Param("drag", [0.0, 0.0, 0.0], "linear rotor drag D = diag(drag) in base_link [N·s/m]",
              kind="double_array", minimum=0.0, check=_n_of("drag", (1, 3))),
        Param("dynamics", "rigid_body", "the vehicle's dynamics: rigid_body (Q48)-(Q50) | "
              "rotorpy (rotorpy's Multirotor with its own drag, inflow and motor lag; the "
              "vehicle parameters above are then rotorpy's)", kind="string",
              check=one_of("rigid_body", "rotorpy")),
        Param("rotorpy_vehicle", "crazyflie", "dynamics: rotorpy — its parameter file: "
              "crazyflie | hummingbird", kind="string", check=one_of("crazyflie", "hummingbird")),
        Param("rotorpy_aero", True, "dynamics: rotorpy — its rotor drag and induced inflow",
              kind="bool"),
    ),
    initial_state=Param("initial_state", [0.0, 0.0, 1.0, *[0.0] * 6, 1.0, *[0.0] * 3], "x(0) = "
                        "(p, v, q, ω) [m, m/s, quaternion x y z w, rad/s]", kind="double_array",
                        check=_n_of("initial_state", 13)),
    initial_offset=Param("initial_offset", [0.0, 0.0, 0.0, 0.0], "added to the flat start: "
                         "position (x, y, z) [m] and a heading turn about world z [rad]",
                         kind="double_array", check=_n_of("initial_offset", 4)))


def quadrotor_plant_from_params(values: Mapping[str, Any] | None = None) -> Quadrotor:
    """The simulated vehicle (Q48)–(Q50) of a ``quadrotor_sim`` section (``limits``: clip the
    input to the actuator limits; ``motor_time_constant``, ``drag``: the optional effects), or
    with ``dynamics: rotorpy`` rotorpy's Multirotor
    (:class:`~fblin_ros.plants.rotorpy_quadrotor.RotorpyQuadrotor`)."""
    v = resolve(QUADROTOR_SIM_PARAMS, values)
    if v["dynamics"] == "rotorpy":
        from fblin_ros.plants.rotorpy_quadrotor import RotorpyQuadrotor

        return RotorpyQuadrotor(v["rotorpy_vehicle"], aero=v["rotorpy_aero"])
    return Quadrotor(vehicle_from(v, motor_time_constant=v["motor_time_constant"],
                                  drag=v["drag"]), limits=v["limits"])


def offset_state(x: np.ndarray, offset) -> np.ndarray:
    """``x`` moved by ``offset = (dx, dy, dz, dψ)``: position plus ``(dx, dy, dz)`` [m], attitude
    turned by ``dψ`` [rad] about world ``z`` (velocity and body rates unchanged)."""
    out = np.array(x, dtype=float)
    out[0:3] += offset[:3]
    turned = Rotation.from_euler("z", offset[3]) * Rotation.from_quat(out[6:10])
    q = turned.as_quat()
    out[6:10] = -q if q[3] < 0 else q
    return out


def quadrotor_initial_state(values: Mapping[str, Any] | None = None) -> np.ndarray:
    """``x(0)`` of a ``quadrotor_sim`` section: ``initial_state``, or with
    ``start_on_reference`` the reference's flat state at its start moved by ``initial_offset``
    (:func:`offset_state`); with a motor lag the actual input starts at the flat (or hover)
    input."""
    v = resolve(QUADROTOR_SIM_PARAMS, values)
    rotorpy = None
    if v["dynamics"] == "rotorpy":
        from fblin_ros.plants.rotorpy_quadrotor import RotorpyQuadrotor

        rotorpy = RotorpyQuadrotor(v["rotorpy_vehicle"], aero=v["rotorpy_aero"])
        vehicle = rotorpy.params
    else:
        vehicle = vehicle_from(v, drag=v["drag"])
    u0 = np.array([vehicle.hover_thrust, 0.0, 0.0, 0.0])
    if v["start_on_reference"]:
        ref, _ = quadrotor_reference_from(v)
        fs = flat_state(ref.derivatives(getattr(ref, "t_start", 0.0)), vehicle)
        x0, u0 = offset_state(fs.x, v["initial_offset"]), fs.u
    else:
        x0 = np.asarray(v["initial_state"], dtype=float)
        if not np.linalg.norm(x0[6:10]) > 0:
            raise ValueError(f"parameter 'initial_state': the quaternion {STATE_NAMES[6:10]} "
                             "must be non-zero")
    if rotorpy is not None:
        return rotorpy.extend(x0, float(u0[0]))       # the rotors at the start's thrust
    if v["motor_time_constant"] > 0:
        x0 = np.concatenate([x0, u0])
    return x0
