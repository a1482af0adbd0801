"""``/diagnostics`` (diagnostic_msgs/DiagnosticArray) from every node, at a bounded rate."""
from __future__ import annotations

import math
import time
from typing import Any

import numpy as np
from builtin_interfaces.msg import Time as TimeMsg
from diagnostic_msgs.msg import DiagnosticArray, DiagnosticStatus, KeyValue
from rclpy.node import Node

from fblin_ros.topics import DIAGNOSTICS

#: diagnostic_msgs/DiagnosticStatus levels as ints (the message stores them as one byte)
OK, WARN, ERROR, STALE = 0, 1, 2, 3


class DiagnosticsReporter:
    """One ``DiagnosticStatus`` on ``/diagnostics``, at most every ``period`` seconds (wall clock),
    but at once when the level or message changes. ``values`` become KeyValue pairs."""

    def __init__(self, node: Node, name: str, hardware_id: str = "", period: float = 0.2) -> None:
        self.pub = node.create_publisher(DiagnosticArray, DIAGNOSTICS, 10)
        self.node = node
        self.name = f"{node.get_name()}: {name}"
        self.hardware_id = hardware_id
        self.period = period
        self._last = (None, None)
        self._t_last = -math.inf
        self.level = OK
        self.message = ""

    def due(self) -> bool:
        """Whether the period has passed since the last report."""
        return time.monotonic() - self._t_last >= self.period

    def report(self, level: int, message: str, values: dict[str, Any] | None = None,
               stamp: TimeMsg | tuple[int, int] | None = None) -> bool:
        """Publish if due; returns whether a message went out (``stamp``: a Time message or
        ``(sec, nanosec)``; default the node's clock now)."""
        now = time.monotonic()
        changed = (level, message) != self._last
        if not changed and now - self._t_last < self.period:
            return False
        self._last = (level, message)
        self._t_last = now
        self.level, self.message = level, message
        status = DiagnosticStatus(level=bytes([level]), name=self.name, message=message,
                                  hardware_id=self.hardware_id)
        if values:
            status.values = [KeyValue(key=str(k), value=_fmt(v)) for k, v in values.items()]
        arr = DiagnosticArray(status=[status])
        if stamp is None:
            stamp = self.node.get_clock().now().to_msg()
        elif isinstance(stamp, tuple):
            stamp = TimeMsg(sec=stamp[0], nanosec=stamp[1])
        arr.header.stamp = stamp
        self.pub.publish(arr)
        return True


def _fmt(v: Any) -> str:
    if isinstance(v, float):
        return f"{v:.6g}"
    if isinstance(v, np.ndarray):
        return np.array2string(v, precision=6, separator=", ")
    return str(v)
