"""The manipulator loop's parameters and builders: ``computed_torque`` (lecture (6)–(10)),
``pfl_controller`` (lecture 2.1.2, (11)–(30)) and ``manipulator_sim``.

What the nodes run, built from a params-file section (``ros__parameters``, nested or dotted
names) without ROS: :func:`computed_torque_from_params`, :func:`pfl_from_params`, and for the sim
:func:`manipulator_plant_from_params` with :func:`manipulator_initial_state`. The reports
(``fblin zero-dynamics``), ``sim.py`` users and the tests call the same functions.
"""
from __future__ import annotations

from collections.abc import Mapping, Sequence
from typing import Any

import numpy as np

from fblin_ros.laws.adaptive import (AdaptiveComputedTorqueController, gamma_matrix,
                                     slotine_li_gains)
from fblin_ros.laws.computed_torque import LAWS, SAFE_MODES, ComputedTorqueController, joint_gains
from fblin_ros.laws.gains import ChainGains
from fblin_ros.laws.joint_split import COLLOCATED, MODES, JointSplit
from fblin_ros.laws.partial import DEFAULT_COUPLING_THRESHOLD, PFLController
from fblin_ros.params.common import HOLD_CANCEL, HOLD_PARAMS, hold_from
from fblin_ros.params.spec import Param, one_of, resolve
from fblin_ros.paths import resolve_path
from fblin_ros.plants.manipulator import (FRICTION_MODELS, FRICTION_WIDTH, ManipulatorModel,
                                          ManipulatorPlant, ModelError, Payload)
from fblin_ros.plants.inertial import TorqueRegressor
from fblin_ros.references.joint import (REFERENCE_TYPES, Excitation, check_within_limits,
                                       joint_reference)

# -- shared by the manipulator nodes ------------------------------------------------------------
URDF = Param("urdf", "", "the robot model (URDF path; relative paths are looked up in the "
             "working directory, then the package's config/)", kind="string")
GRAVITY = Param("gravity", 9.81, "gravity of the model [m/s²]", minimum=0.0)
FRICTION_WIDTH_PARAM = Param(
    "friction_width", FRICTION_WIDTH, "width w of the smoothed Coulomb sign tanh(q̇/w) "
    "[rad/s or m/s]: below |q̇| ~ w the friction fades to zero, so stiction is not modelled (or "
    "cancelled) exactly", minimum=1e-6)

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
    Param("reference.harmonics", 5, "excitation: harmonics L of the Fourier series per joint; "
          "with it offset is the centre of the motion, amplitude its half-span, frequency the "
          "base frequency", kind="int", minimum=2),
    Param("reference.seed", 0, "excitation: the seed of its coefficients (fblin_ros.identify: "
          "the one that conditions the regressor best)", kind="int", minimum=0),
    Param("reference.a", None, "excitation: its coefficients a_il [rad/s], joints x harmonics "
          "row-major, with reference.b instead of the seed's (offset is then q0 of the series, "
          "amplitude and seed unused; fblin_ros.identify.excitation with optimize)",
          kind="double_array"),
    Param("reference.b", None, "excitation: its coefficients b_il [rad/s], as reference.a",
          kind="double_array"),
)


def load_model(values: Mapping[str, Any], *, what: str = "controller",
               mass_scale: Sequence[float] | float = 1.0,
               friction: str = "none", payload: Payload | None = None) -> ManipulatorModel:
    """The pinocchio model of ``values["urdf"]`` with ``values["gravity"]`` [m/s²], the URDF's
    joint damping, and Coulomb friction when ``friction == "coulomb"`` (width
    ``values["friction_width"]``).

    ``mass_scale`` scales the links' masses and inertias: one factor, or one per joint's child
    link (the sim's model mismatch, :meth:`ManipulatorModel.from_urdf`).
    """
    if not values.get("urdf"):
        raise ValueError(f"parameter 'urdf' is required: the path of the {what}'s robot URDF")
    scale = np.atleast_1d(np.asarray(mass_scale, dtype=float))
    return ManipulatorModel.from_urdf(resolve_path(values["urdf"], what="URDF"),
                                      mass_scale=float(scale[0]) if scale.size == 1 else scale,
                                      gravity=values["gravity"], friction=friction,
                                      friction_width=values.get("friction_width",
                                                                FRICTION_WIDTH),
                                      payload=payload)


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
                           duration=values["reference.duration"],
                           harmonics=values.get("reference.harmonics", 5),
                           seed=values.get("reference.seed", 0),
                           a=values.get("reference.a"), b=values.get("reference.b"))


