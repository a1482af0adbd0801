"""``message_io: cdr``: the loop's messages as CDR bytes. The templates' bytes equal rclpy's own
serialization (cut to the wire's exact length), the raw JointState reader gives the numbers the
message reader gives or a StateError, and the computed-torque node publishes, byte for byte, what
it publishes with rclpy messages — over real DDS, read back by a plain rclpy subscriber."""
from __future__ import annotations

import struct

import numpy as np
import pytest

from conftest import CONFIG
from rosutil import overrides

PANDA = [f"panda_joint{i}" for i in range(1, 8)]


def _exact(msg):
    from rclpy.serialization import serialize_message

    from fblin_ros.ros.bag_io import exact_cdr

    return exact_cdr(serialize_message(msg), type(msg))


@pytest.mark.parametrize("names,sizes,frame", [
    (PANDA, (7, 7, 7), ""), (["a"], (1, 0, 0), "base"), (["joint1", "jöint2"], (2, 2, 0), "w"),
    ([], (0, 0, 0), ""), (["x", "yy", "zzz"], (3, 3, 3), "odd_frame")])
def test_joint_state_template_is_rclpys_bytes(names, sizes, frame):
    from sensor_msgs.msg import JointState

    from fblin_ros.bag.encoders import joint_state_template

    rng = np.random.default_rng(len(names))
    vals = [rng.normal(size=n).tolist() for n in sizes]
    msg = JointState(name=names, position=vals[0], velocity=vals[1], effort=vals[2])
    msg.header.stamp.sec, msg.header.stamp.nanosec = 1234, 567_890_123
    msg.header.frame_id = frame
    tpl = joint_state_template(names, *sizes, frame_id=frame)
    assert tpl.fill((1234, 567_890_123), *(v for v in vals if v)) == _exact(msg)
    assert tpl.size == len(_exact(msg))


def test_command_reference_and_age_templates_are_rclpys_bytes():
    from sensor_msgs.msg import TimeReference
    from std_msgs.msg import Float64MultiArray
    from trajectory_msgs.msg import JointTrajectory, JointTrajectoryPoint

    from fblin_ros.bag import encoders

    u = [1.5, -2.25, 3e-9, 1e300, -0.0, 7.0, 8.0]
    assert encoders.float64_multi_array_template(7).fill(u) == _exact(Float64MultiArray(data=u))
    p, v, a = [0.1] * 7, [-0.2] * 7, [9.0] * 7
    traj = JointTrajectory(joint_names=PANDA, points=[
        JointTrajectoryPoint(positions=p, velocities=v, accelerations=a)])
    traj.header.stamp.sec = 42
    assert encoders.joint_trajectory_point_template(PANDA, 7, 7, 7).fill(
        (42, 0), p, v, a) == _exact(traj)
    age = TimeReference(source="received")
    age.header.stamp.sec, age.time_ref.sec, age.time_ref.nanosec = 3, 4, 999_999_999
    assert encoders.time_reference_template("received").fill((3, 0), (4, 999_999_999)) == \
        _exact(age)


def test_the_cdr_reader_gives_the_message_readers_numbers_or_a_state_error():
    from sensor_msgs.msg import JointState

    from fblin_ros.ros.conversions import JointStateReader, StateError

    reader, twin = JointStateReader(PANDA), JointStateReader(PANDA)
    rng = np.random.default_rng(3)
    cases = [PANDA, PANDA[::-1], ["gripper", *PANDA], PANDA]  # in order, reversed, extra joint
    for k, names in enumerate(cases * 3):
        msg = JointState(name=names, position=rng.normal(size=len(names)).tolist(),
                         velocity=rng.normal(size=len(names)).tolist())
        msg.header.stamp.sec, msg.header.stamp.nanosec = 10 + k, 1_000_000 * k + 7
        t, x, stamp = reader.read_cdr(_exact(msg))
        t_ref, x_ref = twin.read(msg)
        assert t == t_ref and stamp == (10 + k, 1_000_000 * k + 7)
        np.testing.assert_array_equal(x, x_ref)
    good = _exact(JointState(name=PANDA, position=[0.0] * 7, velocity=[0.0] * 7))
    bad = {
        "lacks joint": _exact(JointState(name=PANDA[:6], position=[0.0] * 6, velocity=[0.0] * 6)),
        "velocities": _exact(JointState(name=PANDA, position=[0.0] * 7, velocity=[])),
        "malformed": good[:40],
        "malformed joint_states": b"\x00\x01\x00\x00" + struct.pack("<iII", 1, 2, 10**9),
    }
    for what, buf in bad.items():
        with pytest.raises(StateError, match=what.split()[0]):
            reader.read_cdr(buf)
    with pytest.raises(StateError, match="malformed"):  # not little-endian CDR: rclpy reads it
        reader.read_cdr(b"\x00\x00\x00\x00\x01\x02")
    t, x, _ = reader.read_cdr(good)  # a bad message costs nothing: the next one is read
    np.testing.assert_array_equal(x, np.zeros(14))


