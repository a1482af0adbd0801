"""``fblin config MODEL.yaml``: a params file for ``model_controller`` + ``model_sim`` (and the
recorder) on a model file of one's own, which ``fblin run FILE`` runs as it is.

Like the URDF path (:mod:`fblin_ros.params.generate`), the file says in its comments what was
derived and checked: the relative degrees, the closed-loop poles (``A`` Hurwitz by construction:
every pole real and negative), the sampled loop at the control period with the hold in use
(:func:`~fblin_ros.laws.sampled_loop.check_sampled_loop`, refused at a spectral radius ≥ 1 with
the scale of the poles that would hold), and the offline run of exactly these sections
(``sim.py``'s sampled loop through the nodes' builders): the error ``fblin run`` then records.
"""
from __future__ import annotations

from collections.abc import Sequence
from pathlib import Path

import numpy as np
import yaml

from fblin_ros.laws.gains import GainError
from fblin_ros.laws.sampled_loop import check_sampled_loop, sampled_loop_of
from fblin_ros.params.model import (MODEL_CONTROLLER_PARAMS, model_controller_from_params,
                                    model_derivation_from, model_initial_state,
                                    model_plant_from_params)
from fblin_ros.params.spec import resolve
from fblin_ros import topics

#: defaults: the control period [s] (the sim's RK4 runs two steps per period), the run [s], the
#: reference (offset from y(x*) [output units], sinusoid amplitude, frequency [Hz])
CONTROL_PERIOD, DURATION = 2e-3, 5.0
START_OFFSET, AMPLITUDE, FREQUENCY = 0.1, 0.1, 0.2


def default_poles(gamma: Sequence[int]) -> list[float]:
    """``γ_i`` distinct real poles per output, ``-3, -4, …`` [1/s], output-major."""
    return [-(3.0 + k) for g in gamma for k in range(g)]


def _float(v: float) -> str:
    text = f"{float(v):.6g}"
    return text if any(c in text for c in ".en") else text + ".0"


def _fmt(values) -> str:
    return "[" + ", ".join(_float(v) for v in values) + "]"


def is_model_file(path: str | Path) -> bool:
    """A YAML model file (``states``, ``inputs``, ``f``), not a URDF."""
    p = Path(path)
    if p.suffix.lower() not in (".yaml", ".yml") or not p.is_file():
        return False
    try:
        doc = yaml.safe_load(p.read_text())
    except yaml.YAMLError:
        return False
    return isinstance(doc, dict) and "states" in doc and "inputs" in doc


