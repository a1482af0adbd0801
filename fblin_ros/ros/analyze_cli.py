"""``fblin analyze BAG`` and ``fblin compare BAG1 BAG2 ...``.

The designed closed-loop matrix ``A`` and the controller's hold come from the controller's
parameter file: ``--params FILE``, or ``params.yaml`` inside the bag directory, or the file named
by the bag's ``custom_data: params_file``. Gains are read as the nodes read them: ``kp``/``kd``,
``natural_frequency``/``damping`` or ``poles``. A bag of a ROS loop is a sampled loop's: its
error is predicted by the designed ``A`` discretized with that hold at the bag's own period
(:func:`fblin_ros.params.sampled_loop_from_params`), not by the continuous ``expm(A t) z0``.
"""
from __future__ import annotations

import argparse
import json
import sys
from pathlib import Path
from typing import Any

import numpy as np
import yaml

from fblin_ros.bag.analysis import analyze_bag
from fblin_ros.bag.contracts import CONTRACTS_BY_NAME, LoopTopics, find_loop
from fblin_ros.bag.outages import MIN_GAP
from fblin_ros.bag.report import Analysis
from fblin_ros.params import CONTROLLERS, sampled_loop_from_params
from fblin_ros.params.spec import flatten

# -- parameters → A -------------------------------------------------------------------------------
def load_ros_params(path: str | Path) -> dict[str, dict[str, Any]]:
    """``{node_name: {param: value}}`` of a ROS 2 parameter file (nested keys dotted; a
    namespaced section ``robot1: {computed_torque: ...}`` is named by its node)."""
    path = Path(path)
    try:
        data = yaml.safe_load(path.read_text())
    except OSError as exc:
        raise FileNotFoundError(f"cannot read the parameter file {path}: {exc}") from None
    except yaml.YAMLError as exc:
        raise ValueError(f"{path} is not YAML: {exc}") from None
    if not isinstance(data, dict):
        raise ValueError(f"{path}: a ROS parameter file maps node names to ros__parameters")
    out: dict[str, dict[str, Any]] = {}

    def walk(d: dict, ns: str) -> None:
        for k, v in d.items():
            if not isinstance(v, dict):
                continue
            if "ros__parameters" in v:
                out[(ns + "/" + k).strip("/").split("/")[-1]] = flatten(v["ros__parameters"] or {})
            else:
                walk(v, ns + "/" + k)

    walk(data, "")
    return out


def controller_section(params: dict[str, dict[str, Any]], controller: str | None
                       ) -> tuple[str, dict[str, Any]] | None:
    """``(node, values)`` of the controller section: the one the bag's telemetry namespace names,
    else the only controller section of the file; wildcard (``/**``) values apply to it too."""
    names = [n for n in params if n in CONTROLLERS]
    if controller in names:
        node = controller
    elif len(names) == 1:
        node = names[0]
    else:
        return None
    return node, {**params.get("**", {}), **params[node]}


def _bag_params_file(bag: Path) -> Path | None:
    """``params.yaml`` in the bag directory, or ``custom_data: params_file`` of its metadata."""
    if bag.is_dir():
        candidate = bag / "params.yaml"
        if candidate.is_file():
            return candidate
        meta = bag / "metadata.yaml"
        if meta.is_file():
            try:
                info = yaml.safe_load(meta.read_text())["rosbag2_bagfile_information"]
                ref = (info.get("custom_data") or {}).get("params_file")
            except (yaml.YAMLError, KeyError, TypeError, AttributeError):
                ref = None
            if ref:
                path = Path(ref) if Path(ref).is_absolute() else bag / ref
                if path.is_file():
                    return path
    return None


def closed_loop_provider(params_file: str | Path | None, bag: Path, notes: list[str]):
    """A ``closed_loop(roles, names)`` callback for :func:`analyze_bag`: the sampled loop (``A``
    and hold) of the controller the params file configures, built by the same builder as the
    node."""
    path = Path(params_file) if params_file else _bag_params_file(bag)
    if path is None:
        return None, None
    params = load_ros_params(path)

    def provide(roles: LoopTopics, names: list[str]):
        found = controller_section(params, roles.controller)
        if found is None:
            notes.append(f"{path}: no controller gains found (no section of "
                         f"{sorted(CONTROLLERS)} for node {roles.controller!r})")
            return None
        node, values = found
        try:
            return sampled_loop_from_params(node, values, len(names))
        except (ValueError, FileNotFoundError) as exc:
            notes.append(f"{path}: the {node} section gives no closed loop: {exc}")
            return None

    def limits(roles: LoopTopics):
        found = controller_section(params, roles.controller)
        lim = None if found is None else found[1].get("effort_limits")
        return None if lim is None else list(np.atleast_1d(np.asarray(lim, dtype=float)))

    return provide, limits


