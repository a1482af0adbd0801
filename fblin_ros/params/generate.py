"""``fblin config URDF``: a complete, commented params file for computed torque on any fixed-base
URDF, which ``fblin run FILE`` runs as it is.

The file has the three sections a run needs (``manipulator_sim``, ``computed_torque``,
``recorder``) and says in its comments what was read from the URDF and what was checked:

* the joints (URDF order; revolute, continuous, prismatic; mimic joints and whom they follow), their
  position and effort limits, damping ``D`` and friction ``F``;
* the gains ``k_p = ω_n²``, ``k_d = 2 ζ ω_n`` and the eigenvalues of ``A`` (Hurwitz, (10));
* the sampled-data check at the sim step ``dt`` with the command held between samples: ``k_d·dt``,
  each joint's damping rate ``D_ii/M_ii`` at the start pose (the URDF's inertia) and the spectral
  radius of its sampled error map (:func:`~fblin_ros.laws.computed_torque.sampled_spectral_radius`,
  must be < 1), and the RK4 step against the dissipation
  (:func:`~fblin_ros.params.manipulator.check_integration_step`);
* a start pose and a sinusoidal reference inside the position limits (checked by the builder the
  node calls), and the offline run of exactly these sections (``sim.py``'s sampled loop through
  the same builders): the tracking error and the peak torque against the effort limits.

A URDF that cannot be used (missing, floating or planar joints, …) gives one sentence and exit
status 2.
"""
from __future__ import annotations

import argparse
import sys
from collections.abc import Sequence
from pathlib import Path

import numpy as np
import yaml

from fblin_ros.laws.computed_torque import joint_gains, sampled_spectral_radius
from fblin_ros.params.common import SIM_NODE_PARAMS
from fblin_ros.params.manipulator import (check_integration_step, computed_torque_from_params,
                                          dissipation_rates, manipulator_initial_state,
                                          manipulator_plant_from_params, stable_sim_step)
from fblin_ros.params.spec import resolve
from fblin_ros.plants.manipulator import ManipulatorModel, ModelError
from fblin_ros.sim import SETTLE_ABS, SETTLE_FRACTION
from fblin_ros import topics

#: defaults of the generated file
NATURAL_FREQUENCY, DAMPING_RATIO = 10.0, 1.0  # [rad/s], ζ
DT, DURATION = 1e-3, 5.0  # [s]
#: reference amplitude [rad] (prismatic: a fifth of the half-range) and frequency [Hz]
AMPLITUDE, FREQUENCY = 0.2, 0.2


def _float(v: float, digits: int = 6) -> str:
    """A YAML float that rcl reads as a double (``0.0``, not ``0``: a list must not mix types)."""
    text = f"{float(v):.{digits}g}"
    return text if any(c in text for c in ".en") else text + ".0"


def _fmt(values: Sequence[float], digits: int = 6) -> str:
    return "[" + ", ".join(_float(v, digits) for v in values) + "]"


def start_pose(model: ManipulatorModel) -> np.ndarray:
    """A configuration inside the position limits: the middle of each joint's range (0 for a
    joint without limits, or when 0 is within them and the range spans more than 2π)."""
    lo, hi = model.limits.position_lower, model.limits.position_upper
    q = np.zeros(model.n)
    for i in range(model.n):
        if np.isfinite(lo[i]) and np.isfinite(hi[i]):
            wide = hi[i] - lo[i] >= 2 * np.pi and lo[i] <= 0.0 <= hi[i]
            q[i] = 0.0 if wide else 0.5 * (lo[i] + hi[i])
        elif np.isfinite(lo[i]):
            q[i] = lo[i] + 1.0
        elif np.isfinite(hi[i]):
            q[i] = hi[i] - 1.0
    return q


def reference_amplitude(model: ManipulatorModel, offset: np.ndarray) -> np.ndarray:
    """Per joint, an amplitude that keeps ``offset ± amplitude`` inside the limits with a margin
    of a fifth of the room left (revolute/continuous: at most :data:`AMPLITUDE` rad)."""
    lo, hi = model.limits.position_lower, model.limits.position_upper
    room = np.minimum(offset - lo, hi - offset)  # inf without limits
    cap = np.array([AMPLITUDE if k != "prismatic" else np.inf for k in model.kinds])
    return np.minimum(cap, 0.8 * room)


