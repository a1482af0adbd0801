"""``manipulator_sim``: a URDF robot integrated with RK4 on pinocchio's forward dynamics.

Subscribes ``effort_controller/commands`` (std_msgs/Float64MultiArray, one torque per joint of
``actuated`` in that order — the JointGroupEffortController contract); publishes ``joint_states``
(position, velocity, and effort = the torque applied after the URDF effort limits), ``/clock`` and
``/diagnostics``. Passive joints (those not in ``actuated``) get zero torque: the acrobot,
pendubot and cart-pole. ``mass_scale`` makes the simulated robot differ from the controller's
model; ``noise_std`` adds measurement noise. The URDF's joint damping is always simulated, its
Coulomb friction with ``friction: coulomb`` (a smoothed sign of width ``friction_width``; a step
``dt`` that RK4 cannot take on it is refused at start). A continuous joint's angle is published
unwrapped (any real number, as a wheel encoder counts turns). Modes ``lockstep`` / ``realtime``:
see SimNode; in realtime, ``command_timeout`` without a command applies ``safe_action``:
``brake`` (a stiff PD with damping toward where it engaged) or ``zero`` torque.
Parameters: :data:`fblin_ros.params.manipulator.MANIPULATOR_SIM_PARAMS`; the plant and ``x0`` come
from :func:`~fblin_ros.params.manipulator.manipulator_plant_from_params` and
:func:`~fblin_ros.params.manipulator.manipulator_initial_state`, as they do offline.
"""
from __future__ import annotations

import numpy as np
from sensor_msgs.msg import JointState
from std_msgs.msg import Float64MultiArray

from fblin_ros.params.manipulator import (MANIPULATOR_SIM_PARAMS, check_integration_step,
                                          manipulator_initial_state,
                                          manipulator_plant_from_params)
from fblin_ros.plants.safe_action import JointBrake
from fblin_ros.ros import conversions as conv
from fblin_ros import topics
from fblin_ros.ros.runner import run
from fblin_ros.ros.sim_node import SimNode


class ManipulatorSimNode(SimNode):
    """Manipulator simulation node (see the module docstring for topics and parameters)."""

    def __init__(self, **node_kwargs) -> None:
        super().__init__("manipulator_sim", JointState, topics.JOINT_STATES, Float64MultiArray,
                         topics.EFFORT_COMMANDS, extra_params=MANIPULATOR_SIM_PARAMS,
                         **node_kwargs)
        self.plant = manipulator_plant_from_params(self.params.values)
        model = self.plant.model
        self.names = list(model.joint_names)
        self._u_full = np.zeros(model.n)
        check_integration_step(model, self.initial_state()[:model.n], self.dt)
        self.start()
        self.get_logger().info(f"simulating {model.source}: joints {self.names}, actuated "
                               f"{list(self.plant.actuated_names)}, mode {self.params['mode']}")

    def initial_state(self) -> np.ndarray:
        return manipulator_initial_state(self.params.values, self.plant)

    def state_message(self, t: float, x: np.ndarray) -> JointState:
        n = self.plant.model.n
        u = self._clip(self.u) if self._clip is not None else self.u
        self._u_full[self.plant.actuated] = u
        return conv.joint_state(t, self.names, x[:n], x[n:], self._u_full)

    def safe_action(self, x: np.ndarray):
        """``brake``: :class:`~fblin_ros.plants.safe_action.JointBrake` engaged at ``x``;
        ``zero``: no torque."""
        p = self.params
        if p["safe_action"] == "brake":
            return JointBrake.engage(self.plant.model, self.plant.actuated, x,
                                     p["brake_frequency"], p["brake_damping"])
        return self.zero_command()

    def parse_command(self, msg: Float64MultiArray) -> np.ndarray:
        return conv.read_float_array(msg, self.plant.n_u, "effort command")


def main(args=None) -> int:
    return run(ManipulatorSimNode, args)


if __name__ == "__main__":
    raise SystemExit(main())