def test_telemetry_cdr_is_the_messages_bytes():
    from fblin_ros.laws.controller import Evaluation
    from fblin_ros.ros.telemetry import Telemetry

    tel = Telemetry.joint_space(PANDA, xi_names=["a", "b"])
    rng = np.random.default_rng(5)
    ev = Evaluation(u=rng.normal(size=7), xi_dot=rng.normal(size=2), error=rng.normal(size=14),
                    reference=rng.normal(size=(5, 7)), status={})
    xi = rng.normal(size=2)
    from builtin_interfaces.msg import Time

    stamp = Time(sec=8, nanosec=9)
    ref_b, err_b, xi_b = tel.fill_cdr((8, 9), ev, xi)
    ref, err, xi_msg = tel.fill(stamp, ev, xi)
    assert (ref_b, err_b, xi_b) == (_exact(ref), _exact(err), _exact(xi_msg))
    assert tel.fill_cdr(stamp, ev, xi) == (ref_b, err_b, xi_b)  # a Time message as the stamp


@pytest.mark.ros
def test_the_node_sends_the_same_bytes_with_cdr_and_with_rclpy_messages(peer):
    """Two computed-torque nodes, ``message_io`` cdr and rclpy, answer the same states over DDS:
    every command, reference, error and state-age message they send is the same, the raw state
    read by the cdr node included (a plain rclpy publisher sends it)."""
    from sensor_msgs.msg import JointState, TimeReference
    from std_msgs.msg import Float64MultiArray
    from trajectory_msgs.msg import JointTrajectory

    from fblin_ros import topics
    from fblin_ros.ros.computed_torque_node import ComputedTorqueNode
    from fblin_ros.ros.qos import CONTROL_QOS_VOLATILE

    base = dict(urdf=str(CONFIG / "robots/two_link.urdf"), kp=[25.0], kd=[10.0],
                reference__type="sinusoid", reference__amplitude=[0.3],
                reference__frequency=[0.5], reference__offset=[0.2, 0.1],
                state_timeout=5.0, diagnostics_period=0.0)
    got: dict[str, dict[str, list]] = {}
    for io in ("cdr", "rclpy"):
        ns = f"/{io}_ct"
        node = peer.add(ComputedTorqueNode(context=peer.context, namespace=ns,
                                           parameter_overrides=overrides(message_io=io, **base)))
        assert node.raw_state == (io == "cdr")
        box = got[io] = {}
        for name, typ, topic in (("cmd", Float64MultiArray, topics.EFFORT_COMMANDS),
                                 ("ref", JointTrajectory, "computed_torque/reference"),
                                 ("err", JointState, "computed_torque/error"),
                                 ("age", TimeReference, "computed_torque/state_age")):
            lst = box[name] = []
            peer.node.create_subscription(typ, f"{ns}/{topic}", lst.append,
                                          CONTROL_QOS_VOLATILE, raw=True)
    pubs = [peer.node.create_publisher(JointState, f"/{io}_ct/{topics.JOINT_STATES}",
                                       CONTROL_QOS_VOLATILE) for io in ("cdr", "rclpy")]
    peer.spin_until(lambda: all(p.get_subscription_count() == 1 for p in pubs), 10.0,
                    "the nodes' state subscriptions")
    peer.spin_until(lambda: all(len(peer.node.get_publishers_info_by_topic(
        f"/{io}_ct/computed_torque/error")) == 1 for io in got), 10.0, "telemetry publishers")
    peer.spin_for(0.5)  # the raw readers match the nodes' writers
    n = 40
    for k in range(n):
        msg = JointState(name=["joint1", "joint2"], position=[0.2 + 0.01 * k, 0.1],
                         velocity=[0.05, -0.02 * k])
        msg.header.stamp.sec, msg.header.stamp.nanosec = 2, 1_000_000 * (k + 1)
        for p in pubs:
            p.publish(msg)
        peer.spin_until(lambda: all(len(b["cmd"]) > k and len(b["err"]) > k
                                    for b in got.values()), 5.0, f"state {k}'s answers")
    peer.spin_for(0.2)
    for name in ("cmd", "ref", "err"):
        assert len(got["cdr"][name]) == len(got["rclpy"][name]) == n, name
        assert got["cdr"][name] == got["rclpy"][name], name
    from rclpy.serialization import deserialize_message

    ages = [deserialize_message(b, TimeReference) for b in got["cdr"]["age"]]
    assert [(a.header.stamp.sec, a.header.stamp.nanosec) for a in ages] == [
        (2, 1_000_000 * (k + 1)) for k in range(n)]
    assert all(a.source == "received" and a.time_ref.sec > 1_000_000 for a in ages)


