"""The general-model loop's parameters and builders: ``model_controller`` and ``model_sim``
(lecture section 3, any model file).

``model_controller_from_params(values)`` derives the law of the ``model`` file and builds the
:class:`~fblin_ros.laws.symbolic_law.SymbolicController` the ``model_controller`` node runs;
``model_plant_from_params`` / ``model_initial_state`` are what ``model_sim`` integrates. Each takes
a params-file section (nested or dotted names, missing → the spec's default) and needs no ROS.
The derivation skips solving ``det G = 0`` and the normal form (``derive(solve_singular=False,
zero_dynamics=False)``): a controller needs the law, not the report's description of the singular
set or of the zero dynamics, and no derivation work may outlive start-up on a thread of its own.
With ``derivation`` (a file ``fblin derive MODEL --json -o FILE`` wrote) nothing is derived: the
saved law is read back (:func:`fblin_ros.symbolic.serialize.load_derivation`) — a faster start.
"""
from __future__ import annotations

import dataclasses
from collections.abc import Mapping, Sequence
from typing import Any

import numpy as np

from fblin_ros.laws.gains import GainError
from fblin_ros.laws.symbolic_law import SAFE_MODES, SymbolicController, output_gains
from fblin_ros.params.common import HOLD_PARAMS, hold_from
from fblin_ros.params.spec import Param, default_of, one_of, resolve
from fblin_ros.paths import resolve_path
from fblin_ros.references.joint import JointSinusoid, Setpoint
from fblin_ros.symbolic import Model, derive, load_model
from fblin_ros.symbolic.derive import Derivation
from fblin_ros.symbolic.model import parse_extension
from fblin_ros.symbolic.plant import ModelPlant

REFERENCE_TYPES = ("sinusoid", "setpoint")

#: the parameters both model nodes have
MODEL_PARAMS = (
    Param("model", "", "model file (YAML: states, inputs, parameters, f, g, h); relative "
          "paths are looked up in the working directory, then the package's config/",
          kind="string"),
    Param("model_parameters", None, "overrides of the model's parameter values, "
          "'name=value' entries", kind="string_array"),
    Param("state_stamped", True, "state data[0] is the stamp [s], then x; false: data = x "
          "and the node clock gives the time", kind="bool"),
)


def parse_model_parameters(entries) -> dict[str, float]:
    """``["w=1.2", "mu=0.4"]`` → ``{"w": 1.2, "mu": 0.4}`` (``ValueError`` naming a bad entry)."""
    out: dict[str, float] = {}
    for entry in entries or []:
        name, sep, value = str(entry).partition("=")
        try:
            if not sep:
                raise ValueError
            out[name.strip()] = float(value)
        except ValueError:
            raise ValueError(f"model_parameters entry {entry!r} must be 'name=number'") from None
    return out


def load_node_model(path: str, overrides=None, extend: str = "") -> Model:
    """The model file at ``path`` (relative paths: cwd, then the package's config/), with
    parameter overrides and an optional dynamic-extension request (``auto`` or ``u1=1,u2=0``)."""
    model = load_model(resolve_path(path, what="model file"))
    values = parse_model_parameters(overrides)
    if values:
        model = model.with_parameters(values)
    ext = parse_extension(extend)
    if ext is not None:
        model = dataclasses.replace(model, dynamic_extension=ext)
    return model


def model_from(values: Mapping[str, Any], extend: str = "") -> Model:
    """The ``model`` parameter's model (required), with ``model_parameters`` applied."""
    if not values.get("model"):
        raise ValueError("parameter 'model' is required: the path of a model file "
                         "(for example models/example3.yaml)"
                         + ("" if "derivation" not in values else
                            ", or 'derivation': a saved derivation (fblin derive --json)"))
    return load_node_model(values["model"], values.get("model_parameters"), extend)


# -- model_controller -----------------------------------------------------------------------------
def _gains_check(v) -> None:
    if v is not None and len(v) == 0:
        raise ValueError("must not be empty")


