"""The manipulator loop's parameters and builders: ``computed_torque`` (lecture (6)–(10)).

``computed_torque_from_params(values)`` is what the ``computed_torque`` node runs, built from a
params-file section (``ros__parameters``, nested or dotted names) without ROS.
"""
from __future__ import annotations

from collections.abc import Mapping, Sequence
from typing import Any

from fblin_ros.laws.computed_torque import LAWS, SAFE_MODES, ComputedTorqueController, joint_gains
from fblin_ros.laws.gains import ChainGains
from fblin_ros.params.spec import Param, one_of, resolve
from fblin_ros.paths import resolve_path
from fblin_ros.plants.manipulator import ManipulatorModel, ModelError
from fblin_ros.references.joint import REFERENCE_TYPES, joint_reference

# -- shared by the manipulator nodes ------------------------------------------------------------
URDF = Param("urdf", "", "the robot model (URDF path; relative paths are looked up in the "
             "working directory, then the package's config/)", kind="string")
GRAVITY = Param("gravity", 9.81, "gravity of the model [m/s²]", minimum=0.0)

#: per-joint (k_p, k_d), given directly or as (ω_n, ζ); changeable at run time (Hurwitz-checked)
JOINT_GAIN_PARAMS = (
    Param("kp", None, "position gains k_p [1/s²], one per joint or one for all",
          kind="double_array", dynamic=True),
    Param("kd", None, "velocity gains k_d [1/s], one per joint or one for all",
          kind="double_array", dynamic=True),
    Param("natural_frequency", None, "instead of kp, kd: ω_n [rad/s] per joint or one",
          kind="double_array", dynamic=True),
    Param("damping", None, "with natural_frequency: ζ per joint or one", kind="double_array",
          dynamic=True),
)

#: an analytic joint reference (a JointTrajectory message may replace it at run time)
JOINT_REFERENCE_PARAMS = (
    Param("reference.type", "sinusoid", " | ".join(REFERENCE_TYPES), kind="string",
          check=one_of(*REFERENCE_TYPES)),
    Param("reference.offset", [0.0], "q_d offset / setpoint / quintic start [rad]",
          kind="double_array"),
    Param("reference.amplitude", [0.0], "sinusoid amplitude [rad]", kind="double_array"),
    Param("reference.frequency", [0.0], "sinusoid frequency [Hz]", kind="double_array",
          minimum=0.0),
    Param("reference.phase", [0.0], "sinusoid phase [rad]", kind="double_array"),
    Param("reference.goal", None, "quintic goal [rad]", kind="double_array"),
    Param("reference.duration", 2.0, "quintic duration [s]", minimum=1e-3),
)


def load_model(values: Mapping[str, Any], *, what: str = "controller") -> ManipulatorModel:
    """The pinocchio model of ``values["urdf"]`` with ``values["gravity"]``."""
    if not values.get("urdf"):
        raise ValueError(f"parameter 'urdf' is required: the path of the {what}'s robot URDF")
    return ManipulatorModel.from_urdf(resolve_path(values["urdf"], what="URDF"),
                                      gravity=values["gravity"])


def joint_gains_from(values: Mapping[str, Any], names: Sequence[str]) -> ChainGains:
    """ChainGains for ``names`` from kp/kd or natural_frequency/damping (``GainError``, a
    ValueError, when not Hurwitz or malformed)."""
    return joint_gains(n=len(names), kp=values.get("kp"), kd=values.get("kd"),
                       natural_frequency=values.get("natural_frequency"),
                       damping=values.get("damping"), names=tuple(names))


def joint_reference_from(values: Mapping[str, Any], n: int):
    """The joint reference the ``reference.*`` parameters describe, for ``n`` joints."""
    return joint_reference(values["reference.type"], n, offset=values["reference.offset"],
                           amplitude=values["reference.amplitude"],
                           frequency=values["reference.frequency"],
                           phase=values["reference.phase"], goal=values["reference.goal"],
                           duration=values["reference.duration"])


# -- computed_torque ------------------------------------------------------------------------------
COMPUTED_TORQUE_PARAMS = (
    URDF,
    Param("joints", None, "controlled joints, in command order (default: all URDF joints)",
          kind="string_array"),
    Param("law", "computed_torque", " | ".join(LAWS) + " (pd_gravity: the baseline)",
          kind="string", check=one_of(*LAWS)),
    Param("effort_limits", None, "|u| limits [N·m] (default: the URDF's)", kind="double_array",
          minimum=0.0),
    Param("safe_mode", "gravity", "command on a bad or stale state: gravity (N(q) at the last "
          "valid q) | zero", kind="string", check=one_of(*SAFE_MODES)),
    GRAVITY,
    *JOINT_GAIN_PARAMS,
    *JOINT_REFERENCE_PARAMS,
)


def command_joints(values: Mapping[str, Any], model: ManipulatorModel) -> list[str]:
    """The ``joints`` parameter (default all URDF joints): the order of the command."""
    joints = list(values.get("joints") or model.joint_names)
    if len(joints) != model.n:
        raise ModelError(f"computed torque needs every joint actuated: 'joints' lists "
                         f"{len(joints)} of the model's {model.n}; use pfl_controller for an "
                         "underactuated robot")
    model.joint_indices(joints)  # an unknown or repeated name raises ModelError
    return joints


def computed_torque_from_params(values: Mapping[str, Any] | None = None, *,
                                model: ManipulatorModel | None = None) -> ComputedTorqueController:
    """The controller of a ``computed_torque`` params section (defaults for what is not given).

    The law runs in URDF joint order; :func:`command_joints` gives the order of the command.
    ``model`` replaces the URDF's model (a model built elsewhere, the same robot).
    """
    v = resolve(COMPUTED_TORQUE_PARAMS, values)
    model = model if model is not None else load_model(v)
    command_joints(v, model)
    return ComputedTorqueController(
        model, joint_reference_from(v, model.n), joint_gains_from(v, model.joint_names),
        law=v["law"], effort_limit=v["effort_limits"])
