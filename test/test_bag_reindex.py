"""``fblin bag reindex`` and ``fblin bag info`` on real MCAP files: ours, rosbags-written ones,
files cut off anywhere (a recorder killed mid-run), folders of bare ``.mcap`` files. Every
repaired bag is read back by ``rosbags`` (which needs a footer and counts equal to metadata.yaml)
and by mcap's own reader."""
from __future__ import annotations

import json
import shutil
import subprocess

import pytest
import yaml

rosbags_rosbag2 = pytest.importorskip("rosbags.rosbag2")
pytest.importorskip("rclpy")
from mcap.reader import make_reader  # noqa: E402
from mcap.writer import Writer as McapWriter  # noqa: E402

from fblin_ros.bag import BagError, BagReader  # noqa: E402
from fblin_ros.bag.info import bag_info  # noqa: E402
from fblin_ros.bag.inventory import file_inventory, scan_file  # noqa: E402
from fblin_ros.bag.reindex import reindex  # noqa: E402

from conftest import script  # noqa: E402
from test_bag_foreign import BASIC, T0, basic, make_typestore, split_bag, write_foreign  # noqa
from test_bag_writer import TOPICS, _chunk_ends, log_time, write_every_topic  # noqa

N = 150


@pytest.fixture(scope="module")
def typestore():
    return make_typestore()


@pytest.fixture(scope="module")
def full(tmp_path_factory):
    """A complete bag of every contract type in small chunks, and its messages."""
    run = write_every_topic(tmp_path_factory.mktemp("full") / "run", N, chunk_size=4096,
                            custom_data={"params_file": "p.yaml"})
    path = run / "run_0.mcap"
    messages = [(m.topic, m.log_time, m.data) for m in BagReader(path).messages(decode=False)]
    return path, messages


def rosbags_read(bag):
    """(connection counts, messages as (topic, time, bytes)) from rosbags."""
    with rosbags_rosbag2.Reader(bag) as rb:
        counts = {c.topic: c.msgcount for c in rb.connections}
        got = [(c.topic, t, bytes(raw)) for c, t, raw in rb.messages()]
    return counts, got


def metadata(bag):
    return yaml.safe_load((bag / "metadata.yaml").read_text())["rosbag2_bagfile_information"]


def cuts(path):
    """Cut points: inside a chunk, right after a chunk (its index cut), inside a message index,
    at a record boundary, inside the summary, inside the footer, inside the header record."""
    data = path.read_bytes()
    ends = _chunk_ends(path)
    with open(path, "rb") as fh:
        boundary = make_reader(fh).get_summary().chunk_indexes[4].chunk_start_offset
    return {"inside a chunk": ends[3][0] - 7, "chunk end": ends[3][0],
            "inside its index": ends[3][0] + 20, "after a chunk's index": boundary,
            "inside the summary": (ends[-1][0] + len(data)) // 2,
            "inside the footer": len(data) - 5, "inside the header": 12}


@pytest.mark.parametrize("where", ["inside a chunk", "chunk end", "inside its index",
                                   "after a chunk's index", "inside the summary",
                                   "inside the footer", "inside the header"])
def test_reindex_repairs_a_file_cut_anywhere(full, tmp_path, where):
    src, messages = full
    cut = cuts(src)[where]
    bag = tmp_path / "crashed"
    bag.mkdir()
    (bag / "crashed_0.mcap").write_bytes(src.read_bytes()[:cut])
    readable = [(m.topic, m.log_time, m.data)
                for m in BagReader(bag / "crashed_0.mcap").messages(decode=False)]
    assert readable == messages[:len(readable)]
    inv = scan_file(bag / "crashed_0.mcap")
    assert not inv.complete and inv.message_count == len(readable)

    report = reindex(bag)
    (fix,) = report.files
    assert fix.action == "repaired" and fix.messages == len(readable)
    assert report.message_count == len(readable) and report.written
    if where == "inside a chunk":
        assert "lost: a chunk record cut off" in report.text() and "s of messages" in fix.lost
    meta = metadata(bag)
    assert meta["message_count"] == len(readable)
    # rosbags (needs the footer) reads every readable message, counts equal to metadata.yaml
    counts, got = rosbags_read(bag)
    assert counts == {e["topic_metadata"]["name"]: e["message_count"]
                      for e in meta["topics_with_message_count"]}
    assert sum(counts.values()) == len(got) == len(readable)
    assert sorted(got, key=lambda m: m[1]) == sorted(readable, key=lambda m: m[1])
    # mcap's own reader uses the new summary (chunk indexes) and finds the same
    with open(bag / "crashed_0.mcap", "rb") as fh:
        reader = make_reader(fh)
        summary = reader.get_summary()
        assert summary.statistics.message_count == len(readable)
        assert len(summary.chunk_indexes) == summary.statistics.chunk_count
        assert sum(1 for _ in reader.iter_messages()) == len(readable)
    ours = BagReader(bag)
    assert [(m.topic, m.log_time, m.data) for m in ours.messages(decode=False)] == readable
    assert ours.report.complete
    # a second reindex finds a complete file and changes nothing
    before = (bag / "crashed_0.mcap").read_bytes()
    again = reindex(bag)
    assert again.files[0].action == "none" and again.previous_count == len(readable)
    assert (bag / "crashed_0.mcap").read_bytes() == before


