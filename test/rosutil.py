"""In-process ROS test harness: a private context on its own domain, a probe node, spinning."""
from __future__ import annotations

import time
from collections import defaultdict

import rclpy
from rclpy.context import Context
from rclpy.executors import SingleThreadedExecutor
from rclpy.parameter import Parameter

from conftest import fresh_domain_id


class RosHarness:
    """``h = RosHarness()``; ``h.add(node)``; ``h.spin_until(cond, timeout)``; ``h.close()``."""

    def __init__(self) -> None:
        self.context = Context()
        rclpy.init(context=self.context, domain_id=fresh_domain_id())
        self.executor = SingleThreadedExecutor(context=self.context)
        self.nodes = []
        self.probe = rclpy.create_node("probe", context=self.context)
        self.add(self.probe)
        self.received = defaultdict(list)

    def add(self, node):
        self.nodes.append(node)
        self.executor.add_node(node)
        return node

    def listen(self, msg_type, topic, qos=100):
        self.probe.create_subscription(msg_type, topic,
                                       lambda m, t=topic: self.received[t].append(m), qos)

    def publisher(self, msg_type, topic, qos=10):
        return self.probe.create_publisher(msg_type, topic, qos)

    def spin_until(self, cond, timeout=5.0) -> bool:
        end = time.monotonic() + timeout
        while time.monotonic() < end:
            self.executor.spin_once(timeout_sec=0.01)
            if cond():
                return True
        return False

    def spin_for(self, seconds: float) -> None:
        self.spin_until(lambda: False, seconds)

    def wait_matched(self, pub, n=1, timeout=5.0) -> bool:
        return self.spin_until(lambda: pub.get_subscription_count() >= n, timeout)

    def close(self) -> None:
        for n in self.nodes:
            n.destroy_node()
        self.executor.shutdown()
        rclpy.try_shutdown(context=self.context)


def overrides(**params) -> list[Parameter]:
    """``overrides(urdf="x", reference__type="setpoint")`` — ``__`` stands for ``.``."""
    return [Parameter(k.replace("__", "."), value=v) for k, v in params.items()]