def excitation_parameters(reference: Excitation) -> dict[str, Any]:
    """The ``reference.*`` parameters of an :class:`Excitation` given by its coefficients (a
    params file's ``reference:`` block, nested): :func:`joint_reference_from` builds it back."""
    return {"type": "excitation", "offset": reference.offset.tolist(),
            "frequency": [float(reference.base_frequency)],
            "harmonics": int(reference.a.shape[1]),
            "a": reference.a.ravel().tolist(), "b": reference.b.ravel().tolist()}


# -- computed_torque ------------------------------------------------------------------------------
#: Slotine–Li adaptive computed torque instead of ``law`` (:mod:`fblin_ros.laws.adaptive`)
ADAPTIVE_PARAMS = (
    Param("adaptive.enabled", False, "run Slotine–Li adaptive computed torque instead of law: "
          "the model's inertial (and friction) parameters adapt online, the estimate published "
          "on ~/xi; kp, kd, natural_frequency and damping are then not used, the command is "
          "held zoh (set hold: zoh)", kind="bool"),
    Param("adaptive.rate", 15.0, "the error rate [1/s]: Λ = rate and K_D = rate·M_ii(q_d(0)) "
          "(critically damped per joint on the model's diagonal inertia; adaptive.kd_shape), "
          "unless adaptive.lambda / adaptive.kd are given", minimum=1e-6),
    Param("adaptive.kd_shape", "diagonal", "the K_D adaptive.rate gives: diagonal — "
          "rate·M_ii(q_d(0)) per joint; mass — the matrix rate·M(q_d(0)), so M(q)⁻¹K_D = rate "
          "at q_d(0) (light distal links, strongly coupled through M, otherwise make the loop's "
          "fast modes many times the rate)", kind="string", check=one_of("diagonal", "mass")),
    Param("adaptive.lambda", None, "Λ of the sliding surface s = ė + Λ e [1/s], one per joint "
          "or one for all (default adaptive.rate)", kind="double_array", minimum=1e-9),
    Param("adaptive.kd", None, "K_D of τ = Y π̂ − K_D s [N·m·s/rad], one per joint or one for "
          "all (default: from adaptive.rate and adaptive.kd_shape)", kind="double_array",
          minimum=1e-9),
    Param("adaptive.gamma", [5.0], "the update gain Γ of π̂̇ = −Γ Yᵀ s: one γ for every body "
          "or one per body (Γ_b = γ (TᵀT)⁻¹, the metric in which the projection is exact), one "
          "per parameter (Γ's diagonal), or the whole Γ row-major (n_params² entries, "
          "symmetric); positive definite", kind="double_array"),
    Param("adaptive.gamma_friction", 5.0, "with a per-body adaptive.gamma: the update gain of "
          "the friction parameters", minimum=0.0),
    Param("adaptive.friction", "viscous", "the joint friction estimated: none | viscous (D q̇) "
          "| coulomb (D q̇ + F tanh(q̇/w))", kind="string",
          check=one_of("none", "viscous", "coulomb")),
    Param("adaptive.bound", 10.0, "the projection keeps each body's pseudo-inertia "
          "eigenvalues in [ε, bound × the nominal body's largest] and each friction parameter "
          "in [0, bound·max(nominal, 1)]: physically consistent and bounded", minimum=1.0 + 1e-9),
)

