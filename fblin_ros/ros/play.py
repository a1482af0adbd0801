"""``fblin play BAG``: republish a bag's topics on their original timing, with ``/clock``.

A ``player`` node creates one publisher per recorded topic (the recorded type; reliability and
durability of the recorded offered QoS, as ``ros2 bag play`` adapts them) and publishes the raw
CDR bytes — no decoding — when ``(log_time − t_first) / rate`` of wall time has passed since the
start. A topic whose type is not installed here (no class to publish it with) or whose bytes
are not cdr is left out with a warning (asked for by ``--topics``: an error). ``/clock``
carries the bag time (``rosgraph_msgs/Clock``) at ``clock_rate`` Hz, so nodes run with
``use_sim_time:=true`` see the recorded time; a recorded ``/clock`` topic is then not replayed
(it would fight the player's). The bag is streamed: a long bag needs no memory.

The node is spun by :func:`fblin_ros.ros.runner.run`: it ends when the bag is played (or on
SIGINT/SIGTERM).
"""
from __future__ import annotations

import argparse
import sys
import time
from collections.abc import Collection
from pathlib import Path

from fblin_ros.bag.reader import BagReader
from fblin_ros.ros.bag_io import ROS_TYPES, installed_class
from fblin_ros.topics import CLOCK


def _qos(profiles: list[dict], depth: int):
    from rclpy.qos import DurabilityPolicy, HistoryPolicy, QoSProfile, ReliabilityPolicy

    reliable = all(p.get("reliability") == "reliable" for p in profiles) if profiles else True
    latched = bool(profiles) and all(p.get("durability") == "transient_local" for p in profiles)
    return QoSProfile(depth=depth, history=HistoryPolicy.KEEP_LAST,
                      reliability=ReliabilityPolicy.RELIABLE if reliable
                      else ReliabilityPolicy.BEST_EFFORT,
                      durability=DurabilityPolicy.TRANSIENT_LOCAL if latched
                      else DurabilityPolicy.VOLATILE)


