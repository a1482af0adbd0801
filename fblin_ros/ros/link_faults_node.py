"""``link_faults``: a fault-injection relay on one topic — drops, burst outages, delay and jitter,
reordering, duplicates, value noise and frozen messages, seeded (:mod:`fblin_ros.faults`).

Subscribes ``link_in`` and publishes ``link_out`` (messages of ``type``); put it between a sim
(or a robot driver) and a controller by remapping, e.g. for the joint states::

    link_faults --ros-args -p drop:=0.1 -r link_in:=joint_states -r link_out:=joint_states_faulty
    computed_torque --ros-args --params-file ... -r joint_states:=joint_states_faulty

The faults, their order and their distributions are :mod:`fblin_ros.faults`'s. A delayed message
is released by a scheduler thread at its time (sleeping until the earliest due; ~0.1 ms late on
an idle machine), an undelayed one from the subscription callback itself. Counts (received,
forwarded, dropped, burst, frozen, delayed, reordered, duplicated, noised, published) go to
``/diagnostics`` every ``diagnostics_period`` s. The subscription keeps the newest ``depth``
messages (1, the default: a relay that falls behind on a loaded machine forwards the newest state
rather than adding its own queueing delay; raise it to relay every message of a bursty topic).
Stops on SIGINT and SIGTERM (``runner.run``).
"""
from __future__ import annotations

import heapq
import importlib
import itertools
import threading
import time
from array import array

from rclpy.clock import Clock, ClockType
from rclpy.node import Node
from rclpy.qos import QoSProfile

from fblin_ros.params.link_faults import LINK_FAULTS_PARAMS, link_faults_from_params
from fblin_ros import topics
from fblin_ros.ros.diagnostics import OK, DiagnosticsReporter
from fblin_ros.ros.params import Parameters
from fblin_ros.ros.qos import CONTROL_QOS, CONTROL_QOS_VOLATILE, LATEST_QOS
from fblin_ros.ros.runner import run


def message_class(name: str):
    """``pkg/msg/Type`` → the installed message class (``ValueError`` when unknown)."""
    parts = name.split("/")
    if len(parts) != 3 or parts[1] != "msg":
        raise ValueError(f"type must be pkg/msg/Type, got {name!r}")
    try:
        return getattr(importlib.import_module(f"{parts[0]}.msg"), parts[2])
    except (ImportError, AttributeError):
        raise ValueError(f"unknown message type {name!r} (is its package installed?)") from None


def field_accessor(cls, path: str):
    """``(get, set)`` of a dotted field path of messages of ``cls`` (``ValueError`` naming the
    path when a part does not exist or is not a number or an array of numbers)."""
    parts = path.split(".")
    probe = cls()
    obj = probe
    for p in parts:
        if not hasattr(obj, p):
            raise ValueError(f"noise field {path!r}: {type(obj).__name__} has no field {p!r}")
        obj = getattr(obj, p)
    if not isinstance(obj, (float, int, array, list)) or isinstance(obj, bool):
        raise ValueError(f"noise field {path!r} is a {type(obj).__name__}, not numbers")

    def owner(msg):
        for p in parts[:-1]:
            msg = getattr(msg, p)
        return msg

    last = parts[-1]
    return (lambda msg: getattr(owner(msg), last),
            lambda msg, value: setattr(owner(msg), last, value))


