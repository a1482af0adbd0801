"""The ``recorder`` node as a real process over DDS: SIGINT and SIGTERM close the bag, SIGKILL
leaves it readable up to the last chunk; the bytes recorded are the bytes published."""
from __future__ import annotations

import signal
import sys
import time

import numpy as np
import pytest
import yaml

pytest.importorskip("rclpy")
rosbags_rosbag2 = pytest.importorskip("rosbags.rosbag2")
from rosbags.typesys import Stores, get_typestore  # noqa: E402

from fblin_ros.bag import BagReader  # noqa: E402

from conftest import script  # noqa: E402

pytestmark = pytest.mark.ros
TYPESTORE = get_typestore(Stores.ROS2_JAZZY)

# Publishes message k with position/data = k and header stamp k µs, JointState and
# Float64MultiArray at ~200 Hz, DiagnosticArray every 20th tick, until stopped.
PUBLISHER = r"""
import signal, sys, time
import rclpy
from rclpy.node import Node
from rclpy.qos import QoSProfile, ReliabilityPolicy
from builtin_interfaces.msg import Time
from diagnostic_msgs.msg import DiagnosticArray, DiagnosticStatus
from sensor_msgs.msg import JointState
from std_msgs.msg import Float64MultiArray, Header
rclpy.init()
node = Node("test_publisher")
js = node.create_publisher(JointState, "joint_states", 10)
cmd = node.create_publisher(Float64MultiArray, "effort_controller/commands", 10)
diag = node.create_publisher(DiagnosticArray, "/diagnostics", 10)
stop = []
signal.signal(signal.SIGINT, lambda *a: stop.append(1))
signal.signal(signal.SIGTERM, lambda *a: stop.append(1))
k = 0
t_next = time.monotonic()
while not stop:
    h = Header(stamp=Time(sec=0, nanosec=1000 * k), frame_id="world")
    js.publish(JointState(header=h, name=["j1", "j2"], position=[float(k), -float(k)]))
    cmd.publish(Float64MultiArray(data=[float(k)]))
    if k % 20 == 0:
        diag.publish(DiagnosticArray(header=h,
                                     status=[DiagnosticStatus(name="pub", message=str(k))]))
    k += 1
    t_next += 0.005
    time.sleep(max(0.0, t_next - time.monotonic()))
node.destroy_node()
rclpy.try_shutdown()
"""


def published_joint_state(k: int):
    from builtin_interfaces.msg import Time
    from sensor_msgs.msg import JointState
    from std_msgs.msg import Header

    return JointState(header=Header(stamp=Time(sec=0, nanosec=1000 * k), frame_id="world"),
                      name=["j1", "j2"], position=[float(k), -float(k)])


def wait_for_messages(bag_dir, n: int, timeout: float = 20.0) -> int:
    """Poll metadata.yaml (rewritten at every flush) until it counts ``n`` messages."""
    deadline = time.monotonic() + timeout
    count = 0
    while time.monotonic() < deadline:
        try:
            meta = yaml.safe_load((bag_dir / "metadata.yaml").read_text())
            count = meta["rosbag2_bagfile_information"]["message_count"]
        except (OSError, yaml.YAMLError, TypeError, KeyError):
            count = 0
        if count >= n:
            return count
        time.sleep(0.05)
    raise AssertionError(f"recorder wrote only {count} messages to {bag_dir} in {timeout} s")


def start(procs, ros_env, tmp_path, *extra):
    bag_dir = tmp_path / "run"
    pub = procs([sys.executable, "-c", PUBLISHER], ros_env, "publisher")
    rec = procs([script("recorder"), "--ros-args",
                 "-p", "topics:=[joint_states, effort_controller/commands]",
                 "-p", "record_diagnostics:=true",
                 "-p", f"bag_dir:={bag_dir}", "-p", "flush_period:=0.2", *extra],
                ros_env, "recorder")
    return pub, rec, bag_dir


def contiguous(values) -> bool:
    v = np.asarray(values)
    return len(v) > 0 and bool(np.all(np.diff(v) == 1))


