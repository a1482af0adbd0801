"""A params file checked before any node starts: every section against its node's specs.

What ``fblin run`` calls first (and what a node checks itself at start-up, through
:class:`fblin_ros.ros.params.Parameters`): one sentence per fault, each naming the section and
the parameter —

* a name no spec of the node declares, with the nearest known one ("did you mean
  'natural_frequency'?");
* a value of the wrong kind or out of range (:meth:`~fblin_ros.params.spec.Param.coerce`;
  integers are accepted for doubles, in lists too);
* what only the whole section shows (gains that are not Hurwitz or of the wrong length, a
  missing URDF, a reference outside the limits): the ROS-free builder the node calls.

ROS-free; :func:`normalized` gives the sections with every double written as a double, since
rcl's YAML parser refuses a list that mixes ``100`` and ``50.0``.
"""
from __future__ import annotations

import difflib
import importlib
from collections.abc import Mapping
from typing import Any

from fblin_ros.params.spec import Param, flatten

#: parameters rclpy declares on every node itself (not in any spec)
ROS_OWN = ("use_sim_time", "start_type_description_service")
ROS_OWN_PREFIXES = ("qos_overrides.",)

#: sim and link nodes → the builder of what they run from their resolved values
PLANTS = {
    "manipulator_sim": "fblin_ros.params.manipulator:manipulator_plant_from_params",
    "unicycle_sim": "fblin_ros.params.unicycle:unicycle_plant_from_params",
    "planar_uav_sim": "fblin_ros.params.planar_uav:planar_uav_plant_from_params",
    "quadrotor_sim": "fblin_ros.params.quadrotor:quadrotor_plant_from_params",
    "model_sim": "fblin_ros.params.model:model_plant_from_params",
    "link_faults": "fblin_ros.params.link_faults:link_faults_from_params",
}


def node_specs(node: str) -> list[Param]:
    """Every parameter ``node`` (an executable's name) declares: the common controller or sim
    parameters and its own (:data:`fblin_ros.params.docs.TABLES`)."""
    from fblin_ros.params import CONTROLLERS
    from fblin_ros.params.common import CONTROLLER_NODE_PARAMS, SIM_NODE_PARAMS
    from fblin_ros.params.docs import TABLES, specs

    if node not in TABLES or node in ("controller_node", "sim_node"):
        raise ValueError(f"{node!r} is not an fblin_ros node")
    common: tuple[Param, ...] = ()
    if node in CONTROLLERS:
        common = CONTROLLER_NODE_PARAMS
    elif node.endswith("_sim"):
        common = SIM_NODE_PARAMS
    out = {p.name: p for p in common}
    for p in specs(node):
        out.setdefault(p.name, p)
    return list(out.values())


def _ros_own(name: str) -> bool:
    return name in ROS_OWN or name.startswith(ROS_OWN_PREFIXES)


def unknown_sentence(name: str, known: list[str]) -> str:
    """``unknown parameter 'natral_frequency'; did you mean 'natural_frequency'?``"""
    near = difflib.get_close_matches(name, known, n=1, cutoff=0.6)
    hint = f"did you mean '{near[0]}'?" if near else "it is not one of this node's parameters"
    return f"unknown parameter '{name}'; {hint}"


def unknown_faults(specs: list[Param], values: Mapping[str, Any]) -> list[str]:
    """One sentence per name in ``values`` that no spec (and not rclpy) declares."""
    known = sorted(s.name for s in specs)
    return [unknown_sentence(n, known) for n in sorted(flatten(values))
            if n not in known and not _ros_own(n)]


def section_faults(node: str, values: Mapping[str, Any] | None) -> list[str]:
    """The faults of the ``node`` section's ``ros__parameters`` (empty: it would start)."""
    specs = node_specs(node)
    values = values or {}
    if not isinstance(values, Mapping):
        return [f"'ros__parameters' must be a mapping of parameters, got {type(values).__name__}"]
    faults = unknown_faults(specs, values)
    flat = flatten(values)
    resolved: dict[str, Any] = {}
    for s in specs:
        try:
            resolved[s.name] = s.coerce(flat.get(s.name, s.default))
        except ValueError as exc:
            faults.append(str(exc))
    if faults:
        return faults
    return [f for f in [_build(node, values, resolved)] if f]


