"""Bags written by fblin_ros.bag.writer, read back by the independent ``rosbags`` library.

Real ROS message objects (rclpy serialization, no DDS), every contract type: JointState,
Float64MultiArray, Odometry, DiagnosticArray, WrenchStamped, TwistStamped, Clock.
"""
from __future__ import annotations

import re
import shutil

import numpy as np
import pytest
import yaml

pytest.importorskip("rclpy")
rosbags_rosbag2 = pytest.importorskip("rosbags.rosbag2")
from builtin_interfaces.msg import Time  # noqa: E402
from diagnostic_msgs.msg import DiagnosticArray, DiagnosticStatus, KeyValue  # noqa: E402
from geometry_msgs.msg import TwistStamped, WrenchStamped  # noqa: E402
from mcap.reader import make_reader  # noqa: E402
from nav_msgs.msg import Odometry  # noqa: E402
from rosbags.typesys import Stores, get_types_from_msg, get_typestore  # noqa: E402
from rosgraph_msgs.msg import Clock  # noqa: E402
from sensor_msgs.msg import JointState  # noqa: E402
from std_msgs.msg import Float64MultiArray, Header  # noqa: E402

from fblin_ros.bag import BagError, BagReader, BagWriter, qos_profile  # noqa: E402
from fblin_ros.bag import msgdefs  # noqa: E402
from fblin_ros.ros.bag_io import ROS_TYPES, exact_cdr, serialize  # noqa: E402

TYPESTORE = get_typestore(Stores.ROS2_JAZZY)
T0 = 1_700_000_000_000_000_000  # ns
N = 150  # messages per topic
TOPICS = {
    "/joint_states": "sensor_msgs/msg/JointState",
    "/effort_controller/commands": "std_msgs/msg/Float64MultiArray",
    "/odom": "nav_msgs/msg/Odometry",
    "/diagnostics": "diagnostic_msgs/msg/DiagnosticArray",
    "/cmd_wrench": "geometry_msgs/msg/WrenchStamped",
    "/cmd_vel": "geometry_msgs/msg/TwistStamped",
    "/clock": "rosgraph_msgs/msg/Clock",
}
BEST_EFFORT = [qos_profile(history="keep_last", depth=1, reliability="best_effort")]