@pytest.mark.parametrize("sig", [signal.SIGINT, signal.SIGTERM], ids=["SIGINT", "SIGTERM"])
def test_signal_closes_a_complete_bag(procs, ros_env, tmp_path, sig):
    pub, rec, bag_dir = start(procs, ros_env, tmp_path,
                              "-p", "custom_data:=[params_file=/cfg/run.yaml, operator=test]")
    wait_for_messages(bag_dir, 300)
    t_stop = time.time_ns()
    rec.signal(sig)
    assert rec.wait(10) == 0, rec.output()
    pub.stop()
    assert "bag closed" in rec.output()

    meta = yaml.safe_load((bag_dir / "metadata.yaml").read_text())["rosbag2_bagfile_information"]
    counts = {e["topic_metadata"]["name"]: e["message_count"]
              for e in meta["topics_with_message_count"]}
    assert set(counts) == {"/joint_states", "/effort_controller/commands", "/diagnostics"}
    assert meta["custom_data"] == {"params_file": "/cfg/run.yaml", "operator": "test"}
    qos = {e["topic_metadata"]["name"]: e["topic_metadata"]["offered_qos_profiles"]
           for e in meta["topics_with_message_count"]}
    assert qos["/joint_states"][0]["reliability"] == "reliable"  # the publisher's offer

    seen = {t: [] for t in counts}
    reader_counts = dict.fromkeys(counts, 0)
    with rosbags_rosbag2.Reader(bag_dir) as reader:  # independent reader, directory form
        assert {c.topic: c.msgcount for c in reader.connections} == counts
        for conn, t, raw in reader.messages():
            reader_counts[conn.topic] += 1
            m = TYPESTORE.deserialize_cdr(raw, conn.msgtype)
            assert t <= t_stop + 1_000_000_000
            if conn.topic == "/joint_states":
                seen[conn.topic].append(int(m.position[0]))
            elif conn.topic == "/effort_controller/commands":
                seen[conn.topic].append(int(m.data[0]))
    assert reader_counts == counts and meta["message_count"] == sum(counts.values())
    # reliable, deep queue: no message lost between the first and the last recorded
    assert contiguous(seen["/joint_states"]) and contiguous(seen["/effort_controller/commands"])
    assert counts["/joint_states"] >= 150

    # the bytes in the bag are the bytes on the wire, and equal our exact serializer's
    from fblin_ros.ros.bag_io import serialize

    reader = BagReader(bag_dir)
    times = []
    for m in reader.messages(["/joint_states"], decode=False):
        k = int(round(TYPESTORE.deserialize_cdr(m.data, m.type).position[0]))
        assert m.data == serialize(published_joint_state(k))
        times.append(m.log_time)
    assert reader.report.complete
    assert np.all(np.diff(times) >= 0)  # receive times, in order
    rate = (len(times) - 1) / ((times[-1] - times[0]) * 1e-9)
    assert 100 < rate < 300  # ~200 Hz publisher


