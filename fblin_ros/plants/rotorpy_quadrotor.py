"""rotorpy's ``Multirotor`` as a plant: a simulator nobody here wrote, behind ``quadrotor_sim``.

rotorpy (``pip install rotorpy``, in the test extra; imported only when this plant is built) is
stepped with its own integrator and its ``cmd_ctbm`` abstraction: the command
``u = (u1, τx, τy, τz)`` [N, N·m] is held over each step, turned into rotor speeds by rotorpy's
allocation and clipped by it to its rotor-speed range. Its defaults stay on: rotor drag with
induced inflow (``aero``) and the first-order rotor-speed lag ``tau_m``.

State (``n_x = 17``): the project's ``(p, v, q, ω)`` (:mod:`fblin_ros.plants.quadrotor`, the
same scalar-last quaternion as rotorpy's), then the four rotor speeds [rad/s]. ``params`` is the
vehicle as :class:`QuadrotorParams` (mass, inertia, thrust ceiling, the moments its rotors reach,
the rotor drag linearized at hover and the motor time constant): what the controller's model
should be (``config/quadrotor_rotorpy_crazyflie.yaml``).
"""
from __future__ import annotations

import importlib
import math

import numpy as np

from fblin_ros.plants.quadrotor import INPUT_NAMES, STATE_NAMES, QuadrotorParams

#: the rotorpy parameter modules a sim may name
VEHICLES = {"crazyflie": "rotorpy.vehicles.crazyflie_params",
            "hummingbird": "rotorpy.vehicles.hummingbird_params"}


def rotorpy_vehicle(name: str) -> dict:
    """rotorpy's ``quad_params`` of ``name`` (one of :data:`VEHICLES`); ``ValueError`` naming
    the choices, or saying rotorpy is not installed."""
    if name not in VEHICLES:
        raise ValueError(f"rotorpy vehicle must be one of {sorted(VEHICLES)}, got {name!r}")
    try:
        return dict(importlib.import_module(VEHICLES[name]).quad_params)
    except ImportError as exc:
        raise ValueError(f"dynamics 'rotorpy' needs rotorpy installed (pip install "
                         f"rotorpy==3.0.0, in the test extra): {exc}") from None


def vehicle_params(qp: dict, *, drag: bool = True, lag: bool = True, drag_scale: float = 1.0,
                   g: float = 9.81) -> QuadrotorParams:
    """rotorpy's vehicle as :class:`QuadrotorParams`. The rotor drag
    ``H = −Σ_i ω_i diag(k_d, k_d, k_z) v_b`` is linear in the body velocity with a coefficient
    proportional to the rotor-summed speed; at hover that is
    ``D = diag(k_d, k_d, k_z) · n ω_hover`` [N·s/m] (times ``drag_scale``). Moments: two rotors'
    full thrust on the arm's lever (roll, pitch) and ``2 k_m ω_max²`` (yaw)."""
    m, n = qp["mass"], qp["num_rotors"]
    w_hover = math.sqrt(m * g / (n * qp["k_eta"]))
    summed = n * w_hover
    D = (qp["k_d"] * summed, qp["k_d"] * summed, qp["k_z"] * summed) if drag else (0.0,) * 3
    f_max = qp["k_eta"] * qp["rotor_speed_max"] ** 2
    arm = float(np.linalg.norm(qp["rotor_pos"]["r1"][:2])) / math.sqrt(2.0)
    return QuadrotorParams(
        m=m, g=g,
        J=[[qp["Ixx"], qp["Ixy"], qp["Ixz"]], [qp["Ixy"], qp["Iyy"], qp["Iyz"]],
           [qp["Ixz"], qp["Iyz"], qp["Izz"]]],
        u1_max=n * f_max,
        torque_max=(2 * arm * f_max, 2 * arm * f_max, 2 * qp["k_m"] * qp["rotor_speed_max"] ** 2),
        drag=tuple(drag_scale * d for d in D), motor_time_constant=qp["tau_m"] if lag else 0.0)


