"""The quadrotor law in rotorpy's own simulator with its defaults (rotor drag and induced inflow,
72 ms motor lag), beside rotorpy's SE3Control in the same loop: the flights of
``test/test_quadrotor_real_air.py``, the ``make bench`` rows (:func:`run`) and the full table
(``python -m benchmarks.real_air [DRAG_SCALE]``: 100 and 500 Hz).

rotorpy (``rotorpy==3.0.0``, the test extra) is the plant: ``Multirotor`` with its Crazyflie
parameters and its default integrator, the ``cmd_ctbm`` input (collective thrust and body
moments) held over each step. Both controllers fly the *project's* references (exact derivatives
up to snap; rotorpy's own trajectory classes have derivative errors of their own: see
docs/nodes/quadrotor.md), both start on the reference's flat state with the rotors at the flat
thrust's speeds, and both are scored by the RMS position error after a 1 s transient.

The law's model of rotorpy's aerodynamics (:func:`crazyflie_params`): rotorpy's rotor drag is
``H = −Σ_i ω_i diag(k_d, k_d, k_z) v_b`` (plus hub terms that cancel in the sum), i.e. linear in
the body velocity with a coefficient proportional to the rotor-summed speed; at hover that is
``D = diag(k_d, k_d, k_z) · 4 ω_hover`` [N·s/m], the Faessler et al. form the law carries. What
that linearization leaves (the coefficient's change with the thrust, the moments of the hub
forces, the motor lag) is the disturbance observer's job.
"""
from __future__ import annotations

import math
from dataclasses import dataclass, replace

import numpy as np

from fblin_ros.references.quadrotor_refs import RotorpyReference

#: the RMS is taken after this transient [s]
TRANSIENT = 1.0
#: the poles of the measured table (docs/nodes/quadrotor.md) and of the tests
POLES = (-6.0, -7.0, -8.0, -9.0)
YAW_POLES = (-8.0, -9.0)
OBSERVER_POLES = (-12.0, -15.0, -18.0)


def crazyflie_params(*, drag_scale: float = 1.0, drag: bool = True, lag: bool = True):
    """rotorpy's Crazyflie as the law's :class:`QuadrotorParams`
    (:func:`fblin_ros.plants.rotorpy_quadrotor.vehicle_params`): its rotor drag linearized at
    hover times ``drag_scale`` (``drag=False``: none), its motor time constant (``lag=False``:
    none)."""
    from fblin_ros.plants.rotorpy_quadrotor import rotorpy_vehicle, vehicle_params

    return vehicle_params(rotorpy_vehicle("crazyflie"), drag=drag, lag=lag,
                          drag_scale=drag_scale)


class Lissajous:
    """``(A sin(a t + δ), B sin(b t))`` [m] with its derivatives to snap (rotorpy's
    ``TwoDLissajous``' path, exact)."""

    dim = 2

    def __init__(self, A: float = 1.0, B: float = 0.5, a: float = 1.0, b: float = 2.0,
                 delta: float = 0.0, order: int = 4) -> None:
        self.A, self.B, self.a, self.b, self.delta, self.order = A, B, a, b, delta, order

    def derivatives(self, t: float) -> np.ndarray:
        out = np.zeros((self.order + 1, 2))
        for k in range(self.order + 1):
            out[k, 0] = self.A * self.a ** k * math.sin(self.a * t + self.delta + k * math.pi / 2)
            out[k, 1] = self.B * self.b ** k * math.sin(self.b * t + k * math.pi / 2)
        return out


class Shifted:
    """A reference seen ``t0`` [s] later (a rest-to-rest one started at its own 0)."""

    def __init__(self, reference, t0: float) -> None:
        self.reference, self.t0 = reference, t0
        self.dim, self.order = reference.dim, reference.order

    def derivatives(self, t: float) -> np.ndarray:
        return self.reference.derivatives(t + self.t0)


def rotorpy_references() -> dict:
    """rotorpy's own trajectory classes (3.0.0), by name, as :class:`RotorpyReference`
    factories."""
    from rotorpy.trajectories.circular_traj import ThreeDCircularTraj
    from rotorpy.trajectories.lissajous_traj import TwoDLissajous
    from rotorpy.trajectories.minsnap import MinSnap

    points = np.array([[0, 0, 1], [1, 0.5, 1.3], [0.5, 1.5, 1.0], [-0.5, 1.0, 1.4],
                       [-1, 0, 1.1], [0, -0.5, 1]], dtype=float)
    return {
        "rotorpy circle": lambda: RotorpyReference(ThreeDCircularTraj(
            center=np.array([0.0, 0.0, 1.0]), radius=np.array([1.0, 1.0, 0.0]),
            freq=np.array([0.2, 0.2, 0.0]))),
        "rotorpy lissajous forward-yaw": lambda: RotorpyReference(TwoDLissajous(
            A=1.0, B=0.5, a=1.0, b=2.0, height=1.0, yaw_traj="forward")),
        "rotorpy min-snap 6 waypoints with yaw": lambda: RotorpyReference(MinSnap(
            points=points, yaw_angles=np.array([0.0, 0.8, 1.6, 0.9, -0.4, 0.3]), v_avg=1.0,
            verbose=False)),
    }