COMPUTED_TORQUE_PARAMS = (
    URDF,
    Param("joints", None, "controlled joints, in command order (default: all URDF joints)",
          kind="string_array"),
    Param("law", "computed_torque", " | ".join(LAWS) + " (pd_gravity: the baseline)",
          kind="string", check=one_of(*LAWS)),
    Param("effort_limits", None, "|u| limits [N·m] (default: the URDF's)", kind="double_array",
          minimum=0.0),
    Param("safe_mode", "hold", "command on a bad or stale state: hold (gravity plus damping "
          "toward zero velocity: the model braked from the last valid state at safe_damping) | "
          "gravity (N(q) at the last valid q, no damping: the arm coasts) | zero", kind="string",
          check=one_of(*SAFE_MODES)),
    Param("safe_damping", 10.0, "safe_mode hold: the rate at which the joints are braked "
          "[1/s] (velocity time constant 1/safe_damping)", minimum=1e-3),
    Param("saturation_timeout", 1.0, "a command saturated at the effort limits at every state "
          "for this long of state time is an ERROR on /diagnostics and the safe_mode command "
          "follows, until the gains change or the reference clock restarts [s]; 0: off",
          minimum=0.0),
    Param("resume_blend", 0.0, "when the reference clock starts (the first state: a start or a "
          "restart; a stamp that jumped back) farther than resume_threshold from the "
          "reference: reach it by a quintic from the measured state over this long, C² at both "
          "ends (zero error and desired acceleration at the start: no command jump) [s]; 0: off",
          minimum=0.0),
    Param("resume_threshold", 0.05, "resume_blend: the position error [rad or m] beyond which "
          "the start is blended", minimum=0.0),
    Param("recovery_speed", 0.5, "resume_blend: a start (or restart) with a joint faster than "
          "this first brings the arm to rest — gravity compensation plus damping at "
          "safe_damping, within the effort limits, at every fresh state — and blends from where "
          "every joint is slower than this (a robot that held the last torque meanwhile) "
          "[rad/s or m/s]; 0: blend at once", minimum=0.0),
    Param("wrap", None, "per joint (one for all, or one per URDF joint): wrap the tracking error "
          "to (-π, π] (default: true on continuous joints, false elsewhere)", kind="bool_array"),
    Param("friction_compensation", "none", "none | coulomb: also cancel the URDF's Coulomb "
          "friction F tanh(q̇/w) (the joint damping D q̇ is always cancelled); exact only where "
          "the robot's friction is that smooth model — stiction at q̇ = 0 is not cancelled",
          kind="string", check=one_of(*FRICTION_MODELS)),
    FRICTION_WIDTH_PARAM,
    GRAVITY,
    *JOINT_GAIN_PARAMS,
    *JOINT_REFERENCE_PARAMS,
    *HOLD_PARAMS,
    HOLD_CANCEL,
    *ADAPTIVE_PARAMS,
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
                                model: ManipulatorModel | None = None
                                ) -> ComputedTorqueController | AdaptiveComputedTorqueController:
    """The controller of a ``computed_torque`` params section (defaults for what is not given).

    The law runs in URDF joint order; :func:`command_joints` gives the order of the command.
    ``model`` replaces the URDF's model (a model built elsewhere, the same robot). A reference
    that leaves the URDF's position limits is refused (``ValueError`` naming the joint). With
    ``adaptive.enabled`` it is Slotine–Li adaptive computed torque (:func:`adaptive_from_params`).
    """
    v = resolve(COMPUTED_TORQUE_PARAMS, values)
    model = model if model is not None else load_model(v, friction=v["friction_compensation"])
    command_joints(v, model)
    reference = joint_reference_from(v, model.n)
    limits = getattr(model, "limits", None)
    if limits is not None:
        check_within_limits(reference, limits.position_lower, limits.position_upper,
                            model.joint_names)
    if v["adaptive.enabled"]:
        return adaptive_from_params(v, model, reference)
    return ComputedTorqueController(
        model, reference, joint_gains_from(v, model.joint_names),
        law=v["law"], effort_limit=v["effort_limits"], wrap=v["wrap"],
        hold=hold_from(v), safe_damping=v["safe_damping"])


