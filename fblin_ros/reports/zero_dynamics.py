"""``fblin zero-dynamics``: for each PFL demo config, its zero dynamics, eigenvalues and verdict.

A demo config (``config/<name>.yaml``) holds the ``manipulator_sim`` and ``pfl_controller``
sections the ROS nodes read; :func:`load_demo` builds the plant, the controller and the initial
state from them with the builders the nodes call (:func:`~fblin_ros.params.manipulator.
pfl_from_params`, :func:`~fblin_ros.params.manipulator.manipulator_plant_from_params`,
:func:`~fblin_ros.params.manipulator.manipulator_initial_state`), so ``sim.py``, the tests, this
report and the nodes run one description.

The zero dynamics is analysed at the setpoint ``y_d = reference.offset`` (Theorem 1 needs an
equilibrium for all ``t``: a sinusoid's mean, not the moving reference), at the equilibrium
nearest the sim's initial internal coordinates (at rest).
"""
from __future__ import annotations

import argparse
import json
from dataclasses import dataclass
from pathlib import Path

import numpy as np
import yaml

from fblin_ros.laws.joint_split import COLLOCATED, NONCOLLOCATED
from fblin_ros.laws.partial import PFLController
from fblin_ros.laws.zero_dynamics import (InternalDynamics, ZeroDynamicsAnalysis, classify,
                                          find_equilibrium)
from fblin_ros.params.common import SIM_NODE_PARAMS
from fblin_ros.params.manipulator import (PFL_PARAMS, manipulator_initial_state,
                                          manipulator_plant_from_params, pfl_from_params)
from fblin_ros.params.spec import resolve
from fblin_ros.paths import resolve_params_file
from fblin_ros.plants.manipulator import ManipulatorPlant

#: The PFL demo configs, in the order the report prints them.
DEMOS = ("acrobot_collocated", "pendubot_collocated", "cart_pole_collocated",
         "cart_pole_noncollocated")
SIM_SECTION = "manipulator_sim"
CONTROLLER_SECTION = "pfl_controller"


@dataclass
class PFLDemo:
    """One PFL demo, built from its config without ROS.

    Attributes
    ----------
    name : str
    plant : ManipulatorPlant
        The simulated robot (pinocchio on the sim section's URDF, passive joints unactuated).
    controller : PFLController
        Built from the controller section (pinocchio on its URDF).
    x0 : ndarray, shape (2n,)
        Initial ``(q, q̇)`` of the sim section.
    duration, dt : float
        Sim time and RK4 step of the sim section [s].
    setpoint : ndarray, shape (p,)
        ``reference.offset`` for each output joint [rad or m]: where the zero dynamics is analysed.
    """

    name: str
    plant: ManipulatorPlant
    controller: PFLController
    x0: np.ndarray
    duration: float
    dt: float
    setpoint: np.ndarray

    def internal_dynamics(self, reference=None) -> InternalDynamics:
        """``w(z, η, t)`` for the controller's reference, or ``reference`` (an array: setpoint)."""
        c = self.controller
        return InternalDynamics(c.model, c.split, c.mode, c.gains,
                                c.reference if reference is None else reference,
                                c.coupling_threshold)

    def analyze(self, near: np.ndarray | None = None
                ) -> tuple[InternalDynamics, ZeroDynamicsAnalysis]:
        """The zero dynamics at the setpoint and its Theorem 1 verdict, at the equilibrium
        nearest ``near`` (internal joint positions; default the sim's initial ones), at rest."""
        w = self.internal_dynamics(self.setpoint)
        start = self.x0[w.internal] if near is None else np.asarray(near, dtype=float)
        if start.shape != (w.internal.size,):
            raise ValueError(f"{self.name}: give {w.internal.size} internal position(s), got "
                             f"{start.size}")
        guess = np.concatenate([start, np.zeros(w.internal.size)])
        eta0 = find_equilibrium(w.zero_dynamics, guess)
        return w, classify(w.zero_dynamics, eta0, conservative=w.conservative)


def _section(doc: dict, name: str, path: Path) -> dict:
    body = doc.get(name)
    if not isinstance(body, dict) or not isinstance(body.get("ros__parameters"), dict):
        raise ValueError(f"{path}: needs a '{name}: ros__parameters:' section")
    return body["ros__parameters"]


