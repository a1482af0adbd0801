"""In-process ROS test helpers shared by the ROS test files: a peer node with its own context,
bag reading with the independent rosbags library, diagnostics and message helpers."""
from __future__ import annotations

import time
from collections import defaultdict
from pathlib import Path

import numpy as np
import yaml


class Peer:
    """A node in the test process with its own rclpy context, spun by hand.

    ``domain_id=None`` takes ROS_DOMAIN_ID from the environment (the ``ros_env`` fixture sets it);
    pass one to isolate a test that does not use that fixture.
    """

    def __init__(self, name: str = "test_peer", domain_id: int | None = None) -> None:
        import rclpy
        from rclpy.context import Context
        from rclpy.executors import SingleThreadedExecutor

        self.rclpy = rclpy
        self.context = Context()
        if domain_id is None:
            rclpy.init(context=self.context)
        else:
            rclpy.init(context=self.context, domain_id=domain_id)
        self.executor = SingleThreadedExecutor(context=self.context)
        self.node = rclpy.create_node(name, context=self.context)
        self.executor.add_node(self.node)
        self.nodes = [self.node]
        self.received: dict[str, list] = defaultdict(list)

    # -- graph ----------------------------------------------------------------------------
    def add(self, node):
        """Spin another node (a node under test built with ``context=peer.context``)."""
        self.nodes.append(node)
        self.executor.add_node(node)
        return node

    def subscribe(self, msg_type, topic: str, qos=None):
        from fblin_ros.ros.qos import CONTROL_QOS_VOLATILE

        box = self.received[topic]
        return self.node.create_subscription(msg_type, topic, box.append,
                                             qos or CONTROL_QOS_VOLATILE)

    listen = subscribe

    def publisher(self, msg_type, topic: str, qos=None):
        from fblin_ros.ros.qos import CONTROL_QOS

        return self.node.create_publisher(msg_type, topic, qos or CONTROL_QOS)

    # -- spinning -------------------------------------------------------------------------
    def spin_until(self, predicate, timeout: float = 5.0, what: str = "condition") -> bool:
        """Spin until ``predicate()`` (returns True); a timeout raises AssertionError."""
        deadline = time.monotonic() + timeout
        while time.monotonic() < deadline:
            if predicate():
                return True
            self.executor.spin_once(timeout_sec=0.01)
        if predicate():
            return True
        raise AssertionError(f"timed out after {timeout} s waiting for {what}")

    def spin_for(self, seconds: float) -> None:
        deadline = time.monotonic() + seconds
        while time.monotonic() < deadline:
            self.executor.spin_once(timeout_sec=0.01)

    def wait_matched(self, *publishers, n: int = 1, timeout: float = 20.0) -> bool:
        """Until every subscription of this peer has a publisher and each of ``publishers``
        ``n`` subscribers: messages sent before a match are lost (volatile durability)."""
        subs = list(self.node.subscriptions)
        return self.spin_until(lambda: all(s.get_publisher_count() >= 1 for s in subs)
                               and all(p.get_subscription_count() >= n for p in publishers),
                               timeout, "the peer's topics to match")

    def close(self) -> None:
        for n in reversed(self.nodes):
            n.destroy_node()
        self.executor.shutdown()
        self.rclpy.try_shutdown(context=self.context)


def publish_until(peer: Peer, pub, msg, answered, what: str, tries: int = 5) -> None:
    """Publish ``msg`` until ``answered()``: a writer that has just matched a reader may send
    before the reader has matched it back, and that first sample is lost."""
    for _ in range(tries):
        pub.publish(msg)
        try:
            peer.spin_until(answered, 1.0, what)
            return
        except AssertionError:
            continue
    raise AssertionError(f"no answer after {tries} tries: {what}")


def overrides(**params):
    """``overrides(urdf="x", reference__type="setpoint")`` — ``__`` stands for ``.``."""
    from rclpy.parameter import Parameter

    return [Parameter(k.replace("__", "."), value=v) for k, v in params.items()]


# -- messages ---------------------------------------------------------------------------------
def level(status) -> int:
    """A DiagnosticStatus level as an int (rclpy keeps it as one byte)."""
    return status.level[0] if isinstance(status.level, bytes) else int(status.level)


def diagnostics_of(peer: Peer, node_name: str):
    return [s for arr in peer.received.get("/diagnostics", []) for s in arr.status
            if s.name.startswith(node_name)]


def stamp_sec(msg_or_stamp) -> float:
    s = getattr(msg_or_stamp, "header", None)
    s = s.stamp if s is not None else msg_or_stamp
    return s.sec + s.nanosec * 1e-9


def stamps(msgs) -> np.ndarray:
    return np.array([stamp_sec(m) for m in msgs])