def generate(urdf: str | Path, *, joints: Sequence[str] | None = None,
             natural_frequency: float = NATURAL_FREQUENCY, damping: float = DAMPING_RATIO,
             dt: float = DT, duration: float = DURATION, check_run: bool = True) -> str:
    """The params file's text for ``urdf`` (see the module docstring); raises ``ValueError``
    (``ModelError``, ``GainError`` included) or ``FileNotFoundError`` with the reason."""
    path = Path(urdf).expanduser()
    if not path.is_file():
        raise FileNotFoundError(f"URDF file not found: {urdf}")
    path = path.resolve()
    check_urdf_xml(path)  # before urdfdom, which prints its parser's errors to stderr itself
    model = ManipulatorModel.from_urdf(path)
    names = list(model.joint_names)
    order = list(joints) if joints else names
    model.joint_indices(order)  # unknown, repeated or mimic names: one sentence
    missing = [n for n in names if n not in order]
    if missing:
        raise ModelError(f"--joints leaves out {missing}: computed torque drives every joint of "
                         f"the URDF ({names}); list them all, in the order of the commands")
    gains = joint_gains(n=model.n, natural_frequency=natural_frequency, damping=damping,
                        names=tuple(names))
    kp, kd = float(gains.kp[0]), float(gains.kd[0])
    eig = np.unique(np.round(np.linalg.eigvals(gains.closed_loop_matrix()), 4))

    q0 = start_pose(model)
    amp = reference_amplitude(model, q0)
    x_start = q0 + 0.25 * amp  # off the reference by a quarter amplitude, inside the limits
    M = model.mass_matrix(x_start)
    sim_dt = stable_sim_step(model, x_start, dt)  # RK4 sub-steps for stiffly damped links
    check_integration_step(model, x_start, sim_dt)
    rates = model.damping / np.diag(M)
    worst_rate = float(np.max(dissipation_rates(model, x_start)))
    rho = [sampled_spectral_radius(kp, kd, dt, r) for r in rates]
    rho_cont = float(np.exp(np.max(np.linalg.eigvals(gains.closed_loop_matrix()).real) * dt))
    if max(rho) >= 1.0:
        worst = names[int(np.argmax(rho))]
        raise ModelError(f"the sampled loop at dt = {dt:g} s is unstable on joint '{worst}' "
                         f"(spectral radius {max(rho):.4f} ≥ 1): lower --natural-frequency")

    sim = {"urdf": str(path), "mode": "lockstep", "dt": sim_dt, "publish_period": dt,
           "duration": duration, "initial_positions": x_start.tolist()}
    ctl = {"urdf": str(path), "joints": order, "natural_frequency": [natural_frequency],
           "damping": [damping],
           "reference": {"type": "sinusoid", "offset": q0.tolist(), "amplitude": amp.tolist(),
                         "frequency": [FREQUENCY]}}
    check = ""
    if check_run:
        check = _offline_check(sim, ctl, model, natural_frequency=natural_frequency,
                               damping=damping, dt=dt)

    wrap = [k == "continuous" for k in model.kinds]
    lines = [
        f"# Computed torque on {path.name} — written by `fblin config`; run it as it is:",
        "#     fblin run THIS_FILE        (sim + controller + recorder, lockstep, a bag in bags/)",
        "# or per node: ros2 run fblin_ros <section> --ros-args --params-file THIS_FILE",
        "#",
        f"# Joints read from the URDF ({model.n} coordinates, URDF order):",
    ]
    unit = {"prismatic": ("m", "N", "N·s/m")}
    for i, name in enumerate(names):
        u_pos, u_eff, u_d = unit.get(model.kinds[i], ("rad", "N·m", "N·m·s/rad"))
        lo, hi = model.limits.position_lower[i], model.limits.position_upper[i]
        span = "no position limits" if not np.isfinite(lo) and not np.isfinite(hi) else (
            f"[{lo:.4g}, {hi:.4g}] {u_pos}")
        lines.append(f"#   {name}: {model.kinds[i]}, {span}, |u| <= "
                     f"{model.limits.effort[i]:.4g} {u_eff}, damping D = "
                     f"{model.damping[i]:.4g} {u_d}, friction F = {model.coulomb[i]:.4g} {u_eff},"
                     f" M_ii = {M[i, i]:.4g} at the start pose")
    for name, (followed, k, off) in model.mimic_joints.items():
        lines.append(f"#   {name}: mimics {followed} (x{k:g} {off:+g}) — no coordinate of its "
                     "own; its damping/friction are reflected onto the joint it follows")
    lines += [
        "#",
        f"# Gains: ω_n = {natural_frequency:g} rad/s, ζ = {damping:g} per joint → k_p = {kp:.6g} "
        f"1/s², k_d = {kd:.6g} 1/s; A = [[0, I], [-k_p, -k_d]] is Hurwitz, eigenvalues "
        f"{[complex(e) if abs(e.imag) > 0 else float(e.real) for e in eig]}.",
        f"# Sampled-data check at dt = {dt:g} s, the command held between samples: k_d·dt = "
        f"{kd * dt:.4g} (< 2), k_p·dt = {kp * dt:.4g} (< 2 k_d = {2 * kd:.4g});",
        "#   the damping rate D_ii/M_ii at the URDF's inertia and the spectral radius of each "
        "joint's sampled error map",
        f"#   (< 1 is stable; the continuous loop's own figure is {rho_cont:.6f}):",
    ]
    for i, name in enumerate(names):
        lines.append(f"#     {name}: D/M = {rates[i]:.4g} 1/s, dt·D/M = {dt * rates[i]:.3g}, "
                     f"ρ = {rho[i]:.6f}")
    lines.append(
        f"# RK4 step of the sim: dt = {sim_dt:.4g} s ({int(round(dt / sim_dt))} per control "
        f"period; the stiffest joint's rate {worst_rate:.4g} 1/s needs rate·dt <= 2)")
    lines += [
        "# The URDF's damping D q̇ is cancelled by the law and simulated by the sim. Coulomb",
        "# friction is off on both sides; `friction: coulomb` (sim) and `friction_compensation:",
        "# coulomb` (controller) turn it on as F tanh(q̇/w): stiction at q̇ = 0 is not cancelled.",
    ]
    if check:
        lines += check.splitlines()
    lines += [
        "",
        "manipulator_sim:",
        "  ros__parameters:",
        f"    urdf: {path}",
        "    mode: lockstep                      # lockstep (deterministic) | realtime",
        f"    dt: {_float(sim_dt)}                          # RK4 step [s]",
        f"    publish_period: {_float(dt)}              # joint_states period = the control period [s]",
        f"    duration: {_float(duration)}                       # sim time [s]; 0 runs until stopped",
        "    wait_for_subscribers: 1             # the controller (the recorder: below)",
        "    wait_for_recorder: /recorder/status # the bag starts with the run",
        f"    initial_positions: {_fmt(x_start)}   # the start pose [rad | m], URDF order",
        "    effort_limit: true                  # clip torques at the URDF's effort limits",
        "    friction: none                      # none | coulomb (F tanh(q̇/w))",
        "computed_torque:",
        "  ros__parameters:",
        f"    urdf: {path}",
        f"    joints: {_fmt_names(order)}   # command order of effort_controller/commands",
        f"    natural_frequency: [{_float(natural_frequency)}]            # ω_n [rad/s]: k_p = ω_n², "
        "k_d = 2 ζ ω_n",
        f"    damping: [{_float(damping)}]                       # ζ",
        f"    wrap: {_fmt_bools(wrap)}   # per joint: error wrapped to (-π, π] (continuous joints)",
        "    friction_compensation: none         # none | coulomb",
        "    safe_mode: hold                     # bad or stale state: N(q) + brake | gravity | zero",
        "    reference:                          # inside the position limits (checked at start)",
        "      type: sinusoid                    # sinusoid | setpoint | quintic",
        f"      offset: {_fmt(q0)}   # [rad | m]",
        f"      amplitude: {_fmt(amp)}",
        f"      frequency: [{_float(FREQUENCY)}]                # [Hz]",
        "recorder:",
        "  ros__parameters:",
        f"    topics: [/{topics.JOINT_STATES}, /{topics.EFFORT_COMMANDS}, "
        "/computed_torque/reference, /computed_torque/error]",
        "    types:                              # known up front: subscribed before the run",
        f"      - /{topics.JOINT_STATES}:{topics.JOINT_STATE_TYPE}",
        f"      - /{topics.EFFORT_COMMANDS}:{topics.FLOAT_ARRAY_TYPE}",
        f"      - /computed_torque/reference:{topics.JOINT_TRAJECTORY_TYPE}",
        f"      - /computed_torque/error:{topics.JOINT_STATE_TYPE}",
        "    record_clock: true",
        "    record_diagnostics: true",
        "",
    ]
    text = "\n".join(lines)
    doc = yaml.safe_load(text)  # the file must read back as the sections it was built from
    computed_torque_from_params(doc["computed_torque"]["ros__parameters"])
    return text