@pytest.mark.parametrize("node_module,cls_name,extra", [
    ("fblin_ros.ros.unicycle_node", "UnicycleControllerNode", {}),
    ("fblin_ros.ros.unicycle_node", "UnicycleControllerNode", {"use_stamped_cmd_vel": True}),
    ("fblin_ros.ros.planar_uav_node", "PlanarUAVNode", {}),
    ("fblin_ros.ros.quadrotor_node", "QuadrotorNode", {}),
])
def test_the_mobile_nodes_read_odometry_bytes_as_their_messages(harness, node_module, cls_name,
                                                                extra):
    """``parse_state_cdr`` of an Odometry's CDR bytes = ``parse_state`` of the message: time,
    state, and the stamp the command carries; malformed bytes and a zero quaternion are a
    StateError either way."""
    import importlib

    from nav_msgs.msg import Odometry

    from fblin_ros.ros.conversions import StateError

    cls = getattr(importlib.import_module(node_module), cls_name)
    node = cls(context=harness.context, parameter_overrides=overrides(**extra))
    try:
        assert node.raw_state
        rng = np.random.default_rng(11)
        for k in range(20):
            m = Odometry()
            m.header.stamp.sec, m.header.stamp.nanosec = 100 + k, 999_999_000 - k
            m.header.frame_id, m.child_frame_id = "odom", "base_link" + "x" * k
            p, q = m.pose.pose.position, m.pose.pose.orientation
            p.x, p.y, p.z = rng.normal(size=3).tolist()
            quat = rng.normal(size=4)
            q.x, q.y, q.z, q.w = (quat / np.linalg.norm(quat)).tolist()
            m.pose.covariance = rng.normal(size=36).tolist()
            tw = m.twist.twist
            tw.linear.x, tw.linear.y, tw.linear.z = rng.normal(size=3).tolist()
            tw.angular.x, tw.angular.y, tw.angular.z = rng.normal(size=3).tolist()
            t_ref, x_ref = node.parse_state(m)
            stamp_ref = node._stamp
            t, x, stamp = node.parse_state_cdr(_exact(m))
            assert t == t_ref and stamp == (100 + k, 999_999_000 - k)
            np.testing.assert_array_equal(x, x_ref)
            if node._stamp is not None and hasattr(node._stamp, "sec"):
                assert (node._stamp.sec, node._stamp.nanosec) == (stamp_ref.sec,
                                                                  stamp_ref.nanosec)
        zero = Odometry()
        zero.pose.pose.orientation.w = 0.0  # a zero quaternion (the default is the identity)
        with pytest.raises(StateError):
            node.parse_state(zero)
        with pytest.raises(StateError):
            node.parse_state_cdr(_exact(zero))
        with pytest.raises(StateError, match="malformed"):
            node.parse_state_cdr(_exact(zero)[:60])
    finally:
        node.destroy_node()


@pytest.mark.parametrize("frame", ["", "base_link", "odd"])
def test_twist_and_stamped_six_templates_are_rclpys_bytes(frame):
    from geometry_msgs.msg import Twist, TwistStamped, WrenchStamped

    from fblin_ros.bag import encoders

    six = [0.25, -1e-300, 3.5, -0.0, 7e9, -2.0]
    tw = Twist()
    (tw.linear.x, tw.linear.y, tw.linear.z, tw.angular.x, tw.angular.y, tw.angular.z) = six
    assert encoders.twist_template().fill(six) == _exact(tw)
    ts = TwistStamped(twist=tw)
    ts.header.stamp.sec, ts.header.stamp.nanosec, ts.header.frame_id = 7, 123_456_789, frame
    ws = WrenchStamped()
    ws.header = ts.header
    w = ws.wrench
    (w.force.x, w.force.y, w.force.z, w.torque.x, w.torque.y, w.torque.z) = six
    tpl = encoders.stamped_six_template(frame)
    assert tpl.fill((7, 123_456_789), six) == _exact(ts) == _exact(ws)
    assert tpl.fill((7, 123_456_789), six) == encoders.encode_stamped_six(7_123_456_789, six,
                                                                          frame)