def adaptive_from_params(v: Mapping[str, Any], model: ManipulatorModel,
                         reference) -> AdaptiveComputedTorqueController:
    """The Slotine–Li controller of a resolved ``computed_torque`` section with
    ``adaptive.enabled`` (:data:`ADAPTIVE_PARAMS`); a bad value raises ``ValueError`` naming
    its parameter."""
    if v["hold"] != "zoh":
        raise ValueError(f"adaptive.enabled holds its command zoh (the estimate changes the "
                         f"model every state: there is no fixed model to predict with): set "
                         f"hold: zoh, not {v['hold']!r}")
    q0 = reference.derivatives(0.0)[0]
    lam, kd = slotine_li_gains(model, q0, v["adaptive.rate"], shape=v["adaptive.kd_shape"])
    for key, default in (("adaptive.lambda", lam), ("adaptive.kd", kd)):
        given = v[key]
        if given is not None and len(given) not in (1, model.n):
            raise ValueError(f"parameter '{key}' needs 1 or {model.n} values (joints "
                             f"{list(model.joint_names)}), got {len(given)}")
    lam = lam if v["adaptive.lambda"] is None else np.broadcast_to(
        np.asarray(v["adaptive.lambda"], float), (model.n,))
    kd = kd if v["adaptive.kd"] is None else np.broadcast_to(
        np.asarray(v["adaptive.kd"], float), (model.n,))
    regressor = TorqueRegressor(model, friction=v["adaptive.friction"])
    gamma = adaptive_gamma(v["adaptive.gamma"], regressor.n_bodies, regressor.n_params)
    return AdaptiveComputedTorqueController(
        model, reference, lam=lam, kd=kd, gamma=gamma,
        gamma_friction=v["adaptive.gamma_friction"], friction=v["adaptive.friction"],
        bound=v["adaptive.bound"], effort_limit=v["effort_limits"], wrap=v["wrap"])


def adaptive_gamma(values: Sequence[float], n_bodies: int, n_params: int) -> np.ndarray:
    """``adaptive.gamma`` as the law takes it: per body ``γ`` ``(n_bodies,)`` from 1 or
    ``n_bodies`` values, else the matrix ``Γ`` from ``n_params`` values (its diagonal) or
    ``n_params²`` (row-major); ``ValueError`` naming the parameter for another length, a
    non-positive ``γ`` or a ``Γ`` not symmetric positive definite."""
    g = np.asarray(values, dtype=float).ravel()
    sizes = (f"1 or {n_bodies} (per body), {n_params} (Γ's diagonal) or {n_params ** 2} (Γ "
             f"row-major, {n_params} parameters)")
    if g.size in (1, n_bodies):
        if not (np.all(np.isfinite(g)) and np.all(g > 0)):
            raise ValueError(f"parameter 'adaptive.gamma' must be positive (Γ positive "
                             f"definite), got {g.tolist()}")
        return np.broadcast_to(g, (n_bodies,)).copy()
    if g.size == n_params:
        G = np.diag(g)
    elif g.size == n_params ** 2:
        G = g.reshape(n_params, n_params)
    else:
        raise ValueError(f"parameter 'adaptive.gamma' has {g.size} values; it takes {sizes}")
    try:
        return gamma_matrix(G, n_params)
    except ValueError as exc:
        raise ValueError(f"parameter 'adaptive.gamma': {exc}") from None


# -- pfl_controller -------------------------------------------------------------------------------
PFL_PARAMS = (
    URDF,
    Param("mode", COLLOCATED, "collocated: y = actuated joints (18); noncollocated: y = passive "
          "joints (29)", kind="string", check=one_of(*MODES)),
    Param("passive", None, "passive joints (default: those not in 'actuated')",
          kind="string_array"),
    Param("actuated", None, "actuated joints, in command order (default: those not in "
          "'passive')", kind="string_array"),
    Param("coupling_threshold", DEFAULT_COUPLING_THRESHOLD, "noncollocated: σ_min(M12)/tr M "
          "below this is reported singular and the damped pseudo-inverse is used", minimum=1e-9,
          maximum=0.999),
    Param("effort_limits", None, "|u| limits of the actuated joints [N·m or N] (default: the "
          "URDF's)", kind="double_array", minimum=0.0),
    GRAVITY,
    *JOINT_GAIN_PARAMS,
    *JOINT_REFERENCE_PARAMS,
    *HOLD_PARAMS,
)


