"""A parameter: its name, default, unit, range, and the check of a value — without ROS.

Every node declares its parameters from these specs (:class:`fblin_ros.ros.params.Parameters`
turns them into ``declare_parameter`` calls with ``ParameterDescriptor`` ranges), and every
ROS-free builder (``*_from_params`` in :mod:`fblin_ros.params`) resolves a params-file section
against the same specs, so a default, a range or a check is written once.
"""
from __future__ import annotations

import inspect
import math
from collections.abc import Callable, Iterable, Mapping
from dataclasses import dataclass
from typing import Any

#: the kinds a parameter may have (ROS 2 parameter types without byte arrays)
KINDS = ("double", "int", "bool", "string", "double_array", "int_array", "string_array",
         "bool_array")
_NUMERIC = ("double", "int", "double_array", "int_array")


@dataclass(frozen=True)
class Param:
    """A node parameter.

    ``kind`` is one of :data:`KINDS`; ``default=None`` makes it optional-unset (``None`` until
    given). ``check(value)`` raises ``ValueError`` with the reason for a bad value. ``dynamic``
    parameters may change at run time (the others are read-only once the node runs).
    ``minimum``/``maximum`` bound a number (or each element of an array).
    """

    name: str
    default: Any
    description: str
    kind: str = "double"
    check: Callable[[Any], None] | None = None
    dynamic: bool = False
    minimum: float | None = None
    maximum: float | None = None

    def __post_init__(self) -> None:
        if self.kind not in KINDS:
            raise ValueError(f"parameter '{self.name}': unknown kind {self.kind!r}; one of {KINDS}")
        if (self.minimum is not None or self.maximum is not None) and self.kind not in _NUMERIC:
            raise ValueError(f"parameter '{self.name}': a range needs a numeric kind, not "
                             f"{self.kind}")

    def coerce(self, value: Any) -> Any:
        """The value as ``kind`` (int → float for doubles), or ``ValueError`` saying why not."""
        if value is None:
            return None
        k = self.kind
        try:
            if k == "double":
                if isinstance(value, bool) or not isinstance(value, (int, float)):
                    raise TypeError
                out: Any = float(value)
            elif k == "int":
                if isinstance(value, bool) or not isinstance(value, int):
                    raise TypeError
                out = int(value)
            elif k == "bool":
                if not isinstance(value, bool):
                    raise TypeError
                out = value
            elif k == "string":
                if not isinstance(value, str):
                    raise TypeError
                out = value
            elif k in ("double_array", "int_array"):
                if isinstance(value, (int, float)) and not isinstance(value, bool):
                    value = [value]  # one number: "one for all" (``kp: 100`` for ``[100]``)
                seq = list(value) if not isinstance(value, (str, bytes)) else None
                if seq is None or any(isinstance(v, bool) or not isinstance(v, (int, float))
                                      for v in seq):
                    raise TypeError
                if k == "int_array" and any(not isinstance(v, int) for v in seq):
                    raise TypeError
                out = [float(v) for v in seq] if k == "double_array" else [int(v) for v in seq]
            elif k == "bool_array":
                if isinstance(value, bool):
                    value = [value]  # one value: "one for all"
                seq = list(value) if not isinstance(value, (str, bytes)) else None
                if seq is None or any(not isinstance(v, bool) for v in seq):
                    raise TypeError
                out = seq
            else:  # string_array
                seq = list(value) if not isinstance(value, (str, bytes)) else None
                if seq is None or any(not isinstance(v, str) for v in seq):
                    raise TypeError
                out = seq
        except (TypeError, OverflowError):
            raise ValueError(f"parameter '{self.name}' must be {k.replace('_', ' ')}, got "
                             f"{value!r}") from None
        if k in _NUMERIC:
            for v in (out if isinstance(out, list) else [out]):
                if not math.isfinite(v):
                    raise ValueError(f"parameter '{self.name}' must be finite, got {value!r}")
                if self.minimum is not None and v < self.minimum:
                    raise ValueError(f"parameter '{self.name}' must be >= {self.minimum}, got {v}")
                if self.maximum is not None and v > self.maximum:
                    raise ValueError(f"parameter '{self.name}' must be <= {self.maximum}, got {v}")
        if self.check is not None:
            try:
                self.check(out)
            except ValueError as exc:
                raise ValueError(f"parameter '{self.name}': {exc}") from None
        return out


def one_of(*allowed: str) -> Callable[[Any], None]:
    """A ``Param.check`` accepting only the ``allowed`` strings."""
    def check(v):
        if v not in allowed:
            raise ValueError(f"must be one of {list(allowed)}, got {v!r}")
    return check


def default_of(fn: Callable[..., Any], name: str) -> Any:
    """The default of argument ``name`` of ``fn`` (a law's or reference's constructor), so that a
    spec reads the default the code already has instead of writing it a second time."""
    return inspect.signature(fn).parameters[name].default


def complex_poles(values: Mapping[str, Any]) -> list[complex]:
    """The closed-loop poles of a section's ``poles`` (real parts) and ``poles_imag`` (imaginary
    parts, default all zero) [1/s]; ``ValueError`` when the two lists differ in length."""
    re = values.get("poles") or []
    im = values.get("poles_imag") or [0.0] * len(re)
    if len(im) != len(re):
        raise ValueError(f"'poles_imag' needs one value per pole ({len(re)}), got {len(im)}")
    return [complex(a, b) for a, b in zip(re, im)]


def flatten(section: Mapping[str, Any], prefix: str = "") -> dict[str, Any]:
    """A params-file section's nested mappings as ROS names them: ``reference: {type: x}`` is the
    parameter ``reference.type``."""
    out: dict[str, Any] = {}
    for key, value in section.items():
        name = f"{prefix}{key}"
        if isinstance(value, Mapping):
            out.update(flatten(value, name + "."))
        else:
            out[name] = value
    return out


def resolve(specs: Iterable[Param], values: Mapping[str, Any] | None = None) -> dict[str, Any]:
    """Every parameter of ``specs``: the value given in ``values`` (nested or dotted names, as a
    params file's ``ros__parameters`` or a node's declared values), coerced and checked, else the
    default. Names not in ``specs`` are ignored, as a ROS node ignores undeclared parameters."""
    flat = flatten(values or {})
    return {s.name: s.coerce(flat.get(s.name, s.default)) for s in specs}


def unknown(specs: Iterable[Param], values: Mapping[str, Any]) -> list[str]:
    """The names in ``values`` that no spec declares (typos a user may want to hear about)."""
    declared = {s.name for s in specs}
    return sorted(n for n in flatten(values) if n not in declared)
