"""``model_sim``: any model file's ``ẋ = f(x) + g(x) u`` integrated with RK4, over ROS.

Subscribes ``input`` (std_msgs/Float64MultiArray, ``[u_1, …, u_m]`` in the model's input order);
publishes ``state`` (``[t, x_1, …, x_n]``: the sim time [s] first, then the state in the model's
order; ``state_stamped: false`` publishes ``x`` only), ``/clock`` and ``/diagnostics``. The plant is
the same generated code the controller's derivation starts from (:class:`ModelPlant`);
``model_parameters`` overrides make the simulated system differ from the controller's model, and
``u_min`` / ``u_max`` clip the input on the sim side. ``initial_state`` defaults to the model's
equilibrium ``x*``. Modes ``lockstep`` / ``realtime``: see :class:`fblin_ros.ros.sim_node.SimNode`.
"""
from __future__ import annotations

import numpy as np
from std_msgs.msg import Float64MultiArray

from fblin_ros.ros import conversions as conv
from fblin_ros.params.spec import Param
from fblin_ros.ros.sim_node import SimNode
from fblin_ros.ros.model_node import load_node_model, model_params, stamped_array, wait_for_acks
from fblin_ros.ros.runner import run
from fblin_ros.symbolic.plant import ModelPlant


class ModelSimNode(SimNode):
    """Generic model simulation node (see the module docstring for topics and parameters)."""

    def __init__(self, **node_kwargs) -> None:
        specs = [
            *model_params(),
            Param("initial_state", None, "x(0) in the model's state order (default x*)",
                  kind="double_array"),
            Param("u_min", None, "lower input limits applied by the sim, one per input",
                  kind="double_array"),
            Param("u_max", None, "upper input limits applied by the sim, one per input",
                  kind="double_array"),
        ]
        super().__init__("model_sim", Float64MultiArray, "state", Float64MultiArray, "input",
                         extra_params=specs, **node_kwargs)
        p = self.params
        if not p["model"]:
            raise ValueError("parameter 'model' is required: the path of a model file "
                             "(for example models/example3.yaml)")
        model = load_node_model(p["model"], p["model_parameters"])
        self.model = model
        self.plant = ModelPlant(model, p["u_min"], p["u_max"])
        self._stamped = p["state_stamped"]
        names = ",".join(model.state_names)
        self._msg = stamped_array(("t," if self._stamped else "") + names,
                                  model.n + (1 if self._stamped else 0))
        self.start()
        self.get_logger().info(f"simulating {model.name}: states {list(model.state_names)}, "
                               f"inputs {list(model.input_names)}, mode {p['mode']}")

    def close(self) -> None:
        """At exit (``runner.run``): wait for subscribers to acknowledge the last states."""
        wait_for_acks([self.state_pub, self.clock_pub, self.diag.pub])

    def initial_state(self) -> np.ndarray:
        x0 = self.params["initial_state"]
        if x0 is None:
            return np.asarray(self.model.equilibrium, dtype=float)
        x0 = np.asarray(x0, dtype=float)
        if x0.size != self.model.n:
            raise ValueError(f"parameter 'initial_state' needs {self.model.n} values (states "
                             f"{', '.join(self.model.state_names)}), got {x0.size}")
        return x0

    def state_message(self, t: float, x: np.ndarray) -> Float64MultiArray:
        self._msg.data = [t, *x.tolist()] if self._stamped else x.tolist()
        return self._msg

    def parse_command(self, msg: Float64MultiArray) -> np.ndarray:
        return conv.read_float_array(msg, self.plant.n_u, "input")


def main(args=None) -> int:
    return run(ModelSimNode, args)


if __name__ == "__main__":
    raise SystemExit(main())
