"""``fblin identify BAG``: an arm's dynamic parameters from a recorded identification run,
written as a corrected URDF that ``computed_torque`` and ``manipulator_sim`` load.

The nominal model is ``--urdf``, else the ``urdf`` of the ``computed_torque`` section of the
bag's own ``params.yaml`` (``fblin run`` copies it there). The report (fit residual per joint,
condition number, standard errors, what is not identifiable and why) is printed and written
beside the URDF. On any refusal nothing is written and the exit status is 2.
"""
from __future__ import annotations

import argparse
from pathlib import Path

import yaml

from fblin_ros.identify.bag import EFFORT_TIMINGS, samples_from_bag
from fblin_ros.identify.core import DEFAULT_CUTOFF, IdentificationError, identify
from fblin_ros.identify.urdf import identified_urdf, write_text
from fblin_ros.paths import resolve_path
from fblin_ros.plants.inertial import FRICTION_TERMS
from fblin_ros.plants.manipulator import ManipulatorModel


def add_arguments(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("bag", help="the run directory (or .mcap) of the identification run")
    parser.add_argument("--urdf", help="the nominal URDF (default: the computed_torque urdf of "
                        "the bag's params.yaml)")
    parser.add_argument("-o", "--output", metavar="FILE", help="the corrected URDF to write "
                        "(default: BAG/identified.urdf); the report goes beside it (.txt)")
    parser.add_argument("--friction", default="viscous", choices=FRICTION_TERMS,
                        help="friction identified per joint (default viscous)")
    parser.add_argument("--cutoff", type=float, default=DEFAULT_CUTOFF,
                        help="zero-phase low-pass cut-off for the positions before "
                        f"differentiating [Hz] (default {DEFAULT_CUTOFF:g}; above the "
                        "excitation's highest harmonic)")
    parser.add_argument("--fit-cutoff", type=float, default=None,
                        help="zero-phase low-pass applied alike to the regressor and the "
                        "efforts before the fit [Hz] (default 0.4 x --cutoff; no bias however "
                        "low, lower filters out more noise and more signal)")
    parser.add_argument("--joint-states", default="/joint_states",
                        help="the JointState topic (default /joint_states)")
    parser.add_argument("--effort-timing", default="held", choices=EFFORT_TIMINGS,
                        help="held: effort is the torque of the step that ended at the stamp "
                        "(manipulator_sim); stamp: measured at the stamp (a robot driver)")
    parser.add_argument("--gravity", type=float, default=None,
                        help="gravity of the model [m/s²] (default: params.yaml's, else 9.81)")
    # a mobile base instead of an arm (fblin_ros.bag.base_identify)
    base = parser.add_argument_group("a mobile base (--base)")
    base.add_argument("--base", action="store_true",
                      help="identify a mobile base's tau_v, tau_w (and speed scales) from /odom "
                      "and /cmd_vel instead; -o FILE writes the unicycle_controller base.* "
                      "parameters")
    base.add_argument("--odom", default="/odom", help="--base: the Odometry topic")
    base.add_argument("--cmd-vel", default="/cmd_vel",
                      help="--base: the Twist or TwistStamped command topic")
    base.add_argument("--max-accel", type=float, default=float("inf"),
                      help="--base: the base's linear.x.max_acceleration [m/s²] (default none)")
    base.add_argument("--max-angular-accel", type=float, default=float("inf"),
                      help="--base: the base's angular.z.max_acceleration [rad/s²]")


def _nominal(args) -> ManipulatorModel:
    bag = Path(args.bag)
    gravity = args.gravity
    urdf = args.urdf
    params = bag / "params.yaml" if bag.is_dir() else None
    if urdf is None or gravity is None:
        section = {}
        if params is not None and params.is_file():
            doc = yaml.safe_load(params.read_text()) or {}
            for node in doc.values():
                values = (node or {}).get("ros__parameters", {}) if isinstance(node, dict) else {}
                if values.get("urdf"):
                    section = values
                    if "law" in values or "kp" in values or "natural_frequency" in values:
                        break  # the controller's section first
        if urdf is None:
            urdf = section.get("urdf")
            if not urdf:
                raise IdentificationError(
                    f"no nominal URDF: give --urdf, or identify a bag recorded by `fblin run` "
                    f"(its params.yaml names the urdf); looked for {params}")
        if gravity is None:
            gravity = float(section.get("gravity", 9.81))
    return ManipulatorModel.from_urdf(resolve_path(urdf, what="URDF"), gravity=gravity)


def main(args: argparse.Namespace) -> int:
    if getattr(args, "base", False):
        from fblin_ros.bag.base_identify import main as identify_base

        return identify_base(args)
    try:
        model = _nominal(args)
        samples = samples_from_bag(args.bag, model.joint_names, topic=args.joint_states,
                                   effort_timing=args.effort_timing)
        result = identify(model, samples, friction=args.friction, cutoff=args.cutoff,
                          fit_cutoff=args.fit_cutoff)
        text = identified_urdf(model.source, result.regressor, result.pi)
    except IdentificationError as exc:
        print(f"fblin identify: {exc}\nnothing was written.")
        return 2
    bag = Path(args.bag)
    out = Path(args.output) if args.output else (bag if bag.is_dir() else bag.parent) / \
        "identified.urdf"
    report = result.report()
    write_text(out, text)
    write_text(out.with_suffix(".txt"), report + "\n")
    print(report)
    print(f"wrote {out} (urdf: for computed_torque and manipulator_sim) and "
          f"{out.with_suffix('.txt')}")
    return 0
