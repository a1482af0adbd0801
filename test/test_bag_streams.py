"""The fast paths of the bag analysis give exactly what the one-at-a-time paths give: a block of
receive times (TopicStats), of plot rows (Decimated), of JointState telemetry decoded at once
(JointStateDecoder.decode_batch), a cached reference decoder, and BagReader.scan against
BagReader.iter_raw — on clean, irregular, malformed and cut-off data. ROS-free."""
from __future__ import annotations

import dataclasses

import numpy as np
import pytest

from fblin_ros.bag import cdr, encoders
from fblin_ros.bag.analysis import analyze_bag
from fblin_ros.bag.metrics import metrics_from_z
from fblin_ros.bag.reader import BagReader
from fblin_ros.bag.streams import BATCH, Decimated, TopicStats
from fblin_ros.bag.writer import BagWriter

T0 = 1_700_000_000_000_000_000


def fields(obj) -> dict:
    return {f.name: getattr(obj, f.name) for f in dataclasses.fields(obj)}


@pytest.mark.parametrize("n", [1, 2, 100, 256, 257, 5000])
def test_topic_stats_in_blocks_equal_one_by_one(n):
    """Irregular intervals (jitter, gaps, a repeated and an out-of-order time) in blocks of
    random size give the same count, max gap, nominal period and gaps as one time at a time."""
    rng = np.random.default_rng(n)
    dt = rng.choice([1_000_000, 1_000_000, 999_000, 1_001_000, 5_000_000, 0, -300_000], size=n)
    t = (T0 + np.cumsum(dt)).tolist()
    one = TopicStats("/a", "x")
    for tk in t:
        one.add(tk)
    blocks = TopicStats("/a", "x")
    s = 0
    while s < n:
        k = int(rng.integers(1, 300))
        blocks.add_batch(t[s:s + k])
        s += k
    one.finish()
    blocks.finish()
    assert fields(blocks) == fields(one)
    assert blocks.rate == one.rate


@pytest.mark.parametrize("max_points", [0, 1, 7, 50])
def test_decimated_blocks_equal_rows(max_points):
    """Rows in blocks of any size keep exactly the rows kept one at a time."""
    rng = np.random.default_rng(max_points)
    data = rng.normal(size=(20_000, 3))
    one, blocks = Decimated(3, max_points), Decimated(3, max_points)
    for row in data:
        one.add(tuple(row))
    s = 0
    while s < len(data):
        k = int(rng.integers(1, 2000))
        blocks.extend(data[s:s + k])
        s += k
    assert (blocks.seen, blocks.stride) == (one.seen, one.stride)
    np.testing.assert_array_equal(blocks.array(), one.array())


def test_joint_state_block_decoding_equals_one_by_one():
    """A block of JointStates with the cached layout decodes to the per-message values; a block
    with another layout (other names, frame or sizes) is refused, never misread."""
    rng = np.random.default_rng(3)
    names = ["a", "b"]

    def msg(stamp, names=names, frame="", n_eff=2):
        return encoders.encode_joint_state(stamp, names, rng.normal(size=len(names)).tolist(),
                                           rng.normal(size=len(names)).tolist(),
                                           rng.normal(size=n_eff).tolist(), frame_id=frame)

    block = [msg(k * 1_000_003 + (k % 7) * 10**9) for k in range(500)]
    dec = cdr.JointStateDecoder()
    dec(block[0])
    stamps, values = dec.decode_batch(block)
    for b, s, v in zip(block, stamps, values):
        stamp, _n, pos, vel, eff = cdr.joint_state(b)
        assert s == stamp and tuple(v.tolist()) == pos + vel + eff
    for odd in (msg(0, ["a", "c"]), msg(0, frame="x"), msg(0, n_eff=0), block[0][:-8]):
        assert dec.decode_batch(block[:10] + [odd] + block[10:20]) is None


def test_reference_positions_decoder_equals_the_full_decoder():
    rng = np.random.default_rng(4)
    dec = cdr.TrajectoryPositionsDecoder()
    for k in range(300):
        names = [["q1", "q2"], ["q1", "q2"], ["q1"], ["q1", "q2", "q3"], []][k % 5]
        pos = rng.normal(size=len(names) if k % 11 else 0).tolist()
        b = encoders.encode_joint_trajectory_point(T0 + k, names, pos, pos[:1], [], "odom"
                                                   if k % 13 == 0 else "")
        stamp, _names, full_pos, _v, _a = cdr.joint_trajectory_point(b)
        assert dec(b) == (stamp, full_pos)