def test_sigkill_leaves_bag_readable_and_reindex_repairs_it(procs, ros_env, tmp_path):
    """SIGKILL mid-run: readable up to the last chunk; ``fblin bag reindex`` then gives a bag
    that rosbags reads (it needs a footer) with counts equal to metadata.yaml."""
    from fblin_ros.bag.info import bag_info
    from fblin_ros.bag.reindex import reindex

    pub, rec, bag_dir = start(procs, ros_env, tmp_path)
    flushed = wait_for_messages(bag_dir, 400)
    rec.signal(signal.SIGKILL)
    assert rec.wait(10) == -signal.SIGKILL
    pub.stop()

    reader = BagReader(bag_dir)
    values = [int(m.msg.position[0]) for m in reader.messages(["/joint_states"])]
    report = reader.report
    assert not report.complete and "TRUNCATED" in report.summary()
    assert contiguous(values)
    meta = yaml.safe_load((bag_dir / "metadata.yaml").read_text())["rosbag2_bagfile_information"]
    # metadata.yaml was rewritten after the last flushed chunk: it never claims more than is there
    readable = [(m.topic, m.log_time, m.data) for m in BagReader(bag_dir).messages(decode=False)]
    assert flushed <= meta["message_count"] <= len(readable)
    with pytest.raises(rosbags_rosbag2.ReaderError):  # no footer: rosbags cannot open it
        with rosbags_rosbag2.Reader(bag_dir):
            pass
    info = bag_info(bag_dir)
    assert info.message_count == len(readable)
    assert any("cut off" in n and "reindex" in n for n in info.notes), info.notes

    report = reindex(bag_dir)
    assert report.files[0].action == "repaired" and report.message_count == len(readable)
    meta = yaml.safe_load((bag_dir / "metadata.yaml").read_text())["rosbag2_bagfile_information"]
    counts = {e["topic_metadata"]["name"]: e["message_count"]
              for e in meta["topics_with_message_count"]}
    assert meta["message_count"] == sum(counts.values()) == len(readable)
    got = []
    with rosbags_rosbag2.Reader(bag_dir) as reader:
        assert {c.topic: c.msgcount for c in reader.connections} == counts
        for conn, t, raw in reader.messages():
            got.append((conn.topic, t, bytes(raw)))
    assert sorted(got, key=lambda m: m[1]) == sorted(readable, key=lambda m: m[1])
    positions = [int(TYPESTORE.deserialize_cdr(raw, "sensor_msgs/msg/JointState").position[0])
                 for topic, _t, raw in got if topic == "/joint_states"]
    assert positions == values  # the same contiguous run of messages
    again = BagReader(bag_dir)
    assert sum(1 for _ in again.messages(decode=False)) == len(readable)
    assert again.report.complete and not bag_info(bag_dir).notes


def test_bad_parameters_exit_cleanly(procs, ros_env, tmp_path):
    (tmp_path / "taken").mkdir()
    (tmp_path / "taken" / "metadata.yaml").write_text("rosbag2_bagfile_information: {}\n")
    cases = [
        ([], "nothing to record"),
        (["-p", "topics:=[a]", "-p", f"bag_dir:={tmp_path / 'taken'}"], "already exists"),
        (["-p", "topics:=[a]", "-p", "types:=[a-sensor_msgs/msg/JointState]",
          "-p", f"bag_dir:={tmp_path / 'x'}"], "topic:pkg/msg/Type"),
        (["-p", "topics:=[a]", "-p", "qos_reliability:=sometimes",
          "-p", f"bag_dir:={tmp_path / 'y'}"], "qos_reliability"),
        (["-p", "topics:=[a]", "-p", "custom_data:=[novalue]",
          "-p", f"bag_dir:={tmp_path / 'z'}"], "key=value"),
    ]
    started = [(procs([script("recorder"), "--ros-args", *args], ros_env, "bad"), expect)
               for args, expect in cases]
    for proc, expect in started:
        assert proc.wait(15) == 2, proc.output()
        assert "[fatal]" in proc.output() and expect in proc.output(), proc.output()


# Publishes Float64MultiArray [k] on each topic in argv[2:] at ~200 Hz with reliability argv[1].
SIMPLE_PUBLISHER = r"""
import signal, sys, time
import rclpy
from rclpy.node import Node
from rclpy.qos import QoSProfile, ReliabilityPolicy
from std_msgs.msg import Float64MultiArray
rclpy.init()
node = Node("simple_publisher")
rel = ReliabilityPolicy.BEST_EFFORT if sys.argv[1] == "best_effort" else ReliabilityPolicy.RELIABLE
pubs = [node.create_publisher(Float64MultiArray, t, QoSProfile(depth=10, reliability=rel))
        for t in sys.argv[2:]]
stop = []
signal.signal(signal.SIGINT, lambda *a: stop.append(1))
signal.signal(signal.SIGTERM, lambda *a: stop.append(1))
k = 0
while not stop:
    for p in pubs:
        p.publish(Float64MultiArray(data=[float(k)]))
    k += 1
    time.sleep(0.005)
node.destroy_node()
rclpy.try_shutdown()
"""


def recorded_values(bag_dir, topic):
    return [int(m.msg.data[0]) for m in BagReader(bag_dir).messages([topic])]


