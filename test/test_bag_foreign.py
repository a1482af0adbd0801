"""Bags of any rosbag2 writer, with types not installed here: decoded from the bag's own
schemas; other serialization formats reported, never read as zero messages; split bags.

The foreign bags are written by ``rosbags`` (an independent writer) with message definitions this
file declares and registers in rosbags' type store only — no Python class of them exists, so our
reader can decode them only from the ``ros2msg`` schema in the bag. Every value written is checked
after the read.
"""
from __future__ import annotations

import shutil
import warnings

import numpy as np
import pytest
import yaml

rosbags_rosbag2 = pytest.importorskip("rosbags.rosbag2")
from mcap.reader import make_reader  # noqa: E402
from mcap.writer import Writer as McapWriter  # noqa: E402
from rosbags.rosbag2 import StoragePlugin  # noqa: E402
from rosbags.rosbag2 import Writer as RosbagsWriter  # noqa: E402
from rosbags.typesys import Stores, get_types_from_msg, get_typestore  # noqa: E402

from fblin_ros.bag import BagError, BagReader, BagWriter  # noqa: E402
from fblin_ros.bag import decode  # noqa: E402
from fblin_ros.bag.reader import BagWarning, split_order  # noqa: E402
from fblin_ros.ros.bag_io import ROS_TYPES, installed_class, serialize  # noqa: E402

T0 = 1_700_000_000_000_000_000  # ns

# test_msgs-like definitions (the package is not installed here); byte and char stay within
# 0..127, where rosbags (signed) and mcap-ros2-support (unsigned byte, signed char) agree
BASIC = """\
bool bool_value
byte byte_value
char char_value
float32 float32_value
float64 float64_value
int8 int8_value
uint8 uint8_value
int16 int16_value
uint16 uint16_value
int32 int32_value
uint32 uint32_value
int64 int64_value
uint64 uint64_value
string string_value
"""
ARRAYS = """\
int32 CONSTANT_ANSWER=42
std_msgs/Header header
bool[3] bool_values
byte[3] byte_values
float32[3] float32_values
float64[3] float64_values
int8[3] int8_values
uint8[3] uint8_values
int16[3] int16_values
uint16[3] uint16_values
int32[3] int32_values
uint32[3] uint32_values
int64[3] int64_values
uint64[3] uint64_values
string[3] string_values
BasicTypes[2] basic_types_values
float64[] unbounded_values
int16[<=4] bounded_values
BasicTypes[] nested_sequence
string<=8 bounded_string
int32 alignment_check
"""
TYPES = {"test_msgs/msg/BasicTypes": BASIC, "test_msgs/msg/Arrays": ARRAYS}
TOPICS = {"/basic": "test_msgs/msg/BasicTypes", "/arrays": "test_msgs/msg/Arrays"}


def make_typestore():
    """rosbags' Jazzy type store with the definitions above registered (in it only)."""
    ts = get_typestore(Stores.ROS2_JAZZY)
    for name, text in TYPES.items():
        ts.register(get_types_from_msg(text, name))
    return ts


@pytest.fixture(scope="module")
def typestore():
    return make_typestore()


def basic(ts, k: int):
    b = ts.types["test_msgs/msg/BasicTypes"]
    return b(bool_value=bool(k % 2), byte_value=100 + k, char_value=65 + k,
             float32_value=1.5 * k, float64_value=-2.25 * k + 1e-12, int8_value=-100 + k,
             uint8_value=250 - k, int16_value=-30000 + k, uint16_value=60000 + k,
             int32_value=-2**31 + k, uint32_value=2**32 - 1 - k, int64_value=-2**63 + k,
             uint64_value=2**64 - 1 - k, string_value=f"héllo {k}")


