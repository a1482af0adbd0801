"""``recorder``: record topics to a rosbag2 (Jazzy, MCAP) bag — ``ros2 bag record`` in Python.

Each topic's type and its publishers' offered QoS are read from the graph
(``get_publishers_info_by_topic``); a topic not yet on the graph waits until a publisher appears,
or is subscribed at once when ``types`` names its type. Subscriptions are raw (``raw=True``): the
serialized CDR bytes go to :class:`fblin_ros.bag.writer.BagWriter` unparsed, with the receive time
(node clock: wall time, or /clock under ``use_sim_time``) as log time. A topic's channel records
its publishers' offered QoS: it is created at subscription when publishers are on the graph, else
(a ``types`` topic subscribed ahead of its publishers) when its first message arrives. SIGINT and SIGTERM close the bag (``runner.run`` calls :meth:`close`); SIGKILL
leaves a bag readable up to its last flushed chunk (``flush_period``).

Parameters (``--ros-args -p name:=value``):

* ``topics`` (string[]): topics to record; relative names resolve in the node's namespace.
* ``bag_dir`` (string): run directory to create; default ``bags/<YYYY-mm-dd_HH-MM-SS>``.
* ``types`` (string[]): ``"topic:pkg/msg/Type"`` for topics that may not be on the graph yet.
* ``record_clock`` / ``record_diagnostics`` (bool): also record ``/clock`` / ``/diagnostics``.
* ``qos_reliability`` (``auto`` | ``reliable`` | ``best_effort``): ``auto`` requests reliable when
  every publisher offers it, else best effort (rosbag2's adaptation), re-subscribing if a
  best-effort publisher appears later.
* durability: transient local when every publisher offers it (fblin_ros's loop topics do), so
  a writer that matches the recorder late — DDS matches each side of a reader/writer pair on its
  own — still delivers what it has published since (up to its history depth); volatile else.
* ``types_durability`` (``transient_local`` | ``volatile``): the durability of a ``types`` topic
  subscribed ahead of its publishers (``/diagnostics``, which ROS publishes volatile, is always
  volatile). ``transient_local`` (default) matches fblin_ros's publishers as they are, so the
  reader is never replaced: a reader replaced at the start of a lockstep run (volatile first,
  then transient local once the publisher's QoS was known) was seen to receive no state for
  0.6 s, the sim paused for it, and the controller's stale-state command took a step's place. A
  volatile publisher cannot match a transient-local reader: the reader is re-subscribed volatile
  when one appears, and what that publisher sent before is not recorded — choose ``volatile``
  for such topics. A volatile reader is upgraded to transient local (while nothing has been
  received, before "every publisher matched") once all its publishers offer it.
* ``qos_depth`` (int): keep-last depth of each subscription (absorbs bursts at high rates).
* ``chunk_size`` (int, bytes), ``flush_period`` (double, s): MCAP chunking; a chunk is written at
  least every ``flush_period``, which bounds what a crash loses.
* ``custom_data`` (string[]): ``key=value`` pairs stored in metadata.yaml's ``custom_data``;
  ``params_file=PATH`` lets ``fblin analyze`` find the controller's gains by itself.
* ``subscribe_last`` (string[]): topics subscribed only once every other topic's subscription has
  matched a publisher (or after ``match_timeout`` s). A lockstep sim starts when its state topic
  has its subscribers, so ``subscribe_last: [/joint_states]`` makes it wait until the recorder
  hears the controller too — no lost first commands.

At a stop, messages DDS has received but the executor has not dispatched yet are drained from the
subscriptions and written (with their DDS receive times) before the bag is closed.
"""
from __future__ import annotations

import time
from datetime import datetime
from pathlib import Path
from typing import Any

from rclpy.node import Node
from rclpy.qos import DurabilityPolicy, HistoryPolicy, QoSProfile, ReliabilityPolicy
from diagnostic_msgs.msg import DiagnosticStatus, KeyValue

from fblin_ros.bag import msgdefs
from fblin_ros.bag.writer import BagWriter, qos_profile
from fblin_ros.params.spec import Param
from fblin_ros.ros.bag_io import message_class
from fblin_ros.ros.params import Parameters
from fblin_ros import topics
from fblin_ros.ros.runner import run

