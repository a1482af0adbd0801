"""``model_sim``: any model file's ``ẋ = f(x) + g(x) u`` integrated with RK4, over ROS.

Subscribes ``input`` (std_msgs/Float64MultiArray, ``[u_1, …, u_m]`` in the model's input order);
publishes ``state`` (``[t, x_1, …, x_n]``: the sim time [s] first, then the state in the model's
order; ``state_stamped: false`` publishes ``x`` only), ``/clock`` and ``/diagnostics``. The plant is
the same generated code the controller's derivation starts from (:class:`ModelPlant`);
``model_parameters`` overrides make the simulated system differ from the controller's model, and
``u_min`` / ``u_max`` clip the input on the sim side. ``initial_state`` defaults to the model's
equilibrium ``x*``. Modes ``lockstep`` / ``realtime``: see :class:`fblin_ros.ros.sim_node.SimNode`.
The parameters and the plant's builder are in :mod:`fblin_ros.params.model`.
"""
from __future__ import annotations

import numpy as np
from std_msgs.msg import Float64MultiArray

from fblin_ros.params.model import MODEL_SIM_PARAMS, model_initial_state, model_plant_from_params
from fblin_ros.ros import conversions as conv
from fblin_ros import topics
from fblin_ros.ros.model_node import wait_for_acks
from fblin_ros.ros.runner import run
from fblin_ros.ros.sim_node import SimNode
from fblin_ros.ros.telemetry import labeled_array


class ModelSimNode(SimNode):
    """Generic model simulation node (see the module docstring for topics and parameters)."""

    def __init__(self, **node_kwargs) -> None:
        super().__init__("model_sim", Float64MultiArray, topics.STATE, Float64MultiArray,
                         topics.INPUT, extra_params=MODEL_SIM_PARAMS, **node_kwargs)
        p = self.params
        self.plant = model_plant_from_params(p.values)
        self.model = model = self.plant.model
        self._stamped = p["state_stamped"]
        names = ",".join(model.state_names)
        self._msg = labeled_array(("t," if self._stamped else "") + names,
                                  model.n + (1 if self._stamped else 0))
        self.start()
        self.get_logger().info(f"simulating {model.name}: states {list(model.state_names)}, "
                               f"inputs {list(model.input_names)}, mode {p['mode']}")

    def close(self) -> None:
        """At exit (``runner.run``): wait for subscribers to acknowledge the last states."""
        super().close()
        wait_for_acks([self.state_pub, self.clock_pub, self.diag.pub])

    def initial_state(self) -> np.ndarray:
        return model_initial_state(self.params.values, self.model)

    def state_message(self, t: float, x: np.ndarray) -> Float64MultiArray:
        self._msg.data = [t, *x.tolist()] if self._stamped else x.tolist()
        return self._msg

    def parse_command(self, msg: Float64MultiArray) -> np.ndarray:
        return conv.read_float_array(msg, self.plant.n_u, "input")


def main(args=None) -> int:
    return run(ModelSimNode, args)


if __name__ == "__main__":
    raise SystemExit(main())