def joint_state(names, q, v, t: float = 0.0):
    from sensor_msgs.msg import JointState

    from fblin_ros.ros.conversions import sec_to_stamp

    m = JointState()
    m.header.stamp = sec_to_stamp(t)
    m.name, m.position, m.velocity = list(names), list(q), list(v)
    return m


# -- bags, read by the independent rosbags library ----------------------------------------------
def read_bag(bag: Path):
    """``(messages by topic, rosbags' per-topic counts, metadata.yaml's per-topic counts)``."""
    from rosbags.rosbag2 import Reader
    from rosbags.typesys import Stores, get_typestore

    store = get_typestore(Stores.ROS2_JAZZY)
    out: dict[str, list] = {}
    with Reader(bag) as reader:
        counts = {c.topic: c.msgcount for c in reader.connections}
        for conn, _t, raw in reader.messages():
            out.setdefault(conn.topic, []).append(store.deserialize_cdr(raw, conn.msgtype))
    meta = yaml.safe_load((Path(bag) / "metadata.yaml").read_text())[
        "rosbag2_bagfile_information"]
    meta_counts = {t["topic_metadata"]["name"]: t["message_count"]
                   for t in meta["topics_with_message_count"]}
    return out, counts, meta_counts


# -- a joint-space controller under test ---------------------------------------------------------
def joint_loop(peer: Peer, node):
    """Spin ``node`` (a joint-space controller built on ``peer.context``) with the peer listening
    to its commands and /diagnostics and publishing ``joint_states``; returns the publisher."""
    from diagnostic_msgs.msg import DiagnosticArray
    from sensor_msgs.msg import JointState
    from std_msgs.msg import Float64MultiArray

    from fblin_ros import topics

    peer.add(node)
    peer.listen(Float64MultiArray, topics.EFFORT_COMMANDS)
    peer.listen(DiagnosticArray, topics.DIAGNOSTICS)
    pub = peer.publisher(JointState, topics.JOINT_STATES)
    assert peer.wait_matched(pub)
    # and the other way round: the node's reader has matched our writer (else the first state
    # can be dropped by a reader that matches late) — visible here, the node is in process
    peer.spin_until(lambda: node.state_sub.get_publisher_count() >= 1, 10.0,
                    "the node's state subscription to match the probe")
    return pub


def commands(peer: Peer) -> list[np.ndarray]:
    """The effort commands the peer has received, as arrays."""
    from fblin_ros import topics

    return [np.array(m.data) for m in peer.received[topics.EFFORT_COMMANDS]]


# -- parameters over the parameter service -------------------------------------------------------
def parameter_setter(peer: Peer, node_name: str):
    """``set_array(name, values) -> SetParametersResult`` through ``<node>/set_parameters``.

    A request sent just after the service appears can lose its response (the server's response
    writer has not matched our reader yet: a known DDS discovery race), so a call that is not
    answered within 5 s is sent again — setting a parameter twice is harmless.
    """
    from rcl_interfaces.msg import Parameter, ParameterType, ParameterValue
    from rcl_interfaces.srv import SetParameters

    client = peer.node.create_client(SetParameters, f"/{node_name}/set_parameters")
    peer.spin_until(client.service_is_ready, 15.0, "the parameter service")

    def set_array(name: str, values):
        req = SetParameters.Request(parameters=[Parameter(
            name=name, value=ParameterValue(type=ParameterType.PARAMETER_DOUBLE_ARRAY,
                                            double_array_value=list(values)))])
        for _ in range(3):
            fut = client.call_async(req)
            try:
                peer.spin_until(fut.done, 5.0, "the set_parameters answer")
            except AssertionError:
                continue
            return fut.result().results[0]
        raise AssertionError(f"{node_name}/set_parameters did not answer 3 requests")

    return set_array


# -- the in-process twin of a computed-torque params file ---------------------------------------
def two_link_sampled_run(doc: dict, t_final: float):
    """``(model, gains, run)``: sim.py's sampled loop for the sim and controller sections of a
    two-link computed-torque params file — what a lockstep run over DDS reproduces exactly. The
    controller, plant and x0 come from the builders the nodes call."""
    from fblin_ros.params.manipulator import (computed_torque_from_params,
                                              manipulator_initial_state,
                                              manipulator_plant_from_params)
    from fblin_ros.params.common import SIM_NODE_PARAMS
    from fblin_ros.params.spec import resolve
    from fblin_ros.sim import simulate

    ct = doc["computed_torque"]["ros__parameters"]
    sp = doc["manipulator_sim"]["ros__parameters"]
    ctl = computed_torque_from_params(ct)
    plant = manipulator_plant_from_params(sp)
    timing = resolve(SIM_NODE_PARAMS, sp)
    ratio = int(round(timing["publish_period"] / timing["dt"]))  # RK4 steps per control step
    # one sample per control step: the steps the bag records (with RK4 sub-steps in between)
    run = simulate(plant=plant, controller=ctl, x0=manipulator_initial_state(sp, plant),
                   t_final=t_final, dt=timing["dt"], mode="sampled",
                   control_period=timing["publish_period"], record_every=ratio)
    return ctl.model, ctl.gains, run