def stamp(k: int) -> Time:
    t = T0 + k * 1_000_000
    return Time(sec=t // 1_000_000_000, nanosec=t % 1_000_000_000)


def make(topic: str, k: int):
    """The k-th message of a topic; values encode k so a round trip can be checked."""
    h = Header(stamp=stamp(k), frame_id="base_link")
    if topic == "/joint_states":
        return JointState(header=h, name=["shoulder", "elbow"], position=[0.1 * k, -0.2 * k],
                          velocity=[1.0 + k, 2.0], effort=[])
    if topic == "/effort_controller/commands":
        return Float64MultiArray(data=[k * 0.5, -k * 0.25, np.pi])
    if topic == "/odom":
        m = Odometry(header=h, child_frame_id="base_footprint")
        m.pose.pose.position.x = float(k)
        m.pose.pose.orientation.w = 1.0
        m.twist.twist.angular.z = -0.01 * k
        m.pose.covariance[35] = 0.5 + k
        return m
    if topic == "/diagnostics":
        return DiagnosticArray(header=h, status=[DiagnosticStatus(
            level=DiagnosticStatus.WARN if k % 2 else DiagnosticStatus.OK,
            name="computed_torque", message=f"tick {k}", hardware_id="sim",
            values=[KeyValue(key="saturated", value=str(k % 3 == 0))])])
    if topic == "/cmd_wrench":
        m = WrenchStamped(header=h)
        m.wrench.force.z = 9.81 + k
        m.wrench.torque.x = -0.1 * k
        return m
    if topic == "/cmd_vel":
        m = TwistStamped(header=h)
        m.twist.linear.x = 0.5 * k
        m.twist.angular.z = 0.1
        return m
    return Clock(clock=stamp(k))


def check_roundtrip(topic: str, k: int, m) -> None:
    """``m`` (a rosbags-deserialized message) holds the values ``make(topic, k)`` put in."""
    if topic == "/joint_states":
        assert list(m.name) == ["shoulder", "elbow"]
        np.testing.assert_array_equal(m.position, [0.1 * k, -0.2 * k])
        np.testing.assert_array_equal(m.velocity, [1.0 + k, 2.0])
        assert m.header.frame_id == "base_link"
    elif topic == "/effort_controller/commands":
        np.testing.assert_array_equal(m.data, [k * 0.5, -k * 0.25, np.pi])
    elif topic == "/odom":
        assert m.child_frame_id == "base_footprint"
        assert m.pose.pose.position.x == float(k)
        assert m.twist.twist.angular.z == -0.01 * k
        assert m.pose.covariance[35] == 0.5 + k
    elif topic == "/diagnostics":
        s = m.status[0]
        assert s.level == (1 if k % 2 else 0) and s.message == f"tick {k}"
        assert (s.values[0].key, s.values[0].value) == ("saturated", str(k % 3 == 0))
    elif topic == "/cmd_wrench":
        assert m.wrench.force.z == 9.81 + k and m.wrench.torque.x == -0.1 * k
    elif topic == "/cmd_vel":
        assert m.twist.linear.x == 0.5 * k and m.twist.angular.z == 0.1
    else:
        assert m.clock.sec * 1_000_000_000 + m.clock.nanosec == T0 + k * 1_000_000
    if hasattr(m, "header"):
        assert m.header.stamp.sec * 1_000_000_000 + m.header.stamp.nanosec == T0 + k * 1_000_000


def log_time(topic_index: int, k: int) -> int:
    return T0 + k * 1_000_000 + topic_index


def write_every_topic(run_dir, n: int = N, qos=None, **writer_args):
    """A bag of every topic of :data:`TOPICS`, messages ``make(topic, k)`` for k < n at
    ``log_time``; ``qos``: topic → offered profiles."""
    with BagWriter(run_dir, **writer_args) as w:
        for name, msg_type in TOPICS.items():
            w.add_topic(name, msg_type, (qos or {}).get(name))
        for k in range(n):
            for i, name in enumerate(TOPICS):
                w.write(name, serialize(make(name, k)), log_time(i, k))
    return run_dir


@pytest.fixture(scope="module")
def bag(tmp_path_factory):
    return write_every_topic(tmp_path_factory.mktemp("bags") / "run_a", chunk_size=8192,
                             qos={"/clock": BEST_EFFORT})


def test_layout_and_metadata(bag):
    assert sorted(p.name for p in bag.iterdir()) == ["metadata.yaml", "run_a_0.mcap"]
    meta = yaml.safe_load((bag / "metadata.yaml").read_text())["rosbag2_bagfile_information"]
    assert meta["version"] == 9 and meta["storage_identifier"] == "mcap"
    assert meta["ros_distro"] == "jazzy" and meta["compression_mode"] == ""
    assert meta["relative_file_paths"] == ["run_a_0.mcap"]
    assert meta["message_count"] == N * len(TOPICS)
    assert meta["starting_time"]["nanoseconds_since_epoch"] == T0
    assert meta["duration"]["nanoseconds"] == log_time(len(TOPICS) - 1, N - 1) - T0
    assert meta["files"][0]["message_count"] == N * len(TOPICS)
    for entry in meta["topics_with_message_count"]:
        tm = entry["topic_metadata"]
        assert tm["type"] == TOPICS[tm["name"]] and tm["serialization_format"] == "cdr"
        assert re.fullmatch(r"RIHS01_[0-9a-f]{64}", tm["type_description_hash"])
        assert entry["message_count"] == N


def test_mcap_records_match_rosbag2(bag):
    """Profile ros2; ros2msg schemas named pkg/msg/Type; cdr channels whose QoS string parses to
    metadata.yaml's list and whose type hash equals metadata.yaml's (what rosbags matches on)."""
    meta = yaml.safe_load((bag / "metadata.yaml").read_text())["rosbag2_bagfile_information"]
    by_topic = {e["topic_metadata"]["name"]: e["topic_metadata"]
                for e in meta["topics_with_message_count"]}
    with open(bag / "run_a_0.mcap", "rb") as fh:
        reader = make_reader(fh)
        assert reader.get_header().profile == "ros2"
        summary = reader.get_summary()
        assert summary.statistics.chunk_count > 3
        assert all(c.compression == "zstd" for c in summary.chunk_indexes)
        for ch in summary.channels.values():
            schema = summary.schemas[ch.schema_id]
            assert schema.encoding == "ros2msg" and schema.name == TOPICS[ch.topic]
            assert ch.message_encoding == "cdr"
            assert yaml.safe_load(ch.metadata["offered_qos_profiles"]) == \
                by_topic[ch.topic]["offered_qos_profiles"]
            assert ch.metadata["topic_type_hash"] == by_topic[ch.topic]["type_description_hash"]
        metas = list(reader.iter_metadata())
        assert [m.name for m in metas] == ["rosbag2"]
        assert yaml.safe_load(metas[0].metadata["serialized_metadata"])["message_count"] == \
            N * len(TOPICS)


@pytest.mark.parametrize("msg_type", sorted(set(TOPICS.values())))
def test_schema_is_complete(msg_type):
    """The schema alone (no installed packages) defines every nested type exactly as the Jazzy
    type store does: rosbags parses it into identical field definitions."""
    text = msgdefs.full_definition(msg_type)
    assert text.startswith(msgdefs.msg_text(msg_type))
    parsed = get_types_from_msg(text, msg_type)
    for name, fields in parsed.items():
        assert fields == TYPESTORE.fielddefs[name], name
    delimiters = re.findall(r"\n={80}\nMSG: (\S+)\n", text)
    assert len(delimiters) == len(set(delimiters)) == len(parsed) - 1
    if "Stamped" in msg_type or msg_type.endswith(("JointState", "Odometry", "DiagnosticArray")):
        assert {"std_msgs/Header", "builtin_interfaces/Time"} <= set(delimiters)


@pytest.mark.parametrize("path", ["dir", "mcap"])
def test_rosbags_reads_everything(bag, path):
    """rosbags (directory or bare .mcap): every topic, counts equal metadata.yaml, values kept."""
    src = bag if path == "dir" else bag / "run_a_0.mcap"
    seen = {t: 0 for t in TOPICS}
    with rosbags_rosbag2.Reader(src) as reader:
        assert {c.topic: c.msgtype for c in reader.connections} == TOPICS
        if path == "dir":
            assert {c.topic: c.msgcount for c in reader.connections} == dict.fromkeys(TOPICS, N)
        for conn, t, raw in reader.messages():
            k = seen[conn.topic]
            assert t == log_time(list(TOPICS).index(conn.topic), k)
            check_roundtrip(conn.topic, k, TYPESTORE.deserialize_cdr(raw, conn.msgtype))
            seen[conn.topic] += 1
    assert seen == dict.fromkeys(TOPICS, N)


def test_our_reader_decodes_to_ros_messages(bag):
    reader = BagReader(bag, installed=ROS_TYPES)
    assert {t.name: (t.type, t.count) for t in reader.topics.values()} == {
        k: (v, N) for k, v in TOPICS.items()}
    counts = dict.fromkeys(TOPICS, 0)
    for m in reader.messages():
        assert m.msg == make(m.topic, counts[m.topic])
        counts[m.topic] += 1
    assert counts == dict.fromkeys(TOPICS, N)
    assert reader.report.complete and reader.report.error is None
    assert reader.report.messages == N * len(TOPICS)


def test_reader_filters_topics_and_time(bag):
    reader = BagReader(bag / "run_a_0.mcap")  # bare file: topics from the MCAP summary
    assert reader.topics["/odom"].count == N
    t_lo, t_hi = log_time(0, 10), log_time(0, 20)
    got = [m for m in reader.messages(["/odom", "/clock"], decode=False,
                                      start_ns=t_lo, stop_ns=t_hi)]
    assert {m.topic for m in got} == {"/odom", "/clock"}
    assert len(got) == 20 and all(t_lo <= m.log_time < t_hi for m in got)
    assert reader.missing(["/odom", "/nonexistent"]) == ["/nonexistent"]


def test_cdr_is_exact_and_deterministic():
    """rclpy's serialize_message returns an over-long buffer with stale padding; ours is the
    exact CDR: deterministic, accepted by rosbags' strict size check, same message back."""
    from rclpy.serialization import deserialize_message, serialize_message

    m = JointState(name=["a", "b"], position=[1.0, 2.0])
    assert len(serialize_message(m)) > len(serialize(m))  # the upstream quirk this fixes
    a, b = serialize(m), exact_cdr(serialize_message(m), JointState)
    assert a == b and len(a) == 68 and len(a) % 4 == 0
    assert deserialize_message(a, JointState) == m
    TYPESTORE.deserialize_cdr(a, "sensor_msgs/msg/JointState")
    with pytest.raises(ValueError, match="too short"):
        exact_cdr(a[:40], JointState)
    with pytest.raises(ValueError, match="CDR"):
        exact_cdr(b"\x01\x02", JointState)


def _chunk_ends(mcap_path) -> list[tuple[int, int]]:
    """(end offset, cumulative message count) of every chunk."""
    with open(mcap_path, "rb") as fh:
        summary = make_reader(fh).get_summary()
    out, total = [], 0
    from mcap.stream_reader import breakup_chunk
    from mcap.records import Chunk, Message
    from mcap.stream_reader import StreamReader

    with open(mcap_path, "rb") as fh:
        chunks = [r for r in StreamReader(fh, emit_chunks=True).records if isinstance(r, Chunk)]
    for idx, chunk in zip(summary.chunk_indexes, chunks):
        total += sum(isinstance(r, Message) for r in breakup_chunk(chunk))
        out.append((idx.chunk_start_offset + idx.chunk_length, total))
    return out


@pytest.mark.parametrize("compression", ["zstd", "none"])
def test_truncated_file_reads_to_last_complete_chunk(tmp_path, compression):
    """A file cut anywhere yields exactly the messages of its complete chunks, in order, and a
    report saying where it ends — never a traceback, never a partial message."""
    run_dir = write_every_topic(tmp_path / "full", chunk_size=4096, compression=compression)
    src = run_dir / "full_0.mcap"
    data = src.read_bytes()
    ends = _chunk_ends(src)
    assert len(ends) > 5
    full = [(m.topic, m.log_time, m.data) for m in BagReader(src).messages(decode=False)]
    for cut in (ends[2][0] + 1, ends[3][0] - 7, ends[3][0], (ends[-1][0] + len(data)) // 2, 12):
        part = tmp_path / f"cut{cut}.mcap"
        part.write_bytes(data[:cut])
        reader = BagReader(part)
        got = [(m.topic, m.log_time, m.data) for m in reader.messages(decode=False)]
        expected = max([n for end, n in ends if end <= cut], default=0)
        assert got == full[:expected]
        assert not reader.report.complete
        assert "ends" in reader.report.error or "end" in reader.report.summary()
        assert reader.report.offset <= cut
        assert "TRUNCATED" in reader.report.summary()


def test_crash_leaves_consistent_bag(tmp_path):
    """Without close() (a killed recorder), metadata.yaml counts what the flushed chunks hold."""
    w = BagWriter(tmp_path / "crash", chunk_size=1 << 20, flush_period=1e3)
    w.add_topic("/joint_states", TOPICS["/joint_states"])
    for k in range(40):
        w.write("/joint_states", serialize(make("/joint_states", k)), log_time(0, k))
    w.flush()
    for k in range(40, 60):  # still in the open chunk when the process "dies"
        w.write("/joint_states", serialize(make("/joint_states", k)), log_time(0, k))
    snapshot = tmp_path / "snapshot"
    shutil.copytree(tmp_path / "crash", snapshot)
    (snapshot / "snapshot_0.mcap").write_bytes((snapshot / "crash_0.mcap").read_bytes())
    w.close()
    meta = yaml.safe_load((snapshot / "metadata.yaml").read_text())["rosbag2_bagfile_information"]
    assert meta["message_count"] == 40
    reader = BagReader(snapshot / "crash_0.mcap", installed=ROS_TYPES)
    got = [m.msg for m in reader.messages()]
    assert got == [make("/joint_states", k) for k in range(40)]
    assert not reader.report.complete


def test_flush_period_writes_chunks(tmp_path):
    w = BagWriter(tmp_path / "periodic", flush_period=0.01)
    w.add_topic("/clock", TOPICS["/clock"])
    import time

    for k in range(5):
        w.write("/clock", serialize(make("/clock", k)), log_time(0, k))
        time.sleep(0.015)
    size_open = (tmp_path / "periodic" / "periodic_0.mcap").stat().st_size
    w.close()
    with open(tmp_path / "periodic" / "periodic_0.mcap", "rb") as fh:
        assert make_reader(fh).get_summary().statistics.chunk_count >= 4
    assert size_open > 200


def test_empty_bag_is_valid(tmp_path):
    with BagWriter(tmp_path / "empty") as w:
        w.add_topic("/joint_states", TOPICS["/joint_states"])
    with rosbags_rosbag2.Reader(tmp_path / "empty") as reader:
        assert reader.message_count == 0 and list(reader.messages()) == []
    reader = BagReader(tmp_path / "empty")
    assert list(reader.messages()) == [] and reader.report.complete


def test_bad_input_is_refused(tmp_path):
    w = BagWriter(tmp_path / "bad")
    with pytest.raises(msgdefs.MessageDefinitionError, match="pkg/msg/Type"):
        w.add_topic("/x", "JointState")
    with pytest.raises(msgdefs.MessageDefinitionError, match="no .msg file"):
        w.add_topic("/x", "no_such_msgs/msg/Thing")
    with pytest.raises(ValueError, match="not a valid ROS topic"):
        w.add_topic("bad topic", TOPICS["/clock"])
    with pytest.raises(ValueError, match="reliability"):
        w.add_topic("/x", TOPICS["/clock"], [{"reliability": "sometimes"}])
    w.add_topic("/x", TOPICS["/clock"])
    assert w.add_topic("/x", "rosgraph_msgs/Clock") == w.add_topic("/x", TOPICS["/clock"])
    with pytest.raises(ValueError, match="already recorded"):
        w.add_topic("/x", TOPICS["/joint_states"])
    with pytest.raises(KeyError, match="add_topic"):
        w.write("/y", b"\x00\x01\x00\x00", 1)
    with pytest.raises(ValueError, match=">= 0"):
        w.write("/x", b"\x00\x01\x00\x00", -5)
    w.close()
    w.close()  # idempotent
    with pytest.raises(ValueError, match="closed"):
        w.write("/x", b"\x00\x01\x00\x00", 1)
    with pytest.raises(FileExistsError, match="already exists"):
        BagWriter(tmp_path / "bad")
    with pytest.raises(ValueError, match="compression"):
        BagWriter(tmp_path / "other", compression="bz2")
    with pytest.raises(FileNotFoundError):
        BagReader(tmp_path / "nowhere")
    (tmp_path / "junk.mcap").write_bytes(b"not an mcap file at all")
    with pytest.raises(BagError, match="not an MCAP"):
        BagReader(tmp_path / "junk.mcap")
    (tmp_path / "nobag").mkdir()
    with pytest.raises(BagError, match="no .mcap"):
        BagReader(tmp_path / "nobag")


@pytest.mark.parametrize("version", [8, 9])
def test_reads_a_bag_written_by_another_writer(tmp_path, version):
    """A rosbag2 MCAP bag written by rosbags (metadata v8 with QoS as a string, or v9), read by
    our reader — directory and bare file — and decoded to the same values."""
    from rosbags.rosbag2 import StoragePlugin, Writer

    js = TYPESTORE.types["sensor_msgs/msg/JointState"]
    header = TYPESTORE.types["std_msgs/msg/Header"]
    stamp_t = TYPESTORE.types["builtin_interfaces/msg/Time"]
    path = tmp_path / f"foreign_v{version}"
    with Writer(path, version=version, storage_plugin=StoragePlugin.MCAP) as w:
        conn = w.add_connection("/joint_states", "sensor_msgs/msg/JointState", typestore=TYPESTORE)
        for k in range(25):
            msg = js(header=header(stamp=stamp_t(sec=k, nanosec=7), frame_id="w"),
                     name=["a"], position=np.array([0.5 * k]), velocity=np.array([1.0]),
                     effort=np.array([]))
            w.write(conn, T0 + k, TYPESTORE.serialize_cdr(msg, conn.msgtype))
    for src in (path, next(path.glob("*.mcap"))):
        reader = BagReader(src, installed=ROS_TYPES)
        assert reader.topics["/joint_states"].type == "sensor_msgs/msg/JointState"
        got = [(m.log_time, m.msg.position[0], m.msg.header.stamp.sec) for m in reader.messages()]
        assert got == [(T0 + k, 0.5 * k, k) for k in range(25)]
        assert reader.report.complete


def test_corrupt_chunk_stops_the_read_with_a_reason(tmp_path):
    """A flipped byte inside a compressed chunk: the messages before it come out, then the
    report names the failing chunk — no traceback, no garbage message."""
    run_dir = tmp_path / "corrupt"
    with BagWriter(run_dir, chunk_size=4096) as w:
        w.add_topic("/joint_states", TOPICS["/joint_states"])
        for k in range(N):
            w.write("/joint_states", serialize(make("/joint_states", k)), log_time(0, k))
    path = run_dir / "corrupt_0.mcap"
    ends = _chunk_ends(path)
    data = bytearray(path.read_bytes())
    middle = (ends[2][0] + ends[3][0]) // 2  # inside the 4th chunk's record
    data[middle] ^= 0xFF
    path.write_bytes(bytes(data))
    reader = BagReader(run_dir, installed=ROS_TYPES)
    got = [m.msg for m in reader.messages()]
    assert got == [make("/joint_states", k) for k in range(ends[2][1])]
    assert not reader.report.complete and reader.report.error
    assert ends[2][0] <= reader.report.offset < middle  # ends before the corrupt chunk


def test_split_bag_is_read_file_after_file(tmp_path):
    """rosbag2 splits long recordings (max_bag_size): metadata.yaml lists several files."""
    parts = []
    for i, ks in enumerate((range(0, 40), range(40, 90))):
        d = tmp_path / f"part{i}"
        with BagWriter(d) as w:
            w.add_topic("/joint_states", TOPICS["/joint_states"])
            for k in ks:
                w.write("/joint_states", serialize(make("/joint_states", k)), log_time(0, k))
        parts.append(d / f"part{i}_0.mcap")
    bag = tmp_path / "split"
    bag.mkdir()
    meta = yaml.safe_load((tmp_path / "part0" / "metadata.yaml").read_text())
    info = meta["rosbag2_bagfile_information"]
    info["relative_file_paths"] = ["split_0.mcap", "split_1.mcap"]
    info["message_count"] = info["topics_with_message_count"][0]["message_count"] = 90
    (bag / "metadata.yaml").write_text(yaml.safe_dump(meta))
    for i, p in enumerate(parts):
        shutil.copy(p, bag / f"split_{i}.mcap")
    reader = BagReader(bag, installed=ROS_TYPES)
    assert [m.msg for m in reader.messages()] == [make("/joint_states", k) for k in range(90)]
    assert reader.report.complete and reader.report.messages == 90
    assert sum(1 for _ in reader.iter_raw()) == 90 and reader.report.complete
    with rosbags_rosbag2.Reader(bag) as rb:  # the independent reader agrees
        assert sum(1 for _ in rb.messages()) == 90
    # the second file cut short: the first is whole, the report names the second
    data = (bag / "split_1.mcap").read_bytes()
    (bag / "split_1.mcap").write_bytes(data[:300])  # inside its one chunk
    reader = BagReader(bag)
    n = sum(1 for _ in reader.messages(decode=False))
    assert n == 40 and not reader.report.complete
    assert reader.report.path.name == "split_1.mcap"
    assert reader.report.offset > parts[0].stat().st_size
    (bag / "split_1.mcap").unlink()
    with pytest.raises(BagError, match="not there"):
        BagReader(bag)


def test_raw_read_is_at_least_4x_mcaps_reader(tmp_path):
    """The record walker's raw read (``messages(decode=False)``) against mcap's own reader on
    the same 30 k-message bag, interleaved, best of 5 each (a loaded machine slows both): at
    least 4× as fast (``make bench`` prints the figure)."""
    import time

    data = serialize(JointState(name=[f"j{i}" for i in range(7)], position=[0.1] * 7,
                                velocity=[0.2] * 7, effort=[0.3] * 7))
    with BagWriter(tmp_path / "speed") as w:
        w.add_topic("/joint_states", TOPICS["/joint_states"])
        for k in range(30_000):
            w.write("/joint_states", data, T0 + k)
    path = tmp_path / "speed" / "speed_0.mcap"

    def ours():
        return sum(1 for _ in BagReader(path).messages(decode=False))

    def theirs():
        with open(path, "rb") as fh:
            return sum(1 for _ in make_reader(fh).iter_messages())

    best = {ours: float("inf"), theirs: float("inf")}
    for _ in range(5):
        for fn in best:
            t0 = time.perf_counter()
            assert fn() == 30_000
            best[fn] = min(best[fn], time.perf_counter() - t0)
    ratio = best[theirs] / best[ours]
    print(f"raw read: {30_000 / best[ours]:,.0f} msg/s, mcap's reader "
          f"{30_000 / best[theirs]:,.0f} msg/s: {ratio:.1f}x")
    assert ratio >= 4.0