def arrays(ts, k: int):
    a = ts.types["test_msgs/msg/Arrays"]
    header = ts.types["std_msgs/msg/Header"]
    stamp = ts.types["builtin_interfaces/msg/Time"]
    u = np.uint8
    return a(
        header=header(stamp=stamp(sec=-3 + k, nanosec=999_999_999 - k), frame_id=f"frame{k}"),
        bool_values=np.array([True, False, k % 2 == 0]),
        byte_values=np.array([1, 2, 3 + k], dtype=np.int8),
        float32_values=np.array([0.5, -0.25, k], dtype=np.float32),
        float64_values=np.array([np.pi, -np.e, 1e300 * k]),
        int8_values=np.array([-128, 127, k], dtype=np.int8),
        uint8_values=np.array([0, 255, k], dtype=u),
        int16_values=np.array([-32768, 32767, k], dtype=np.int16),
        uint16_values=np.array([0, 65535, k], dtype=np.uint16),
        int32_values=np.array([-2**31, 2**31 - 1, k], dtype=np.int32),
        uint32_values=np.array([0, 2**32 - 1, k], dtype=np.uint32),
        int64_values=np.array([-2**63, 2**63 - 1, k], dtype=np.int64),
        uint64_values=np.array([0, 2**64 - 1, k], dtype=np.uint64),
        string_values=["", "a", "x" * k],
        basic_types_values=[basic(ts, k), basic(ts, k + 1)],
        unbounded_values=np.arange(k, dtype=float) / 3.0,
        bounded_values=np.array([-1, 2, 3][:k % 4], dtype=np.int16),
        nested_sequence=[basic(ts, j) for j in range(k % 3)],
        bounded_string="b" * (k % 8), alignment_check=-7 - k)


def as_plain(value):
    """Lists of Python numbers / strings / dicts, whatever the decoder's containers."""
    if isinstance(value, (bytes, bytearray)):
        return list(value)
    if isinstance(value, np.ndarray):
        return value.tolist()
    if isinstance(value, (list, tuple)):
        return [as_plain(v) for v in value]
    if isinstance(value, (bool, int, float, str, np.generic)):
        return value.item() if isinstance(value, np.generic) else value
    fields = getattr(value, "__dataclass_fields__", None) or getattr(value, "__slots__", None)
    if fields is None:
        fields = [k for k in vars(value) if not k.startswith("_")]
    return {f: as_plain(getattr(value, f)) for f in fields
            if not f.startswith("_") and not f.isupper()}  # fields, not constants


def assert_same(decoded, written) -> None:
    got, expected = as_plain(decoded), as_plain(written)
    assert got.keys() == expected.keys()
    for key in expected:
        g, e = got[key], expected[key]
        if isinstance(e, float) or (isinstance(e, list) and e and isinstance(e[0], float)):
            np.testing.assert_allclose(g, e, rtol=1e-7, err_msg=key)  # float32 round trip
        else:
            assert g == e, key


def write_foreign(path, ts, counts=(4, 3), version: int = 9):
    """A rosbags-written MCAP bag: /basic and /arrays (7 messages by default)."""
    with RosbagsWriter(path, version=version, storage_plugin=StoragePlugin.MCAP) as w:
        conns = {topic: w.add_connection(topic, msg_type, typestore=ts)
                 for topic, msg_type in TOPICS.items()}
        written = []
        n = max(counts)
        for k in range(n):
            for (topic, msg_type), count in zip(TOPICS.items(), counts):
                if k >= count:
                    continue
                msg = basic(ts, k) if topic == "/basic" else arrays(ts, k)
                t = T0 + k * 10_000_000 + len(written)
                w.write(conns[topic], t, ts.serialize_cdr(msg, msg_type))
                written.append((topic, t, msg))
    return written


def test_the_types_are_not_installed():
    for msg_type in TYPES:
        assert installed_class(msg_type) is None