def sim_substeps(values: Mapping[str, Any]) -> int:
    """RK4 steps per published state of a sim's resolved ``dt`` and ``publish_period``;
    ``ValueError`` unless the period is a whole multiple of the step."""
    dt, period = values["dt"], values["publish_period"]
    n = int(round(period / dt))
    if n < 1 or abs(n * dt - period) > 1e-9:
        raise ValueError(f"publish_period {period} must be a multiple of dt {dt}")
    return n


def _build(node: str, values: Mapping[str, Any], resolved: dict[str, Any]) -> str | None:
    """The builder's refusal of a section whose parameters each passed, or None."""
    from fblin_ros.params import CONTROLLERS, controller_from_params

    try:
        if node.endswith("_sim"):
            sim_substeps(resolved)
        if node in CONTROLLERS:
            controller = controller_from_params(node, values)
            return _sampled_fault(controller, resolved.get("control_period"))
        elif node in PLANTS:
            module, name = PLANTS[node].split(":")
            getattr(importlib.import_module(module), name)(resolved)
    except (ValueError, FileNotFoundError) as exc:
        return str(exc)
    except KeyError as exc:
        return str(exc.args[0]) if exc.args else repr(exc)
    return None


def _sampled_fault(controller, period: float | None) -> str | None:
    """The start-up check a controller node makes (its ``control_period``): gains whose sampled
    loop, with the hold in use, has a spectral radius of 1 or more."""
    from fblin_ros.laws.sampled_loop import check_sampled_loop, sampled_loop_of

    if not period:
        return None
    try:
        check = check_sampled_loop(sampled_loop_of(controller), [period])
    except ValueError:  # not integrator chains: the node does not check this law either
        return None
    if check.holds:
        return None
    return (f"the gains are refused at start-up: the sampled loop cannot hold them, "
            f"{check.describe()}; every closed-loop eigenvalue × {check.scale:.3g} would hold")


def file_faults(doc: Any, nodes: Mapping[str, str] | None = None) -> list[str]:
    """Every fault of a params file's sections (``doc``, the YAML as read), each sentence
    starting with its section's name; sections whose name is not a node (``nodes``: the
    executables, default :data:`fblin_ros.params.docs.TABLES`' nodes) and wildcard sections
    (``/**``) are the caller's to judge."""
    from fblin_ros.params.docs import TABLES

    names = set(nodes) if nodes is not None else set(TABLES) - {"controller_node", "sim_node"}
    out = []
    for section, body in (doc or {}).items():
        if section not in names or not isinstance(body, Mapping):
            continue
        out += [f"{section}: {f}" for f in section_faults(section, body.get("ros__parameters"))]
    return out


def normalized(doc: Mapping[str, Any]) -> dict[str, Any]:
    """``doc`` with every value of a ``double`` / ``double_array`` parameter written as float,
    so rcl reads ``kp: [100, 50.0]`` as the double array it means (other values unchanged)."""
    out: dict[str, Any] = {}
    for section, body in doc.items():
        try:
            kinds = {s.name: s.kind for s in node_specs(section)}
        except ValueError:
            out[section] = body
            continue
        params = (body or {}).get("ros__parameters") or {}
        out[section] = {**body, "ros__parameters": _floats(params, kinds, "")}
    return out


def _floats(values: Mapping[str, Any], kinds: dict[str, str], prefix: str) -> dict[str, Any]:
    out: dict[str, Any] = {}
    for key, v in values.items():
        name = f"{prefix}{key}"
        kind = kinds.get(name)
        if isinstance(v, Mapping):
            out[key] = _floats(v, kinds, name + ".")
        elif kind == "double" and isinstance(v, int) and not isinstance(v, bool):
            out[key] = float(v)
        elif kind == "double_array" and isinstance(v, list) and all(
                isinstance(x, (int, float)) and not isinstance(x, bool) for x in v):
            out[key] = [float(x) for x in v]
        else:
            out[key] = v
    return out