MODEL_CONTROLLER_PARAMS = (
    *MODEL_PARAMS,
    Param("derivation", "", "a saved derivation (fblin derive MODEL --json -o FILE) loaded "
          "instead of deriving at start-up; refused if `model` is given and is not the file it "
          "was derived from", kind="string"),
    Param("extend", "", "dynamic extension: '' (as the model file says), 'auto', or "
          "'input=count,...'", kind="string"),
    Param("poles", None, "closed-loop poles [1/s] (real): γ values for every output, or "
          "Σγ_i output-major", kind="double_array", dynamic=True, check=_gains_check),
    Param("k", None, "instead of poles: chain gains k_0..k_{γ−1} (k_0 on the error), γ "
          "for every output or Σγ_i output-major", kind="double_array", dynamic=True,
          check=_gains_check),
    Param("reference.type", REFERENCE_TYPES[0], " | ".join(REFERENCE_TYPES), kind="string",
          check=one_of(*REFERENCE_TYPES)),
    Param("reference.offset", [0.0], "offset / setpoint per output (or one for all) "
          "[output units]", kind="double_array"),
    Param("reference.amplitude", [0.0], "sinusoid amplitude per output [output units]",
          kind="double_array"),
    Param("reference.frequency", [0.0], "sinusoid frequency per output [Hz]",
          kind="double_array", minimum=0.0),
    Param("reference.phase", [0.0], "sinusoid phase per output [rad]",
          kind="double_array"),
    Param("xi0", None, "initial compensator (dynamic extension only); default: the ξ "
          "that puts the output derivatives on the reference at the first state",
          kind="double_array"),
    Param("singular_tol", default_of(SymbolicController, "singular_tol"), "|det G| at or "
          "below which the law is singular", minimum=0.0),
    Param("u_min", None, "lower input limits, one per input", kind="double_array"),
    Param("u_max", None, "upper input limits, one per input", kind="double_array"),
    Param("safe_mode", SAFE_MODES[0], "command on a bad or stale state or a singular G: zero | "
          "equilibrium (the input u* holding x*)", kind="string", check=one_of(*SAFE_MODES)),
    *HOLD_PARAMS,
)


def split_per_output(values, gamma: Sequence[int]) -> list[list[float]] | None:
    """A flat parameter list → one list per output (``γ`` values for all, or ``Σ γ_i``)."""
    if values is None:
        return None
    values = [float(v) for v in values]
    if len(set(gamma)) == 1 and len(values) == gamma[0]:
        return [values] * len(gamma)
    if len(values) == sum(gamma):
        out, i = [], 0
        for g in gamma:
            out.append(values[i:i + g])
            i += g
        return out
    raise GainError(f"relative degrees {tuple(gamma)} need {sum(gamma)} values output-major"
                    + (f" (or {gamma[0]} for every output)" if len(set(gamma)) == 1 else "")
                    + f", got {len(values)}")


def model_gains_from(values: Mapping[str, Any], gamma: Sequence[int],
                     names: Sequence[str]) -> tuple:
    """Per-output ChainGains from ``poles`` or ``k`` (neither: the law's default poles)."""
    poles, k = values.get("poles"), values.get("k")
    if poles is not None and k is not None:
        raise GainError("give either 'poles' or 'k', not both")
    return output_gains(gamma, poles=split_per_output(poles, gamma),
                        k=split_per_output(k, gamma), names=names)


def _per_output(values, p: int, name: str) -> np.ndarray:
    arr = np.asarray(values, dtype=float).ravel()
    if arr.size == 1:
        return np.full(p, float(arr[0]))
    if arr.size != p:
        raise ValueError(f"reference.{name} needs {p} values (one per output) or one for all, "
                         f"got {arr.size}")
    return arr


def model_reference_from(values: Mapping[str, Any], p: int, order: int):
    """Sinusoid or setpoint per output (``p`` outputs, derivatives up to ``order``) from the
    ``reference.*`` parameters."""
    off = _per_output(values["reference.offset"], p, "offset")
    if values["reference.type"] == "setpoint":
        return Setpoint(off, order=order)
    return JointSinusoid(offset=off, amplitude=_per_output(values["reference.amplitude"], p,
                                                           "amplitude"),
                         frequency=_per_output(values["reference.frequency"], p, "frequency"),
                         phase=_per_output(values["reference.phase"], p, "phase"), order=order)