@pytest.mark.parametrize("form", ["dir", "mcap"])
def test_unknown_types_decode_fully_from_the_bag_schema(tmp_path, typestore, form):
    """7 messages of two types not installed here: every field of every message as written."""
    bag = tmp_path / "foreign"
    written = write_foreign(bag, typestore)
    src = bag if form == "dir" else next(bag.glob("*.mcap"))
    reader = BagReader(src, installed=ROS_TYPES)
    assert {t: i.type for t, i in reader.topics.items()} == TOPICS
    got = list(reader.messages())
    assert len(got) == len(written) == 7
    for m, (topic, t, msg) in zip(got, written):
        assert (m.topic, m.log_time) == (topic, t)
        assert_same(m.msg, msg)
    assert {t: d.path for t, d in reader.decoders.items()} == dict.fromkeys(TOPICS,
                                                                             decode.SCHEMA)
    assert reader.decoders["/basic"].reason == "type not installed"
    assert reader.report.complete and reader.report.per_topic == {"/basic": 4, "/arrays": 3}
    with pytest.raises(BagError, match="/basic: no installed Python class"):
        list(reader.messages(["/basic"], decoder="installed"))  # what a node would need


def test_old_style_type_name(tmp_path, typestore):
    """A schema named ``pkg/Type`` (no ``/msg/``), as older bags spell it: decoded all the same,
    for a type not installed (schema) and an installed one (its class)."""
    path = tmp_path / "old.mcap"
    js = typestore.types["sensor_msgs/msg/JointState"]
    header = typestore.types["std_msgs/msg/Header"]
    stamp = typestore.types["builtin_interfaces/msg/Time"]
    with open(path, "wb") as fh:
        w = McapWriter(fh)
        w.start(profile="ros2", library="test")
        sid = w.register_schema("test_msgs/BasicTypes", "ros2msg", BASIC.encode())
        cid = w.register_channel("/basic", "cdr", sid)
        js_text = typestore.generate_msgdef("sensor_msgs/msg/JointState")[0]
        sid2 = w.register_schema("sensor_msgs/JointState", "ros2msg", js_text.encode())
        cid2 = w.register_channel("/joint_states", "cdr", sid2)
        for k in range(7):
            w.add_message(cid, T0 + 2 * k, bytes(typestore.serialize_cdr(
                basic(typestore, k), "test_msgs/msg/BasicTypes")), T0 + 2 * k)
            msg = js(header=header(stamp=stamp(sec=k, nanosec=0), frame_id=""), name=["a"],
                     position=np.array([0.5 * k]), velocity=np.array([]),
                     effort=np.array([]))
            w.add_message(cid2, T0 + 2 * k + 1, bytes(typestore.serialize_cdr(
                msg, "sensor_msgs/msg/JointState")), T0 + 2 * k + 1)
        w.finish()
    reader = BagReader(path, installed=ROS_TYPES)
    assert reader.topics["/basic"].type == "test_msgs/BasicTypes"
    got = {"/basic": [], "/joint_states": []}
    for m in reader.messages():
        got[m.topic].append(m.msg)
    for k, m in enumerate(got["/basic"]):
        assert_same(m, basic(typestore, k))
    assert [m.position[0] for m in got["/joint_states"]] == [0.5 * k for k in range(7)]
    assert reader.decoders["/basic"].path == decode.SCHEMA
    assert reader.decoders["/joint_states"].path == decode.INSTALLED
    assert type(got["/joint_states"][0]).__module__.startswith("sensor_msgs.msg")


def ros_plain(msg):
    """An rclpy message as :func:`as_plain` gives a schema-decoded one (a ``byte`` field, bytes
    of length 1 in rclpy, is its number)."""
    out = {}
    for name, ftype in msg.get_fields_and_field_types().items():
        value = getattr(msg, name)
        if hasattr(value, "get_fields_and_field_types"):
            out[name] = ros_plain(value)
        elif ftype == "octet" or ftype == "byte":
            out[name] = value[0] if isinstance(value, bytes) else value
        elif isinstance(value, (str, bool, int, float)):
            out[name] = value
        else:
            items = list(value)
            out[name] = [ros_plain(v) if hasattr(v, "get_fields_and_field_types") else
                         (v[0] if isinstance(v, bytes) else v) for v in items]
            out[name] = [x.item() if isinstance(x, np.generic) else x for x in out[name]]
    return out