# -- the thrust-vectored loops (planar UAV, quadrotor): config, bag rows, a controller under test -
def config(name: str, **overrides) -> dict:
    """``config/<name>.yaml`` with ``overrides = {node: {parameter: value}}`` put into each
    node's ``ros__parameters``."""
    cfg = yaml.safe_load((Path(__file__).resolve().parents[1] / "config" / f"{name}.yaml")
                         .read_text())
    for node, values in overrides.items():
        cfg[node]["ros__parameters"].update(values)
    return cfg


def lockstep_bag(procs, ros_env, tmp_path: Path, name: str, duration: float):
    """``fblin run`` of ``config/<name>.yaml`` (recorder, controller, sim, each its own process
    over DDS) with the sim ``<name>_sim`` running ``duration`` [s] and the recorder writing
    ``tmp_path / "bag"``; returns ``(config, bag, read_bag(bag))``."""
    from conftest import script

    bag = tmp_path / "bag"
    params = tmp_path / f"{name}.yaml"
    cfg = config(name, **{f"{name}_sim": {"duration": duration}}, recorder={"bag_dir": str(bag)})
    params.write_text(yaml.safe_dump(cfg))
    run_all = procs([script("fblin"), "run", params, "--bag", bag, "--timeout", "90"], ros_env,
                    "fblin-run")
    assert run_all.wait(100) == 0, run_all.output()
    return cfg, bag, read_bag(bag)


def rows_by_stamp(msgs: dict, topic: str, period: float) -> tuple[list, np.ndarray]:
    """The recorded messages of ``topic`` and their rows in a run sampled every ``period`` [s],
    by stamp; each stamp a whole number of periods (asserted). A stamp recorded twice must be the
    same message twice: a lockstep sim publishes a state again when it is not answered within
    ``lockstep_timeout`` (a controller's reader matched late, on a loaded machine), and the
    controller answers both alike; the copy is left out (at most 3 of them)."""
    ms = msgs[topic]
    t = stamps(ms)
    idx = np.round(t / period).astype(int)
    np.testing.assert_allclose(idx * period, t, atol=1e-9)
    first: dict[int, int] = {}
    keep = []
    for j, i in enumerate(idx.tolist()):
        if i in first:
            assert repr(ms[j]) == repr(ms[first[i]]), \
                f"{topic}: stamp {t[j]:.9f} s recorded twice with different contents"
            continue
        first[i] = j
        keep.append(j)
    assert len(ms) - len(keep) <= 3, f"{topic}: {len(ms) - len(keep)} stamps recorded twice"
    return [ms[j] for j in keep], idx[keep]


def odometry_states(msgs, to_state) -> np.ndarray:
    """The states ``to_state(position, orientation, linear, angular)`` (a plant's
    ``odometry_to_state``) of Odometry messages, one row each."""
    from fblin_ros.ros.odometry_node import odometry_fields

    return np.array([to_state(*odometry_fields(m)) for m in msgs])


def wrench_controller(peer: Peer, node: str):
    """The peer listening to ``node``'s cmd_wrench, /diagnostics and ``~/reference`` and
    publishing ``odom`` and ``waypoints``, once the controller reads odom; returns ``(cmds,
    send, path)``: the commands received, ``send(odom, what)`` → the command answering it, and
    the ``waypoints`` publisher."""
    from diagnostic_msgs.msg import DiagnosticArray
    from geometry_msgs.msg import WrenchStamped
    from nav_msgs.msg import Odometry, Path as PathMsg
    from trajectory_msgs.msg import JointTrajectory

    peer.subscribe(WrenchStamped, "cmd_wrench")
    peer.subscribe(DiagnosticArray, "/diagnostics", qos=10)
    peer.subscribe(JointTrajectory, f"/{node}/reference", qos=100)
    odom = peer.publisher(Odometry, "odom")
    path = peer.publisher(PathMsg, "waypoints", qos=10)
    peer.spin_until(lambda: odom.get_subscription_count() >= 1, 15.0, "the controller")
    cmds = peer.received["cmd_wrench"]

    def send(msg, what):
        n = len(cmds)
        publish_until(peer, odom, msg, lambda: len(cmds) > n, what)
        return cmds[-1]

    return cmds, send, path
