"""What the thrust-vectored vehicles' parameter sets share: ``planar_uav_*`` and ``quadrotor_*``.

The vehicle section (mass, inertia, gravity, thrust and torque limits), the reference section
(hover / circle / figure-eight / minimum snap), the position gains (``k`` or poles), the
controller's start-up check and safe command, and the sim's start, limits and frames: the same
names, kinds and checks for both; each vehicle module fills in its axes (the planar UAV's
``(y, z)``, the quadrotor's ``(x, y, z)`` and heading) and builds its own law and plant.
"""
from __future__ import annotations

from collections.abc import Callable, Mapping, Sequence
from typing import Any

import numpy as np

from fblin_ros.laws.thrust_extension import SAFE_MODES
from fblin_ros.laws.thrust_vectored import InfeasibleReference
from fblin_ros.params.common import HOLD_PARAMS
from fblin_ros.params.spec import Param, default_of, one_of
from fblin_ros.references.minsnap import MinimumSnap

REFERENCE_TYPES = ("hover", "circle", "figure_eight", "min_snap")
#: the horizon [s] of the start-up check of a periodic reference is at most this
MAX_CHECK_HORIZON = 120.0


def vehicle_params(defaults, inertia: Param, torque_max: Param) -> tuple[Param, ...]:
    """``mass``, ``inertia``, ``gravity``, ``thrust_max``, ``torque_max`` with the defaults of
    the vehicle's parameter dataclass ``defaults`` (its ``m``, ``g``, ``u1_max``)."""
    return (
        Param("mass", defaults.m, "vehicle mass m [kg]", minimum=1e-9),
        inertia,
        Param("gravity", defaults.g, "gravity g [m/s²]", minimum=0.0),
        Param("thrust_max", defaults.u1_max, "thrust limit u1_max [N] (0 ≤ u1 ≤ u1_max)",
              minimum=1e-9),
        torque_max,
    )


def reference_params(*, circle, figure_eight, center: str, center_check: Callable,
                     a_along: str, b_lobe: str, waypoints: Param,
                     heading: Sequence[Param] = ()) -> tuple[Param, ...]:
    """The ``reference.*`` section: ``type``, ``center`` (``center`` names its axes), ``radius``,
    ``a`` (half-width along ``a_along``), ``b`` (``b_lobe``: the lobe's extent), ``omega``,
    ``phase``, the ``heading`` parameters, then ``waypoints``, ``times`` and ``average_speed``
    of a minimum snap; defaults from the vehicle's ``circle`` and ``figure_eight`` factories."""
    return (
        Param("reference.type", "figure_eight", " | ".join(REFERENCE_TYPES), kind="string",
              check=one_of(*REFERENCE_TYPES)),
        Param("reference.center", list(default_of(figure_eight, "center")), "hover point / "
              f"circle or figure-eight centre {center} [m]", kind="double_array",
              check=center_check),
        Param("reference.radius", default_of(circle, "radius"), "circle radius [m]",
              minimum=1e-6),
        Param("reference.a", default_of(figure_eight, "a"), "figure-eight half-width along "
              f"{a_along} [m]", minimum=1e-6),
        Param("reference.b", default_of(figure_eight, "b"), f"figure-eight {b_lobe} [m]",
              minimum=1e-6),
        Param("reference.omega", default_of(figure_eight, "omega"), "circle / figure-eight "
              "angular rate [rad/s]"),
        Param("reference.phase", default_of(figure_eight, "phase"), "circle / figure-eight "
              "phase at t = 0 [rad]"),
        *heading,
        waypoints,
        Param("reference.times", None, "min_snap knot times [s], one per waypoint (default: "
              "from average_speed)", kind="double_array"),
        Param("reference.average_speed", 1.0, "min_snap speed along the waypoints [m/s]",
              minimum=1e-6),
    )


def periodic_reference(values: Mapping[str, Any], kind: str, center, *, circle, figure_eight,
                       period: Callable, **heading):
    """The ``circle`` or ``figure_eight`` of the ``reference.*`` values and its period [s]
    (``heading``: the quadrotor's yaw arguments); ``ValueError`` for ``omega = 0``."""
    if values["reference.omega"] == 0:
        raise ValueError(f"parameter 'reference.omega' must be nonzero for a {kind}; use "
                         "reference.type: hover to hold a point")
    common = dict(center=center, omega=values["reference.omega"],
                  phase=values["reference.phase"], **heading)
    ref = (circle(radius=values["reference.radius"], **common) if kind == "circle" else
           figure_eight(a=values["reference.a"], b=values["reference.b"], **common))
    return ref, period(ref)


def minimum_snap_reference(values: Mapping[str, Any], waypoints: np.ndarray, **options):
    """The minimum snap through ``waypoints`` at ``reference.times`` or, without them, at
    ``reference.average_speed``, and its duration [s] (the horizon to check it over)."""
    times = values.get("reference.times")
    ref = (MinimumSnap(waypoints, times) if times else
           MinimumSnap(waypoints, average_speed=values["reference.average_speed"], **options))
    return ref, ref.t_end