def check_urdf_xml(path: Path) -> None:
    """``ModelError`` in one sentence when ``path`` is not XML or its root is not ``<robot>``."""
    import xml.etree.ElementTree as ET

    try:
        root = ET.parse(path).getroot()
    except ET.ParseError as exc:
        raise ModelError(f"{path} is not a URDF: it is not XML ({exc})") from None
    if root.tag != "robot":
        raise ModelError(f"{path} is not a URDF: its root element is <{root.tag}>, not <robot>")


def _fmt_names(names: Sequence[str]) -> str:
    return "[" + ", ".join(names) + "]"


def _fmt_bools(values: Sequence[bool]) -> str:
    return "[" + ", ".join("true" if v else "false" for v in values) + "]"


#: how far the offline check looks for a natural frequency that settles every joint
_SETTLE_SEARCH = (1.5, 2.0, 3.0, 4.0)


def _offline_run(sim: dict, ctl: dict):
    """sim.py's sampled loop of these sections at the control period the file sets (the sim's
    ``publish_period``; the RK4 at ``dt`` in between), one sample per control step — the steps a
    lockstep ``fblin run`` records."""
    from fblin_ros.sim import simulate

    controller = computed_torque_from_params(ctl)
    plant = manipulator_plant_from_params(sim)
    sp = resolve(SIM_NODE_PARAMS, sim)
    ratio = int(round(sp["publish_period"] / sp["dt"]))
    return simulate(plant=plant, controller=controller, x0=manipulator_initial_state(sim, plant),
                    t_final=sim["duration"], dt=sp["dt"], mode="sampled",
                    control_period=sp["publish_period"], record_every=ratio)


