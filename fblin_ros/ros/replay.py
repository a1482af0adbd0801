"""``fblin replay BAG --params FILE``: the recorded states through a controller, offline.

The controller node named in the parameter file (a section such as ``computed_torque:``) is built
exactly as ``ros2 run`` builds it — same class, same parameter file — but never spun and cut off
from the graph (``ROS_AUTOMATIC_DISCOVERY_RANGE=OFF`` while it exists). Its publishers are
replaced by recorders of what they are given; each recorded state message of the bag is handed
to the node's state callback in order, so the node's own code computes the command and the
telemetry it would have published. Those are compared, message by message, with the ones in the
bag: every numeric field (header stamps excluded), max absolute difference per topic.

Same controller and parameters as the run → the recorded commands to ~1e-12; a changed gain, law
or model → a difference, and where it starts. ``/diagnostics`` is not compared (its rate depends
on the wall clock).
"""
from __future__ import annotations

import argparse
import json
import os
import sys
from collections.abc import Sequence
from contextlib import contextmanager
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np
import yaml

from fblin_ros.bag.reader import BagReader
from fblin_ros.ros.bag_io import ROS_TYPES, serialize
from fblin_ros.params import CONTROLLERS
from fblin_ros import topics

NOT_COMPARED = (topics.DIAGNOSTICS, topics.ROSOUT, topics.PARAMETER_EVENTS)


@dataclass
class TopicDiff:
    """Replayed vs recorded messages of one topic."""

    topic: str
    recorded: int
    replayed: int
    compared: int = 0
    max_abs_diff: float = 0.0
    at_index: int | None = None  # message index of the largest difference
    first_over: int | None = None  # first index whose difference exceeds the tolerance
    size_mismatches: int = 0
    unpaired: int = 0  # stamped topics: replayed messages whose stamp is not in the bag


@dataclass
class ReplayReport:
    bag: str
    node: str
    state_topic: str
    states: int
    tolerance: float
    topics: dict[str, TopicDiff] = field(default_factory=dict)
    notes: list[str] = field(default_factory=list)

    @property
    def ok(self) -> bool:
        """Every replayed message has a recorded one within ``tolerance`` (recorded messages
        after the last replayed one — a controller's safe commands once the states stopped —
        do not count against it)."""
        compared = [d for d in self.topics.values() if d.compared]
        return bool(compared) and all(
            d.max_abs_diff <= self.tolerance and d.size_mismatches == 0 and
            d.compared == d.replayed - d.unpaired for d in compared)

    def markdown(self) -> str:
        lines = [f"## replay of {Path(self.bag).name} through `{self.node}`", "",
                 f"{self.states} states from {self.state_topic}; tolerance {self.tolerance:g}", "",
                 "| topic | recorded | replayed | compared | max abs diff | at message | "
                 "first over tolerance |", "|---|---|---|---|---|---|---|"]
        for d in self.topics.values():
            first = "—" if d.first_over is None else str(d.first_over)
            at = "—" if d.at_index is None else str(d.at_index)
            lines.append(f"| {d.topic} | {d.recorded} | {d.replayed} | {d.compared} | "
                         f"{d.max_abs_diff:.3e} | {at} | {first} |")
        lines.append("")
        lines.append("**same commands**" if self.ok else "**the replayed controller differs**")
        for n in self.notes:
            lines.append(f"- {n}")
        return "\n".join(lines) + "\n"

    def to_dict(self) -> dict[str, Any]:
        return {"bag": self.bag, "node": self.node, "state_topic": self.state_topic,
                "states": self.states, "tolerance": self.tolerance, "ok": self.ok,
                "notes": self.notes,
                "topics": {k: vars(v) for k, v in self.topics.items()}}


# -- messages → numbers ---------------------------------------------------------------------------
def numeric_fields(msg) -> np.ndarray:
    """Every number of a ROS message, depth first, header stamps and strings left out."""
    out: list[float] = []

    def walk(m) -> None:
        for name, ftype in m.get_fields_and_field_types().items():
            if name == "header":
                continue
            value = getattr(m, name)
            if hasattr(value, "get_fields_and_field_types"):
                walk(value)
            elif isinstance(value, (bool, int, float, np.integer, np.floating)):
                out.append(float(value))
            elif isinstance(value, (bytes, str)):
                continue
            elif "string" in ftype:
                continue
            else:
                seq = list(value)
                if seq and hasattr(seq[0], "get_fields_and_field_types"):
                    for item in seq:
                        walk(item)
                else:
                    out.extend(float(v) for v in seq if not isinstance(v, (str, bytes)))

    walk(msg)
    return np.asarray(out, dtype=float)


