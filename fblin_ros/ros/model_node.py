"""``model_controller``: the feedback-linearizing law derived from any model file, over ROS.

The node loads ``model`` (a YAML model file, see :mod:`fblin_ros.symbolic.model`), derives
``u = G⁻¹(x)(v − [L_f^{γ_i} h_i])`` once at start-up (lecture section 3; a dynamic extension when
the model asks for one) and runs it with ``v_i = y_{d,i}^{(γ_i)} − Σ_k k_{i,k} e_i^{(k)}``
(:class:`fblin_ros.laws.symbolic_law.SymbolicController`).

Topics (std_msgs/Float64MultiArray throughout — the general-model contract of DESIGN.md):

* ``state`` (in): ``data = [t, x_1, …, x_n]`` — the stamp [s] first, then the state in the model
  file's order (``state_stamped: false``: ``data = x`` and the node clock gives the time);
* ``input`` (out): ``data = [u_1, …, u_m]`` in the model's input order, published first;
* ``~/reference`` (out): ``[t, y_d, ẏ_d, …, y_d^{(max γ)}]`` (rows of ``(max γ + 1, p)``,
  row-major);
* ``~/error`` (out): ``[t, e_1, ė_1, …, e_1^{(γ_1−1)}, e_2, …]`` (output-major; ``ż = A z``);
* ``~/compensator`` (out, only with a dynamic extension): ``[t, ξ…]``;
* ``/diagnostics``: tracking / singular (``|det G| ≤ singular_tol``) / saturated, ``det_G``.

A bad or stale state, or a singular ``G``, gives the ``safe_mode`` command: ``zero`` or
``equilibrium`` (the input ``u*`` that holds the model's equilibrium ``x*``).
Gains: ``poles`` (real, [1/s]) or ``k``: ``γ`` values when every output has relative degree ``γ``,
or ``Σ γ_i`` values output-major; validated Hurwitz at start-up and on every change (at run time
the one just set replaces the gains, whichever was used before).
"""
from __future__ import annotations

import dataclasses

import numpy as np
from std_msgs.msg import Float64MultiArray, MultiArrayDimension

from fblin_ros.laws.gains import GainError
from fblin_ros.laws.symbolic_law import SymbolicController, output_gains
from fblin_ros.references.joint import JointSinusoid, Setpoint
from fblin_ros.params.spec import Param, one_of
from fblin_ros.paths import resolve_path
from fblin_ros.ros.controller_node import ControllerNode
from fblin_ros.ros.conversions import StateError
from fblin_ros.ros.qos import CONTROL_QOS
from fblin_ros.ros.runner import run
from fblin_ros.symbolic import Model, derive, load_model
from fblin_ros.symbolic.model import parse_extension
from fblin_ros.symbolic.derive import equilibrium_input


def parse_model_parameters(entries) -> dict[str, float]:
    """``["w=1.2", "mu=0.4"]`` → ``{"w": 1.2, "mu": 0.4}`` (``ValueError`` naming a bad entry)."""
    out: dict[str, float] = {}
    for entry in entries or []:
        name, sep, value = str(entry).partition("=")
        try:
            if not sep:
                raise ValueError
            out[name.strip()] = float(value)
        except ValueError:
            raise ValueError(f"model_parameters entry {entry!r} must be 'name=number'") from None
    return out


def load_node_model(path: str, overrides, extend: str = "") -> Model:
    """The model file at ``path`` (relative paths: cwd, then the package's config/), with
    parameter overrides and an optional dynamic-extension request (``auto`` or ``u1=1,u2=0``)."""
    model = load_model(resolve_path(path, what="model file"))
    values = parse_model_parameters(overrides)
    if values:
        model = model.with_parameters(values)
    ext = parse_extension(extend)
    if ext is not None:
        model = dataclasses.replace(model, dynamic_extension=ext)
    return model