def pfl_from_params(values: Mapping[str, Any] | None = None, *,
                    model: ManipulatorModel | None = None) -> PFLController:
    """The controller of a ``pfl_controller`` params section (defaults for what is not given).

    Collocated (18) or non-collocated (29) PFL on the URDF's robot; ``passive`` and/or
    ``actuated`` name the split (one is required). The reference and the gains are for the output
    joints (``controller.output_names``: the actuated ones collocated, the passive ones
    non-collocated); ``u`` is in the order of ``actuated``. ``model`` replaces the URDF's model (a
    model built elsewhere, the same robot). A bad value raises ``ValueError`` with the reason.
    """
    v = resolve(PFL_PARAMS, values)
    model = model if model is not None else load_model(v)
    if v["passive"] is None and v["actuated"] is None:
        raise ValueError("give 'passive' or 'actuated' (joint names): which joints have no "
                         "actuator")
    split = JointSplit.from_names(model.joint_names, passive=v["passive"],
                                  actuated=v["actuated"])  # a bad name raises ValueError
    output = [model.joint_names[i] for i in split.output(v["mode"])]
    return PFLController(
        model, joint_reference_from(v, len(output)), joint_gains_from(v, output),
        passive=split.passive_names, actuated=split.actuated_names, mode=v["mode"],
        coupling_threshold=v["coupling_threshold"], effort_limit=v["effort_limits"],
        hold=hold_from(v))


# -- manipulator_sim ------------------------------------------------------------------------------
MANIPULATOR_SIM_PARAMS = (
    URDF,
    Param("actuated", None, "actuated joints, in command order (default: all)",
          kind="string_array"),
    Param("initial_positions", None, "q(0) [rad or m], URDF joint order (default 0)",
          kind="double_array"),
    Param("initial_velocities", None, "q̇(0) [rad/s or m/s], URDF joint order (default 0)",
          kind="double_array"),
    Param("mass_scale", [1.0], "link mass and inertia factors of the simulated robot against "
          "the URDF: one for all links, or one per joint's child link in the URDF's joint "
          "order (a mimic joint's link takes its leader's factor, or gets its own)",
          kind="double_array", minimum=1e-6),
    Param("payload.link", "", "a rigid payload the controller may not know, fixed to this URDF "
          "link (a gripper, a tool, a load); empty: none", kind="string"),
    Param("payload.mass", 0.0, "payload mass [kg]", minimum=0.0),
    Param("payload.com", [0.0, 0.0, 0.0], "payload centre of mass in the link's frame [m]",
          kind="double_array"),
    Param("payload.inertia", [0.0] * 6, "payload inertia about its centre of mass in the "
          "link's axes (Ixx, Ixy, Iyy, Ixz, Iyz, Izz) [kg·m²]", kind="double_array"),
    Param("effort_limit", True, "clip torques at the URDF effort limits", kind="bool"),
    Param("friction", "none", "none | coulomb: model the URDF's Coulomb friction as "
          "F tanh(q̇/w) (the joint damping D q̇ is always modelled)", kind="string",
          check=one_of(*FRICTION_MODELS)),
    FRICTION_WIDTH_PARAM,
    GRAVITY,
    Param("safe_action", "brake", "realtime, after command_timeout without a command: brake "
          "(a stiff PD toward the position where it engaged, with damping; "
          ":class:`fblin_ros.plants.safe_action.JointBrake`) | zero (no torque)", kind="string",
          check=one_of("brake", "zero")),
    Param("brake_frequency", 20.0, "brake: ω_b of each joint's PD, K_p = M_ii ω_b² [rad/s]",
          minimum=1e-3),
    Param("brake_damping", 1.0, "brake: ζ_b of each joint's PD, K_d = 2 ζ_b ω_b M_ii",
          minimum=1e-3),
)


