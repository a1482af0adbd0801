"""Live parameter changes a bag recorded (``/parameter_events``: the recorder's
``record_parameter_events``, which ``fblin run`` turns on), on the error telemetry's time axis.

Every rclpy node publishes a ``rcl_interfaces/msg/ParameterEvent`` when a parameter is declared
(``new_parameters``) or set (``changed_parameters``); only the changes are kept. Their time on
the plots' axis (``t − t0`` of the error's stamps) is:

* on a sim-time bag (it holds ``/clock``), the sim time the clock had last published when the
  event was logged: the controller stamps its events on its own clock (the wall clock, unless
  it runs ``use_sim_time``), and the log time is the recorder's, so the bag's own ``/clock``
  messages (log time → sim time) are the one mapping that holds for every node;
* otherwise the event's own stamp (the node's clock, as the error stamps are).

ROS-free: the events are decoded from the bag's schema.
"""
from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path

import numpy as np

from fblin_ros import topics
from fblin_ros.bag import cdr
from fblin_ros.bag.reader import BagReader

#: rcl_interfaces/msg/ParameterType → the ParameterValue field holding the value
_VALUE_FIELDS = {1: "bool_value", 2: "integer_value", 3: "double_value", 4: "string_value",
                 5: "byte_array_value", 6: "bool_array_value", 7: "integer_array_value",
                 8: "double_array_value", 9: "string_array_value"}


@dataclass(frozen=True)
class ParameterChange:
    """One event's changes: ``t`` [s] on the error's axis (``t − t0``), the ``node`` and its
    ``changes`` as ``(name, value as text)``."""

    t: float
    node: str
    changes: tuple[tuple[str, str], ...]

    def label(self) -> str:
        """``node: name = value, …`` (what a plot's marker says)."""
        return f"{self.node.lstrip('/')}: " + ", ".join(f"{k} = {v}" for k, v in self.changes)

    def to_dict(self) -> dict:
        return {"t_s": self.t, "node": self.node, "changes": dict(self.changes)}


def value_text(value) -> str:
    """A ParameterValue as text: ``8.0``, ``[12.0, 12.0]``, ``'hold'``."""
    field = _VALUE_FIELDS.get(int(value.type))
    if field is None:
        return "(not set)"
    v = getattr(value, field)
    if isinstance(v, str):
        return repr(v)
    if isinstance(v, (bytes, bytearray)):
        return f"<{len(v)} bytes>"
    if isinstance(v, (list, tuple)) or hasattr(v, "tolist"):
        items = list(v.tolist() if hasattr(v, "tolist") else v)
        return "[" + ", ".join(f"{x:g}" if isinstance(x, float) else str(x) for x in items) + "]"
    return f"{v:g}" if isinstance(v, float) else str(v)


def parameter_changes(path: str | Path, t0_ns: int, sim_clock: bool) -> list[ParameterChange]:
    """The bag's live parameter changes, in order, at ``t − t0`` [s] (see the module's
    docstring for the clock); [] when it recorded none."""
    reader = BagReader(path)
    if topics.PARAMETER_EVENTS not in reader.topics:
        return []
    found: list[tuple[int, int, str, tuple[tuple[str, str], ...]]] = []
    for m in reader.messages([topics.PARAMETER_EVENTS]):
        ev = m.msg
        if not ev.changed_parameters:
            continue  # declarations at start-up (new_parameters), deletions
        stamp = int(ev.stamp.sec) * 1_000_000_000 + int(ev.stamp.nanosec)
        found.append((m.log_time, stamp, ev.node,
                      tuple((p.name, value_text(p.value)) for p in ev.changed_parameters)))
    if not found:
        return []
    if sim_clock and topics.CLOCK in reader.topics:
        log, sim = [], []
        for m in BagReader(path).messages([topics.CLOCK], decode=False):
            log.append(m.log_time)
            sim.append(cdr.clock(m.data))
        log_a, sim_a = np.asarray(log, dtype=np.int64), np.asarray(sim, dtype=np.int64)
        order = np.argsort(log_a, kind="stable")
        log_a, sim_a = log_a[order], sim_a[order]

        def when(t_log: int, _stamp: int) -> int:
            k = int(np.searchsorted(log_a, t_log, side="right")) - 1
            return int(sim_a[max(k, 0)]) if len(sim_a) else t_log
    else:
        def when(_t_log: int, stamp: int) -> int:
            return stamp
    return [ParameterChange((when(t_log, stamp) - t0_ns) * 1e-9, node, changes)
            for t_log, stamp, node, changes in found]