def test_schema_decoder_agrees_with_the_installed_classes(tmp_path):
    """Every contract type written by our writer: the schema path gives the same fields and
    values as the installed classes (two independent decoders of the same bytes)."""
    pytest.importorskip("rclpy")
    from test_bag_writer import TOPICS as OURS
    from test_bag_writer import write_every_topic

    bag = write_every_topic(tmp_path / "ours", 20, chunk_size=8192)
    installed = BagReader(bag, installed=ROS_TYPES)
    schema = BagReader(bag)
    pairs = list(zip(installed.messages(), schema.messages(decoder="schema")))
    assert len(pairs) == 20 * len(OURS)
    assert set(d.path for d in installed.decoders.values()) == {decode.INSTALLED}
    assert set(d.path for d in schema.decoders.values()) == {decode.SCHEMA}
    for a, b in pairs:
        assert as_plain(b.msg) == ros_plain(a.msg), a.topic


def test_without_the_ros_types_every_topic_decodes_from_its_schema(tmp_path):
    """``BagReader(path)`` without ``installed`` (bag/ is ROS-free): installed types too are
    decoded from the bag's schemas, to the same values as through rclpy, and ROS message objects
    are refused with the way to get them."""
    pytest.importorskip("rclpy")
    from test_bag_writer import TOPICS as OURS
    from test_bag_writer import write_every_topic

    bag = write_every_topic(tmp_path / "ours", 3)
    plain, ros = BagReader(bag), BagReader(bag, installed=ROS_TYPES)
    pairs = list(zip(plain.messages(), ros.messages()))
    assert len(pairs) == 3 * len(OURS)
    assert {t: (d.path, d.reason) for t, d in plain.decoders.items()} == dict.fromkeys(
        OURS, (decode.SCHEMA, "no ROS install handed over"))
    assert set(d.path for d in ros.decoders.values()) == {decode.INSTALLED}
    for a, b in pairs:
        assert as_plain(a.msg) == ros_plain(b.msg), a.topic
    with pytest.raises(BagError, match=r"/joint_states: .*installed=fblin_ros\.ros\.bag_io\.ROS_"):
        list(plain.messages(["/joint_states"], decoder="installed"))


def test_a_recorded_type_hash_that_differs_uses_the_schema(tmp_path):
    """A JointState recorded under another definition (its type hash differs from the installed
    one): decoded from the bag's schema, and the reason says why."""
    pytest.importorskip("rclpy")
    from sensor_msgs.msg import JointState

    bag = tmp_path / "hash"
    with BagWriter(bag) as w:
        w.add_topic("/joint_states", "sensor_msgs/msg/JointState",
                    type_hash="RIHS01_" + "0" * 64)
        w.write("/joint_states", serialize(JointState(name=["a"], position=[1.5])), T0)
    reader = BagReader(bag, installed=ROS_TYPES)
    (m,) = list(reader.messages())
    assert list(m.msg.position) == [1.5]
    d = reader.decoders["/joint_states"]
    assert d.path == decode.SCHEMA and "type hash" in d.reason


def _one_channel(path, schema_name, encoding, data, payload=b"\x00\x01\x00\x00", n=3):
    with open(path, "wb") as fh:
        w = McapWriter(fh)
        w.start(profile="ros2", library="test")
        sid = w.register_schema(schema_name, encoding, data) if schema_name else 0
        cid = w.register_channel("/thing", "cdr", sid)
        for k in range(n):
            w.add_message(cid, T0 + k, payload, T0 + k)
        w.finish()
    return path


