"""Parameters declared on a node from their specs (:mod:`fblin_ros.params.spec`).

Each :class:`~fblin_ros.params.spec.Param` becomes ``declare_parameter(name, default,
ParameterDescriptor(...))`` with its description, its range (``floating_point_range`` /
``integer_range`` from ``minimum``/``maximum``, so ``ros2 param describe`` shows it) and
``read_only = not dynamic``. A value is coerced and checked at start-up (a bad one raises
``ValueError`` naming the parameter, which ``runner.run`` turns into a clean exit 2) and on every
change (an on-set callback rejecting with the reason).
"""
from __future__ import annotations

from collections.abc import Callable, Sequence
from typing import Any

from rcl_interfaces.msg import (FloatingPointRange, IntegerRange, ParameterDescriptor,
                                SetParametersResult)
from rclpy.exceptions import ParameterNotDeclaredException
from rclpy.node import Node

from fblin_ros.params.spec import Param
from fblin_ros.params.validate import unknown_faults, unknown_sentence


class UnknownParameter(ParameterNotDeclaredException):
    """A change of a parameter the node does not have, refused with the project's sentence
    (rclpy's own reads "Invalid access to undeclared parameter(s): []"); the parameter service
    returns ``str(exc)`` as the reason."""

    def __init__(self, text: str) -> None:
        Exception.__init__(self, text)

_INT_MIN, _INT_MAX = -(2**63), 2**63 - 1


def descriptor(spec: Param) -> ParameterDescriptor:
    """The ROS descriptor of a spec: description, range, read-only unless dynamic.

    Typing stays dynamic (a ``None`` default is "unset", and YAML's ``10`` is accepted where a
    double is expected); the range is checked by ``Param.coerce`` for arrays as well.
    """
    d = ParameterDescriptor(description=spec.description, dynamic_typing=True,
                            read_only=not spec.dynamic)
    if spec.minimum is not None or spec.maximum is not None:
        if spec.kind in ("double", "double_array"):
            lo = -float("inf") if spec.minimum is None else float(spec.minimum)
            hi = float("inf") if spec.maximum is None else float(spec.maximum)
            d.floating_point_range = [FloatingPointRange(from_value=lo, to_value=hi, step=0.0)]
        else:
            lo = _INT_MIN if spec.minimum is None else int(spec.minimum)
            hi = _INT_MAX if spec.maximum is None else int(spec.maximum)
            d.integer_range = [IntegerRange(from_value=lo, to_value=hi, step=0)]
    return d


class Parameters:
    """Declared, validated parameter values of one node: ``params["kp"]``.

    ``on_change(candidate: dict)`` is called with the full set of values a change would produce; it
    raises ``ValueError`` to reject (gains that are not Hurwitz, say) or applies them.
    """

    def __init__(self, node: Node, specs: Sequence[Param],
                 on_change: Callable[[dict[str, Any]], None] | None = None) -> None:
        self.node = node
        self.specs = {s.name: s for s in specs}
        self.values: dict[str, Any] = {}
        self.on_change = on_change
        # a name the params file (or -p) gives that no spec declares is a typo, refused by name
        # with the nearest known one — rclpy would ignore it silently
        faults = unknown_faults(list(specs), {n: None for n in getattr(
            node, "_parameter_overrides", {})})
        if faults:
            raise ValueError("; ".join(faults))
        for s in specs:
            p = node.declare_parameter(s.name, s.default, descriptor(s))
            self.values[s.name] = s.coerce(p.value)
        node.add_on_set_parameters_callback(self._on_set)
        node.add_pre_set_parameters_callback(self._pre_set)

    def __getitem__(self, name: str) -> Any:
        return self.values[name]

    def get(self, name: str, default: Any = None) -> Any:
        v = self.values.get(name)
        return default if v is None else v

    def _pre_set(self, params):
        """Refuse a change naming a parameter this node does not declare, by name with the
        nearest known one (before rclpy's check, whose message lists nothing)."""
        for p in params:
            if not self.node.has_parameter(p.name):
                known = sorted(self.specs)
                raise UnknownParameter(f"{self.node.get_name()}: "
                                       f"{unknown_sentence(p.name, known)}; nothing was changed")
        return params

    def _on_set(self, params) -> SetParametersResult:
        candidate = dict(self.values)
        try:
            for p in params:
                spec = self.specs.get(p.name)
                if spec is None:
                    continue  # use_sim_time and other rclpy parameters
                if not spec.dynamic:
                    raise ValueError(f"parameter '{p.name}' cannot change at run time; restart")
                candidate[p.name] = spec.coerce(p.value)
            if self.on_change is not None:
                self.on_change(candidate)
        except ValueError as exc:
            self.node.get_logger().warning(f"rejected parameter change: {exc}")
            return SetParametersResult(successful=False, reason=str(exc))
        self.values = candidate
        return SetParametersResult(successful=True)
