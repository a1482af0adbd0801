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
                                      SAFE_MODES, InfeasibleReference, QuadrotorController,
                                      quadrotor_gains)
from fblin_ros.laws.quadrotor_flatness import flat_state
from fblin_ros.params.common import HOLD_PARAMS, hold_from
from fblin_ros.params.spec import Param, complex_poles, default_of, one_of, resolve
from fblin_ros.plants.quadrotor import STATE_NAMES, Quadrotor, QuadrotorParams
from fblin_ros.references.minsnap import MinimumSnap, unwrap_yaw
from fblin_ros.references.quadrotor_refs import YAW_MODES, circle, figure_eight, hover, period

REFERENCE_TYPES = ("hover", "circle", "figure_eight", "min_snap")
#: the horizon [s] of the start-up check of a periodic reference is at most this
MAX_CHECK_HORIZON = 120.0


def _n_of(name: str, n: int | tuple[int, ...]):
    sizes = (n,) if isinstance(n, int) else n

    def check(v):
        if len(v) not in sizes:
            raise ValueError(f"needs {' or '.join(map(str, sizes))} values, got {len(v)}")
    return check


# -- shared by the controller and the sim -----------------------------------------------------
def _vehicle_params() -> tuple[Param, ...]:
    d = QuadrotorParams()
    return (
        Param("mass", d.m, "vehicle mass m [kg]", minimum=1e-9),
        Param("inertia", [v for row in d.J for v in row], "inertia J [kg·m²]: 3 diagonal "
              "entries or 9 values row-major (symmetric positive definite)", kind="double_array",
              check=_n_of("inertia", (3, 9))),
        Param("gravity", d.g, "gravity g [m/s²]", minimum=0.0),
        Param("thrust_max", d.u1_max, "thrust limit u1_max [N] (0 ≤ u1 ≤ u1_max)", minimum=1e-9),
        Param("torque_max", list(d.torque_max), "body moment limits [N·m] (|τ_i| ≤ torque_max_i)",
              kind="double_array", minimum=1e-12, check=_n_of("torque_max", (1, 3))),
    )


#: the vehicle (Q48)–(Q50): the controller's model, or the simulated vehicle
VEHICLE_PARAMS = _vehicle_params()

#: the analytic or minimum-snap reference (the sim's start_on_reference reads it too)
QUADROTOR_REFERENCE_PARAMS = (
    Param("reference.type", "figure_eight", " | ".join(REFERENCE_TYPES), kind="string",
          check=one_of(*REFERENCE_TYPES)),
    Param("reference.center", list(default_of(figure_eight, "center")), "hover point / circle "
          "or figure-eight centre (x, y, z) [m]", kind="double_array",
          check=_n_of("center", 3)),
    Param("reference.radius", default_of(circle, "radius"), "circle radius [m]", minimum=1e-6),
    Param("reference.a", default_of(figure_eight, "a"), "figure-eight half-width along x [m]",
          minimum=1e-6),
    Param("reference.b", default_of(figure_eight, "b"), "figure-eight lobe width along y [m]",
          minimum=1e-6),
    Param("reference.omega", default_of(figure_eight, "omega"), "circle / figure-eight angular "
          "rate [rad/s]"),
    Param("reference.phase", default_of(figure_eight, "phase"), "circle / figure-eight phase at "
          "t = 0 [rad]"),
    Param("reference.yaw", 0.0, "heading ψ [rad] (hover; fixed or initial for circle / "
          "figure-eight)"),
    Param("reference.yaw_mode", "fixed", "circle / figure-eight heading: " + " | ".join(YAW_MODES),
          kind="string", check=one_of(*YAW_MODES)),
    Param("reference.yaw_rate", 0.0, "heading rate for yaw_mode: rate [rad/s]"),
    Param("reference.waypoints", [0.0, 0.0, 1.0, 0.0, 1.0, 1.0, 1.5, 1.57], "min_snap poses "
          "x0, y0, z0, yaw0, x1, ... [m, rad]", kind="double_array",
          check=lambda v: _poses("reference.waypoints", v)),
    Param("reference.times", None, "min_snap knot times [s], one per waypoint (default: "
          "from average_speed)", kind="double_array"),
    Param("reference.average_speed", 1.0, "min_snap speed along the waypoints [m/s]",
          minimum=1e-6),
)


