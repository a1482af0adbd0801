"""The QoS profiles of the loop's topics, defined once for nodes, recorder, tests and benchmarks."""
from __future__ import annotations

from rclpy.qos import DurabilityPolicy, HistoryPolicy, QoSProfile, ReliabilityPolicy

#: QoS of every publisher: reliable, with a deep writer history so that a reader that stalls for
#: a moment (the recorder writing a chunk on a loaded machine) still receives every sample.
CONTROL_QOS = QoSProfile(depth=1000, reliability=ReliabilityPolicy.RELIABLE,
                         history=HistoryPolicy.KEEP_LAST, durability=DurabilityPolicy.VOLATILE)
#: QoS of the loop's own subscriptions (state in the controller, command in the sim): reliable,
#: newest only — a controller that falls behind acts on the latest state, never on a backlog.
LATEST_QOS = QoSProfile(depth=1, reliability=ReliabilityPolicy.RELIABLE,
                        history=HistoryPolicy.KEEP_LAST, durability=DurabilityPolicy.VOLATILE)