def test_a_missing_or_unparsable_schema_is_an_error_naming_the_topic(tmp_path, typestore):
    cases = {
        "none": (None, "", b"", "carries no schema"),
        "empty": ("test_msgs/msg/Thing", "ros2msg", b"", "carries no schema"),
        "garbage": ("test_msgs/msg/Thing", "ros2msg", b"float64 x y z\n!!! not a msg", "parse"),
        "idl": ("test_msgs/msg/Thing", "ros2idl", b"module test_msgs { };", "ros2idl"),
    }
    for name, (schema, encoding, data, match) in cases.items():
        path = _one_channel(tmp_path / f"{name}.mcap", schema, encoding, data)
        reader = BagReader(path)
        assert len(list(reader.messages(decode=False))) == 3  # raw reads need no schema
        with pytest.raises(BagError, match=match) as err:
            list(reader.messages())
        assert "/thing" in str(err.value), name
    # bytes that are not the schema's message: an error naming the topic and the log time
    path = _one_channel(tmp_path / "short.mcap", "test_msgs/msg/BasicTypes", "ros2msg",
                        BASIC.encode())
    with pytest.raises(BagError, match=r"/thing.*logged at .* does not decode"):
        list(BagReader(path).messages())
    with pytest.raises(ValueError, match="decoder"):
        list(BagReader(path).messages(decoder="fast"))


# -- serialization formats other than cdr ---------------------------------------------------------
def _wrong_format(bag, topics=("/basic", "/arrays")):
    meta_path = bag / "metadata.yaml"
    meta = yaml.safe_load(meta_path.read_text())
    for entry in meta["rosbag2_bagfile_information"]["topics_with_message_count"]:
        if entry["topic_metadata"]["name"] in topics:
            entry["topic_metadata"]["serialization_format"] = "wrong_format"
    meta_path.write_text(yaml.safe_dump(meta))


def test_a_non_cdr_bag_is_an_error_not_zero_messages(tmp_path, typestore):
    """metadata.yaml says wrong_format for both topics (7 messages): a clear error, as rosbags
    gives one; asked for with a cdr topic, a warning with the topics and counts skipped."""
    bag = tmp_path / "wrong"
    write_foreign(bag, typestore)
    _wrong_format(bag)
    with pytest.raises(rosbags_rosbag2.ReaderError, match="wrong_format"):
        with rosbags_rosbag2.Reader(bag):
            pass
    reader = BagReader(bag)
    assert {i.serialization_format for i in reader.topics.values()} == {"wrong_format"}
    for read in (lambda: list(reader.messages()), lambda: list(reader.messages(["/basic"])),
                 lambda: list(reader.iter_raw()), lambda: list(reader.messages(decode=False))):
        with pytest.raises(BagError, match=r"/basic \[wrong_format, 4 messages\].*cdr"):
            read()

    mixed = tmp_path / "mixed"
    write_foreign(mixed, typestore)
    _wrong_format(mixed, ("/arrays",))
    reader = BagReader(mixed)
    with pytest.warns(BagWarning, match=r"/arrays \[wrong_format, 3 messages\]"):
        got = list(reader.messages())
    assert [m.topic for m in got] == ["/basic"] * 4
    assert reader.report.skipped == {"/arrays": ("wrong_format", 3)}
    with warnings.catch_warnings():
        warnings.simplefilter("error")  # the cdr topic alone: nothing skipped, no warning
        assert len(list(reader.messages(["/basic"]))) == 4
    with pytest.raises(BagError, match="wrong_format"):
        list(reader.messages(["/arrays"]))


def test_a_non_cdr_channel_without_metadata(tmp_path):
    """A bare .mcap whose channel says json: its topic is reported with its count."""
    path = tmp_path / "json.mcap"
    with open(path, "wb") as fh:
        w = McapWriter(fh)
        w.start(profile="ros2", library="test")
        sid = w.register_schema("test_msgs/msg/BasicTypes", "ros2msg", BASIC.encode())
        cid = w.register_channel("/as_json", "json", sid)
        for k in range(5):
            w.add_message(cid, T0 + k, b"{}", T0 + k)
        w.finish()
    reader = BagReader(path)
    assert reader.topics["/as_json"].serialization_format == "json"
    with pytest.raises(BagError, match=r"/as_json \[json, 5 messages\]"):
        list(reader.messages())


