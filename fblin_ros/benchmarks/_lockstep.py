"""The lockstep-loop benchmark shared by the unicycle and planar-UAV figures.

A probe subscribes to the sim's odometry while ``<loop>_sim`` (lockstep, 1 kHz) runs against a
controller in another process; the wall-clock interval between consecutive odometry messages is one
sim → controller → sim round trip (and one RK4 step). The baseline controller is a bare rclpy echo
(:func:`echo_main`) that answers each odometry message with a fixed command, spun like our nodes.
"""
from __future__ import annotations

import os
import random
import signal
import subprocess
import sys
import time
from contextlib import contextmanager
from pathlib import Path

import numpy as np

from fblin_ros.ros import topics

BIN = Path(sys.executable).parent

#: loop → (command type, command topic, controller node name, extra sim parameters)
LOOPS = {
    "unicycle": ("geometry_msgs.msg:Twist", topics.CMD_VEL, "unicycle_controller", []),
    "planar_uav": ("geometry_msgs.msg:WrenchStamped", topics.CMD_WRENCH,
                   "planar_uav_controller",
                   ["-p", "initial_state:=[0.0, 1.5, 0.0, 0.0, 0.0, 0.0]"]),
}


def echo_command(loop: str, queue: str = "latest") -> list[str]:
    """The command line of the bare echo for ``loop``."""
    return [sys.executable, "-c", "from fblin_ros.benchmarks._lockstep import echo_main; "
            f"echo_main({loop!r}, {queue!r})"]


def echo_main(loop: str, queue: str = "latest") -> int:
    """odom → a fixed command (a zero Twist, or the hover wrench), no law: the baseline.

    ``queue="latest"`` subscribes with the controllers' own QoS (``LATEST_QOS``, newest only),
    ``"deep"`` with the publishers' deep history (``CONTROL_QOS``)."""
    import importlib

    from nav_msgs.msg import Odometry
    from rclpy.node import Node

    from fblin_ros.plants.planar_uav import PlanarUAVParams
    from fblin_ros.ros.qos import CONTROL_QOS, LATEST_QOS
    from fblin_ros.ros.runner import run

    type_path, topic, name, _ = LOOPS[loop]
    module, cls = type_path.split(":")
    cmd_type = getattr(importlib.import_module(module), cls)
    sub_qos = LATEST_QOS if queue == "latest" else CONTROL_QOS

    class Echo(Node):
        def __init__(self) -> None:
            super().__init__(name)
            self.pub = self.create_publisher(cmd_type, topic, CONTROL_QOS)
            self.msg = cmd_type()
            if loop == "planar_uav":  # the hover wrench of the default vehicle
                self.msg.header.frame_id = "base_link"
                self.msg.wrench.force.z = PlanarUAVParams().hover_thrust
            self.create_subscription(Odometry, topics.ODOM,
                                     lambda m: self.pub.publish(self.msg), sub_qos)

    return run(Echo, ["echo"])


@contextmanager
def private_domain():
    """A random ROS_DOMAIN_ID and localhost discovery for this process and its children."""
    keys = ("ROS_DOMAIN_ID", "ROS_AUTOMATIC_DISCOVERY_RANGE")
    saved = {k: os.environ.get(k) for k in keys}
    os.environ.update(ROS_DOMAIN_ID=str(random.randint(101, 199)),
                      ROS_AUTOMATIC_DISCOVERY_RANGE="LOCALHOST")
    try:
        yield dict(os.environ, PYTHONUNBUFFERED="1")
    finally:
        for k, v in saved.items():
            if v is None:
                os.environ.pop(k, None)
            else:
                os.environ[k] = v


def lockstep_intervals(loop: str, controller_cmd: list[str], steps: int, env: dict
                       ) -> np.ndarray:
    """Wall-clock intervals [s] between consecutive odometry messages of a ``steps``-step
    lockstep run of ``<loop>_sim`` at 1 kHz against ``controller_cmd``, warm-up tenth dropped."""
    import rclpy
    from nav_msgs.msg import Odometry
    from rclpy.context import Context
    from rclpy.executors import SingleThreadedExecutor

    from fblin_ros.ros.qos import CONTROL_QOS

    sim_cmd = [str(BIN / f"{loop}_sim"), "--ros-args", "-p", "publish_period:=0.001",
               "-p", "dt:=0.001", "-p", f"duration:={steps / 1000.0}",
               "-p", "wait_for_subscribers:=2", *LOOPS[loop][3]]
    ctx = Context()
    rclpy.init(context=ctx)
    node = rclpy.create_node(f"{loop}_bench_probe", context=ctx)
    ex = SingleThreadedExecutor(context=ctx)
    ex.add_node(node)
    arrivals: list[float] = []
    node.create_subscription(Odometry, topics.ODOM,
                             lambda m: arrivals.append(time.perf_counter()), CONTROL_QOS)
    children = [subprocess.Popen(cmd, env=env, stdout=subprocess.DEVNULL,
                                 stderr=subprocess.DEVNULL) for cmd in (controller_cmd, sim_cmd)]
    try:
        deadline = time.monotonic() + 120.0
        while children[1].poll() is None and time.monotonic() < deadline:
            ex.spin_once(timeout_sec=0.01)
        t_end = time.monotonic() + 0.5
        while time.monotonic() < t_end:
            ex.spin_once(timeout_sec=0.01)
    finally:
        for c in children:
            if c.poll() is None:
                c.send_signal(signal.SIGINT)
                try:
                    c.wait(5)
                except subprocess.TimeoutExpired:
                    c.kill()
                    c.wait(5)
        ex.shutdown()
        node.destroy_node()
        rclpy.shutdown(context=ctx)
    a = np.array(arrivals)
    return np.diff(a[len(a) // 10:])