def test_reindex_a_folder_of_bare_mcap_files(tmp_path, typestore):
    """rosbags-written split files without metadata.yaml, named so that name order is wrong:
    metadata.yaml lists them in rosbag2's order; rosbags reads counts equal to it."""
    bag, written = split_bag(tmp_path, typestore, metadata=False)
    assert not (bag / "metadata.yaml").exists()
    report = reindex(bag)
    assert [f.path.name for f in report.files] == ["run_8.mcap", "run_9.mcap", "run_10.mcap"]
    meta = metadata(bag)
    assert meta["relative_file_paths"] == ["run_8.mcap", "run_9.mcap", "run_10.mcap"]
    assert [f["message_count"] for f in meta["files"]] == [5, 6 + 3, 7 + 4]
    assert meta["starting_time"]["nanoseconds_since_epoch"] == written[0][1]
    assert meta["duration"]["nanoseconds"] == written[-1][1] - written[0][1]
    counts, got = rosbags_read(bag)
    assert counts == {"/basic": 18, "/arrays": 7} == report.topics
    assert len(got) == len(written) == meta["message_count"]
    entry = next(e for e in meta["topics_with_message_count"]
                 if e["topic_metadata"]["name"] == "/arrays")
    assert entry["topic_metadata"]["type"] == "test_msgs/msg/Arrays"
    assert entry["topic_metadata"]["serialization_format"] == "cdr"


def test_reindex_keeps_custom_data_and_reports_the_old_counts(full, tmp_path):
    src, messages = full
    bag = tmp_path / "kept"
    shutil.copytree(src.parent, bag)
    meta_path = bag / "metadata.yaml"
    meta = yaml.safe_load(meta_path.read_text())
    meta["rosbag2_bagfile_information"]["message_count"] = 99  # a stale count
    meta_path.write_text(yaml.safe_dump(meta))
    report = reindex(bag)
    assert report.previous_count == 99 and report.message_count == len(messages)
    assert "(+" in report.text()
    assert metadata(bag)["custom_data"] == {"params_file": "p.yaml"}
    # without metadata.yaml, custom_data comes from the file's rosbag2 metadata record
    meta_path.unlink()
    reindex(bag)
    assert metadata(bag)["custom_data"] == {"params_file": "p.yaml"}
    assert metadata(bag)["topics_with_message_count"] == meta[
        "rosbag2_bagfile_information"]["topics_with_message_count"]  # as the writer wrote it


def test_dry_run_and_no_repair(full, tmp_path):
    src, _ = full
    bag = tmp_path / "dry"
    bag.mkdir()
    cut = src.read_bytes()[:cuts(src)["inside a chunk"]]
    (bag / "dry_0.mcap").write_bytes(cut)
    report = reindex(bag, dry_run=True)
    assert report.files[0].action == "would repair" and not report.written
    assert (bag / "dry_0.mcap").read_bytes() == cut and not (bag / "metadata.yaml").exists()
    report = reindex(bag, repair=False)
    assert "left truncated" in report.files[0].action
    assert (bag / "dry_0.mcap").read_bytes() == cut
    assert metadata(bag)["message_count"] == report.message_count
    with pytest.raises(rosbags_rosbag2.ReaderError):  # why the repair is the default
        rosbags_read(bag)