# -- the node, offline ----------------------------------------------------------------------------
class _Capture:
    """Stands in for a Publisher: keeps the numbers of what the node publishes (at publish
    time — nodes reuse and mutate one message object)."""

    def __init__(self, topic_name: str) -> None:
        self.topic_name = topic_name
        self.values: list[np.ndarray] = []
        self.stamps: list[int | None] = []

    def publish(self, msg) -> None:
        self.values.append(numeric_fields(msg))
        self.stamps.append(_stamp(msg))


def _stamp(msg) -> int | None:
    """Header stamp [ns] of a stamped message, else None."""
    header = getattr(msg, "header", None)
    if header is None:
        return None
    return header.stamp.sec * 1_000_000_000 + header.stamp.nanosec

    def get_subscription_count(self) -> int:
        return 1


def controller_sections(params_file: Path) -> list[str]:
    """Controller node sections of a parameter file (:data:`fblin_ros.params.CONTROLLERS`)."""
    doc = yaml.safe_load(params_file.read_text())
    if not isinstance(doc, dict):
        raise ValueError(f"{params_file}: expected node sections at the top level")
    return [k for k in doc if k in CONTROLLERS]


def _node_class(section: str):
    """The Node subclass of an executable (its module's ControllerNode subclass)."""
    import importlib

    from fblin_ros.ros.controller_node import ControllerNode
    from fblin_ros.ros.executables import NODES

    module = importlib.import_module(NODES[section].split(":")[0])
    classes = [c for c in vars(module).values() if isinstance(c, type) and
               issubclass(c, ControllerNode) and c is not ControllerNode and
               c.__module__ == module.__name__]
    if len(classes) != 1:
        raise ValueError(f"{module.__name__}: cannot tell which class is the node "
                         f"({[c.__name__ for c in classes]})")
    return classes[0]


def _bag_topic(topics: Sequence[str], name: str) -> str | None:
    if name in topics:
        return name
    found = sorted((t for t in topics if t.endswith("/" + name.lstrip("/"))), key=len)
    return found[0] if found else None


def choose_section(params_file: Path, node: str | None = None) -> str:
    """The controller section of ``params_file`` to build (``node``, or the only one)."""
    sections = controller_sections(params_file)
    if node is not None:
        if node not in sections:
            raise ValueError(f"{params_file} has no section for controller {node!r} "
                             f"(controllers: {sections})")
        return node
    if len(sections) != 1:
        raise ValueError(f"{params_file}: {'no' if not sections else 'several'} controller "
                         f"sections {sections}; choose one with --node")
    return sections[0]


@contextmanager
def offline_node(params_file: str | Path, node: str | None = None):
    """``(section, node)``: the controller node of ``params_file``, built as ``ros2 run`` builds
    it (with ``message_io: rclpy``, ``first_command_wait: 0``) but cut off from the graph
    (discovery OFF while it is created) and never spun."""
    import rclpy
    from rclpy.context import Context

    params_file = Path(params_file)
    if not params_file.is_file():
        raise FileNotFoundError(f"no parameter file {params_file}")
    section = choose_section(params_file, node)
    cls = _node_class(section)
    # rclpy messages in and out (message_io rclpy): the bag's states go in as messages and the
    # captures take messages; the numbers are those of the CDR path (test_wire). No graph: the
    # first command does not wait for the sim's reader (first_command_wait 0)
    args = ["fblin", "--ros-args", "--params-file", str(params_file), "-p", "message_io:=rclpy",
            "-p", "first_command_wait:=0.0"]
    saved = os.environ.get("ROS_AUTOMATIC_DISCOVERY_RANGE")
    os.environ["ROS_AUTOMATIC_DISCOVERY_RANGE"] = "OFF"
    ctx = Context()
    use_default = False
    ctl_node = None
    try:
        try:
            rclpy.init(context=ctx, args=args)
            try:
                ctl_node = cls(context=ctx)
            except TypeError:  # a node class that does not forward Node kwargs: default context
                rclpy.try_shutdown(context=ctx)
                if rclpy.ok():
                    raise ValueError(f"{cls.__name__} needs the default rclpy context, which "
                                     "is already in use in this process") from None
                rclpy.init(args=args)
                use_default = True
                ctl_node = cls()
        finally:
            if saved is None:
                os.environ.pop("ROS_AUTOMATIC_DISCOVERY_RANGE", None)
            else:
                os.environ["ROS_AUTOMATIC_DISCOVERY_RANGE"] = saved
        yield section, ctl_node
    finally:
        if ctl_node is not None:
            ctl_node.destroy_node()
        if use_default:
            rclpy.try_shutdown()
        rclpy.try_shutdown(context=ctx)