def generate_model(model: str | Path, *, poles: Sequence[float] | None = None,
                   control_period: float = CONTROL_PERIOD, duration: float = DURATION,
                   check_run: bool = True) -> str:
    """The params file's text for the model file ``model`` (see the module docstring); raises
    ``ValueError`` (``GainError`` included) or ``FileNotFoundError`` with the reason."""
    path = Path(model).expanduser()
    if not path.is_file():
        raise FileNotFoundError(f"model file not found: {model}")
    path = path.resolve()
    if not (control_period > 0 and np.isfinite(control_period)):
        raise ValueError(f"--dt must be a positive number of seconds, got {control_period}")
    # derived once; every controller below is built from this derivation, as the node builds it
    d = model_derivation_from(resolve(MODEL_CONTROLLER_PARAMS, {"model": str(path)}))
    gamma = list(d.gamma)
    p = len(gamma)
    poles = list(poles) if poles else default_poles(gamma)
    if any(not (v < 0) for v in poles):
        raise GainError(f"every pole must be real and negative (A Hurwitz), got {poles}")
    # y(x*): the error at x* against a zero reference, its position rows (z is output-major)
    sim = {"model": str(path)}
    x0 = model_initial_state(sim, model_plant_from_params(sim).model)
    probe = model_controller_from_params({"model": str(path), "poles": poles}, derivation=d)
    probe.reset(0.0, x0)
    z = np.asarray(probe.update(0.0, x0).error, float)
    rows = np.cumsum([0] + gamma[:-1])
    y0 = z[rows]
    offset = y0 + START_OFFSET  # the start off the reference by START_OFFSET
    ctl = {"model": str(path), "poles": [float(v) for v in poles],
           "reference": {"type": "sinusoid", "offset": offset.tolist(),
                         "amplitude": [AMPLITUDE] * p, "frequency": [FREQUENCY] * p,
                         "phase": [0.0] * p}}
    controller = model_controller_from_params(ctl, derivation=d)
    check = check_sampled_loop(sampled_loop_of(controller), [control_period])
    if not check.holds:
        raise GainError(f"the sampled loop cannot hold these poles: {check.describe()}; poles "
                        f"scaled by {check.scale:.3g} would hold (--poles "
                        f"{' '.join(_float(v * check.scale) for v in poles)})")
    sim_dt = control_period / 2.0
    sim = {"model": str(path), "mode": "lockstep", "dt": sim_dt,
           "publish_period": control_period, "duration": duration,
           "initial_state": x0.tolist()}
    eig = np.linalg.eigvals(controller.closed_loop_matrix)
    lines = [
        f"# The feedback-linearizing law of {path.name} — written by `fblin config`; run it as it "
        "is:",
        "#     fblin run THIS_FILE        (sim + controller + recorder, lockstep, a bag in bags/)",
        "# or per node: ros2 run fblin_ros <section> --ros-args --params-file THIS_FILE",
        "#",
        f"# Derived: states {list(controller.derivation.model.state_names)}, inputs "
        f"{[str(u) for u in controller.derivation.model.inputs]}, outputs "
        f"{list(controller.derivation.model.output_names)} of relative degrees {gamma}.",
        f"# Poles {poles} (output-major): A is Hurwitz, eigenvalues "
        f"{sorted(round(float(e.real), 4) for e in eig)}.",
        f"# Sampled loop at the control period, the command held between states: "
        f"{check.describe()}.",
        f"# The start x(0) = x* = {_fmt(x0)}; the reference starts {START_OFFSET:g} off y(x*) = "
        f"{_fmt(y0)}.",
    ]
    if check_run:
        lines += _offline_check(sim, ctl, gamma, d)
    lines += [
        "",
        "model_sim:",
        "  ros__parameters:",
        f"    model: {path}",
        "    mode: lockstep                    # lockstep (deterministic) | realtime",
        f"    dt: {_float(sim_dt)}                       # RK4 step [s]",
        f"    publish_period: {_float(control_period)}           # state period = the control "
        "period [s]",
        f"    duration: {_float(duration)}                     # sim time [s]; 0 runs until stopped",
        "    wait_for_subscribers: 1           # the controller (the recorder: below)",
        "    wait_for_recorder: /recorder/status   # the bag starts with the run",
        "    recorder_start_delay: 1.0         # [s]: the controller's telemetry matched too",
        f"    initial_state: {_fmt(x0)}",
        "model_controller:",
        "  ros__parameters:",
        f"    model: {path}",
        f"    poles: {_fmt(poles)}           # closed-loop poles [1/s], output-major",
        f"    control_period: {_float(control_period)}           # the sampled-loop check's period [s]",
        "    reference:",
        "      type: sinusoid                  # sinusoid | setpoint",
        f"      offset: {_fmt(offset)}",
        f"      amplitude: {_fmt([AMPLITUDE] * p)}",
        f"      frequency: {_fmt([FREQUENCY] * p)}             # [Hz]",
        f"      phase: {_fmt([0.0] * p)}",
        "recorder:",
        "  ros__parameters:",
        f"    topics: [/{topics.STATE}, /{topics.INPUT}, /model_controller/reference, "
        "/model_controller/error]",
        "    types:",
        f"      - /{topics.STATE}:{topics.FLOAT_ARRAY_TYPE}",
        f"      - /{topics.INPUT}:{topics.FLOAT_ARRAY_TYPE}",
        f"      - /model_controller/reference:{topics.FLOAT_ARRAY_TYPE}",
        f"      - /model_controller/error:{topics.FLOAT_ARRAY_TYPE}",
        "    record_clock: true",
        "    record_diagnostics: true",
        f"    subscribe_last: [/{topics.STATE}]   # the sim starts once every topic is "
        "recorded",
        "",
    ]
    text = "\n".join(lines)
    doc = yaml.safe_load(text)  # the file must read back as the sections it was built from
    model_controller_from_params(doc["model_controller"]["ros__parameters"], derivation=d)
    return text


def _offline_run(sim: dict, ctl: dict, derivation=None):
    """sim.py's sampled loop of these sections at the control period, one sample per step."""
    from fblin_ros.sim import simulate

    controller = model_controller_from_params(ctl, derivation=derivation)
    plant = model_plant_from_params(sim)
    ratio = int(round(sim["publish_period"] / sim["dt"]))
    return simulate(plant=plant, controller=controller,
                    x0=model_initial_state(sim, plant.model), t_final=sim["duration"],
                    dt=sim["dt"], mode="sampled", control_period=sim["publish_period"],
                    record_every=ratio)


def _offline_check(sim: dict, ctl: dict, gamma: Sequence[int], derivation) -> list[str]:
    run = _offline_run(sim, ctl, derivation)
    if not run.ok:
        return [f"# Offline run of these sections: it failed ({run.message})."]
    rows = np.cumsum([0] + list(gamma[:-1]))
    late = run.t >= run.t[-1] - 1.0
    e_end = float(np.max(np.abs(run.error[late][:, rows])))
    peak = np.max(np.abs(run.u), axis=0)
    return [f"# Offline run of these sections ({sim['duration']:g} s, sim.py's sampled loop at "
            f"the control period through the nodes' builders): max |e| over the last second "
            f"{e_end:.3g}; peak |u| {_fmt(peak)}."]