def make_player(bag: str | Path, *, rate: float = 1.0, topics: Collection[str] | None = None,
                clock: bool = True, clock_rate: float = 100.0, delay: float = 1.0,
                depth: int = 100, wait_for_subscribers: int = 0, wait_timeout: float = 30.0):
    """The player node factory for :func:`fblin_ros.ros.runner.run` (bad input → ValueError)."""
    from rclpy.node import Node
    from rosgraph_msgs.msg import Clock

    if not rate > 0:
        raise ValueError(f"rate must be > 0, got {rate}")
    if not clock_rate > 0:
        raise ValueError(f"clock rate must be > 0 Hz, got {clock_rate}")
    if wait_for_subscribers < 0:
        raise ValueError(f"wait_for_subscribers must be >= 0, got {wait_for_subscribers}")
    reader = BagReader(bag, installed=ROS_TYPES)
    chosen = dict(reader.topics)
    if topics:
        unknown = [t for t in topics if t not in chosen]
        if unknown:
            raise ValueError(f"{bag} has no topic(s) {unknown}; it has {sorted(chosen)}")
        chosen = {t: chosen[t] for t in topics}
    if clock:
        chosen.pop(CLOCK, None)
    # a publisher needs the type's installed class, and the bytes must be cdr
    unplayable = {t: ("serialization format " + i.serialization_format
                      if i.serialization_format != "cdr" else f"type {i.type} not installed")
                  for t, i in chosen.items()
                  if i.serialization_format != "cdr" or installed_class(i.type) is None}
    if unplayable and topics:
        raise ValueError(f"{bag}: cannot play " + "; ".join(
            f"{t} ({why})" for t, why in unplayable.items()))
    for t in unplayable:
        del chosen[t]
    if not chosen:
        raise ValueError(f"{bag}: nothing to play" + (" (" + "; ".join(
            f"{t}: {why}" for t, why in unplayable.items()) + ")" if unplayable else ""))

    class Player(Node):
        """Publishes the bag's messages on their recorded timing."""

        def __init__(self) -> None:
            super().__init__("player")
            self.finished = False
            self.pubs = {}
            for t, why in unplayable.items():
                self.get_logger().warning(f"not playing {t}: {why}")
            for name, info in chosen.items():
                cls = installed_class(info.type)
                self.pubs[name] = self.create_publisher(cls, name,
                                                        _qos(info.offered_qos_profiles, depth))
            self.clock_pub = self.create_publisher(Clock, CLOCK, 10) if clock else None
            self._messages = reader.iter_raw(set(chosen))
            self._next = None
            self._t0_bag: int | None = None
            self._wall0 = time.monotonic() + delay
            self._last_clock = -1.0
            self.published = dict.fromkeys(chosen, 0)
            self._advance()
            if self._next is None:
                raise ValueError(f"{bag}: no message on {sorted(chosen)}")
            self._t0_bag = self._next[1]
            self._waiting = wait_for_subscribers > 0
            self._wait_until = time.monotonic() + wait_timeout
            what = (f"once every topic has {wait_for_subscribers} subscriber(s), then "
                    if self._waiting else "")
            self.get_logger().info(f"playing {len(chosen)} topics of {bag} at {rate:g}x, "
                                   f"{what}in {delay:g} s"
                                   + (", publishing /clock" if clock else ""))
            self.timer = self.create_timer(0.001, self._tick)

        def _advance(self) -> None:
            for item in self._messages:
                if item[0] in self.pubs:
                    self._next = item
                    return
            self._next = None

        def bag_time(self, wall: float) -> int:
            return self._t0_bag + int(max(0.0, wall - self._wall0) * rate * 1e9)

        def _tick(self) -> None:
            now = time.monotonic()
            if self._waiting:
                if all(p.get_subscription_count() >= wait_for_subscribers
                       for p in self.pubs.values()):
                    self._waiting = False
                elif now > self._wait_until:
                    self.get_logger().warning("not every topic has its subscribers; playing")
                    self._waiting = False
                else:
                    return
                self._wall0 = now + delay
                return
            if now < self._wall0:
                return
            if self.clock_pub is not None and now - self._last_clock >= 1.0 / clock_rate:
                t = self.bag_time(now)
                msg = Clock()
                msg.clock.sec, msg.clock.nanosec = divmod(t, 1_000_000_000)
                self.clock_pub.publish(msg)
                self._last_clock = now
            horizon = self._t0_bag + (now - self._wall0) * rate * 1e9
            while self._next is not None and self._next[1] <= horizon:
                topic, _t, data = self._next
                self.pubs[topic].publish(data)
                self.published[topic] += 1
                self._advance()
            if self._next is None:
                report = reader.report
                if report is not None and not report.complete:
                    self.get_logger().warning(f"bag truncated: {report.summary()}")
                self.get_logger().info("played " + ", ".join(
                    f"{k} {v}" for k, v in self.published.items()))
                self.finished = True

    return Player


def add_arguments(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("bag", help="bag directory or .mcap file")
    parser.add_argument("--rate", type=float, default=1.0, help="playback speed (default 1)")
    parser.add_argument("--topics", nargs="+", help="play only these topics")
    parser.add_argument("--no-clock", action="store_true",
                        help="do not publish /clock (replay a recorded /clock instead)")
    parser.add_argument("--clock-rate", type=float, default=100.0,
                        help="/clock publication rate [Hz] (default 100)")
    parser.add_argument("--delay", type=float, default=1.0,
                        help="seconds to wait before the first message, for subscribers to "
                        "match (default 1)")
    parser.add_argument("--wait-for-subscribers", type=int, default=0, metavar="N",
                        help="start (then wait --delay) once every played topic has N "
                        "subscribers (default 0: do not wait)")


def main(args: argparse.Namespace | None = None) -> int:
    from fblin_ros.ros.runner import run

    if args is None:
        p = argparse.ArgumentParser(prog="fblin play")
        add_arguments(p)
        args = p.parse_args()
    factory = make_player(args.bag, rate=args.rate, topics=args.topics,
                          clock=not args.no_clock, clock_rate=args.clock_rate, delay=args.delay,
                          wait_for_subscribers=args.wait_for_subscribers)
    return run(factory, ["fblin-play"])


if __name__ == "__main__":
    sys.exit(main())
