"""The tracking summary ``fblin demo`` prints, computed from the bag alone."""
from __future__ import annotations

from pathlib import Path

import numpy as np

from fblin_ros.bag.contracts import find_loop, leaf
from fblin_ros.bag.plots import COMMAND_UNITS, output_unit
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
    loop = find_loop({k: v.type for k, v in reader.topics.items()}).contract
    loop = loop.loop if loop is not None else None
    counts = dict(reader.report.per_topic)
    for name, info in reader.topics.items():
        if info.count is not None:
            counts[name] = info.count
    return {"bag": str(bag), "topic": topic, "loop": loop, "joints": names,
            "units": [_unit(loop, n) for n in names or []], "samples": len(t),
            "duration": float(t[-1] - t[0]) if t else 0.0,
            "rms": np.sqrt(np.mean(e**2, axis=0)).tolist(),
            "max": np.max(np.abs(e), axis=0).tolist(), "final": np.abs(e[-1]).tolist(),
            "peak_effort": (np.max(np.abs(u), axis=0).tolist()
                            if u.ndim == 2 and u.shape[1] == len(names or []) else []),
            "topics": counts}


_DERIVATIVE_SUFFIX = (("_dddot", "/s³"), ("_ddot", "/s²"), ("_dot", "/s"))


def _unit(loop: str | None, name: str) -> str:
    """The unit of an error channel: its output's (``output_unit``), per second**k for a
    ``_dot`` / ``_ddot`` / ``_dddot`` derivative channel."""
    for suffix, per in _DERIVATIVE_SUFFIX:
        if name.endswith(suffix):
            return output_unit(loop, name[: -len(suffix)]) + per
    return output_unit(loop, name)


def print_tracking_summary(bag: str | Path) -> int:
    s = tracking_summary(bag)
    arm = s["loop"] == "manipulator"
    effort = bool(s["peak_effort"])
    unit = "N·m" if arm else COMMAND_UNITS.get(s["loop"] or "", "")
    print(f"\nbag: {s['bag']}  ({s['samples']} control steps over {s['duration']:.3f} s)")
    print("topics: " + ", ".join(f"{k} ({v})" for k, v in sorted(s["topics"].items())))
    if arm:  # an arm's joints are revolute but for a rare prismatic one (then m and N)
        print("\n| joint | RMS error [rad] | max error [rad] | final error [rad] |"
              + (" peak |u| [N·m] |" if effort else ""))
        print("|---|---|---|---|" + ("---|" if effort else ""))
    else:
        print("\n| output | unit | RMS error | max error | final error |"
              + (f" peak |u| [{unit}] |" if effort else ""))
        print("|---|---|---|---|---|" + ("---|" if effort else ""))
    for i, j in enumerate(s["joints"]):
        row = (f"| {j} |" + ("" if arm else f" {s['units'][i]} |")
               + f" {s['rms'][i]:.3e} | {s['max'][i]:.3e} | {s['final'][i]:.3e} |")
        print(row + (f" {s['peak_effort'][i]:.2f} |" if effort else ""))
    return 0
