"""The recorder SIGKILLed at random moments ("≥ 10 trials"): in every trial each
message up to the last flushed chunk is readable (a contiguous run of the publisher's counter,
never a hole) and ``fblin bag reindex`` rebuilds metadata.yaml so that the independent rosbags
reader opens the bag with counts equal to metadata.yaml's and to what it reads."""
from __future__ import annotations

import random
import signal
import time

import pytest
import yaml

pytest.importorskip("rclpy")
rosbags_rosbag2 = pytest.importorskip("rosbags.rosbag2")

from conftest import script  # noqa: E402
from test_recorder import PUBLISHER, TYPESTORE, contiguous, wait_for_messages  # noqa: E402

pytestmark = [pytest.mark.ros, pytest.mark.slow]

TRIALS = 10
SEED = 17


def test_sigkill_at_random_moments_then_reindex(procs, ros_env, tmp_path):
    import sys

    from fblin_ros.bag import BagReader
    from fblin_ros.bag.reindex import reindex

    rng = random.Random(SEED)
    pub = procs([sys.executable, "-c", PUBLISHER], ros_env, "publisher")  # ~200 Hz, runs on
    results = []
    for k in range(TRIALS):
        bag_dir = tmp_path / f"run{k}"
        rec = procs([script("recorder"), "--ros-args",
                     "-p", "topics:=[joint_states, effort_controller/commands]",
                     "-p", "record_diagnostics:=true", "-p", f"bag_dir:={bag_dir}",
                     "-p", "flush_period:=0.2"], ros_env, f"recorder{k}")
        wait_for_messages(bag_dir, 1, 30.0)  # recording (a first chunk is flushed): from here on
        moment = rng.uniform(0.0, 2.0)      # any moment is fair, mid-chunk or mid-flush
        time.sleep(moment)
        rec.signal(signal.SIGKILL)
        assert rec.wait(10) == -signal.SIGKILL

        readable = [(m.topic, m.log_time, m.data)
                    for m in BagReader(bag_dir).messages(decode=False)]
        values = [int(TYPESTORE.deserialize_cdr(d, "sensor_msgs/msg/JointState").position[0])
                  for t, _lt, d in readable if t == "/joint_states"]
        assert not values or contiguous(values), (k, moment)
        before = yaml.safe_load((bag_dir / "metadata.yaml").read_text())[
            "rosbag2_bagfile_information"]["message_count"]
        assert before <= len(readable)  # metadata never claims more than the file holds

        if not readable:  # killed before the first chunk: nothing to index, nothing lost
            results.append((round(moment, 2), 0, "empty"))
            continue
        report = reindex(bag_dir)
        assert report.message_count == len(readable)
        meta = yaml.safe_load((bag_dir / "metadata.yaml").read_text())[
            "rosbag2_bagfile_information"]
        counts = {e["topic_metadata"]["name"]: e["message_count"]
                  for e in meta["topics_with_message_count"]}
        got = []
        with rosbags_rosbag2.Reader(bag_dir) as reader:
            assert {c.topic: c.msgcount for c in reader.connections} == counts
            for conn, t, raw in reader.messages():
                got.append((conn.topic, t, bytes(raw)))
        assert meta["message_count"] == sum(counts.values()) == len(got) == len(readable)
        assert sorted(got, key=lambda m: m[1]) == sorted(readable, key=lambda m: m[1])
        results.append((round(moment, 2), len(readable), report.files[0].action))
    print(f"\n{TRIALS} SIGKILL trials (moment after the first flush [s], messages readable, "
          f"reindex): {results}")
    assert pub.p.poll() is None
    assert all(r[1] > 0 for r in results)  # each was killed while recording