def _unsettled(run, n: int) -> np.ndarray:
    """Indices of the joints whose final error lies outside the analysis's settling band."""
    e = run.error[:, :n]
    band = np.maximum(SETTLE_ABS, SETTLE_FRACTION * np.abs(e[0]))
    return np.flatnonzero(np.abs(e[-1]) > band)


def _offline_check(sim: dict, ctl: dict, model: ManipulatorModel, *,
                   natural_frequency: float = NATURAL_FREQUENCY, damping: float = DAMPING_RATIO,
                   dt: float = DT) -> str:
    """The comment block of the offline run of these sections (``sim.py``, sampled loop at the
    control period): the figure ``fblin run`` then records, and a warning naming any joint that
    does not settle, with the natural frequency that would settle them all."""
    run = _offline_run(sim, ctl)
    n = model.n
    if not run.ok:
        return f"# Offline run of these sections: it failed ({run.message})."
    settled = run.t >= run.t[-1] - 1.0
    e_end = float(np.max(np.abs(run.error[settled, :n])))
    peak = np.max(np.abs(run.u), axis=0)
    ratio = peak / model.limits.effort
    worst = int(np.argmax(ratio))
    out = [f"# Offline run of these sections ({sim['duration']:g} s, sim.py's sampled loop at the "
           f"control period {sim['publish_period']:g} s through the nodes' builders): max |e| over "
           f"the last second {e_end:.3g}; peak |u| / effort limit: {_fmt(ratio, 3)}."]
    if ratio[worst] >= 1.0:
        out.append(f"# WARNING: joint '{model.joint_names[worst]}' saturates (peak "
                   f"{peak[worst]:.4g} > {model.limits.effort[worst]:.4g}): lower the gains or "
                   "the reference amplitude.")
    bad = _unsettled(run, n)
    if bad.size:
        names = [model.joint_names[i] for i in bad]
        finals = ", ".join(f"{model.joint_names[i]} {abs(run.error[-1, i]):.3g}" for i in bad)
        out.append(f"# WARNING: {', '.join(repr(j) for j in names)} "
                   f"{'does' if len(names) == 1 else 'do'} not settle: the final error ({finals}) "
                   f"is outside the settling band max({SETTLE_ABS:g}, {SETTLE_FRACTION:g}·|e(0)|).")
        out.append("#   " + _settling_gain(sim, ctl, model, natural_frequency, damping, dt))
    return "\n".join(out)


