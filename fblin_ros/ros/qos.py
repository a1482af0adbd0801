"""The QoS profiles of the loop's topics, defined once for nodes, recorder, tests and benchmarks."""
from __future__ import annotations

from rclpy.qos import DurabilityPolicy, HistoryPolicy, QoSProfile, ReliabilityPolicy

#: QoS of every publisher: reliable, with a deep writer history so that a reader that stalls for
#: a moment (the recorder writing a chunk on a loaded machine) still receives every sample, and
#: transient local, so that a reader that asks for it (the recorder) gets that history when the
#: writer matches it late: DDS matches a reader and a writer in each participant separately, and a
#: controller's writers were seen to match the recorder's readers 5-22 lockstep steps after the
#: recorder had matched them. Volatile readers (the loop's own, LATEST_QOS) get no
#: history: a restarted node never acts on old samples.
CONTROL_QOS = QoSProfile(depth=1000, reliability=ReliabilityPolicy.RELIABLE,
                         history=HistoryPolicy.KEEP_LAST,
                         durability=DurabilityPolicy.TRANSIENT_LOCAL)
#: CONTROL_QOS for a reader that wants only what is published after it matched
CONTROL_QOS_VOLATILE = QoSProfile(depth=1000, reliability=ReliabilityPolicy.RELIABLE,
                                  history=HistoryPolicy.KEEP_LAST,
                                  durability=DurabilityPolicy.VOLATILE)
#: QoS of the loop's own subscriptions (state in the controller, command in the sim): reliable,
#: newest only — a controller that falls behind acts on the latest state, never on a backlog.
LATEST_QOS = QoSProfile(depth=1, reliability=ReliabilityPolicy.RELIABLE,
                        history=HistoryPolicy.KEEP_LAST, durability=DurabilityPolicy.VOLATILE)
