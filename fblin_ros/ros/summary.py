"""The tracking summary ``fblin demo`` prints, computed from the bag alone."""
from __future__ import annotations

from pathlib import Path

import numpy as np

from fblin_ros.bag.contracts import leaf
from fblin_ros.bag.reader import BagReader
from fblin_ros.ros.bag_io import ROS_TYPES
from fblin_ros.topics import ERROR, JOINT_STATE_TYPE


def error_topics(reader: BagReader) -> list[str]:
    """The ``<controller>/error`` JointState topics of the bag, sorted."""
    suffix = "/" + leaf(ERROR)
    return sorted(t for t, info in reader.topics.items()
                  if t.endswith(suffix) and info.type == JOINT_STATE_TYPE)


def tracking_summary(bag: str | Path) -> dict:
    """Per-joint RMS, max and final position error [rad] and peak |u| [N·m] from the
    ``<controller>/error`` topic (JointState: position = e, effort = u) of a manipulator bag."""
    reader = BagReader(bag, installed=ROS_TYPES)
    topics = error_topics(reader)
    if not topics:
        raise ValueError(f"{bag}: no <controller>/error JointState topic to summarise")
    topic = topics[0]
    t, e, u, names = [], [], [], None
    for m in reader.messages([topic], decoder="installed"):
        names = list(m.msg.name)
        t.append(m.msg.header.stamp.sec + m.msg.header.stamp.nanosec * 1e-9)
        e.append(np.asarray(m.msg.position))
        u.append(np.asarray(m.msg.effort))
    e, u = np.array(e), np.array(u)
    counts = dict(reader.report.per_topic)
    for name, info in reader.topics.items():
        if info.count is not None:
            counts[name] = info.count
    return {"bag": str(bag), "topic": topic, "joints": names, "samples": len(t),
            "duration": float(t[-1] - t[0]) if t else 0.0,
            "rms": np.sqrt(np.mean(e**2, axis=0)).tolist(),
            "max": np.max(np.abs(e), axis=0).tolist(), "final": np.abs(e[-1]).tolist(),
            "peak_effort": np.max(np.abs(u), axis=0).tolist() if u.size else [],
            "topics": counts}


def print_tracking_summary(bag: str | Path) -> int:
    s = tracking_summary(bag)
    print(f"\nbag: {s['bag']}  ({s['samples']} control steps over {s['duration']:.3f} s)")
    print("topics: " + ", ".join(f"{k} ({v})" for k, v in sorted(s["topics"].items())))
    print("\n| joint | RMS error [rad] | max error [rad] | final error [rad] | peak |u| [N·m] |")
    print("|---|---|---|---|---|")
    for i, j in enumerate(s["joints"]):
        pk = s["peak_effort"][i] if s["peak_effort"] else float("nan")
        print(f"| {j} | {s['rms'][i]:.3e} | {s['max'][i]:.3e} | {s['final'][i]:.3e} | {pk:.2f} |")
    return 0