def run_analysis(bag: str | Path, params_file: str | Path | None = None, **kwargs
                 ) -> tuple[Analysis, Any]:
    bag = Path(bag)
    if not bag.exists():
        raise FileNotFoundError(f"no bag at {bag}")
    notes: list[str] = []
    provide, limits = closed_loop_provider(params_file, bag, notes)
    analysis = analyze_bag(bag, closed_loop=provide, **kwargs)
    if analysis.roles.get("error") is None and analysis.roles.get("state") and params_file:
        # no telemetry recorded: compute it offline from the recorded states and the controller
        import tempfile

        from fblin_ros.ros.replay import synthesize_telemetry

        original = analysis
        with tempfile.TemporaryDirectory() as tmp:
            try:
                derived = synthesize_telemetry(bag, params_file, Path(tmp) / "telemetry",
                                               node=kwargs.get("controller"))
            except (ImportError, ValueError, FileNotFoundError) as exc:
                notes.append(f"no error telemetry, and it could not be computed offline: {exc}")
            else:
                analysis = analyze_bag(derived, closed_loop=provide, **kwargs)
                analysis.bag = original.bag
                analysis.read = original.read
                derived_topics = analysis.topics
                analysis.topics = original.topics  # rates and gaps of what was recorded
                computed = sorted(t for t in derived_topics if t not in original.topics)
                analysis.missing = [m for m in original.missing if "telemetry" not in m]
                notes.append(f"error telemetry computed offline: the recorded states replayed "
                             f"through the controller of {params_file} ({', '.join(computed)})")
    analysis.notes.extend(notes)
    _model_input_names(analysis, params_file, bag)
    _attribute(analysis, params_file, bag)
    lim = None
    if limits is not None:
        lim = limits(find_loop({k: v.type for k, v in analysis.topics.items()},
                               kwargs.get("loop"), kwargs.get("controller")))
    return analysis, lim


def _attribute(analysis: Analysis, params_file: str | Path | None, bag: Path) -> None:
    """A computed-torque bag: its error's gap from ``expm(A t) z0`` split into the sampling's
    and the model's (:mod:`fblin_ros.bag.attribution`); the adaptive node's estimate, first and
    last."""
    from fblin_ros.bag.attribution import attribute, estimate_summary

    if analysis.controller and bag.exists():
        analysis.estimate = estimate_summary(bag, analysis.controller)
    path = Path(params_file) if params_file else _bag_params_file(bag)
    if path is None or not analysis.outputs or analysis.hold is None:
        return
    found = controller_section(load_ros_params(path), analysis.controller)
    if found is None or found[0] != "computed_torque":
        return
    changed = "live parameter changes" if analysis.parameter_changes else (
        "outages or restarts of the error telemetry" if analysis.outages else None)
    if changed:
        analysis.notes.append(f"no attribution of the error to sampling or model: the bag has "
                              f"{changed}, which a replay of the params file does not have")
        return
    gap, why = attribute(analysis.series, analysis.sample_period, analysis.duration, found[1])
    analysis.model_gap = gap
    if why is not None:
        analysis.notes.append(f"no attribution of the error to sampling or model: {why}")


def _model_input_names(analysis: Analysis, params_file: str | Path | None, bag: Path) -> None:
    """A symbolic model's inputs under the names its model file gives them (``V``, not
    ``u0``), when the bag's parameters name the model file and it is on this machine."""
    generic = [f"u{j}" for j in range(len(analysis.inputs))]
    if analysis.loop != "model" or not analysis.inputs or [
            i.name for i in analysis.inputs] != generic:
        return
    path = Path(params_file) if params_file else _bag_params_file(bag)
    try:
        from fblin_ros.params.model import model_from

        _, section = controller_section(load_ros_params(path), "model_controller")
        names = [str(s) for s in model_from(section).inputs]
    except (ValueError, TypeError, KeyError, OSError):
        return  # no params, no model file here, a model that no longer loads: u0… stay
    if len(names) == len(analysis.inputs):
        for i, name in zip(analysis.inputs, names):
            i.name = name


# -- analyze --------------------------------------------------------------------------------------
def _positive(text: str) -> float:
    """An argparse type: a finite number > 0."""
    try:
        value = float(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"not a number: {text!r}") from None
    if not (value > 0 and np.isfinite(value)):
        raise argparse.ArgumentTypeError(f"must be a finite number > 0, got {text}")
    return value