@pytest.mark.ros
@pytest.mark.parametrize("node_module,cls_name,extra", [
    ("fblin_ros.ros.unicycle_node", "UnicycleControllerNode", {}),
    ("fblin_ros.ros.unicycle_node", "UnicycleControllerNode", {"use_stamped_cmd_vel": True}),
    ("fblin_ros.ros.planar_uav_node", "PlanarUAVNode", {}),
    ("fblin_ros.ros.quadrotor_node", "QuadrotorNode", {}),
])
def test_the_mobile_nodes_send_the_same_command_bytes_with_cdr_and_rclpy(peer, node_module,
                                                                       cls_name, extra):
    """A mobile controller with ``message_io`` cdr and one with rclpy answer the same odometry
    over DDS: their commands (Twist, TwistStamped with the state's stamp, WrenchStamped) are the
    same bytes."""
    import importlib

    from nav_msgs.msg import Odometry

    from fblin_ros.ros.qos import CONTROL_QOS_VOLATILE

    cls = getattr(importlib.import_module(node_module), cls_name)
    got: dict[str, list] = {}
    cmd_topics = {}
    for io in ("cdr", "rclpy"):
        ns = f"/{io}_mobile"
        node = peer.add(cls(context=peer.context, namespace=ns, parameter_overrides=overrides(
            message_io=io, state_timeout=5.0, diagnostics_period=0.0, **extra)))
        assert node.cdr_io == (io == "cdr") == (node._cmd_cdr is not None)
        topic = cmd_topics[io] = node.cmd_pub.topic_name
        got[io] = []
        peer.node.create_subscription(node.cmd_pub.msg_type, topic, got[io].append,
                                      CONTROL_QOS_VOLATILE, raw=True)
    pubs = [peer.node.create_publisher(Odometry, f"/{io}_mobile/odom", CONTROL_QOS_VOLATILE)
            for io in ("cdr", "rclpy")]
    peer.spin_until(lambda: all(p.get_subscription_count() == 1 for p in pubs), 10.0,
                    "the nodes' odometry subscriptions")
    peer.spin_for(0.5)  # the raw readers match the nodes' writers
    n = 30
    for k in range(n):
        m = Odometry()
        m.header.stamp.sec, m.header.stamp.nanosec = 3, 10_000_000 * (k + 1) + 17
        m.header.frame_id, m.child_frame_id = "odom", "base_link"
        p = m.pose.pose.position
        p.x, p.y, p.z = 0.01 * k, -0.02 * k, 1.5 + 0.001 * k
        yaw = 0.03 * k
        m.pose.pose.orientation.z, m.pose.pose.orientation.w = np.sin(yaw / 2), np.cos(yaw / 2)
        m.twist.twist.linear.x = 0.2
        for pub in pubs:
            pub.publish(m)
        peer.spin_until(lambda: all(len(v) > k for v in got.values()), 5.0, f"state {k}'s "
                        "commands")
    peer.spin_for(0.2)
    assert len(got["cdr"]) == len(got["rclpy"]) == n
    assert got["cdr"] == got["rclpy"]
    from rclpy.serialization import deserialize_message

    cmd = deserialize_message(got["cdr"][-1], node.cmd_pub.msg_type)
    if hasattr(cmd, "header"):  # the command carries the stamp of the state it answers
        assert (cmd.header.stamp.sec, cmd.header.stamp.nanosec) == (3, 10_000_000 * n + 17)
    values = (cmd.twist if hasattr(cmd, "twist") else cmd) if "unicycle" in node_module else \
        cmd.wrench
    assert any(abs(v) > 0 for v in np.ravel([[getattr(vec, a) for a in "xyz"]
                                              for vec in vars_of(values)]))


def vars_of(msg):
    """The two Vector3 of a Twist or Wrench."""
    return [getattr(msg, f) for f in ("linear", "angular", "force", "torque") if hasattr(msg, f)]