# -- split bags -----------------------------------------------------------------------------------
def split_bag(tmp_path, typestore, *, indices=(8, 9, 10), metadata: bool):
    """Three files of one recording (rosbag2 split it at max_bag_size): /basic in all three,
    /arrays in the last two; named with the indices given (9 before 10, whatever the names'
    sorting)."""
    bag = tmp_path / ("split_meta" if metadata else "split_bare")
    bag.mkdir()
    written = []
    for part, index in enumerate(indices):
        d = tmp_path / f"part{index}_{metadata}"
        counts = (5 + part, 0 if part == 0 else 2 + part)
        with RosbagsWriter(d, version=9, storage_plugin=StoragePlugin.MCAP) as w:
            conns = {t: w.add_connection(t, ty, typestore=typestore) for t, ty in TOPICS.items()
                     if t == "/basic" or part > 0}
            for k in range(max(counts)):
                for (topic, msg_type), count in zip(TOPICS.items(), counts):
                    if k >= count:
                        continue
                    msg = basic(typestore, k) if topic == "/basic" else arrays(typestore, k)
                    t = T0 + part * 1_000_000_000 + k * 1000 + (topic == "/arrays")
                    w.write(conns[topic], t, typestore.serialize_cdr(msg, msg_type))
                    written.append((topic, t))
        shutil.copy(next(d.glob("*.mcap")), bag / f"run_{index}.mcap")
    if metadata:
        from fblin_ros.bag.reindex import reindex

        reindex(bag)
    return bag, written


@pytest.mark.parametrize("metadata", [True, False], ids=["metadata", "no_metadata"])
def test_split_bag_counts_are_summed_and_files_read_in_order(tmp_path, typestore, metadata):
    bag, written = split_bag(tmp_path, typestore, metadata=metadata)
    expected = {"/basic": 5 + 6 + 7, "/arrays": 3 + 4}
    reader = BagReader(bag)
    assert [p.name for p in reader.mcap_paths] == ["run_8.mcap", "run_9.mcap", "run_10.mcap"]
    assert {t: i.count for t, i in reader.topics.items()} == expected
    assert reader.message_count == sum(expected.values()) == len(written)
    got = [(m.topic, m.log_time) for m in reader.messages(decode=False)]
    assert got == written  # file after file, in rosbag2's order
    assert reader.report.complete and reader.report.per_topic == expected
    if metadata:
        with rosbags_rosbag2.Reader(bag) as rb:  # the independent reader agrees
            assert {c.topic: c.msgcount for c in rb.connections} == expected
            assert sum(1 for _ in rb.messages()) == len(written)


def test_split_order():
    names = ["b_10.mcap", "b_9.mcap", "b_0.mcap", "other.mcap", "b_1.mcap"]
    assert [p.name for p in split_order(names)] == ["b_0.mcap", "b_1.mcap", "b_9.mcap",
                                                    "b_10.mcap", "other.mcap"]


def test_rosbag2_file_compression_is_refused_with_a_reason(tmp_path, typestore):
    bag = tmp_path / "compressed"
    write_foreign(bag, typestore)
    meta_path = bag / "metadata.yaml"
    meta = yaml.safe_load(meta_path.read_text())
    meta["rosbag2_bagfile_information"].update(compression_mode="file",
                                               compression_format="zstd")
    meta_path.write_text(yaml.safe_dump(meta))
    with pytest.raises(BagError, match="file compression"):
        BagReader(bag)


def test_mcap_reader_sees_what_rosbags_wrote(tmp_path, typestore):
    """Sanity of the fixture: mcap's own reader counts the same 7 messages."""
    bag = tmp_path / "foreign"
    write_foreign(bag, typestore)
    with open(next(bag.glob("*.mcap")), "rb") as fh:
        assert sum(1 for _ in make_reader(fh).iter_messages()) == 7