def _common(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("--loop", choices=list(CONTRACTS_BY_NAME),
                        help="the loop contract (default: detected from the topics)")
    parser.add_argument("--controller", help="controller node whose telemetry to use "
                        "(default: the only one recorded)")
    parser.add_argument("--settle-fraction", type=float, default=0.02,
                        help="settling band as a fraction of |e(t0)| (default 0.02)")
    parser.add_argument("--settle-abs", type=float, default=1e-3,
                        help="smallest settling band, in output units (default 1e-3)")
    parser.add_argument("--outage", type=_positive, default=MIN_GAP, metavar="SECONDS",
                        help="shortest silence of the error telemetry marked as an outage "
                        f"(at least 10 of its periods; default {MIN_GAP:g} s)")
    parser.add_argument("--json", nargs="?", const="-", metavar="FILE",
                        help="write the metrics as JSON to FILE (no FILE or '-': stdout)")
    parser.add_argument("--no-progress", action="store_true", help="no progress bar")


def add_analyze_arguments(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("bag", help="bag directory or .mcap file")
    parser.add_argument("--params", metavar="FILE", help="the controller's ROS parameter file "
                        "(gains → A for the expm(A t) z0 prediction)")
    parser.add_argument("--plots", metavar="DIR", help="write PNG plots into DIR")
    _common(parser)


def _kwargs(args) -> dict[str, Any]:
    return dict(loop=args.loop, controller=args.controller, settle_fraction=args.settle_fraction,
                settle_abs=args.settle_abs, outage_min=args.outage,
                progress=not args.no_progress and sys.stderr.isatty())


def _emit_json(target: str | None, payload: Any) -> None:
    if not target:
        return
    text = json.dumps(payload, indent=2, allow_nan=False)
    if target == "-":
        print(text)
    else:
        Path(target).write_text(text + "\n")


def analyze_main(args: argparse.Namespace) -> int:
    analysis, limits = run_analysis(args.bag, args.params, **_kwargs(args))
    if args.json != "-":
        print(analysis.markdown())
    if args.plots:
        from fblin_ros.bag.plots import plot_analysis

        for path in plot_analysis(analysis, args.plots, effort_limits=limits):
            if args.json != "-":
                print(f"wrote {path}")
    _emit_json(args.json, analysis.to_dict())
    return 0 if analysis.outputs else 1


# -- compare --------------------------------------------------------------------------------------
COMPARED = (("rms_error", "RMS error"), ("max_error", "max error"),
            ("final_error", "final error"), ("settling_time", "settling time [s]"),
            ("rms_effort", "RMS effort"), ("max_effort", "max effort"),
            ("effort_integral", "∫u² dt"), ("prediction_fit", "prediction fit"))


def add_compare_arguments(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("bags", nargs="+", help="bag directories or .mcap files")
    parser.add_argument("--params", metavar="FILE", nargs="+",
                        help="one parameter file for all bags, or one per bag")
    _common(parser)


def compare_table(analyses: list[Analysis]) -> str:
    """Markdown: one row per (output, metric), one column per bag."""
    heads = [Path(a.bag).name for a in analyses]
    lines = ["| output | metric | " + " | ".join(heads) + " |",
             "|---|---|" + "---|" * len(heads)]
    outputs = []
    for a in analyses:
        for o in a.outputs:
            if o.name not in outputs:
                outputs.append(o.name)
    for name in outputs:
        for attr, label in COMPARED:
            cells = []
            for a in analyses:
                o = next((x for x in a.outputs if x.name == name), None)
                v = None if o is None else getattr(o, attr)
                if attr == "settling_time" and o is not None and v is None:
                    cells.append("not settled")
                else:
                    cells.append("—" if v is None else f"{v:.4g}")
            lines.append(f"| {name} | {label} | " + " | ".join(cells) + " |")
    for a in analyses:
        if a.flags and any(v > 0 for v in a.flags.seconds.values()):
            flags = ", ".join(f"{k} {v:.3f} s" for k, v in a.flags.seconds.items() if v > 0)
            lines.append(f"\n{Path(a.bag).name}: {flags}")
    return "\n".join(lines) + "\n"


def compare_main(args: argparse.Namespace) -> int:
    params = args.params or [None]
    if len(params) not in (1, len(args.bags)):
        raise ValueError(f"--params takes one file or one per bag ({len(args.bags)}), "
                         f"got {len(params)}")
    if len(params) == 1:
        params = params * len(args.bags)
    analyses = [run_analysis(b, p, **_kwargs(args))[0] for b, p in zip(args.bags, params)]
    if args.json != "-":
        print(compare_table(analyses))
        for a in analyses:
            for note in a.notes + [f"missing: {m}" for m in a.missing]:
                print(f"- {Path(a.bag).name}: {note}")
    _emit_json(args.json, [a.to_dict() for a in analyses])
    return 0 if all(a.outputs for a in analyses) else 1


# `fblin analyze` / `fblin compare` dispatch to the functions above (cli.COMMANDS).
add_arguments = add_analyze_arguments
main = analyze_main
