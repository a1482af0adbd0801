"""The bare rclpy echo the controller's round trip is compared with: joint_states in,
a Float64MultiArray of the same length out, nothing else. Spun exactly like our nodes.
``raw`` takes the state's CDR bytes and sends the command's instead of rclpy's messages: the
floor of a Python node, printed beside the echo.

``after_us`` > 0 makes it a probe of the executor: that much busy work after each publish, in the
callback or (``defer_after``) from a zero-period timer armed after the publish, as the
controller nodes defer their telemetry (``ControllerNode.run_after_command``)."""
from __future__ import annotations

import time

from rclpy.node import Node
from sensor_msgs.msg import JointState
from std_msgs.msg import Float64MultiArray

from fblin_ros.bag.cdr import JointStateDecoder
from fblin_ros.bag.encoders import float64_multi_array_template
from fblin_ros import topics
from fblin_ros.ros.qos import CONTROL_QOS, LATEST_QOS
from fblin_ros.ros.runner import run


class EchoNode(Node):
    """joint_states → effort_controller/commands, copying the positions."""

    def __init__(self, **kwargs) -> None:
        super().__init__("echo", **kwargs)
        # treated like the loop's nodes when they get it (the soak gives both SCHED_FIFO)
        self.declare_parameter("realtime_priority", 0)
        self.after_s = self.declare_parameter("after_us", 0.0).value * 1e-6
        self.defer = self.declare_parameter("defer_after", False).value
        self.timer = self.create_timer(0.0, self.after)
        self.timer.cancel()
        #: ``raw``: take the state's CDR bytes and send the command's (the floor of a Python
        #: node: no message conversion either way)
        self.raw = self.declare_parameter("raw", False).value
        self.pub = self.create_publisher(Float64MultiArray, topics.EFFORT_COMMANDS,
                                         CONTROL_QOS)
        self.msg = Float64MultiArray()
        self._decoder = JointStateDecoder()
        self._template, self._n = None, -1
        self.create_subscription(JointState, topics.JOINT_STATES,
                                 self.on_raw if self.raw else self.on_state, LATEST_QOS,
                                 raw=self.raw)
        self.get_logger().info("echo up")

    def on_state(self, msg: JointState) -> None:
        self.msg.data = msg.position.tolist()
        self.pub.publish(self.msg)
        if self.after_s > 0.0:
            self._after_publish()

    def on_raw(self, buf: bytes) -> None:
        pos = self._decoder(buf)[2]
        if self._template is None or self._n != len(pos):
            self._n, self._template = len(pos), float64_multi_array_template(len(pos))
        self.pub.publish(self._template.fill(pos))
        if self.after_s > 0.0:
            self._after_publish()

    def _after_publish(self) -> None:
        if self.defer:
            self.timer.reset()
        else:
            self.after()

    def after(self) -> None:
        """``after_us`` of busy work (what a node does once its command is out)."""
        self.timer.cancel()
        end = time.perf_counter() + self.after_s
        while time.perf_counter() < end:
            pass


def main(args=None) -> int:
    return run(EchoNode, args)


if __name__ == "__main__":
    raise SystemExit(main())