# -- analysis and replay of bags with topics of unknown types -------------------------------------
def with_foreign_topic(src, dst, ts, n: int = 50):
    """``dst``: the bag ``src`` message for message, plus /camera/basic of a type not installed
    (spread over the same span; its schema given to the writer as text)."""
    reader = BagReader(src)
    msgs = list(reader.messages(decode=False))
    t0, t1 = msgs[0].log_time, msgs[-1].log_time
    extra = [(t0 + (t1 - t0) * k // (n - 1), bytes(ts.serialize_cdr(
        basic(ts, k % 20), "test_msgs/msg/BasicTypes"))) for k in range(n)]
    with BagWriter(dst) as w:
        for name, info in reader.topics.items():
            w.add_topic(name, info.type, info.offered_qos_profiles)
        w.add_topic("/camera/basic", "test_msgs/msg/BasicTypes", definition=BASIC)
        k = 0
        for m in msgs:
            while k < n and extra[k][0] <= m.log_time:
                w.write("/camera/basic", extra[k][1], extra[k][0])
                k += 1
            w.write(m.topic, m.data, m.log_time, m.publish_time)
        for t, data in extra[k:]:
            w.write("/camera/basic", data, t)
    params = src / "params.yaml" if src.is_dir() else None
    if params is not None and params.is_file():
        shutil.copy(params, dst / "params.yaml")
    return dst


def test_analysis_of_a_loop_bag_with_topics_of_unknown_types(tmp_path, typestore):
    """The same metrics with a topic of a type not installed beside the loop; its timing is
    reported; marked wrong_format, it is named in the notes and the analysis still runs."""
    from fblin_ros.bag.analysis import analyze_bag
    from fblin_ros.bag.runbag import write_manipulator_run
    from benchmarks.bag import synthetic_run

    src = write_manipulator_run(synthetic_run(3000), tmp_path / "loop",
                                joint_names=["joint1", "joint2"])
    dst = with_foreign_topic(src, tmp_path / "loop_plus", typestore)
    a, b = analyze_bag(src), analyze_bag(dst)
    assert b.loop == "manipulator" and b.outputs
    for x, y in zip(a.outputs, b.outputs):
        assert x == y
    assert b.topics["/camera/basic"].count == 50 and b.read.complete
    assert b.duration == a.duration > 2.9 and b.span == pytest.approx(a.span, abs=1e-9)
    _wrong_format(dst, ("/camera/basic",))
    c = analyze_bag(dst)
    assert [o.rms_error for o in c.outputs] == [o.rms_error for o in a.outputs]
    assert any("/camera/basic: serialization format wrong_format, 50 messages" in n
               for n in c.notes)
    assert c.topics["/camera/basic"].count == 50  # its timing is still read


def test_analysis_reports_the_true_span_of_a_bag_without_a_loop(tmp_path, capsys):
    """A talker (std_msgs/String, 10 Hz for 4.5 s): duration 4.5 s, not 0."""
    pytest.importorskip("rclpy")
    from std_msgs.msg import String

    from fblin_ros.ros.analyze_cli import analyze_main, add_analyze_arguments
    import argparse

    bag = tmp_path / "talker"
    with BagWriter(bag) as w:
        w.add_topic("/chatter", "std_msgs/msg/String")
        for k in range(46):
            w.write("/chatter", serialize(String(data=f"Hello World: {k}")), T0 + k * 100_000_000)
    from fblin_ros.bag.analysis import analyze_bag

    a = analyze_bag(bag)
    assert a.loop is None and not a.outputs
    assert a.span == pytest.approx(4.5) and a.duration == pytest.approx(4.5)
    assert a.start_ns == T0 and a.end_ns == T0 + 45 * 100_000_000
    assert a.topics["/chatter"].rate == pytest.approx(10.0)
    assert a.to_dict()["span_s"] == pytest.approx(4.5)
    parser = argparse.ArgumentParser()
    add_analyze_arguments(parser)
    assert analyze_main(parser.parse_args([str(bag), "--no-progress"])) == 1  # no loop in it
    out = capsys.readouterr().out
    assert "duration 4.500 s" in out and "46 messages logged over 4.500 s" in out
