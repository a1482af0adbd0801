"""``model_controller``: the feedback-linearizing law derived from any model file, over ROS.

The node loads ``model`` (a YAML model file, see :mod:`fblin_ros.symbolic.model`), derives
``u = G⁻¹(x)(v − [L_f^{γ_i} h_i])`` once at start-up (lecture section 3; a dynamic extension when
the model asks for one) — or, with ``derivation``, reads the law a ``fblin derive MODEL --json``
saved, which starts faster (see the README's results table) and runs it with ``v_i = y_{d,i}^{(γ_i)} − Σ_k k_{i,k} e_i^{(k)}``
(:class:`fblin_ros.laws.symbolic_law.SymbolicController`, built by
:func:`fblin_ros.params.model.model_controller_from_params`).

Topics (std_msgs/Float64MultiArray throughout — the general-model contract of
docs/architecture.md):

* ``state`` (in): ``data = [t, x_1, …, x_n]`` — the stamp [s] first, then the state in the model
  file's order (``state_stamped: false``: ``data = x`` and the node clock gives the time);
* ``input`` (out): ``data = [u_1, …, u_m]`` in the model's input order, published first;
* ``~/reference`` (out): ``[t, y_d, ẏ_d, …, y_d^{(max γ)}]`` (rows of ``(max γ + 1, p)``,
  row-major);
* ``~/error`` (out): ``[t, e_1, ė_1, …, e_1^{(γ_1−1)}, e_2, …]`` (output-major; ``ż = A z``);
* ``~/compensator`` (out, only with a dynamic extension): ``[t, ξ…]``;
* ``/diagnostics``: tracking / singular (``|det G| ≤ singular_tol``) / saturated, ``det_G``.

A bad or stale state, or a singular ``G``, gives the ``safe_mode`` command: ``zero`` or
``equilibrium`` (the input ``u*`` that holds the model's equilibrium ``x*``). The singular set is
not solved at start-up (``derive(solve_singular=False)``: sympy's solve has no time limit and
would otherwise go on in a background thread beside the control loop); the node logs ``det G``
and checks ``|det G(x)|`` at every state instead (``fblin derive`` solves ``det G = 0``).
Gains: ``poles`` (real, [1/s]) or ``k``: ``γ`` values when every output has relative degree ``γ``,
or ``Σ γ_i`` values output-major; validated Hurwitz at start-up and on every change (at run time
the one just set replaces the gains, whichever was used before).
"""
from __future__ import annotations

import numpy as np
from std_msgs.msg import Float64MultiArray

from fblin_ros.laws.gains import GainError
from fblin_ros.params.model import (MODEL_CONTROLLER_PARAMS, model_controller_from_params,
                                    model_gains_from, reference_order)
from fblin_ros import topics
from fblin_ros.ros.controller_node import ControllerNode
from fblin_ros.ros.conversions import StateError
from fblin_ros.ros.qos import CONTROL_QOS
from fblin_ros.ros.runner import run
from fblin_ros.ros.telemetry import ArrayTelemetry
from fblin_ros.symbolic.derive import Derivation

#: the longest ``det G`` expression the start-up log prints in full [characters]
_LOG_DET = 160


def model_telemetry(d: Derivation, node=None) -> ArrayTelemetry:
    """The node's telemetry layout for derivation ``d``: ``~/reference`` rows ``y_d^(0..r)``
    (``r`` = :func:`~fblin_ros.params.model.reference_order`), ``~/error`` ``e_i^(k)``
    output-major, ``~/compensator`` the extension's states (none without one)."""
    names = d.model.output_names
    return ArrayTelemetry(names, reference_order(d) + 1,
                          [f"{nm}^({k})" for nm, g in zip(names, d.gamma) for k in range(g)],
                          d.model.state_names[d.original.n:], node=node)


class ModelControllerNode(ControllerNode):
    """Generic model controller node (see the module docstring for topics and parameters)."""

    def __init__(self, **node_kwargs) -> None:
        super().__init__("model_controller", Float64MultiArray, topics.STATE,
                         extra_params=MODEL_CONTROLLER_PARAMS, **node_kwargs)
        p = self.params
        self.controller = model_controller_from_params(p.values)
        d = self.derivation = self.controller.derivation
        self.model = d.original
        self._n = self.model.n
        self._stamped = p["state_stamped"]
        self.cmd_pub = self.create_publisher(Float64MultiArray, topics.INPUT, CONTROL_QOS)
        self.telemetry = model_telemetry(d, node=self)
        self._cmd = Float64MultiArray()
        eig = np.round(np.linalg.eigvals(self.controller.closed_loop_matrix), 4)
        ext = f", dynamic extension {dict(d.extension)}" if d.extension else ""
        ext += f"; law loaded from {p['derivation']}" if p["derivation"] else ""
        det = str(d.det_G)
        det = det if len(det) <= _LOG_DET else det[:_LOG_DET] + " …"
        self.get_logger().info(
            f"model {self.model.name}: relative degree {d.gamma}{ext}; states "
            f"{list(self.model.state_names)}, inputs {list(self.model.input_names)}; "
            f"closed-loop eigenvalues {eig.tolist()}; singular {d.singular_where}: det G = "
            f"{det}, |det G| <= {self.controller.singular_tol:g} gives the safe command")

    def close(self) -> None:
        """At exit (``runner.run``): wait for subscribers to acknowledge the last messages."""
        wait_for_acks([self.cmd_pub, *self.telemetry.publishers, self.diag.pub])

    # -- parameters ---------------------------------------------------------------------------
    def gains_from(self, values: dict):
        current = self.params.values
        changed = [n for n in ("poles", "k") if values.get(n) != current.get(n)]
        if not changed:
            return None
        if len(changed) == 2:
            raise GainError("change either 'poles' or 'k', not both at once")
        # the parameter just set wins over the other one (which keeps its old value)
        chosen = {changed[0]: values[changed[0]]}
        return model_gains_from(chosen, self.derivation.gamma,
                                self.derivation.model.output_names)

    # -- adapter ------------------------------------------------------------------------------
    def parse_state(self, msg: Float64MultiArray):
        data = msg.data
        want = self._n + (1 if self._stamped else 0)
        if len(data) != want:
            raise StateError(f"state has {len(data)} values, expected {want} ("
                             + ("t, " if self._stamped else "")
                             + ", ".join(self.model.state_names) + ")")
        if self._stamped:
            return float(data[0]), np.asarray(data[1:], dtype=float)
        return self.get_clock().now().nanoseconds * 1e-9, np.asarray(data, dtype=float)

    def publish_command(self, u: np.ndarray) -> None:
        self._cmd.data = u.tolist()
        self.cmd_pub.publish(self._cmd)

    def publish_telemetry(self, msg, t: float, ev) -> None:
        """Stamped in the first entry with the state's time [s] (the array has no header)."""
        self.telemetry.publish(t + (self.t0 or 0.0), ev, self.controller.xi)


def wait_for_acks(publishers, timeout: float = 2.0) -> None:
    """Before the process exits, let every reliable subscriber (a recorder lagging on a loaded
    machine) acknowledge what was published: samples still unacknowledged when a DDS writer is
    destroyed are lost."""
    from rclpy.duration import Duration

    deadline = Duration(seconds=timeout)
    for pub in publishers:
        if pub is not None:
            try:
                pub.wait_for_all_acked(deadline)
            except Exception:  # pragma: no cover - a context already shut down
                pass


def main(args=None) -> int:
    return run(ModelControllerNode, args)


if __name__ == "__main__":
    raise SystemExit(main())