def _bag(path, n=3000, chunk_size=4096):
    """Three topics at different rates, one of them not CDR-decoded by anything."""
    with BagWriter(path, chunk_size=chunk_size) as w:
        w.add_topic("/a", "sensor_msgs/msg/JointState")
        w.add_topic("/b", "std_msgs/msg/Float64MultiArray")
        w.add_topic("/c", "std_msgs/msg/Float64MultiArray")
        for k in range(n):
            w.write("/a", encoders.encode_joint_state(k, ["x"], [k], [0.0]), T0 + 10 * k)
            if k % 3 == 0:
                w.write("/b", encoders.encode_float64_multi_array([k]), T0 + 10 * k + 1)
            if k % 7 == 0:
                w.write("/c", encoders.encode_float64_multi_array([k, k]), T0 + 10 * k + 2)
    return path


def _scan(path, data_topics):
    times: dict[str, list[int]] = {}
    reader = BagReader(path)
    got = [(topic, t, data) for topic, t, _pt, data in reader.scan(
        data_topics, lambda topic, block: times.setdefault(topic, []).extend(block))]
    return reader, got, times


def test_scan_equals_iter_raw(tmp_path):
    """scan yields the iter_raw messages of the data topics, and hands over the receive times of
    every topic, in file order; its report counts what iter_raw's does."""
    bag = _bag(tmp_path / "bag")
    raw_reader = BagReader(bag)
    raw = list(raw_reader.iter_raw({"/b"}))
    reader, got, times = _scan(bag, {"/b"})
    assert got == [m for m in raw if m[0] == "/b"]
    for topic in ("/a", "/b", "/c"):
        assert times[topic] == [t for name, t, _ in raw if name == topic]
    r, q = reader.report, raw_reader.report
    assert (r.messages, r.complete, r.offset, r.first_time, r.last_time) == \
        (q.messages, q.complete, q.offset, q.first_time, q.last_time)
    assert r.per_topic == {"/a": 3000, "/b": 1000, "/c": 429}


def test_scan_of_a_cut_off_file_and_a_topic_dropped_midway(tmp_path):
    bag = _bag(tmp_path / "bag")
    mcap = next(bag.glob("*.mcap"))
    data = mcap.read_bytes()
    cut = tmp_path / "cut.mcap"
    cut.write_bytes(data[:len(data) * 2 // 3])
    raw_reader = BagReader(cut)
    raw = list(raw_reader.iter_raw({"/a"}))
    reader, got, times = _scan(cut, {"/a"})
    assert got == [m for m in raw if m[0] == "/a"] and len(got) > 1000
    assert sum(map(len, times.values())) == len(raw) == reader.report.messages
    assert not reader.report.complete and reader.report.error == raw_reader.report.error
    # a topic taken out of data_topics stops coming at the next chunk
    wanted = {"/a", "/c"}
    seen = []
    for topic, _t, _pt, _data in BagReader(bag).scan(wanted, lambda topic, block: None):
        seen.append(topic)
        if len(seen) == 50:
            wanted.discard("/a")
    assert 50 <= seen.count("/a") < 500 and seen.count("/c") == 429


def test_error_telemetry_with_odd_messages_equals_the_good_rows(tmp_path):
    """Error telemetry over several batches with malformed messages (another size) and a
    renamed joint: the analysis keeps exactly the well-formed rows, in order — the same metrics,
    to the last bit, as the accumulator fed those rows directly."""
    n = 3 * BATCH + 123
    t = np.arange(n) * 1e-3
    z = np.column_stack([0.3 * np.exp(-3 * t), -0.2 * np.exp(-5 * t), -0.9 * np.exp(-3 * t),
                         np.exp(-5 * t)])
    u = np.column_stack([np.sin(t), np.cos(t)])
    bad = {17, 4000, 8191, 8192, 9000, 20_000, n - 1}
    good = []
    with BagWriter(tmp_path / "odd") as w:
        w.add_topic("/c/error", "sensor_msgs/msg/JointState")
        for k in range(n):
            stamp = int(round(t[k] * 1e9))
            if k in bad and k % 2:
                msg = encoders.encode_joint_state(stamp, ["a", "b"], z[k, :2].tolist(),
                                                  z[k, 2:3].tolist(), u[k].tolist())
            elif k in bad:
                msg = encoders.encode_joint_state(stamp, ["a", "b", "c"], [0.0] * 3, [0.0] * 3,
                                                  [0.0] * 3)
            else:
                good.append(k)
                msg = encoders.encode_joint_state(stamp, ["a", "b"], z[k, :2].tolist(),
                                                  z[k, 2:].tolist(), u[k].tolist())
            w.write("/c/error", msg, T0 + k)
    a = analyze_bag(tmp_path / "odd")
    expected = metrics_from_z(t[good], z[good], u[good], names=["a", "b"])
    assert [fields(o) for o in a.outputs] == [fields(o) for o in expected]
    assert a.topics["/c/error"].count == n