def test_unindexed_file_is_repaired_without_chunk_indexes(tmp_path, typestore):
    """Messages outside chunks (a writer without chunking), cut off: the repaired summary has
    statistics but no chunk index, and rosbags reads it by a scan."""
    bag = tmp_path / "loose"
    bag.mkdir()
    path = bag / "loose_0.mcap"
    with open(path, "wb") as fh:
        w = McapWriter(fh, use_chunking=False)
        w.start(profile="ros2", library="test")
        sid = w.register_schema("test_msgs/msg/BasicTypes", "ros2msg", BASIC.encode())
        cid = w.register_channel("/basic", "cdr", sid)
        for k in range(40):
            w.add_message(cid, T0 + k, bytes(typestore.serialize_cdr(
                basic(typestore, k % 20), "test_msgs/msg/BasicTypes")), T0 + k)
        w.finish()
    data = path.read_bytes()
    path.write_bytes(data[:len(data) // 2])
    readable = sum(1 for _ in BagReader(path).messages(decode=False))
    report = reindex(bag)
    assert not report.files[0].indexed and report.message_count == readable
    counts, got = rosbags_read(bag)
    assert counts == {"/basic": readable} and len(got) == readable
    assert [m.msg.int32_value for m in BagReader(bag).messages()] == [
        basic(typestore, k % 20).int32_value for k in range(readable)]


def test_reindex_refuses_bad_input(tmp_path, full):
    src, _ = full
    with pytest.raises(BagError, match="directory"):
        reindex(src)
    with pytest.raises(FileNotFoundError):
        reindex(tmp_path / "nowhere")
    (tmp_path / "empty").mkdir()
    with pytest.raises(BagError, match="no .mcap"):
        reindex(tmp_path / "empty")
    (tmp_path / "junk").mkdir()
    (tmp_path / "junk" / "junk_0.mcap").write_bytes(b"not an mcap file")
    with pytest.raises(BagError, match="not an MCAP"):
        reindex(tmp_path / "junk")
    bad = subprocess.run([script("fblin"), "bag", "reindex", str(tmp_path / "empty")],
                         capture_output=True, text=True, timeout=60)
    assert bad.returncode == 2 and "no .mcap" in bad.stderr and "Traceback" not in bad.stderr


# -- info -----------------------------------------------------------------------------------------
def test_info_of_our_bag(full):
    src, messages = full
    info = bag_info(src.parent)
    assert info.message_count == len(messages) == 7 * N
    assert {t.name: (t.type, t.count, t.serialization_format) for t in info.topics} == {
        name: (msg_type, N, "cdr") for name, msg_type in TOPICS.items()}
    assert all(t.qos and t.qos[0]["reliability"] == "reliable" for t in info.topics)
    assert info.start == log_time(0, 0) and info.end == log_time(len(TOPICS) - 1, N - 1)
    assert not info.notes
    text = info.text()
    for line in ("Files:             run_0.mcap", "Storage id:        mcap",
                 "ROS Distro:        jazzy", f"Messages:          {7 * N}",
                 "Compression:       zstd chunks",
                 f"Duration:          {(info.end - info.start) * 1e-9:.9f}s",
                 "Topic information: Topic: /clock"):
        assert line in text, line
    assert f"| Type: sensor_msgs/msg/JointState | Count: {N} | Serialization Format: cdr | " \
           "QoS: reliable, volatile, keep_last 10" in text
    out = subprocess.run([script("fblin"), "bag", "info", str(src.parent), "--json"],
                         capture_output=True, text=True, timeout=60)
    assert out.returncode == 0, out.stderr
    data = json.loads(out.stdout)
    assert data["messages"] == 7 * N and data["files"][0]["complete"]
    assert data["compression"] == "zstd chunks"


def test_info_of_rosbags_bags_split_and_cut(tmp_path, typestore, full):
    bag = tmp_path / "foreign"
    write_foreign(bag, typestore)
    info = bag_info(bag)
    assert {t.name: (t.type, t.count) for t in info.topics} == {
        "/basic": ("test_msgs/msg/BasicTypes", 4), "/arrays": ("test_msgs/msg/Arrays", 3)}
    assert info.message_count == 7 and not info.notes
    split, written = split_bag(tmp_path, typestore, metadata=False)
    info = bag_info(split)
    assert [f.path.name for f in info.files] == ["run_8.mcap", "run_9.mcap", "run_10.mcap"]
    assert {t.name: t.count for t in info.topics} == {"/basic": 18, "/arrays": 7}
    assert any("no metadata.yaml" in n for n in info.notes)
    assert "  run_10.mcap: " in info.text() and ", 11 messages" in info.text()  # file table
    # a file cut off: counted by a walk, and the note says so
    src, _ = full
    cut = tmp_path / "cut"
    shutil.copytree(src.parent, cut)
    (cut / "run_0.mcap").write_bytes(src.read_bytes()[:cuts(src)["inside a chunk"]])
    info = bag_info(cut)
    readable = sum(1 for _ in BagReader(cut / "run_0.mcap").messages(decode=False))
    assert info.message_count == readable and not info.files[0].complete
    assert any("is cut off" in n and "reindex" in n for n in info.notes)
    assert any(f"metadata.yaml counts {7 * N} messages, the files hold {readable}" in n
               for n in info.notes)
    out = subprocess.run([script("fblin"), "bag", "info", str(cut)], capture_output=True,
                         text=True, timeout=60)
    assert out.returncode == 0 and "CUT OFF" not in out.stdout  # one file: no file table
    assert "is cut off" in out.stdout
    bad = subprocess.run([script("fblin"), "bag", "info", str(tmp_path / "nowhere")],
                         capture_output=True, text=True, timeout=60)
    assert bad.returncode == 2 and "no bag" in bad.stderr


def test_inventory_from_summary_equals_the_walk(full):
    src, _ = full
    a, b = file_inventory(src), scan_file(src)
    assert (a.source, b.source) == ("summary", "scan")
    assert a.counts == b.counts and (a.start, a.end) == (b.start, b.end)
    assert a.compression == b.compression == {"zstd"} and a.complete and b.complete
    assert {c: ch.topic for c, ch in a.channels.items()} == \
        {c: ch.topic for c, ch in b.channels.items()}
    assert a.rosbag2["custom_data"] == b.rosbag2["custom_data"] == {"params_file": "p.yaml"}
