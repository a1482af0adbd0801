"""The first command waits until the state sender can hear it (``first_command_wait``): DDS matches a
writer and a reader in each participant separately, so a controller may answer a sim's first
state before its command writer knows the sim's command reader — the command is lost, a lockstep
sim republishes its state after ``lockstep_timeout`` and a bag records the first command twice
Over real DDS, two participants: the sim's command reader appears only after its first
state was answered."""
from __future__ import annotations

import time

import numpy as np
import pytest

from conftest import CONFIG
from rosutil import Peer, overrides

pytestmark = pytest.mark.ros

NAMES = ["joint1", "joint2"]


def _controller(peer):
    from fblin_ros.ros.computed_torque_node import ComputedTorqueNode

    return peer.add(ComputedTorqueNode(context=peer.context, parameter_overrides=overrides(
        urdf=str(CONFIG / "robots/two_link.urdf"), kp=[25.0], kd=[10.0],
        reference__type="setpoint", reference__offset=[0.2, 0.1], state_timeout=5.0)))


def _state(k: int):
    from sensor_msgs.msg import JointState

    msg = JointState(name=NAMES, position=[0.2, 0.1], velocity=[0.0, 0.0])
    msg.header.stamp.nanosec = 1_000_000 * k
    return msg


def _spin_both(a, b, seconds: float, until=lambda: False) -> None:
    deadline = time.monotonic() + seconds
    while time.monotonic() < deadline and not until():
        a.executor.spin_once(timeout_sec=0.0005)
        b.executor.spin_once(timeout_sec=0.0005)


def test_the_first_command_waits_for_the_senders_command_reader(ros_env):
    """The sim publishes its first state with no command reader yet: the command is held, and
    sent once the reader exists — received by it, once."""
    from sensor_msgs.msg import JointState
    from std_msgs.msg import Float64MultiArray

    from fblin_ros import topics
    from fblin_ros.ros.qos import CONTROL_QOS, LATEST_QOS

    ctl_side, sim = Peer("ctl_side"), Peer("sim")
    try:
        node = _controller(ctl_side)
        PEER_WAIT = node.params["first_command_wait"]
        assert PEER_WAIT == 0.5  # the default
        pub = sim.node.create_publisher(JointState, topics.JOINT_STATES, CONTROL_QOS)
        _spin_both(ctl_side, sim, 10.0, lambda: pub.get_subscription_count() >= 1)
        pub.publish(_state(1))
        _spin_both(ctl_side, sim, 5.0, lambda: node.n_updates >= 1)
        assert node.n_updates == 1 and node._deferred_u is not None  # answered, held back
        got: list = []
        t_reader = time.monotonic()
        sim.node.create_subscription(Float64MultiArray, topics.EFFORT_COMMANDS, got.append,
                                     LATEST_QOS)  # volatile: only what is sent after it matched
        _spin_both(ctl_side, sim, 3.0, lambda: bool(got))
        _spin_both(ctl_side, sim, 0.2)
        assert len(got) == 1, "the first command reaches the sim once"
        np.testing.assert_allclose(got[0].data, node.controller.last.u.tolist())
        assert node._peer_heard and node.peer_wait < PEER_WAIT
        assert time.monotonic() - t_reader < PEER_WAIT
        pub.publish(_state(2))  # then every command goes at once
        _spin_both(ctl_side, sim, 3.0, lambda: len(got) >= 2)
        assert len(got) == 2
    finally:
        sim.close()
        ctl_side.close()


def test_behind_a_relay_the_first_command_goes_after_the_wait(ros_env):
    """States from a participant without a command reader (a relay on joint_states): the
    command goes after first_command_wait, with an INFO, and no later command waits."""
    from sensor_msgs.msg import JointState
    from std_msgs.msg import Float64MultiArray

    from fblin_ros import topics
    from fblin_ros.ros.qos import CONTROL_QOS, LATEST_QOS

    ctl_side, relay, robot = Peer("ctl_side"), Peer("relay"), Peer("robot")
    try:
        node = _controller(ctl_side)
        PEER_WAIT = node.params["first_command_wait"]
        assert PEER_WAIT == 0.5  # the default
        got: list = []
        robot.node.create_subscription(Float64MultiArray, topics.EFFORT_COMMANDS,
                                       lambda m: got.append((time.monotonic(), m)), LATEST_QOS)
        pub = relay.node.create_publisher(JointState, topics.JOINT_STATES, CONTROL_QOS)
        _spin_both(ctl_side, relay, 10.0, lambda: pub.get_subscription_count() >= 1
                   and node.cmd_pub.get_subscription_count() >= 1)
        t_sent = time.monotonic()
        pub.publish(_state(1))
        _spin_both(ctl_side, robot, 3.0, lambda: bool(got))
        assert got, "the command went after the wait"
        assert PEER_WAIT <= got[0][0] - t_sent < PEER_WAIT + 0.5
        assert node._peer_heard and node.peer_wait >= PEER_WAIT
    finally:
        robot.close()
        relay.close()
        ctl_side.close()
