"""The samples of an identification run read from a bag: sensor_msgs/JointState with positions
and efforts, by joint name, stamped by the header (the state's own time, sim or robot).

``manipulator_sim`` publishes as ``effort`` the torque it applied over the step that ended at the
stamp (``effort_timing="held"``: centred half a period before the stamp); a robot driver that
reports the measured torque at the stamp is ``effort_timing="stamp"``.
"""
from __future__ import annotations

from pathlib import Path

import numpy as np

from fblin_ros.bag import cdr
from fblin_ros.bag.reader import BagError, BagReader
from fblin_ros.identify.core import RECORD_HINT, IdentificationError, Samples
from fblin_ros.topics import JOINT_STATE_TYPE, JOINT_STATES

EFFORT_TIMINGS = ("held", "stamp")


def samples_from_bag(path: str | Path, joints, *, topic: str = "/" + JOINT_STATES,
                     effort_timing: str = "held") -> Samples:
    """:class:`Samples` of ``joints`` (names) from the JointState ``topic`` of the bag at
    ``path``; :class:`IdentificationError` naming what is missing and what to record."""
    if effort_timing not in EFFORT_TIMINGS:
        raise ValueError(f"effort_timing must be one of {EFFORT_TIMINGS}, got {effort_timing!r}")
    try:
        reader = BagReader(path)
    except (BagError, FileNotFoundError, OSError) as exc:
        raise IdentificationError(f"cannot read the bag {path}: {exc}") from None
    if topic not in reader.topics:
        states = [t for t, info in reader.topics.items() if info.type == JOINT_STATE_TYPE]
        raise IdentificationError(
            f"the bag {path} has no topic {topic} (its JointState topics: {states or 'none'}; "
            f"all topics: {sorted(reader.topics)}); name one with --joint-states, or "
            f"{RECORD_HINT}")
    joints = list(joints)
    t, q, tau = [], [], []
    no_effort = 0
    missing: set[str] = set()
    for m in reader.messages([topic], decode=False):
        stamp, names, pos, _vel, eff = cdr.joint_state(m.data)
        index = {name: i for i, name in enumerate(names)}
        absent = [j for j in joints if j not in index or index[j] >= len(pos)]
        if absent:
            missing.update(absent)
            continue
        if len(eff) != len(names):
            no_effort += 1
            continue
        t.append(stamp * 1e-9)
        q.append([pos[index[j]] for j in joints])
        tau.append([eff[index[j]] for j in joints])
    if missing:
        raise IdentificationError(
            f"the bag's {topic} lacks joint(s) {sorted(missing)} of the model (in some or all "
            f"of its messages); record every joint of {joints}, or identify a model of the "
            "joints the bag has")
    if no_effort and not t:
        raise IdentificationError(
            f"the bag's {topic} carries no efforts ({no_effort} messages, effort empty): "
            "identification needs the torque each joint received — record the joint_states of "
            "a sim or driver that reports effort (manipulator_sim does), or " + RECORD_HINT)
    if no_effort:
        raise IdentificationError(f"{no_effort} of {no_effort + len(t)} messages on {topic} "
                                  "carry no efforts; record a run in which every state has them")
    if len(t) < 2:
        raise IdentificationError(f"the bag's {topic} holds {len(t)} usable states; "
                                  + RECORD_HINT)
    t_arr = np.array(t)
    order = np.argsort(t_arr, kind="stable")
    t_arr = t_arr[order]
    keep = np.concatenate([[True], np.diff(t_arr) > 0])  # repeated stamps: the first
    dt = float(np.median(np.diff(t_arr[keep])))
    offset = -0.5 * dt if effort_timing == "held" else 0.0
    return Samples(t_arr[keep], np.array(q)[order][keep], np.array(tau)[order][keep],
                   tuple(joints), offset)