def test_typed_topic_waits_for_a_late_best_effort_publisher(procs, ros_env, tmp_path):
    """``types`` subscribes before any publisher exists (reliable); a best-effort publisher
    that appears later is matched by re-subscribing best effort, and its QoS is recorded."""
    bag_dir = tmp_path / "late"
    params = tmp_path / "rec.yaml"
    params.write_text(yaml.safe_dump({"recorder": {"ros__parameters": {
        "topics": ["late"], "types": ["/late:std_msgs/msg/Float64MultiArray"],
        "bag_dir": str(bag_dir), "flush_period": 0.2}}}))
    rec = procs([script("recorder"), "--ros-args", "--params-file", str(params)], ros_env,
                "recorder")
    time.sleep(1.0)
    pub = procs([sys.executable, "-c", SIMPLE_PUBLISHER, "best_effort", "late"], ros_env, "pub")
    wait_for_messages(bag_dir, 100)
    rec.signal()
    assert rec.wait(10) == 0, rec.output()
    pub.stop()
    assert "re-subscribing best effort" in rec.output()
    meta = yaml.safe_load((bag_dir / "metadata.yaml").read_text())["rosbag2_bagfile_information"]
    (entry,) = meta["topics_with_message_count"]
    assert entry["topic_metadata"]["offered_qos_profiles"][0]["reliability"] == "best_effort"
    assert len(recorded_values(bag_dir, "/late")) == entry["message_count"] >= 100


def test_subscribe_last_waits_for_the_other_topics(procs, ros_env, tmp_path):
    """``subscribe_last: [b]``: b is not subscribed while a has no publisher (until
    match_timeout), so the first values published on b are not in the bag."""
    bag_dir = tmp_path / "last"
    pub = procs([sys.executable, "-c", SIMPLE_PUBLISHER, "reliable", "b"], ros_env, "pub")
    rec = procs([script("recorder"), "--ros-args", "-p", "topics:=[a, b]",
                 "-p", "subscribe_last:=[b]", "-p", "match_timeout:=3.0",
                 "-p", f"bag_dir:={bag_dir}", "-p", "flush_period:=0.2"], ros_env, "recorder")
    t0 = time.monotonic()
    wait_for_messages(bag_dir, 50)
    waited = time.monotonic() - t0
    rec.signal()
    assert rec.wait(10) == 0, rec.output()
    pub.stop()
    values = recorded_values(bag_dir, "/b")
    assert contiguous(values)
    assert waited > 3.0  # nothing before match_timeout, though b was published all along


# Waits for one subscriber on "burst", publishes argv[1] messages as fast as it can (a deep
# reliable history, so nothing is dropped at the writer), prints "done" and waits.
BURST_PUBLISHER = r"""
import sys, time
import rclpy
from rclpy.node import Node
from rclpy.qos import QoSProfile, ReliabilityPolicy
from std_msgs.msg import Float64MultiArray
rclpy.init()
node = Node("burst_publisher")
pub = node.create_publisher(Float64MultiArray, "burst",
                            QoSProfile(depth=5000, reliability=ReliabilityPolicy.RELIABLE))
while pub.get_subscription_count() < 1:
    time.sleep(0.01)
time.sleep(0.5)
for k in range(int(sys.argv[1])):
    pub.publish(Float64MultiArray(data=[float(k)] * 50))
pub.wait_for_all_acked()
print("done", flush=True)
time.sleep(30)
"""


def test_stop_right_after_a_burst_keeps_every_message(procs, ros_env, tmp_path):
    """SIGINT the moment the last message is acknowledged: what DDS delivered but the executor
    had not dispatched is drained into the bag before it closes."""
    bag_dir = tmp_path / "burst"
    params = tmp_path / "rec.yaml"
    params.write_text(yaml.safe_dump({"recorder": {"ros__parameters": {
        "topics": ["burst"], "types": ["/burst:std_msgs/msg/Float64MultiArray"],
        "bag_dir": str(bag_dir), "qos_depth": 5000}}}))
    rec = procs([script("recorder"), "--ros-args", "--params-file", str(params)], ros_env,
                "recorder")
    pub = procs([sys.executable, "-c", BURST_PUBLISHER, "3000"], ros_env, "publisher")
    deadline = time.monotonic() + 30
    while "done" not in pub.output() and time.monotonic() < deadline:
        time.sleep(0.01)
    assert "done" in pub.output(), pub.output()
    rec.signal(signal.SIGINT)
    assert rec.wait(15) == 0, rec.output()
    values = recorded_values(bag_dir, "/burst")
    assert values == list(range(3000)), (len(values), rec.output()[-300:])