def _poses(name: str, flat) -> np.ndarray:
    if len(flat) % 4 or not flat:
        raise ValueError(f"{name} must list x, y, z, yaw quadruples (a multiple of 4), got "
                         f"{len(flat)} values")
    arr = np.asarray(flat, dtype=float).reshape(-1, 4)
    arr[:, 3] = unwrap_yaw(arr[:, 3])
    return arr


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
        if values["reference.omega"] == 0:
            raise ValueError(f"parameter 'reference.omega' must be nonzero for a {kind}; use "
                             "reference.type: hover to hold a point")
        common = dict(center=center, omega=values["reference.omega"],
                      phase=values["reference.phase"], yaw=yaw,
                      yaw_mode=values["reference.yaw_mode"], yaw_rate=values["reference.yaw_rate"])
        ref = (circle(radius=values["reference.radius"], **common) if kind == "circle" else
               figure_eight(a=values["reference.a"], b=values["reference.b"], **common))
        return ref, period(ref)
    w = _poses("reference.waypoints", values["reference.waypoints"])
    times = values.get("reference.times")
    ref = (MinimumSnap(w, times) if times else
           MinimumSnap(w, average_speed=values["reference.average_speed"], speed_dims=3))
    return ref, ref.t_end


# -- quadrotor_controller ---------------------------------------------------------------------
#: the gains of (Q57), given directly or as closed-loop poles; changeable at run time
QUADROTOR_GAIN_PARAMS = (
    Param("k", None, "position K0..K3 of (Q57): k0, k1, k2, k3 for all axes, or 12 values (x, y, "
          "z rows) [1/s⁴, 1/s³, 1/s², 1/s]", kind="double_array", dynamic=True),
    Param("poles", list(DEFAULT_POLES), "instead of k: the 4 closed-loop poles' real parts "
          "[1/s] of each position axis", kind="double_array", dynamic=True),
    Param("poles_imag", None, "imaginary parts of the poles [1/s] (conjugate pairs)",
          kind="double_array", dynamic=True),
    Param("k_yaw", None, "heading gains k_ψ0, k_ψ1 [1/s², 1/s]", kind="double_array",
          dynamic=True),
    Param("yaw_poles", list(DEFAULT_YAW_POLES), "instead of k_yaw: the heading's 2 closed-loop "
          "poles [1/s] (real)", kind="double_array", dynamic=True),
)

