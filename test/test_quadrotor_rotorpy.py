"""Our quadrotor law flying rotorpy's own simulator, beside rotorpy's own SE(3) controller.

rotorpy (PyPI ``rotorpy==3.0.0``, a test dependency; written independently of this package) is
the plant: its ``Multirotor`` with the ``cmd_ctbm`` control abstraction (collective thrust and
body moments, turned into rotor speeds by its own allocation), its Crazyflie parameters, its own
trajectories (``ThreeDCircularTraj``, ``TwoDLissajous``) and its ``SE3Control`` (Lee, Leok,
McClamroch) in the same loop at the same rate, both started on the trajectory's flat state.

* The exact check: rotorpy's motor dynamics off — each step starts with the rotor speeds at the
  commanded ones, so its first-order motor model has nothing to do — and ``aero=False`` (no rotor
  or parasitic drag); rotorpy's ``solve_ivp`` with tight tolerances (its ``integrator_kwargs``).
  Our law's position RMS error must be ≥ 10× smaller than SE3Control's.
* Then rotorpy's defaults for the vehicle: motor lag (τ_m = 72 ms) and rotor drag on, with the
  rigid-body law (no drag model, no lead, no observer): both errors are printed, not hidden.
  With the drag, the lead and the observer in the law the same air costs ours ≤ 0.02×
  SE3Control's: test/test_quadrotor_real_air.py.
"""
from __future__ import annotations

import math

import numpy as np
import pytest

rotorpy = pytest.importorskip("rotorpy")

from rotorpy.controllers.quadrotor_control import SE3Control  # noqa: E402
from rotorpy.trajectories.circular_traj import ThreeDCircularTraj  # noqa: E402
from rotorpy.trajectories.lissajous_traj import TwoDLissajous  # noqa: E402
from rotorpy.vehicles.crazyflie_params import quad_params  # noqa: E402
from rotorpy.vehicles.multirotor import Multirotor  # noqa: E402

from fblin_ros.laws.quadrotor import QuadrotorController, quadrotor_gains  # noqa: E402
from fblin_ros.laws.quadrotor_flatness import flat_state  # noqa: E402
from fblin_ros.plants.quadrotor import QuadrotorParams  # noqa: E402
from fblin_ros.references.quadrotor_refs import RotorpyReference  # noqa: E402

QP = dict(quad_params)
#: the Crazyflie as our law's model: rotorpy's mass and full inertia, its thrust ceiling
P = QuadrotorParams(
    m=QP["mass"], g=9.81,
    J=[[QP["Ixx"], QP["Ixy"], QP["Ixz"]], [QP["Ixy"], QP["Iyy"], QP["Iyz"]],
       [QP["Ixz"], QP["Iyz"], QP["Izz"]]],
    u1_max=QP["num_rotors"] * QP["k_eta"] * QP["rotor_speed_max"] ** 2, torque_max=(1, 1, 1))
TIGHT = {"method": "RK45", "rtol": 1e-10, "atol": 1e-12}
STEP = 0.01       # rotorpy's own default simulation step (100 Hz), for both controllers
DURATION = 5.0


def fly(traj, controller: str, *, exact: bool, step: float = STEP, duration: float = DURATION):
    """Position errors [m] at every step of rotorpy's Multirotor under ``controller`` ("dfl":
    ours, "se3": rotorpy's SE3Control), from the trajectory's flat state at t = 0."""
    ref = RotorpyReference(traj)
    x0 = flat_state(ref.derivatives(0.0), P).x
    vehicle = Multirotor(QP, control_abstraction="cmd_ctbm", aero=not exact,
                         integrator_kwargs=TIGHT)
    hover_speed = math.sqrt(P.hover_thrust / QP["num_rotors"] / QP["k_eta"])
    state = {"x": x0[0:3].copy(), "v": x0[3:6].copy(), "q": x0[6:10].copy(),
             "w": x0[10:13].copy(), "wind": np.zeros(3),
             "rotor_speeds": np.full(QP["num_rotors"], hover_speed)}
    if controller == "dfl":
        ctl = QuadrotorController(P, quadrotor_gains(poles=[-6, -7, -8, -9], yaw_poles=[-8, -9]),
                                  ref, tilt_max=1.4)
        ctl.reset(0.0, x0)
    else:
        ctl = SE3Control(QP)
    errors = []
    n = int(round(duration / step))
    for k in range(n + 1):
        t = k * step
        flat = traj.update(t)
        errors.append(float(np.linalg.norm(state["x"] - flat["x"])))
        if k == n:
            break
        if controller == "dfl":
            u = ctl.update(t, np.concatenate([state["x"], state["v"], state["q"],
                                              state["w"]])).u
            control = {"cmd_thrust": u[0], "cmd_moment": u[1:]}
        else:
            control = ctl.update(t, state, flat)
        if exact:  # no motor lag: the rotors turn at the commanded speeds from the step's start
            state["rotor_speeds"] = np.clip(vehicle.get_cmd_motor_speeds(state, control),
                                            QP["rotor_speed_min"], QP["rotor_speed_max"])
        state = vehicle.step(state, control, step)
    return np.array(errors)


def rms(e: np.ndarray) -> float:
    return float(np.sqrt(np.mean(e ** 2)))


TRAJECTORIES = {
    "circle": lambda: ThreeDCircularTraj(center=np.array([0.0, 0.0, 1.0]),
                                         radius=np.array([1.0, 1.0, 0.0]),
                                         freq=np.array([0.2, 0.2, 0.0])),
    "lissajous": lambda: TwoDLissajous(A=1.0, B=0.5, a=1.0, b=2.0, height=1.0,
                                       yaw_traj="forward"),
}


@pytest.mark.slow
@pytest.mark.parametrize("name", sorted(TRAJECTORIES))
def test_our_law_on_rotorpys_multirotor_beats_se3control_tenfold(name):
    ours = fly(TRAJECTORIES[name](), "dfl", exact=True)
    se3 = fly(TRAJECTORIES[name](), "se3", exact=True)
    i2 = int(round(2.0 / STEP))
    print(f"rotorpy {name}, motors and drag off, 100 Hz: position RMS ours {rms(ours):.2e} m "
          f"(max {ours.max():.2e}), SE3Control {rms(se3):.2e} m (max {se3.max():.2e}, "
          f"{se3[i2]:.2e} at 2 s): {rms(se3) / rms(ours):.0f}x")
    assert np.all(np.isfinite(ours))
    assert rms(ours) * 10 <= rms(se3)


@pytest.mark.slow
def test_with_rotorpys_motor_dynamics_and_drag_on_both_errors_are_stated():
    """Not an exactness claim: rotorpy's 72 ms motor lag and rotor drag are outside our model.
    Measured (circle, 100 Hz): ours ~30 mm RMS, SE3Control ~11.5 mm. Separately (one effect at a
    time, same loop): the motor lag alone costs ours 0.6 mm RMS, rotorpy's rotor drag alone
    29.7 mm — the drag, which our model leaves out, is what loses the edge; both loops stay
    bounded."""
    ours = fly(TRAJECTORIES["circle"](), "dfl", exact=False)
    se3 = fly(TRAJECTORIES["circle"](), "se3", exact=False)
    print(f"rotorpy circle, motor lag and drag ON, 100 Hz: position RMS ours {rms(ours):.2e} m "
          f"(max {ours.max():.2e}), SE3Control {rms(se3):.2e} m (max {se3.max():.2e})")
    assert np.all(np.isfinite(ours)) and ours.max() < 0.1
    assert se3.max() < 0.1