def reference_order(d: Derivation) -> int:
    """The order of the node's reference: ``max γ``, at least 2 (``~/reference`` carries
    ``y_d, ẏ_d, ÿ_d`` at least)."""
    return max(max(d.gamma), 2)


def model_derivation_from(values: Mapping[str, Any]) -> Derivation:
    """The law a ``model_controller`` section asks for: the saved ``derivation`` loaded (checked
    against ``model``, ``extend`` and with ``model_parameters`` applied), else derived from the
    ``model`` file — the law only (``derive(..., solve_singular=False, zero_dynamics=False)``: no
    singular-set solve, no η search, no thread)."""
    v = resolve(MODEL_CONTROLLER_PARAMS, values)
    if not v["derivation"]:
        return derive(model_from(v, v["extend"]), solve_singular=False, zero_dynamics=False)
    from fblin_ros.symbolic.serialize import load_derivation

    path = resolve_path(v["derivation"], what="saved derivation")
    model_file = resolve_path(v["model"], what="model file") if v["model"] else None
    d = load_derivation(path, model_file=model_file)
    ext = parse_extension(v["extend"])
    if isinstance(ext, Mapping) and {k: n for k, n in ext.items() if n} != dict(d.extension or {}):
        raise ValueError(f"parameter 'extend' asks for {dict(ext)} but the saved derivation "
                         f"{path.name} has the extension {dict(d.extension or {}) or 'none'}")
    values_over = parse_model_parameters(v["model_parameters"])
    if values_over:
        original = d.original.with_parameters(values_over)
        model = original if d.model is d.original else d.model.with_parameters(values_over)
        d = dataclasses.replace(d, original=original, model=model)
    return d


def model_controller_from_params(values: Mapping[str, Any] | None = None, *,
                                 derivation: Derivation | None = None) -> SymbolicController:
    """The controller of a ``model_controller`` params section (defaults for what is not given).

    The law is :func:`model_derivation_from` the section unless ``derivation`` (of the same model)
    is given.
    """
    v = resolve(MODEL_CONTROLLER_PARAMS, values)
    d = derivation if derivation is not None else model_derivation_from(v)
    ref = model_reference_from(v, len(d.gamma), reference_order(d))
    return SymbolicController(d, ref, model_gains_from(v, d.gamma, d.model.output_names),
                              xi0=v["xi0"], singular_tol=v["singular_tol"], u_min=v["u_min"],
                              u_max=v["u_max"], hold=hold_from(v))


# -- model_sim ------------------------------------------------------------------------------------
MODEL_SIM_PARAMS = (
    *MODEL_PARAMS,
    Param("initial_state", None, "x(0) in the model's state order (default x*)",
          kind="double_array"),
    Param("u_min", None, "lower input limits applied by the sim, one per input",
          kind="double_array"),
    Param("u_max", None, "upper input limits applied by the sim, one per input",
          kind="double_array"),
)


def model_plant_from_params(values: Mapping[str, Any] | None = None) -> ModelPlant:
    """``ẋ = f(x) + g(x) u`` of a ``model_sim`` section's model (its ``model_parameters``
    applied), the input clipped to ``[u_min, u_max]``."""
    v = resolve(MODEL_SIM_PARAMS, values)
    return ModelPlant(model_from(v), v["u_min"], v["u_max"])


def model_initial_state(values: Mapping[str, Any] | None, model: Model) -> np.ndarray:
    """``x(0)`` of a ``model_sim`` section: ``initial_state``, else the model's equilibrium."""
    x0 = resolve(MODEL_SIM_PARAMS, values)["initial_state"]
    if x0 is None:
        return np.asarray(model.equilibrium, dtype=float)
    x0 = np.asarray(x0, dtype=float)
    if x0.size != model.n:
        raise ValueError(f"parameter 'initial_state' needs {model.n} values (states "
                         f"{', '.join(model.state_names)}), got {x0.size}")
    return x0