def model_params() -> list[Param]:
    """The parameters both model nodes share."""
    return [
        Param("model", "", "model file (YAML: states, inputs, parameters, f, g, h); relative "
              "paths are looked up in the working directory, then the package's config/",
              kind="string"),
        Param("model_parameters", None, "overrides of the model's parameter values, "
              "'name=value' entries", kind="string_array"),
        Param("state_stamped", True, "state data[0] is the stamp [s], then x; false: data = x "
              "and the node clock gives the time", kind="bool"),
    ]


def _gains_check(v) -> None:
    if v is not None and len(v) == 0:
        raise ValueError("must not be empty")


def split_per_output(values, gamma) -> list[list[float]] | None:
    """A flat parameter list → one list per output (``γ`` values for all, or ``Σ γ_i``)."""
    if values is None:
        return None
    values = [float(v) for v in values]
    if len(set(gamma)) == 1 and len(values) == gamma[0]:
        return [values] * len(gamma)
    if len(values) == sum(gamma):
        out, i = [], 0
        for g in gamma:
            out.append(values[i:i + g])
            i += g
        return out
    raise GainError(f"relative degrees {tuple(gamma)} need {sum(gamma)} values output-major"
                    + (f" (or {gamma[0]} for every output)" if len(set(gamma)) == 1 else "")
                    + f", got {len(values)}")


def gains_from(values: dict, gamma, names) -> tuple:
    poles, k = values.get("poles"), values.get("k")
    if poles is not None and k is not None:
        raise GainError("give either 'poles' or 'k', not both")
    return output_gains(gamma, poles=split_per_output(poles, gamma),
                        k=split_per_output(k, gamma), names=names)


def _per_output(values, p: int, name: str) -> np.ndarray:
    arr = np.asarray(values, dtype=float).ravel()
    if arr.size == 1:
        return np.full(p, float(arr[0]))
    if arr.size != p:
        raise ValueError(f"reference.{name} needs {p} values (one per output) or one for all, "
                         f"got {arr.size}")
    return arr


def make_reference(values: dict, p: int, order: int):
    """Sinusoid or setpoint per output from the ``reference.*`` parameters."""
    off = _per_output(values["reference.offset"], p, "offset")
    if values["reference.type"] == "setpoint":
        return Setpoint(off, order=order)
    return JointSinusoid(offset=off, amplitude=_per_output(values["reference.amplitude"], p,
                                                           "amplitude"),
                         frequency=_per_output(values["reference.frequency"], p, "frequency"),
                         phase=_per_output(values["reference.phase"], p, "phase"), order=order)


def stamped_array(labels: str, size: int) -> Float64MultiArray:
    msg = Float64MultiArray()
    msg.layout.dim = [MultiArrayDimension(label=labels, size=size, stride=size)]
    return msg