def gain_params(k: str, poles: str, default_poles: Sequence[float]) -> tuple[Param, ...]:
    """``k`` (described by ``k``), ``poles`` (by ``poles``, default ``default_poles``) and
    ``poles_imag``: the position chains' gains, changeable at run time."""
    return (
        Param("k", None, k, kind="double_array", dynamic=True),
        Param("poles", list(default_poles), poles, kind="double_array", dynamic=True),
        Param("poles_imag", None, "imaginary parts of the poles [1/s] (conjugate pairs)",
              kind="double_array", dynamic=True),
    )


def position_k(values: Mapping[str, Any], n_axes: int, rows: str):
    """The ``k`` parameter as ``(k0..k3)`` for every axis or one row per axis (``rows`` names
    them), None when not given; ``ValueError`` for another count."""
    k = values.get("k")
    if not k:
        return None
    if len(k) not in (4, 4 * n_axes):
        raise ValueError(f"parameter 'k' needs 4 values (k0..k3) or {4 * n_axes} ({rows}), got "
                         f"{len(k)}")
    return np.reshape(k, (-1, 4)) if len(k) == 4 * n_axes else k


def controller_params(vehicle: Sequence[Param], gains: Sequence[Param],
                      reference: Sequence[Param], guards: Sequence[Param]) -> tuple[Param, ...]:
    """A controller's section: the vehicle, gains, reference, its ``guards``, then the start-up
    check (``refuse_infeasible``, ``check_horizon``), ``path_average_speed``, ``safe_mode``,
    ``base_frame`` and the hold."""
    return (
        *vehicle, *gains, *reference, *guards,
        Param("refuse_infeasible", True, "refuse a reference that needs negative thrust or "
              "exceeds the limits (else fly it saturated, reported)", kind="bool"),
        Param("check_horizon", 0.0, "seconds of reference checked at start; 0: one period / "
              f"the min-snap duration (at most {MAX_CHECK_HORIZON:g} s)", minimum=0.0),
        Param("path_average_speed", 1.0, "speed for an unstamped Path [m/s]", minimum=1e-6),
        Param("entry", "auto", "how the first state enters the reference: auto (through a "
              "blend the vehicle can fly where the designed transient from there would "
              "saturate) | blend (wherever it is off the reference) | direct (the designed transient "
              "from the state)", kind="string", check=one_of("auto", "blend", "direct")),
        Param("safe_mode", SAFE_MODES[0], "command on a bad or stale state: hover (m g, 0) | "
              "zero", kind="string", check=one_of(*SAFE_MODES)),
        Param("base_frame", "base_link", "frame of cmd_wrench", kind="string"),
        *HOLD_PARAMS,
    )


def checked_at_start(controller, reference, horizon: float, values: Mapping[str, Any]):
    """``controller`` with ``reference`` checked over ``check_horizon`` (or ``horizon``, at most
    :data:`MAX_CHECK_HORIZON`) from its start: an infeasible one raises ``ValueError`` with the
    time and reason when ``refuse_infeasible``, else is kept (``reference_report`` says why)."""
    horizon = values["check_horizon"] or min(horizon, MAX_CHECK_HORIZON)
    t_begin = getattr(reference, "t_start", 0.0)
    try:
        controller.set_reference(reference, check=(t_begin, t_begin + horizon),
                                 refuse_infeasible=values["refuse_infeasible"])
    except InfeasibleReference as exc:
        raise ValueError(f"reference refused (refuse_infeasible: true): "
                         f"{exc.report.reason}") from None
    return controller


def sim_params(vehicle: Sequence[Param], reference: Sequence[Param], *, torque_limit: str,
               torque_zero: str, initial_state: Param, initial_offset: Param,
               effects: Sequence[Param] = ()) -> tuple[Param, ...]:
    """A sim's section: the vehicle, reference, optional ``effects``, then ``limits``
    (``torque_limit`` says the torques'), the start (``initial_state``, ``start_on_reference``,
    ``initial_offset``), ``initial_command`` and ``safe_action`` (``torque_zero``: the torques
    of hover) and the frames."""
    def hover_or_zero(name: str, when: str) -> Param:
        return Param(name, "hover", f"{when}: hover (u1 = m g, {torque_zero}) | zero (rotors "
                     "off)", kind="string", check=one_of("hover", "zero"))

    return (
        *vehicle, *reference, *effects,
        Param("limits", True, f"apply 0 ≤ u1 ≤ thrust_max, {torque_limit}", kind="bool"),
        initial_state,
        Param("start_on_reference", False, "start on the reference's flat state at t = 0 "
              "(plus initial_offset)", kind="bool"),
        initial_offset,
        hover_or_zero("initial_command", "command held until the first cmd_wrench arrives"),
        hover_or_zero("safe_action", "realtime, after command_timeout without a command"),
        Param("odom_frame", "odom", "frame of the pose", kind="string"),
        Param("base_frame", "base_link", "frame of the twist and of cmd_wrench", kind="string"),
    )