def test_close_drains_what_the_executor_has_not_dispatched(tmp_path, ros_env):
    """In process, never spun: every message DDS delivered is still written at close()."""
    import rclpy
    from rclpy.context import Context
    from rclpy.parameter import Parameter
    from std_msgs.msg import Float64MultiArray

    from fblin_ros.ros.recorder_node import RecorderNode

    ctx = Context()
    rclpy.init(context=ctx, domain_id=int(ros_env["ROS_DOMAIN_ID"]))
    nodes = []
    try:
        node = RecorderNode(context=ctx, parameter_overrides=[
            Parameter("topics", value=["drain"]),
            Parameter("types", value=["/drain:std_msgs/msg/Float64MultiArray"]),
            Parameter("types_durability", value="volatile"),  # the probe publishes volatile
            Parameter("bag_dir", value=str(tmp_path / "drain"))])
        # ahead of its publishers a 'types' topic is subscribed with types_durability
        # (transient local by default: fblin_ros's publishers, never re-subscribed); ROS
        # publishes /diagnostics volatile
        assert not node.recorded["/drain"].durable
        nodes.append(node)
        probe = rclpy.create_node("probe", context=ctx)
        nodes.append(probe)
        pub = probe.create_publisher(Float64MultiArray, "/drain", 1000)
        deadline = time.monotonic() + 10
        while pub.get_subscription_count() < 1 and time.monotonic() < deadline:
            time.sleep(0.01)
        time.sleep(0.3)
        for k in range(500):
            pub.publish(Float64MultiArray(data=[float(k)]))
        pub.wait_for_all_acked()
        node.close()
        assert node.writer.counts == {"/drain": 500}
    finally:
        for n in nodes:
            n.destroy_node()
        rclpy.try_shutdown(context=ctx)
    assert recorded_values(tmp_path / "drain", "/drain") == list(range(500))


def test_types_topics_are_subscribed_transient_local_ahead_of_their_publishers(tmp_path,
                                                                             ros_env):
    """The default ``types_durability``: a 'types' topic subscribed before any publisher asks
    for transient local (what the loop's publishers offer: the reader is never replaced at the
    start of a run), /diagnostics volatile; a bad value is refused."""
    import rclpy
    from rclpy.context import Context
    from rclpy.parameter import Parameter
    from rclpy.qos import DurabilityPolicy

    from fblin_ros.ros.recorder_node import RecorderNode

    ctx = Context()
    rclpy.init(context=ctx, domain_id=int(ros_env["ROS_DOMAIN_ID"]))
    try:
        node = RecorderNode(context=ctx, parameter_overrides=[
            Parameter("topics", value=["odom"]), Parameter("record_diagnostics", value=True),
            Parameter("types", value=["/odom:nav_msgs/msg/Odometry"]),
            Parameter("bag_dir", value=str(tmp_path / "ahead"))])
        try:
            rec, diag = node.recorded["/odom"], node.recorded["/diagnostics"]
            assert rec.durable and not diag.durable
            assert (rec.subscription.qos_profile.durability
                    == DurabilityPolicy.TRANSIENT_LOCAL)
            assert not node.all_matched()  # no publisher yet
        finally:
            node.close()
            node.destroy_node()
        with pytest.raises(ValueError, match="transient_local or volatile"):
            RecorderNode(context=ctx, parameter_overrides=[
                Parameter("topics", value=["odom"]),
                Parameter("types_durability", value="durable"),
                Parameter("bag_dir", value=str(tmp_path / "bad"))])
    finally:
        rclpy.try_shutdown(context=ctx)