def load_demo(path: str | Path) -> PFLDemo:
    """Build a :class:`PFLDemo` from a demo config (a path or a name in :data:`DEMOS`).

    Every value not in the file is the default of its parameter spec, as in the nodes; a bad
    value raises ``ValueError`` naming the file and the parameter.
    """
    path = resolve_params_file(path)
    doc = yaml.safe_load(path.read_text())
    if not isinstance(doc, dict):
        raise ValueError(f"{path}: expected node sections at the top level")
    sim, ctl = _section(doc, SIM_SECTION, path), _section(doc, CONTROLLER_SECTION, path)
    try:
        plant = manipulator_plant_from_params(sim)
        x0 = manipulator_initial_state(sim, plant)
        run = resolve(SIM_NODE_PARAMS, sim)
        controller = pfl_from_params(ctl)
        offset = resolve(PFL_PARAMS, ctl)["reference.offset"]
    except ValueError as exc:
        raise ValueError(f"{path}: {exc}") from None
    p = controller.output.size
    setpoint = np.broadcast_to(np.asarray(offset, dtype=float), (p,)).copy()
    return PFLDemo(name=path.stem, plant=plant, controller=controller, x0=x0,
                   duration=run["duration"], dt=run["dt"], setpoint=setpoint)


_FORMS = {
    COLLOCATED: "η = (q1, q̇1): η̇1 = η2 (20), η̇2 = −M11⁻¹ (M12 ÿ + h1 + φ1) (21), ÿ = 0 at z = 0",
    NONCOLLOCATED: "η = (q2, q̇2): η̇1 = η2 (31), η̇2 = −M12† (M11 ÿ + h1 + φ1) (32), ÿ = 0 at "
                     "z = 0",
}


def report(demo: PFLDemo, near: np.ndarray | None = None) -> dict:
    """The analysis of one demo as a plain dict (what the CLI prints)."""
    w, a = demo.analyze(near)
    c = demo.controller
    names = c.split.joint_names
    return {
        "demo": demo.name,
        "mode": c.mode,
        "passive": list(c.split.passive_names),
        "actuated": list(c.split.actuated_names),
        "output": [names[i] for i in w.output],
        "internal": [names[i] for i in w.internal],
        "setpoint": demo.setpoint.tolist(),
        "zero_dynamics": _FORMS[c.mode],
        "eta0": np.round(a.eta0, 9).tolist(),
        "jacobian": np.round(a.jacobian, 6).tolist(),
        "eigenvalues": [[float(np.round(e.real, 6)), float(np.round(e.imag, 6))]
                        for e in a.eigenvalues],
        "closed_loop_eigenvalues": [[float(np.round(e.real, 6)), float(np.round(e.imag, 6))]
                                    for e in np.linalg.eigvals(c.closed_loop_matrix)],
        "verdict": a.verdict.value,
        "reason": a.reason,
    }


def _fmt_eig(pairs) -> str:
    return ", ".join(f"{re:+.4g}{im:+.4g}j" if im else f"{re:+.4g}" for re, im in pairs)


def add_arguments(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("configs", nargs="*", help=f"demo configs (default: {', '.join(DEMOS)})")
    parser.add_argument("--json", nargs="?", const="-", metavar="FILE",
                        help="write JSON instead of text to FILE (no FILE or '-': stdout)")
    parser.add_argument("--near", type=float, nargs="+", metavar="Q",
                        help="analyse the equilibrium nearest these internal joint positions "
                        "[rad or m] (default: the sim's initial ones), e.g. the upright")


def main(args: argparse.Namespace) -> int:
    near = None if args.near is None else np.array(args.near)
    rows = [report(load_demo(c), near) for c in (args.configs or DEMOS)]
    if args.json:
        text = json.dumps(rows, indent=2, ensure_ascii=False)
        if args.json == "-":
            print(text)
        else:
            Path(args.json).write_text(text + "\n")
        return 0
    for r in rows:
        print(f"## {r['demo']}: {r['mode']} PFL, passive {r['passive']}, actuated "
              f"{r['actuated']}")
        print(f"   output y = {r['output']} held at {r['setpoint']}; internal {r['internal']}")
        print(f"   zero dynamics: {r['zero_dynamics']}")
        print(f"   equilibrium η0 = {r['eta0']}")
        print(f"   linearization J = {r['jacobian']}")
        print(f"   eigenvalues of J: {_fmt_eig(r['eigenvalues'])}")
        print(f"   linear part A (Hurwitz): {_fmt_eig(r['closed_loop_eigenvalues'])}")
        print(f"   Theorem 1: (0, η0) is {r['verdict'].upper()} — {r['reason']}")
    return 0