def replay(bag: str | Path, params_file: str | Path, *, node: str | None = None,
           tolerance: float = 1e-9, limit: int | None = None) -> ReplayReport:
    """Feed the bag's states through the controller of ``params_file``; compare its outputs."""
    from rclpy.publisher import Publisher

    reader = BagReader(bag, installed=ROS_TYPES)
    with offline_node(params_file, node) as (section, ctl_node):
        return _replay(reader, bag, section, ctl_node, tolerance, limit, Publisher)


def _replay(reader, bag, section, ctl_node, tolerance, limit, Publisher) -> ReplayReport:
    captures: dict[str, _Capture] = {}

    def swap(owner) -> None:
        for attr, value in list(vars(owner).items()):
            if isinstance(value, Publisher):
                cap = captures.setdefault(value.topic_name, _Capture(value.topic_name))
                setattr(owner, attr, cap)

    swap(ctl_node)
    for part in ("diag", "telemetry"):  # the node's diagnostics and telemetry writers
        if getattr(ctl_node, part, None) is not None:
            swap(getattr(ctl_node, part))
    state_topic = _bag_topic(list(reader.topics), ctl_node.state_sub.topic_name)
    if state_topic is None:
        raise ValueError(f"{bag}: no state topic {ctl_node.state_sub.topic_name} to replay "
                         f"(topics: {sorted(reader.topics)})")
    report = ReplayReport(str(bag), section, state_topic, 0, tolerance)
    for m in reader.messages([state_topic], decoder="installed"):
        ctl_node._on_state(m.msg)
        ctl_node.run_after_command()  # its telemetry, as the executor runs it
        report.states += 1
        if limit is not None and report.states >= limit:
            break
    if reader.report is not None and not reader.report.complete and limit is None:
        report.notes.append(f"bag truncated: {reader.report.summary()}")
    # compare, topic by topic, message by message
    bag_topics = list(reader.topics)
    pairs = {}
    for name, cap in captures.items():
        if name in NOT_COMPARED or name.endswith(topics.DIAGNOSTICS):
            continue
        topic = _bag_topic(bag_topics, name)
        if topic is None:
            report.notes.append(f"{name}: published by the node, not in the bag")
            continue
        pairs[topic] = cap
    recorded_iters = {t: [] for t in pairs}
    recorded_stamps = {t: [] for t in pairs}
    for m in reader.messages(list(pairs), decoder="installed"):
        recorded_iters[m.topic].append(numeric_fields(m.msg))
        recorded_stamps[m.topic].append(_stamp(m.msg))
        if limit is not None and all(len(v) >= limit for v in recorded_iters.values()):
            break
    for topic, cap in pairs.items():
        rec, rec_st = recorded_iters[topic], recorded_stamps[topic]
        rep = cap.values
        if limit is not None:
            rec, rec_st = rec[:len(rep)], rec_st[:len(rep)]
        d = TopicDiff(topic, len(rec), len(rep))
        if rec_st and rec_st[0] is not None and len(set(rec_st)) == len(rec_st):
            # stamped: pair each replayed message with the recorded one of the same stamp,
            # so a message lost by the recorder does not shift the comparison
            by_stamp = dict(zip(rec_st, rec))
            paired = [(by_stamp[s_], v) for s_, v in zip(cap.stamps, rep) if s_ in by_stamp]
            d.unpaired = len(rep) - len(paired)
        else:
            paired = list(zip(rec, rep))
        for k, (a, b) in enumerate(paired):
            if a.shape != b.shape:
                d.size_mismatches += 1
                continue
            d.compared += 1
            diff = float(np.max(np.abs(a - b))) if a.size else 0.0
            if not np.isfinite(diff):
                diff = float("inf") if not np.array_equal(a, b, equal_nan=True) else 0.0
            if diff > d.max_abs_diff:
                d.max_abs_diff, d.at_index = diff, k
            if diff > tolerance and d.first_over is None:
                d.first_over = k
        if d.unpaired:
            report.notes.append(f"{topic}: {d.unpaired} replayed message(s) have no recorded "
                                "message of the same stamp (lost by the recorder)")
        elif d.recorded > d.replayed:
            report.notes.append(f"{topic}: {d.recorded - d.replayed} recorded message(s) "
                                "after the last replayed one (e.g. safe commands once the "
                                "states stopped)")
        elif d.recorded < d.replayed:
            report.notes.append(f"{topic}: {d.replayed - d.recorded} message(s) missing from "
                                "the bag (lost, or the recorder started late); unstamped, so "
                                "compared in order: a missing message shifts the comparison")
        report.topics[topic] = d
    return report


