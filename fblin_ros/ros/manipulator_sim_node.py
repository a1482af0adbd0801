"""``manipulator_sim``: a URDF robot integrated with RK4 on pinocchio's forward dynamics.

Subscribes ``effort_controller/commands`` (std_msgs/Float64MultiArray, one torque per joint of
``actuated`` in that order — the JointGroupEffortController contract); publishes ``joint_states``
(position, velocity, and effort = the torque applied after the URDF effort limits), ``/clock`` and
``/diagnostics``. Passive joints (those not in ``actuated``) get zero torque: the acrobot,
pendubot and cart-pole. ``mass_scale`` makes the simulated robot differ from the controller's
model; ``noise_std`` adds measurement noise. Modes ``lockstep`` / ``realtime``: see SimNode.
"""
from __future__ import annotations

import numpy as np
from sensor_msgs.msg import JointState
from std_msgs.msg import Float64MultiArray

from fblin_ros.plants.manipulator import ManipulatorModel, ManipulatorPlant
from fblin_ros.ros import conversions as conv
from fblin_ros.params.spec import Param
from fblin_ros.paths import resolve_path
from fblin_ros.ros.sim_node import SimNode
from fblin_ros.ros.runner import run


class ManipulatorSimNode(SimNode):
    """Manipulator simulation node (see the module docstring for topics and parameters)."""

    def __init__(self, **node_kwargs) -> None:
        specs = [
            Param("urdf", "", "robot to simulate (URDF path; relative paths are looked up in "
                  "the package's config/)", kind="string"),
            Param("actuated", None, "actuated joints, in command order (default: all)",
                  kind="string_array"),
            Param("initial_positions", None, "q(0) [rad], URDF joint order (default 0)",
                  kind="double_array"),
            Param("initial_velocities", None, "q̇(0) [rad/s], URDF joint order (default 0)",
                  kind="double_array"),
            Param("mass_scale", [1.0], "link mass and inertia factors of the simulated robot "
                  "against the URDF: one for all links or one per link", kind="double_array",
                  minimum=1e-6),
            Param("effort_limit", True, "clip torques at the URDF effort limits", kind="bool"),
            Param("gravity", 9.81, "gravity [m/s²]", minimum=0.0),
        ]
        super().__init__("manipulator_sim", JointState, "joint_states", Float64MultiArray,
                         "effort_controller/commands", extra_params=specs, **node_kwargs)
        p = self.params
        if not p["urdf"]:
            raise ValueError("parameter 'urdf' is required: the path of the robot's URDF")
        scale = p["mass_scale"]
        model = ManipulatorModel.from_urdf(resolve_path(p["urdf"], what="URDF"),
                                           mass_scale=scale[0] if len(scale) == 1 else scale,
                                           gravity=p["gravity"])
        self.plant = ManipulatorPlant(model, p["actuated"], effort_limit=p["effort_limit"])
        self.names = list(model.joint_names)
        self._u_full = np.zeros(model.n)
        self.start()
        self.get_logger().info(f"simulating {model.source}: joints {self.names}, actuated "
                               f"{list(self.plant.actuated_names)}, mode {p['mode']}")

    def initial_state(self) -> np.ndarray:
        n = self.plant.model.n
        out = []
        for name in ("initial_positions", "initial_velocities"):
            v = self.params[name]
            v = np.zeros(n) if v is None else np.asarray(v, dtype=float)
            if v.size != n:
                raise ValueError(f"parameter '{name}' needs {n} values (joints {self.names}), "
                                 f"got {v.size}")
            out.append(v)
        return np.concatenate(out)

    def state_message(self, t: float, x: np.ndarray) -> JointState:
        n = self.plant.model.n
        u = self._clip(self.u) if self._clip is not None else self.u
        self._u_full[self.plant.actuated] = u
        return conv.joint_state(t, self.names, x[:n], x[n:], self._u_full)

    def parse_command(self, msg: Float64MultiArray) -> np.ndarray:
        return conv.read_float_array(msg, self.plant.n_u, "effort command")


def main(args=None) -> int:
    return run(ManipulatorSimNode, args)


if __name__ == "__main__":
    raise SystemExit(main())