class ModelControllerNode(ControllerNode):
    """Generic model controller node (see the module docstring for topics and parameters)."""

    def __init__(self, **node_kwargs) -> None:
        specs = [
            *model_params(),
            Param("extend", "", "dynamic extension: '' (as the model file says), 'auto', or "
                  "'input=count,...'", kind="string"),
            Param("poles", None, "closed-loop poles [1/s] (real): γ values for every output, or "
                  "Σγ_i output-major", kind="double_array", dynamic=True, check=_gains_check),
            Param("k", None, "instead of poles: chain gains k_0..k_{γ−1} (k_0 on the error), γ "
                  "for every output or Σγ_i output-major", kind="double_array", dynamic=True,
                  check=_gains_check),
            Param("reference.type", "sinusoid", "sinusoid | setpoint", kind="string",
                  check=one_of("sinusoid", "setpoint")),
            Param("reference.offset", [0.0], "offset / setpoint per output (or one for all) "
                  "[output units]", kind="double_array"),
            Param("reference.amplitude", [0.0], "sinusoid amplitude per output [output units]",
                  kind="double_array"),
            Param("reference.frequency", [0.0], "sinusoid frequency per output [Hz]",
                  kind="double_array", minimum=0.0),
            Param("reference.phase", [0.0], "sinusoid phase per output [rad]",
                  kind="double_array"),
            Param("xi0", None, "initial compensator (dynamic extension only); default: the ξ "
                  "that puts the output derivatives on the reference at the first state",
                  kind="double_array"),
            Param("singular_tol", 1e-9, "|det G| at or below which the law is singular",
                  minimum=0.0),
            Param("u_min", None, "lower input limits, one per input", kind="double_array"),
            Param("u_max", None, "upper input limits, one per input", kind="double_array"),
            Param("safe_mode", "zero", "command on a bad or stale state or a singular G: zero | "
                  "equilibrium (the input u* holding x*)", kind="string",
                  check=one_of("zero", "equilibrium")),
        ]
        super().__init__("model_controller", Float64MultiArray, "state", extra_params=specs,
                         **node_kwargs)
        p = self.params
        if not p["model"]:
            raise ValueError("parameter 'model' is required: the path of a model file "
                             "(for example models/example3.yaml)")
        model = load_node_model(p["model"], p["model_parameters"], p["extend"])
        d = derive(model)
        self.derivation = d
        self.model = d.original
        gamma = d.gamma
        names = d.model.output_names
        ref = make_reference(p.values, len(gamma), max(max(gamma), 2))
        self.controller = SymbolicController(
            d, ref, gains_from(p.values, gamma, names), xi0=p["xi0"],
            singular_tol=p["singular_tol"], u_min=p["u_min"], u_max=p["u_max"])
        n, m = self.model.n, self.model.m
        self._n = n
        self._stamped = p["state_stamped"]
        u_star = equilibrium_input(d.original)
        self._safe = np.zeros(m) if p["safe_mode"] == "zero" else u_star
        self.cmd_pub = self.create_publisher(Float64MultiArray, "input", CONTROL_QOS)
        self.ref_pub = self.create_publisher(Float64MultiArray, "~/reference", CONTROL_QOS)
        self.err_pub = self.create_publisher(Float64MultiArray, "~/error", CONTROL_QOS)
        self.xi_pub = (self.create_publisher(Float64MultiArray, "~/compensator", CONTROL_QOS)
                       if self.controller.n_xi else None)
        self._cmd = Float64MultiArray()
        rows = max(max(gamma), 2) + 1
        self._ref_msg = stamped_array("t,y_d^(0..%d) x %s row-major" % (rows - 1, ",".join(names)),
                                      1 + rows * len(gamma))
        err_labels = ",".join(f"{nm}^({k})" for nm, g in zip(names, gamma) for k in range(g))
        self._err_msg = stamped_array("t," + err_labels, 1 + d.rho)
        self._xi_msg = stamped_array("t," + ",".join(d.model.state_names[n:]),
                                     1 + self.controller.n_xi)
        eig = np.round(np.linalg.eigvals(self.controller.closed_loop_matrix), 4)
        ext = f", dynamic extension {dict(d.extension)}" if d.extension else ""
        self.get_logger().info(
            f"model {self.model.name}: relative degree {gamma}{ext}; states "
            f"{list(self.model.state_names)}, inputs {list(self.model.input_names)}; "
            f"closed-loop eigenvalues {eig.tolist()}")

    def close(self) -> None:
        """At exit (``runner.run``): wait for subscribers to acknowledge the last messages."""
        wait_for_acks([self.cmd_pub, self.ref_pub, self.err_pub, self.xi_pub,
                       self.diag.pub])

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
        return gains_from(chosen, self.derivation.gamma, self.derivation.model.output_names)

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

    def publish_safe_command(self) -> None:
        self._cmd.data = self._safe.tolist()
        self.cmd_pub.publish(self._cmd)

    def publish_telemetry(self, msg, t: float, ev) -> None:
        t_abs = t + (self.t0 or 0.0)
        self._ref_msg.data = [t_abs, *ev.reference.ravel().tolist()]
        self.ref_pub.publish(self._ref_msg)
        self._err_msg.data = [t_abs, *ev.error.tolist()]
        self.err_pub.publish(self._err_msg)
        if self.xi_pub is not None:
            self._xi_msg.data = [t_abs, *self.controller.xi.tolist()]
            self.xi_pub.publish(self._xi_msg)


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