def references() -> dict:
    """The flown references (the project's own, derivative-exact), by name."""
    from fblin_ros.references.minsnap import minimum_snap_with_yaw
    from fblin_ros.references.quadrotor_refs import ForwardYaw, circle, hover

    waypoints = [(0, 0, 1), (1, 0.5, 1.3), (0.5, 1.5, 1.0), (-0.5, 1.0, 1.4), (-1, 0, 1.1),
                 (0, -0.5, 1)]
    yaws = [0.0, 0.8, 1.6, 0.9, -0.4, 0.3]
    return {
        "circle": lambda: circle(center=(0, 0, 1), radius=1.0, omega=2 * math.pi * 0.2),
        "circle fast": lambda: circle(center=(0, 0, 1), radius=0.8, omega=2 * math.pi * 0.25,
                                      yaw_mode="rate", yaw_rate=0.5),
        "lissajous forward-yaw": lambda: ForwardYaw(Lissajous(), 1.0),
        "min-snap 6 waypoints with yaw": lambda: minimum_snap_with_yaw(
            waypoints, yaws, t_now=0.0, average_speed=1.0),
        "hover step": lambda: minimum_snap_with_yaw(
            [(0.0, 0.0, 1.0), (0.3, -0.2, 1.2)], [0.0, 0.4], t_now=0.0, average_speed=0.3),
        "raw step 0.4 m": lambda: hover((0.0, 0.0, 1.0)),
        "raw step 1 m and yaw": lambda: hover((0.0, 0.0, 1.0)),
    }


#: raw steps: the vehicle starts hovering this far [m], [rad] from a hover reference (x, y, z,
#: yaw), both controllers see the step itself; ours enters through its entry blend
#: (``QuadrotorController.enter``) where the designed transient would saturate
STEP_OFFSET: dict = {
    "raw step 0.4 m": (0.3, -0.2, 0.2, 0.0),
    "raw step 1 m and yaw": (-0.8, 0.5, -0.3, 0.6),
}


@dataclass(frozen=True)
class Flight:
    """One flight: position errors [m] at each step, how it ended."""

    errors: np.ndarray
    step: float
    flipped: bool = False

    @property
    def rms(self) -> float:
        e = self.errors[int(round(TRANSIENT / self.step)):]
        return float(np.sqrt(np.mean(e ** 2))) if e.size else math.nan

    @property
    def stable(self) -> bool:
        return bool(np.all(np.isfinite(self.errors)) and not self.flipped
                    and self.errors.max() < 1.0)


def flat_outputs(d: np.ndarray) -> dict:
    """Our reference's row at ``t`` as rotorpy's ``flat_output`` dict."""
    return {"x": d[0, :3], "x_dot": d[1, :3], "x_ddot": d[2, :3], "x_dddot": d[3, :3],
            "x_ddddot": d[4, :3], "yaw": d[0, 3], "yaw_dot": d[1, 3], "yaw_ddot": d[2, 3]}