def _settling_gain(sim: dict, ctl: dict, model: ManipulatorModel, natural_frequency: float,
                   damping: float, dt: float) -> str:
    """The smallest of a few larger natural frequencies whose sampled loop is stable and settles
    every joint in the offline run, as a sentence."""
    M = model.mass_matrix(np.asarray(sim["initial_positions"], float))
    rates = model.damping / np.diag(M)
    for factor in _SETTLE_SEARCH:
        wn = natural_frequency * factor
        g = joint_gains(n=model.n, natural_frequency=wn, damping=damping)
        kp, kd = float(g.kp[0]), float(g.kd[0])
        if max(sampled_spectral_radius(kp, kd, dt, r) for r in rates) >= 1.0:
            break
        run = _offline_run(sim, {**ctl, "natural_frequency": [wn]})
        if run.ok and not _unsettled(run, model.n).size:
            return (f"--natural-frequency {wn:g} settles every joint (sampled loop stable at "
                    f"dt = {dt:g} s).")
    return (f"no natural frequency up to {natural_frequency * _SETTLE_SEARCH[-1]:g} rad/s settles "
            "every joint with a stable sampled loop: lower the reference amplitude, or a shorter "
            "--dt.")


def add_arguments(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("urdf", metavar="URDF|MODEL", help="the robot's URDF, or a model file "
                        "(YAML: states, inputs, f, g, h) for model_controller + model_sim")
    parser.add_argument("-o", "--output", metavar="FILE",
                        help="write the params file to FILE (default: stdout)")
    parser.add_argument("--out", dest="output", help=argparse.SUPPRESS)  # the former spelling
    parser.add_argument("--joints", nargs="+", metavar="JOINT",
                        help="command order of the joints (default: URDF order; all of them)")
    parser.add_argument("--natural-frequency", type=float, default=NATURAL_FREQUENCY,
                        help="ω_n of every joint's error [rad/s] (default %(default)s)")
    parser.add_argument("--damping", type=float, default=DAMPING_RATIO,
                        help="ζ of every joint's error (default %(default)s)")
    parser.add_argument("--poles", type=float, nargs="+", metavar="P",
                        help="a model file: closed-loop poles [1/s], output-major (default "
                        "-3, -4, … per output)")
    parser.add_argument("--dt", type=float, help=f"control period [s] (default {DT:g}; a model "
                        "file: 0.002)")
    parser.add_argument("--duration", type=float, default=DURATION, help="sim time [s]")
    parser.add_argument("--no-check-run", action="store_true",
                        help="skip the offline run of the generated sections")


def main(args: argparse.Namespace) -> int:
    from fblin_ros.params.generate_model import CONTROL_PERIOD, generate_model, is_model_file

    if is_model_file(args.urdf):
        text = generate_model(args.urdf, poles=args.poles,
                              control_period=args.dt or CONTROL_PERIOD, duration=args.duration,
                              check_run=not args.no_check_run)
    else:
        text = generate(args.urdf, joints=args.joints, natural_frequency=args.natural_frequency,
                        damping=args.damping, dt=args.dt or DT, duration=args.duration,
                        check_run=not args.no_check_run)
    if args.output:
        out = Path(args.output)
        out.parent.mkdir(parents=True, exist_ok=True)
        out.write_text(text)
        print(f"wrote {out}: fblin run {out}", file=sys.stderr)
    else:
        sys.stdout.write(text)
    return 0
