"""``fblin swingup``: Spong's acrobot swing-up in ``sim.py``, and the time it takes.

Simulates :class:`~fblin_ros.laws.swingup.SwingUpController` on the closed-form Spong acrobot
from hanging down at rest (``q = (−π/2, 0)``, angles from the horizontal) and reports when the
upright is reached and held: the first time after which the balance phase never lets go and
``|x̃| < tol`` for the rest of the run.
"""
from __future__ import annotations

import argparse
from dataclasses import dataclass
from math import pi

import numpy as np

from fblin_ros.laws.swingup import SwingUpController, SwingUpParams
from fblin_ros.plants.acrobot import SPONG, TwoLinkUnderactuated, underactuated_plant
from fblin_ros.plants.two_link import TwoLinkParams
from fblin_ros.sim import Run, simulate

HANGING_STATE = np.array([-pi / 2, 0.0, 0.0, 0.0])
#: sim time [s] and RK4 step [s] of a run (``swing_up`` and the CLI's defaults)
T_FINAL, DT = 10.0, 1e-3


@dataclass
class SwingUpResult:
    """A swing-up run and what it achieved.

    Attributes
    ----------
    run : Run
    caught : float or None
        Sim time [s] from which the balance phase holds to the end (``None``: never for good).
    upright : float or None
        Sim time [s] from which ``|x̃| < tol`` holds to the end.
    max_effort : float
        ``max |u|`` [N·m] over the run (after the controller's and the plant's saturation).
    torque_limit : float
    """

    run: Run
    caught: float | None
    upright: float | None
    max_effort: float
    torque_limit: float

    def held_for(self) -> float:
        """How long [s] the upright was held at the end of the run (0 if not reached)."""
        return 0.0 if self.upright is None else float(self.run.t[-1] - self.upright)


def _from_when(t: np.ndarray, ok: np.ndarray) -> float | None:
    if not ok.size or not ok[-1]:
        return None
    bad = np.flatnonzero(~ok)
    return float(t[0] if bad.size == 0 else t[bad[-1] + 1])


def swing_up(*, params: SwingUpParams | None = None, robot: TwoLinkParams = SPONG,
             x0: np.ndarray = HANGING_STATE, t_final: float = T_FINAL, dt: float = DT,
             tol: float = 1e-2, record_every: int = 10) -> SwingUpResult:
    """Run the swing-up in the continuous loop of ``sim.py`` (RK4, step ``dt`` [s])."""
    params = params or SwingUpParams()
    controller = SwingUpController(TwoLinkUnderactuated(robot), params)
    plant = underactuated_plant("joint1", params=robot, torque_limit=params.torque_limit)
    run = simulate(plant=plant, controller=controller, x0=np.asarray(x0, dtype=float),
                   t_final=t_final, dt=dt, record_every=record_every)
    balance = np.array([f.get("phase") == "balance" for f in run.flags])
    near = np.linalg.norm(run.error, axis=1) < tol if run.error.size else np.zeros(0, bool)
    return SwingUpResult(run=run, caught=_from_when(run.t, balance),
                         upright=_from_when(run.t, near),
                         max_effort=float(np.max(np.abs(run.u))) if run.u.size else 0.0,
                         torque_limit=params.torque_limit)


def add_arguments(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("--torque-limit", type=float, default=SwingUpParams().torque_limit,
                        help="|u| limit at the elbow [N·m] (default %(default)s)")
    parser.add_argument("--t-final", type=float, default=T_FINAL, help="sim time [s]")
    parser.add_argument("--dt", type=float, default=DT, help="RK4 step [s]")
    parser.add_argument("--q0", type=float, nargs=2, default=None, metavar=("Q1", "Q2"),
                        help="initial angles [rad] from the horizontal (default hanging: "
                        "-1.5708 0)")


def main(args: argparse.Namespace) -> int:
    x0 = HANGING_STATE.copy()
    if args.q0 is not None:
        x0[:2] = args.q0
    res = swing_up(params=SwingUpParams(torque_limit=args.torque_limit), x0=x0,
                   t_final=args.t_final, dt=args.dt)
    run = res.run
    print(f"acrobot swing-up (Spong's robot, collocated PFL + energy pump, LQR balance), "
          f"|u| <= {res.torque_limit:g} N·m, from q0 = {np.round(x0[:2], 4).tolist()} rad")
    print(f"  run: {run.status.value}, {run.t[-1]:.2f} s simulated, max |u| = "
          f"{res.max_effort:.3g} N·m")
    if res.caught is None or res.upright is None:
        print("  the upright was not reached and held by the end of the run")
        return 1
    print(f"  LQR balance from t = {res.caught:.2f} s; upright (|x̃| < 0.01) from "
          f"t = {res.upright:.2f} s, held for {res.held_for():.2f} s")
    print(f"  final state error x̃ = {np.round(run.error[-1], 6).tolist()}")
    return 0