CLOCK_TOPIC = (topics.CLOCK, topics.CLOCK_TYPE)
DIAGNOSTICS_TOPIC = (topics.DIAGNOSTICS, topics.DIAGNOSTIC_ARRAY_TYPE)
#: every node publishes its parameter changes here: the bag's record of live gain changes. Not a
#: loop topic: the recorder's status does not wait for its publishers, and an empty one is no
#: warning
PARAMETER_EVENTS_TOPIC = (topics.PARAMETER_EVENTS, "rcl_interfaces/msg/ParameterEvent")


def default_bag_dir() -> str:
    """``bags/<local time>`` relative to the working directory."""
    return str(Path("bags") / datetime.now().strftime("%Y-%m-%d_%H-%M-%S"))


def parse_types(entries: list[str]) -> dict[str, str]:
    """``["/js:sensor_msgs/msg/JointState"]`` → ``{"/js": "sensor_msgs/msg/JointState"}``."""
    out = {}
    for entry in entries:
        topic, sep, msg_type = entry.rpartition(":")
        if not sep or not topic:
            raise ValueError(f"types entry {entry!r} must be 'topic:pkg/msg/Type'")
        out[topic] = msgdefs.normalize_type(msg_type)
    return out


def _duration(d) -> dict[str, int]:
    ns = int(d.nanoseconds)
    return {"sec": ns // 1_000_000_000, "nsec": ns % 1_000_000_000}


def offered_qos(endpoint_infos) -> list[dict[str, Any]]:
    """rosbag2's version-9 QoS dicts of the publishers in ``get_publishers_info_by_topic``."""
    out = []
    for info in endpoint_infos:
        q = info.qos_profile
        out.append(qos_profile(
            history=q.history.name.lower(), depth=int(q.depth),
            reliability=q.reliability.name.lower(), durability=q.durability.name.lower(),
            deadline=_duration(q.deadline), lifespan=_duration(q.lifespan),
            liveliness=q.liveliness.name.lower(),
            liveliness_lease_duration=_duration(q.liveliness_lease_duration),
            avoid_ros_namespace_conventions=bool(q.avoid_ros_namespace_conventions)))
    return out


class _Recorded:
    """One recorded topic: its subscription and the callback that writes its bytes."""

    def __init__(self, node: RecorderNode, topic: str, msg_type: str, reliable: bool,
                 durable: bool = False) -> None:
        self.node = node
        self.topic = topic
        self.msg_type = msg_type
        self.reliable = reliable
        self.durable = durable  # transient local: a writer that matches late sends its history
        self.added = False
        self.subscription = None

    def subscribe(self) -> None:
        node = self.node
        qos = QoSProfile(depth=node.params["qos_depth"], history=HistoryPolicy.KEEP_LAST,
                         reliability=(ReliabilityPolicy.RELIABLE if self.reliable
                                      else ReliabilityPolicy.BEST_EFFORT),
                         durability=(DurabilityPolicy.TRANSIENT_LOCAL if self.durable
                                     else DurabilityPolicy.VOLATILE))
        cls = message_class(self.msg_type)
        self.subscription = node.create_subscription(cls, self.topic, self.on_message, qos,
                                                     raw=True)

    def resubscribe(self, reliable: bool, durable: bool) -> None:
        self.node.destroy_subscription(self.subscription)
        self.reliable = reliable
        self.durable = durable
        self.subscribe()

    def on_message(self, data: bytes) -> None:
        """Write the bytes; the first message creates the channel with the publishers' QoS."""
        t = self.node.now_ns()
        if not self.added:
            self._add_channel()
        self.node.writer.write(self.topic, data, t)

    def take_pending(self) -> list[tuple[int, _Recorded, bytes]]:
        """Messages received by DDS but not yet handed to the callback: ``(t, self, data)``
        with the DDS receive time (or the node clock under use_sim_time)."""
        out = []
        sub = self.subscription
        try:
            with sub.handle:
                while True:
                    taken = sub.handle.take_message(sub.msg_type, True)
                    if taken is None:
                        break
                    data, info = taken
                    t = info.get("received_timestamp") if not self.node._sim_time else None
                    out.append((int(t) if t else self.node.now_ns(), self, data))
        except Exception as exc:  # rclpy's InvalidHandle: the subscription is already gone
            self.node.get_logger().warning(f"{self.topic}: could not drain ({exc})")
        return out

    def _add_channel(self) -> None:
        infos = self.node.get_publishers_info_by_topic(self.topic)
        type_hash = next((str(i.topic_type_hash) for i in infos
                          if i.topic_type == self.msg_type), None)
        self.node.writer.add_topic(self.topic, self.msg_type, offered_qos(infos), type_hash)
        self.added = True
        self.node.get_logger().info(f"recording {self.topic} [{self.msg_type}]")


class RecorderNode(Node):
    """Record ``topics`` (and optionally /clock, /diagnostics) into a rosbag2 MCAP bag."""

    def __init__(self, **node_kwargs) -> None:
        super().__init__("recorder", **node_kwargs)
        self.params = Parameters(self, [
            Param("topics", None, "topics to record (relative names resolve in the namespace)",
                  kind="string_array"),
            Param("bag_dir", "", "run directory to create (default bags/<timestamp>)",
                  kind="string"),
            Param("types", None, "'topic:pkg/msg/Type' for topics not yet on the graph",
                  kind="string_array"),
            Param("record_clock", False, "also record /clock", kind="bool"),
            Param("record_diagnostics", False, "also record /diagnostics", kind="bool"),
            Param("record_parameter_events", False, "also record /parameter_events (live "
                  "parameter changes: fblin analyze lists them and marks them on its plots)",
                  kind="bool"),
            Param("qos_reliability", "auto", "auto | reliable | best_effort", kind="string",
                  check=_reliability),
            Param("types_durability", "transient_local", "durability of a 'types' topic "
                  "subscribed ahead of its publishers: transient_local (fblin_ros's publishers) "
                  "| volatile", kind="string", check=_durability),
            Param("qos_depth", 1000, "keep-last depth of each subscription", kind="int",
                  minimum=1),
            Param("chunk_size", 1 << 20, "MCAP chunk size [bytes] (uncompressed)", kind="int",
                  minimum=1024),
            Param("flush_period", 1.0, "write a chunk at least this often [s]", minimum=0.01),
            Param("subscribe_last", None, "topics subscribed once the others have matched a "
                  "publisher (a lockstep sim's state topic)", kind="string_array"),
            Param("match_timeout", 10.0, "subscribe the subscribe_last topics after this long "
                  "even if some topic has no publisher [s]", minimum=0.0),
            Param("custom_data", None, "'key=value' pairs for metadata.yaml's custom_data, e.g. "
                  "params_file=PATH (fblin analyze then finds the controller's gains)",
                  kind="string_array"),
        ])
        p = self.params
        wanted = [t for t in p.get("topics", []) if t]
        if p["record_clock"]:
            wanted.append(CLOCK_TOPIC[0])
        if p["record_diagnostics"]:
            wanted.append(DIAGNOSTICS_TOPIC[0])
        if p["record_parameter_events"]:
            wanted.append(PARAMETER_EVENTS_TOPIC[0])
        types = parse_types([t for t in p.get("types", []) if t])
        types = {self._resolve(k): v for k, v in types.items()}
        types.setdefault(CLOCK_TOPIC[0], CLOCK_TOPIC[1])
        types.setdefault(DIAGNOSTICS_TOPIC[0], DIAGNOSTICS_TOPIC[1])
        types.setdefault(PARAMETER_EVENTS_TOPIC[0], PARAMETER_EVENTS_TOPIC[1])
        self.wanted = list(dict.fromkeys(self._resolve(t) for t in wanted))
        if not self.wanted:
            raise ValueError("nothing to record: set 'topics' (and/or record_clock, "
                             "record_diagnostics)")
        self.types = types
        self.last = [self._resolve(t) for t in p.get("subscribe_last", []) if t]
        unknown = [t for t in self.last if t not in self.wanted]
        if unknown:
            raise ValueError(f"subscribe_last names topics that are not recorded: {unknown}")
        self._t_start = time.monotonic()
        self._matched_at: float | None = None
        for topic in self.wanted:
            if topic in types:
                message_class(types[topic])  # fail now for an uninstalled type
        bag_dir = p["bag_dir"] or default_bag_dir()
        custom = {}
        for entry in p.get("custom_data", []):
            key, sep, value = entry.partition("=")
            if not sep or not key.strip():
                raise ValueError(f"custom_data entry {entry!r} must be 'key=value'")
            custom[key.strip()] = value.strip()
        try:
            self.writer = BagWriter(bag_dir, chunk_size=p["chunk_size"],
                                    flush_period=p["flush_period"], custom_data=custom)
        except FileExistsError as exc:
            raise ValueError(str(exc)) from None
        self.bag_dir = self.writer.run_dir
        self._sim_time = bool(self.get_parameter("use_sim_time").value)
        self.recorded: dict[str, _Recorded] = {}
        self._closed = False
        self._slow_discovery = False
        self.get_logger().info(f"recording to {self.bag_dir}: {', '.join(self.wanted)}")
        self._discovery_timer = self.create_timer(0.1, self._discover)
        # ~/status (diagnostic_msgs/DiagnosticStatus, 20 Hz): level OK once every recorded topic
        # has a matched publisher and every publisher the graph shows is matched; values: the
        # messages written per topic. A lockstep sim (`wait_for_recorder`) starts on OK — so the
        # bag holds the run from its first state — and pauses while the recorder lags behind.
        self._status_pub = self.create_publisher(DiagnosticStatus, topics.RECORDER_STATUS, 10)
        self._status_timer = self.create_timer(0.05, self._publish_status)
        self._discover()
        self._flush_timer = self.create_timer(min(0.25, p["flush_period"] / 2),
                                              self.writer.maybe_flush)

    def now_ns(self) -> int:
        """Receive time [ns]: wall clock, or the node clock (/clock) under use_sim_time."""
        if self._sim_time:
            return self.get_clock().now().nanoseconds
        return time.time_ns()

    def _resolve(self, topic: str) -> str:
        try:
            return self.resolve_topic_name(topic)
        except Exception as exc:  # rclpy raises its own InvalidTopicNameException
            raise ValueError(f"invalid topic name {topic!r}: {exc}") from None

    @staticmethod
    def _durable(infos) -> bool:
        """Transient local when every publisher offers it (rosbag2's adaptation)."""
        return all(i.qos_profile.durability == DurabilityPolicy.TRANSIENT_LOCAL for i in infos)

    def _upgrade_pending(self, topic: str, infos) -> bool:
        """A topic subscribed volatile ahead of its publishers, whose publishers all offer
        transient local, and nothing received yet: re-subscribe transient local first."""
        rec = self.recorded[topic]
        return (not rec.durable and bool(infos) and self._durable(infos)
                and not self.writer.counts.get(topic))

    def _reliable(self, infos) -> bool:
        mode = self.params["qos_reliability"]
        if mode != "auto":
            return mode == "reliable"
        return all(i.qos_profile.reliability == ReliabilityPolicy.RELIABLE for i in infos)

    def _discover(self) -> None:
        """Subscribe to topics that appeared; adapt reliability to late best-effort publishers."""
        for topic in self.wanted:
            infos = self.get_publishers_info_by_topic(topic)
            rec = self.recorded.get(topic)
            if rec is None and topic in self.last and not self._others_matched():
                continue
            if rec is None:
                if infos:
                    msg_type = infos[0].topic_type
                    if len({i.topic_type for i in infos}) > 1:
                        self.get_logger().warning(f"{topic} has publishers of several types; "
                                                  f"recording {msg_type}")
                elif topic in self.types:
                    msg_type = self.types[topic]
                else:
                    continue
                try:
                    message_class(msg_type)
                except msgdefs.MessageDefinitionError as exc:
                    self.get_logger().error(f"cannot record {topic}: {exc}")
                    self.wanted.remove(topic)
                    return
                durable = (self._durable(infos) if infos else
                           self.params["types_durability"] == "transient_local"
                           and topic != DIAGNOSTICS_TOPIC[0])
                rec = _Recorded(self, topic, msg_type, self._reliable(infos), durable)
                rec.subscribe()
                self.recorded[topic] = rec
                if infos and topic != PARAMETER_EVENTS_TOPIC[0]:
                    # the offered QoS is known: keep the first message fast (the parameter
                    # events' channel waits for one: a run without a change has no such topic)
                    rec._add_channel()
            elif rec.reliable and infos and not self._reliable(infos):
                self.get_logger().warning(f"{topic}: a best-effort publisher appeared; "
                                          "re-subscribing best effort")
                rec.resubscribe(False, rec.durable and self._durable(infos))
            elif rec.durable and infos and not self._durable(infos):
                self.get_logger().warning(
                    f"{topic}: a volatile publisher; re-subscribing volatile (it cannot match "
                    "the transient-local reader subscribed ahead of it: what it published "
                    "before now is not in the bag; types_durability: volatile avoids that)")
                rec.resubscribe(rec.reliable, False)
            elif self._upgrade_pending(topic, infos):
                rec.resubscribe(rec.reliable, True)  # nothing received yet: nothing duplicated
        if (len(self.recorded) == len(self.wanted) and not self._slow_discovery
                and self.all_matched()):
            # everything subscribed: only late best-effort publishers are left to watch for
            self._discovery_timer.cancel()
            self._slow_discovery = True
            self._discovery_timer = self.create_timer(1.0, self._discover)

    def drain(self, passes: int = 5, pause: float = 0.02) -> int:
        """Write what DDS has received but the executor has not dispatched yet (a stop request
        ends spinning at once; a lockstep run ends faster than a recorder empties its queues).
        Repeats until a pass finds nothing; messages are written in receive-time order."""
        total = 0
        for _ in range(passes):
            pending = [m for rec in self.recorded.values() for m in rec.take_pending()]
            if not pending:
                break
            pending.sort(key=lambda m: m[0])
            for t, rec, data in pending:
                if not rec.added:
                    rec._add_channel()
                self.writer.write(rec.topic, data, t)
            total += len(pending)
            time.sleep(pause)
        return total

    def _others_matched(self) -> bool:
        """Every topic not in subscribe_last is subscribed and matched (then 0.2 s more)."""
        now = time.monotonic()
        if now - self._t_start > self.params["match_timeout"]:
            return True
        others = [t for t in self.wanted if t not in self.last
                  and t != PARAMETER_EVENTS_TOPIC[0]]
        if not all(t in self.recorded and self.recorded[t].subscription.get_publisher_count() > 0
                   for t in others):
            return False
        if self._matched_at is None:
            self._matched_at = now
        return now - self._matched_at >= 0.2

    def all_matched(self) -> bool:
        """Every recorded topic subscribed, with at least one publisher matched and every
        publisher the graph shows for it matched."""
        if len(self.recorded) < len(self.wanted):
            return False
        for topic, rec in self.recorded.items():
            if topic == PARAMETER_EVENTS_TOPIC[0]:
                continue  # any node's, as it comes and goes (a `ros2 param set` is one)
            matched = rec.subscription.get_publisher_count()
            if matched < 1 or matched < self.count_publishers(topic):
                return False
            if self._upgrade_pending(topic, self.get_publishers_info_by_topic(topic)):
                return False
        return True

    def _publish_status(self) -> None:
        ok = self.all_matched()
        counts = self.writer.counts
        self._status_pub.publish(DiagnosticStatus(
            level=bytes([0 if ok else 1]), name=self.get_fully_qualified_name(),
            message="recording: every publisher matched" if ok else "waiting for publishers",
            values=[KeyValue(key=t, value=str(counts.get(t, 0))) for t in self.wanted]))

    def close(self) -> None:
        """Close the bag (called once by ``runner.run`` on SIGINT/SIGTERM or shutdown)."""
        if self._closed:
            return
        self._closed = True
        drained = self.drain()
        self.writer.close()
        counts = self.writer.counts
        missing = [t for t in self.wanted if not counts.get(t) and t != PARAMETER_EVENTS_TOPIC[0]]
        self.get_logger().info(
            f"bag closed: {self.bag_dir} ({self.writer.message_count} messages: "
            + ", ".join(f"{k} {v}" for k, v in counts.items())
            + (f"; nothing received on {', '.join(missing)}" if missing else "")
            + (f"; {drained} drained from the queues at stop" if drained else "") + ")")


def _durability(value: str) -> None:
    if value not in ("transient_local", "volatile"):
        raise ValueError(f"must be transient_local or volatile, got {value!r}")


def _reliability(value: str) -> None:
    if value not in ("auto", "reliable", "best_effort"):
        raise ValueError(f"must be auto, reliable or best_effort, got {value!r}")


def main(args=None) -> int:
    return run(RecorderNode, args)


if __name__ == "__main__":
    raise SystemExit(main())