def manipulator_plant_from_params(values: Mapping[str, Any] | None = None) -> ManipulatorPlant:
    """The plant of a ``manipulator_sim`` params section: ``ẋ = (q̇, q̈)`` of the URDF's robot
    (its links scaled by ``mass_scale``), zero torque on the joints not in ``actuated`` (form
    (11)), inputs clipped at the URDF effort limits when ``effort_limit``."""
    v = resolve(MANIPULATOR_SIM_PARAMS, values)
    model = load_model(v, what="sim", mass_scale=v["mass_scale"], friction=v["friction"],
                       payload=payload_from(v))
    return ManipulatorPlant(model, v["actuated"], effort_limit=v["effort_limit"])


def payload_from(values: Mapping[str, Any]) -> Payload | None:
    """The ``payload.*`` parameters as a :class:`Payload` (None without ``payload.link``); a
    link without a positive mass is refused."""
    if not values.get("payload.link"):
        return None
    if not values["payload.mass"] > 0:
        raise ValueError(f"payload.link '{values['payload.link']}' needs payload.mass > 0 kg")
    return Payload(values["payload.link"], float(values["payload.mass"]),
                   tuple(values["payload.com"]), tuple(values["payload.inertia"]))


#: RK4 on ``q̇ = −r q`` is stable for ``r·dt < 2.78``; the sim keeps this margin below it
RK4_RATE_LIMIT = 2.5


def dissipation_rates(model: ManipulatorModel, q: np.ndarray) -> np.ndarray:
    """Per joint ``(D_ii + F_i/w) / M_ii(q)`` [1/s]: how fast the damping (and the smoothed
    friction's slope at rest, when modelled) acts on that joint alone."""
    M = model.mass_matrix(np.asarray(q, dtype=float))
    slope = model.damping + (model.coulomb / model.friction_width
                             if model.friction == "coulomb" else 0.0)
    return slope / np.diag(M)


def stable_sim_step(model: ManipulatorModel, q: np.ndarray, period: float) -> float:
    """The largest ``dt = period / k`` (k = 1, 2, …) that :func:`check_integration_step` accepts
    at ``q`` with a margin (rate·dt ≤ 2): a stiffly damped light link (the xArm7's last joint,
    ``D/M ≈ 1.4e4 1/s``) needs sub-steps of the control period."""
    worst = float(np.max(dissipation_rates(model, q)))
    k = max(1, int(np.ceil(worst * period / 2.0)))
    return period / k


def check_integration_step(model: ManipulatorModel, q: np.ndarray, dt: float) -> None:
    """Refuse a sim step ``dt`` [s] that RK4 cannot take on the model's dissipation at ``q``:
    per joint the rate of :func:`dissipation_rates` must keep ``rate · dt`` below
    :data:`RK4_RATE_LIMIT`, else ``ValueError`` naming the joint and what to change."""
    rate = dissipation_rates(model, q)
    worst = int(np.argmax(rate * dt))
    if rate[worst] * dt >= RK4_RATE_LIMIT:
        name = model.joint_names[worst]
        raise ValueError(
            f"joint '{name}': its dissipation rate (D + F/w)/M = {rate[worst]:.4g} 1/s makes the "
            f"RK4 step dt = {dt:g} s unstable (rate·dt = {rate[worst] * dt:.3g} ≥ "
            f"{RK4_RATE_LIMIT}); use dt <= {stable_sim_step(model, q, dt):.3g} s (publish_period "
            "stays a multiple of it) or, with friction, a wider friction_width")


def manipulator_initial_state(values: Mapping[str, Any] | None, plant: ManipulatorPlant
                              ) -> np.ndarray:
    """``x0 = (q(0), q̇(0))``, shape (2n,), of a ``manipulator_sim`` section (0 where not given),
    in the plant's joint order; a wrong length raises ``ValueError`` naming the joints."""
    v = resolve(MANIPULATOR_SIM_PARAMS, values)
    names = list(plant.model.joint_names)
    n = len(names)
    parts = []
    for name in ("initial_positions", "initial_velocities"):
        x = np.zeros(n) if v[name] is None else np.asarray(v[name], dtype=float)
        if x.size != n:
            raise ValueError(f"parameter '{name}' needs {n} values (joints {names}), got "
                             f"{x.size}")
        parts.append(x)
    return np.concatenate(parts)