def synthesize_telemetry(bag: str | Path, params_file: str | Path, out_dir: str | Path, *,
                         node: str | None = None) -> Path:
    """A bag holding the bag's state topic and everything the controller of ``params_file``
    publishes when fed those states (command, reference, error, ξ, /diagnostics), each message
    logged at the receive time of the state that produced it.

    For a bag that holds only the contract topics (a robot run under another controller, or a
    recorder that missed the telemetry): its error can then be analyzed against the design.
    """
    from rclpy.publisher import Publisher

    from fblin_ros.bag.msgdefs import type_name_of
    from fblin_ros.bag.writer import BagWriter

    reader = BagReader(bag, installed=ROS_TYPES)
    with offline_node(params_file, node) as (_section, ctl_node):
        out: list[tuple[str, bytes]] = []

        class Tap:
            def __init__(self, topic: str) -> None:
                self.topic_name = topic

            def publish(self, msg) -> None:
                out.append((self.topic_name, type_name_of(msg), serialize(msg)))

            def get_subscription_count(self) -> int:
                return 1

        for owner in (ctl_node, getattr(ctl_node, "diag", None)):
            if owner is None:
                continue
            for attr, value in list(vars(owner).items()):
                if isinstance(value, Publisher):
                    setattr(owner, attr, Tap(value.topic_name))
        state_topic = _bag_topic(list(reader.topics), ctl_node.state_sub.topic_name)
        if state_topic is None:
            raise ValueError(f"{bag}: no state topic {ctl_node.state_sub.topic_name}")
        state_type = reader.topics[state_topic].type
        with BagWriter(out_dir) as w:
            w.add_topic(state_topic, state_type)
            for m in reader.messages([state_topic], decoder="installed"):
                w.write(state_topic, m.data, m.log_time)
                out.clear()
                ctl_node._on_state(m.msg)
                ctl_node.run_after_command()  # its telemetry, as the executor runs it
                for k, (topic, msg_type, data) in enumerate(out):
                    w.add_topic(topic, msg_type)
                    w.write(topic, data, m.log_time + k + 1)
    return Path(out_dir)


# -- CLI ------------------------------------------------------------------------------------------
def add_arguments(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("bag", help="bag directory or .mcap file")
    parser.add_argument("--params", required=True, metavar="FILE",
                        help="the controller's ROS parameter file (the run's, or a changed one)")
    parser.add_argument("--node", help="controller section of the file (default: the only one)")
    parser.add_argument("--tolerance", type=float, default=1e-9,
                        help="max abs difference counted as equal (default 1e-9)")
    parser.add_argument("--limit", type=int, help="replay only the first N states")
    parser.add_argument("--json", nargs="?", const="-", metavar="FILE",
                        help="write the report as JSON to FILE (no FILE or '-': stdout)")


def main(args: argparse.Namespace | None = None) -> int:
    if args is None:
        p = argparse.ArgumentParser(prog="fblin replay")
        add_arguments(p)
        args = p.parse_args()
    report = replay(args.bag, args.params, node=args.node, tolerance=args.tolerance,
                    limit=args.limit)
    if args.json == "-":
        print(json.dumps(report.to_dict(), indent=2))
    else:
        print(report.markdown())
        if args.json:
            Path(args.json).write_text(json.dumps(report.to_dict(), indent=2) + "\n")
    return 0 if report.ok else 1


if __name__ == "__main__":
    sys.exit(main())