class RotorpyQuadrotor:
    """rotorpy's Multirotor stepped with a held ``cmd_ctbm`` command (module docstring).

    Parameters
    ----------
    vehicle : str
        A key of :data:`VEHICLES`.
    aero : bool
        rotorpy's rotor drag and induced inflow (its default: on).
    """

    n_u = 4
    n_x = 17
    input_names = INPUT_NAMES
    state_names = STATE_NAMES + ("rotor1", "rotor2", "rotor3", "rotor4")
    limits = True

    def __init__(self, vehicle: str = "crazyflie", *, aero: bool = True) -> None:
        from rotorpy.vehicles.multirotor import Multirotor

        self.qp = rotorpy_vehicle(vehicle)
        self.vehicle = vehicle
        self.aero = bool(aero)
        self.params = vehicle_params(self.qp, drag=self.aero)
        self._multirotor = Multirotor(self.qp, control_abstraction="cmd_ctbm", aero=self.aero)

    def rotor_speeds(self, thrust: float) -> np.ndarray:
        """Equal rotor speeds [rad/s] giving the collective ``thrust`` [N]."""
        n = self.qp["num_rotors"]
        return np.full(n, math.sqrt(max(thrust, 0.0) / (n * self.qp["k_eta"])))

    def extend(self, x13: np.ndarray, thrust: float) -> np.ndarray:
        """``(p, v, q, ω)`` and the rotor speeds of ``thrust`` [N]: a 17-entry state."""
        return np.concatenate([np.asarray(x13, dtype=float)[:13], self.rotor_speeds(thrust)])

    def held_step(self, t: float, x: np.ndarray, u: np.ndarray, dt: float) -> np.ndarray:
        """The state ``dt`` [s] after ``x`` under ``u`` held: rotorpy's own ``step``."""
        state = {"x": x[0:3].copy(), "v": x[3:6].copy(), "q": x[6:10].copy(),
                 "w": x[10:13].copy(), "wind": np.zeros(3), "rotor_speeds": x[13:17].copy()}
        control = {"cmd_thrust": float(u[0]), "cmd_moment": np.asarray(u[1:4], dtype=float)}
        out = self._multirotor.step(state, control, dt)
        return np.concatenate([out["x"], out["v"], out["q"], out["w"], out["rotor_speeds"]])

    def dynamics(self, t: float, x: np.ndarray, u: np.ndarray) -> np.ndarray:
        """``ẋ`` from rotorpy's own state derivative (its ``_s_dot_fn``), the rotor speeds
        commanded by its allocation of ``u``."""
        state = {"x": x[0:3], "v": x[3:6], "q": x[6:10], "w": x[10:13], "wind": np.zeros(3),
                 "rotor_speeds": x[13:17]}
        control = {"cmd_thrust": float(u[0]), "cmd_moment": np.asarray(u[1:4], dtype=float)}
        mr = self._multirotor
        cmd = np.clip(mr.get_cmd_motor_speeds(state, control), self.qp["rotor_speed_min"],
                      self.qp["rotor_speed_max"])
        s = mr._pack_state(state)
        sd = mr._s_dot_fn(t, s, cmd)
        return np.concatenate([sd[0:13], sd[16:]])

    def clip_input(self, u: np.ndarray) -> np.ndarray:
        """rotorpy clips the rotor speeds itself; the command passes unchanged."""
        return np.asarray(u, dtype=float)

    def input_saturated(self, u: np.ndarray) -> tuple[bool, bool]:
        """Whether rotorpy's allocation of ``u`` asks for a rotor speed outside its range
        (thrust, moments alike)."""
        forces = self._multirotor.TM_to_f @ np.asarray(u[:4], dtype=float)
        f_max = self.qp["k_eta"] * self.qp["rotor_speed_max"] ** 2
        out = bool(np.any(forces < 0.0) or np.any(forces > f_max))
        return out, out