class LinkFaultsNode(Node):
    """The relay (module docstring)."""

    def __init__(self, **node_kwargs) -> None:
        super().__init__("link_faults", **node_kwargs)
        self.params = Parameters(self, LINK_FAULTS_PARAMS)
        self.faults = link_faults_from_params(self.params.values)
        cls = message_class(self.params["type"])
        self._fields = [field_accessor(cls, f) for f in self.faults.config.noise_fields]
        self.pub = self.create_publisher(cls, topics.LINK_OUT, CONTROL_QOS)
        # without noise the messages are relayed serialized (never decoded: cheaper)
        depth = self.params["depth"]
        # volatile: a relay that matches late must not replay the loop's history (CONTROL_QOS
        # writers keep it for the recorder)
        qos = LATEST_QOS if depth == 1 else QoSProfile(
            depth=depth, reliability=CONTROL_QOS.reliability, history=CONTROL_QOS.history,
            durability=CONTROL_QOS_VOLATILE.durability)
        self.sub = self.create_subscription(cls, topics.LINK_IN, self._on_message, qos,
                                            raw=not self._fields)
        self.diag = DiagnosticsReporter(self, "link faults", period=0.0)
        self.n_published = 0
        self.n_noised = 0
        self._t0: float | None = None
        self._frozen = None  # the last message forwarded outside a freeze
        self._held = None  # (message, copies, since) held back behind the next one
        self._heap: list = []
        self._seq = itertools.count()
        self._cv = threading.Condition()
        self._stop = False
        self._lock = threading.Lock()  # publishes from the callback and the scheduler
        self._thread = threading.Thread(target=self._scheduler, name="link_faults", daemon=True)
        self._thread.start()
        steady = Clock(clock_type=ClockType.STEADY_TIME)
        self.create_timer(self.params["diagnostics_period"], self._report, clock=steady)
        if self.faults.config.reorder > 0:
            self.create_timer(0.01, self._release_stale_held, clock=steady)
        c = self.faults.config
        self.get_logger().info(
            f"relaying {self.params['type']} {self.sub.topic_name} -> {self.pub.topic_name}: "
            f"drop {c.drop:g}, bursts {c.burst_rate:g}/s x {c.burst_length:g} s, outages "
            f"{list(c.outages)}, delay {c.delay * 1e3:g} ms, jitter {c.jitter * 1e3:g} ms "
            f"({c.jitter_distribution}), reorder {c.reorder:g}, duplicate {c.duplicate:g}, "
            f"noise {c.noise_std:g} on {list(c.noise_fields)}, freezes {c.freeze_rate:g}/s x "
            f"{c.freeze_length:g} s, seed {c.seed}")

    # -- the relay ----------------------------------------------------------------------------
    def _on_message(self, msg) -> None:
        now = time.monotonic()
        if self._t0 is None:
            self._t0 = now
        d = self.faults.decide(now - self._t0)
        if d.fate in ("burst", "dropped"):
            return
        if d.fate == "frozen":
            if self._frozen is None:
                self._frozen = msg  # nothing before the freeze: its first message is repeated
            msg = self._frozen
        else:
            if self._fields:
                self._noise(msg)
            self._frozen = msg
        release = self._t0 + d.release
        held, self._held = self._held, None
        if d.held:
            self._held = (msg, d.copies, now)
        else:
            self._send(msg, d.copies, release)
        if held is not None:  # swapped: after this one
            self._send(held[0], held[1], max(release, now))

    def _noise(self, msg) -> None:
        for get, put in self._fields:
            v = get(msg)
            if isinstance(v, (float, int)):
                put(msg, float(v + self.faults.noise(1)[0]))
            else:
                n = len(v)
                if n:
                    put(msg, array("d", (float(a) + e for a, e in zip(v, self.faults.noise(n)))))
        self.n_noised += 1

    def _send(self, msg, copies: int, release: float) -> None:
        if release <= time.monotonic() and not self._heap:
            self._publish(msg, copies)
            return
        with self._cv:
            heapq.heappush(self._heap, (release, next(self._seq), msg, copies))
            self._cv.notify()

    def _publish(self, msg, copies: int) -> None:
        with self._lock:
            for _ in range(copies):
                self.pub.publish(msg)
                self.n_published += 1

    def _scheduler(self) -> None:
        cv = self._cv
        while True:
            with cv:
                while not self._stop and (not self._heap
                                          or self._heap[0][0] > time.monotonic()):
                    wait = None if not self._heap else self._heap[0][0] - time.monotonic()
                    cv.wait(wait)
                if self._stop:
                    return
                _, _, msg, copies = heapq.heappop(self._heap)
            try:
                self._publish(msg, copies)
            except Exception:  # the context is shutting down
                return

    def _release_stale_held(self) -> None:
        held = self._held
        if held is not None and time.monotonic() - held[2] > self.faults.config.reorder_hold:
            self._held = None
            self._send(held[0], held[1], time.monotonic())

    # -- reporting and shutdown -----------------------------------------------------------------
    def counts(self) -> dict[str, int]:
        return {**self.faults.counts, "noised": self.n_noised, "published": self.n_published,
                "pending": len(self._heap)}

    def _report(self) -> None:
        self.diag.report(OK, "relaying", self.counts())

    def close(self) -> None:
        """Stop the scheduler (``runner.run`` calls this before the node goes)."""
        with self._cv:
            self._stop = True
            self._cv.notify()
        self._thread.join(1.0)
        self._report()
        self.get_logger().info(f"link_faults: {self.counts()}")


def main(args=None) -> int:
    return run(LinkFaultsNode, args)


if __name__ == "__main__":
    raise SystemExit(main())