def fly(name: str, controller: str, *, step: float = 0.01, duration: float = 4.0,
        drag_scale: float = 1.0, observer: bool = True, aero: bool = True, lag: bool = True,
        poles=POLES, yaw_poles=YAW_POLES, observer_poles=OBSERVER_POLES,
        lead: bool = True, reference=None, entry: str = "blend") -> Flight:
    """Fly reference ``name`` in rotorpy's Multirotor under ``controller`` (``"dfl"``: ours,
    ``"se3"``: rotorpy's SE3Control) for ``duration`` [s] with the command held ``step`` [s].

    ``reference``: a factory of another reference to fly instead of ``name``'s (rotorpy's own
    trajectory classes through :class:`RotorpyReference`). ``aero``/``lag``: rotorpy's drag and
    motor lag (its defaults: both on; ``lag=False`` starts
    every step with the rotors at the commanded speeds). ``drag_scale`` mis-sets the law's drag
    (1: rotorpy's, linearized at hover); ``observer``: the law's disturbance observer.
    ``entry``: how ours starts (``QuadrotorController.enter``: ``blend`` enters through the
    blend, ``auto`` only where the designed transient from the start would saturate, ``direct``
    runs that transient). A name in
    :data:`STEP_OFFSET` starts at rest that far from the reference (its flat state's attitude
    level, yawed by the offset).
    """
    from rotorpy.controllers.quadrotor_control import SE3Control
    from rotorpy.vehicles.crazyflie_params import quad_params as qp
    from rotorpy.vehicles.multirotor import Multirotor

    from fblin_ros.laws.quadrotor import QuadrotorController, observer_gains, quadrotor_gains
    from fblin_ros.laws.quadrotor_flatness import flat_state

    ref = (reference or references()[name])()
    truth = crazyflie_params(drag=aero, lag=lag)
    model = crazyflie_params(drag=aero, drag_scale=drag_scale, lag=lag and lead)
    d0 = ref.derivatives(0.0)
    fs = flat_state(d0, truth)
    x0 = fs.x.copy()
    u1_0 = fs.u[0]
    if name in STEP_OFFSET:
        off = STEP_OFFSET[name]
        x0[:3] += off[:3]
        x0[6:10] = (0.0, 0.0, math.sin(0.5 * off[3]), math.cos(0.5 * off[3]))
        x0[3:6] = 0.0
        x0[10:13] = 0.0
    vehicle = Multirotor(qp, control_abstraction="cmd_ctbm", aero=aero)
    speed0 = math.sqrt(u1_0 / qp["num_rotors"] / qp["k_eta"])
    state = {"x": x0[0:3].copy(), "v": x0[3:6].copy(), "q": x0[6:10].copy(),
             "w": x0[10:13].copy(), "wind": np.zeros(3),
             "rotor_speeds": np.full(qp["num_rotors"], speed0)}
    if controller == "dfl":
        ctl = QuadrotorController(
            model, quadrotor_gains(poles=poles, yaw_poles=yaw_poles), ref, tilt_max=1.4,
            observer=observer_gains(observer_poles) if observer else None)
        ctl.enter(0.0, x0, mode=entry)
    else:
        ctl = SE3Control(qp)
    n = int(round(duration / step))
    errors = np.full(n + 1, math.nan)
    flipped = False
    for k in range(n + 1):
        t = k * step
        d = ref.derivatives(t)
        errors[k] = float(np.linalg.norm(state["x"] - d[0, :3]))
        if k == n or not np.isfinite(errors[k]) or errors[k] > 1.0:
            break
        R33 = 1.0 - 2.0 * (state["q"][0] ** 2 + state["q"][1] ** 2)
        if R33 < 0.0:
            flipped = True
            break
        if controller == "dfl":
            u = ctl.update(t, np.concatenate([state["x"], state["v"], state["q"], state["w"]])).u
            ctl.finish()
            control = {"cmd_thrust": u[0], "cmd_moment": u[1:]}
        else:
            control = ctl.update(t, state, flat_outputs(d))
        if not lag:
            state["rotor_speeds"] = np.clip(vehicle.get_cmd_motor_speeds(state, control),
                                            qp["rotor_speed_min"], qp["rotor_speed_max"])
        state = vehicle.step(state, control, step)
    return Flight(errors, step, flipped)


def table(steps=(0.01, 0.002), duration: float = 4.0, drag_scale: float = 1.0) -> list[tuple]:
    """``(reference, rate [Hz], SE3 RMS, ours RMS, ratio, ours stable)`` for every reference."""
    rows = []
    for name in references():
        for step in steps:
            se3 = fly(name, "se3", step=step, duration=duration)
            ours = fly(name, "dfl", step=step, duration=duration, drag_scale=drag_scale)
            rows.append((name, round(1 / step), se3.rms, ours.rms, ours.rms / se3.rms,
                         ours.stable))
    return rows


def run():
    """The bench rows: ours / SE3Control's RMS after 1 s at 100 Hz on every reference (target
    0.1), and with the law's drag mis-set by half on the circle and the Lissajous (target 0.3);
    none without rotorpy."""
    from benchmarks import Row

    try:
        import rotorpy  # noqa: F401
    except ImportError:
        return [Row("quadrotor in rotorpy vs SE3Control", float("nan"), "x",
                    note="pip install rotorpy to measure")]
    rows = []
    cases = [(name, 1.0, 0.1) for name in references()] + [
        ("circle", 0.5, 0.3), ("lissajous forward-yaw", 0.5, 0.3)]
    se3 = {}
    for name, scale, target in cases:
        if name not in se3:
            se3[name] = fly(name, "se3").rms
        ours = fly(name, "dfl", drag_scale=scale)
        what = "" if scale == 1.0 else f", law's drag x{scale:g}"
        rows.append(Row(f"quadrotor in rotorpy (drag, lag), {name}{what}, 100 Hz / SE3Control",
                        ours.rms / se3[name] if ours.stable else float("inf"), "x", target,
                        note=f"RMS after 1 s: ours {ours.rms * 1e3:.3f} mm, SE3Control "
                        f"{se3[name] * 1e3:.2f} mm"))
    return rows


if __name__ == "__main__":
    import sys

    scale = float(sys.argv[1]) if len(sys.argv) > 1 else 1.0
    for row in table(drag_scale=scale):
        print(f"{row[0]:<32} {row[1]:>4} Hz  SE3 {row[2] * 1e3:8.3f} mm  ours "
              f"{row[3] * 1e3:8.3f} mm  ratio {row[4]:.3f}  stable {row[5]}")