QUADROTOR_CONTROLLER_PARAMS = (
    *VEHICLE_PARAMS, *QUADROTOR_GAIN_PARAMS, *QUADROTOR_REFERENCE_PARAMS,
    Param("thrust_min", 0.0, "thrust guard ξ1 ≥ thrust_min [N]; 0 means 0.05 m g", minimum=0.0),
    Param("tilt_max", DEFAULT_TILT_MAX, "tilt guard and the reference check's limit [rad], "
          "below π/2", minimum=1e-6, maximum=0.5 * math.pi - 1e-6),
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


def quadrotor_gains_from(values: Mapping[str, Any]):
    """QuadrotorGains from ``k`` / ``poles`` (+ ``poles_imag``) and ``k_yaw`` / ``yaw_poles``;
    GainError (a ValueError) says why not."""
    k, k_yaw = values.get("k"), values.get("k_yaw")
    yaw = dict(k_yaw=k_yaw) if k_yaw else dict(yaw_poles=values.get("yaw_poles") or None)
    if k:
        if len(k) not in (4, 12):
            raise ValueError(f"parameter 'k' needs 4 values (k0..k3) or 12 (x, y, z rows), got "
                             f"{len(k)}")
        return quadrotor_gains(k=np.reshape(k, (-1, 4)) if len(k) == 12 else k, **yaw)
    return quadrotor_gains(poles=complex_poles(values), **yaw)


def quadrotor_from_params(values: Mapping[str, Any] | None = None) -> QuadrotorController:
    """The controller of a ``quadrotor_controller`` params section (defaults for what is not
    given), its reference checked against the vehicle's limits over ``check_horizon`` (or one
    period / the min-snap duration, at most :data:`MAX_CHECK_HORIZON`): an infeasible one raises
    ``ValueError`` with the time and reason when ``refuse_infeasible``, else is kept
    (``reference_report`` says why)."""
    v = resolve(QUADROTOR_CONTROLLER_PARAMS, values)
    vehicle, gains = vehicle_from(v), quadrotor_gains_from(v)
    ref, horizon = quadrotor_reference_from(v)
    ctl = QuadrotorController(vehicle, gains, ref, thrust_min=v["thrust_min"] or None,
                              tilt_max=v["tilt_max"], hold=hold_from(v))
    horizon = v["check_horizon"] or min(horizon, MAX_CHECK_HORIZON)
    t_begin = getattr(ref, "t_start", 0.0)
    try:
        ctl.set_reference(ref, check=(t_begin, t_begin + horizon),
                          refuse_infeasible=v["refuse_infeasible"])
    except InfeasibleReference as exc:
        raise ValueError(f"reference refused (refuse_infeasible: true): "
                         f"{exc.report.reason}") from None
    return ctl


# -- quadrotor_sim ------------------------------------------------------------------------------
QUADROTOR_SIM_PARAMS = (
    *VEHICLE_PARAMS, *QUADROTOR_REFERENCE_PARAMS,
    Param("motor_time_constant", 0.0, "first-order lag of thrust and moments [s]; 0: none",
          minimum=0.0),
    Param("drag", [0.0, 0.0, 0.0], "linear rotor drag D = diag(drag) in base_link [N·s/m]",
          kind="double_array", minimum=0.0, check=_n_of("drag", (1, 3))),
    Param("limits", True, "apply 0 ≤ u1 ≤ thrust_max, |τ_i| ≤ torque_max_i", kind="bool"),
    Param("initial_state", [0.0, 0.0, 1.0, *[0.0] * 6, 1.0, *[0.0] * 3], "x(0) = (p, v, q, "
          "ω) [m, m/s, quaternion x y z w, rad/s]", kind="double_array",
          check=_n_of("initial_state", 13)),
    Param("start_on_reference", False, "start on the reference's flat state at t = 0 "
          "(plus initial_offset)", kind="bool"),
    Param("initial_offset", [0.0, 0.0, 0.0, 0.0], "added to the flat start: position (x, y, z) "
          "[m] and a heading turn about world z [rad]", kind="double_array",
          check=_n_of("initial_offset", 4)),
    Param("initial_command", "hover", "command held until the first cmd_wrench arrives: "
          "hover (u1 = m g, τ = 0) | zero (rotors off)", kind="string",
          check=one_of("hover", "zero")),
    Param("safe_action", "hover", "realtime, after command_timeout without a command: hover "
          "(u1 = m g, τ = 0) | zero (rotors off)", kind="string",
          check=one_of("hover", "zero")),
    Param("odom_frame", "odom", "frame of the pose", kind="string"),
    Param("base_frame", "base_link", "frame of the twist and of cmd_wrench", kind="string"),
)


def quadrotor_plant_from_params(values: Mapping[str, Any] | None = None) -> Quadrotor:
    """The simulated vehicle (Q48)–(Q50) of a ``quadrotor_sim`` section (``limits``: clip the
    input to the actuator limits; ``motor_time_constant``, ``drag``: the optional effects)."""
    v = resolve(QUADROTOR_SIM_PARAMS, values)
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
    vehicle = vehicle_from(v)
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
    if v["motor_time_constant"] > 0:
        x0 = np.concatenate([x0, u0])
    return x0
