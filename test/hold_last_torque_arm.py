"""An independent two-link arm for the restart tests: a robot whose driver, like ros2_control's
forward effort controller, keeps applying the last command it received (no command timeout).

Not the project's sim code: the lecture's Example 1 arm in closed form (m = 1 kg, l = 1 m,
lc = 0.5 m, I = m l²/12, joint angles from the horizontal, gravity 9.81 m/s²), its own RK4, its
own realtime clock. Every 1 ms of wall time it integrates to now under the held torque (clipped
at ±200 N·m, the URDF's limit) and publishes sensor_msgs/JointState (stamp: seconds since it
started; effort: the torque it applies) on joint_states; it reads effort_controller/commands
(std_msgs/Float64MultiArray, joint1 then joint2).

    python hold_last_torque_arm.py Q1 Q2 [V1 V2]
"""
from __future__ import annotations

import math
import signal
import sys
import time

M1 = M2 = 1.0
L1 = 1.0
LC1 = LC2 = 0.5
I1 = I2 = 1.0 / 12.0
G = 9.81
LIMIT = 200.0
SUBSTEP = 5e-4


def dynamics(x, u):
    """``ẋ`` of the arm at ``x = (q1, q2, q̇1, q̇2)`` under torque ``u`` (plain floats: the
    2×2 solve by hand, so the robot keeps up with its clock on a loaded machine)."""
    q1, q2, v1, v2 = x
    c2, s2 = math.cos(q2), math.sin(q2)
    m11 = M1 * LC1**2 + M2 * (L1**2 + LC2**2 + 2 * L1 * LC2 * c2) + I1 + I2
    m12 = M2 * (LC2**2 + L1 * LC2 * c2) + I2
    m22 = M2 * LC2**2 + I2
    h = -M2 * L1 * LC2 * s2
    g2 = M2 * LC2 * G * math.cos(q1 + q2)
    g1 = (M1 * LC1 + M2 * L1) * G * math.cos(q1) + g2
    r1 = u[0] - h * (2 * v1 * v2 + v2 * v2) - g1
    r2 = u[1] + h * v1 * v1 - g2
    det = m11 * m22 - m12 * m12
    return (v1, v2, (m22 * r1 - m12 * r2) / det, (m11 * r2 - m12 * r1) / det)


def rk4(x, u, h: float):
    def at(k, c):
        return tuple(xi + c * ki for xi, ki in zip(x, k))

    k1 = dynamics(x, u)
    k2 = dynamics(at(k1, 0.5 * h), u)
    k3 = dynamics(at(k2, 0.5 * h), u)
    k4 = dynamics(at(k3, h), u)
    return tuple(xi + (h / 6.0) * (a + 2 * b + 2 * c + d)
                 for xi, a, b, c, d in zip(x, k1, k2, k3, k4))


def main() -> int:
    import rclpy
    from rclpy.qos import QoSProfile, ReliabilityPolicy
    from sensor_msgs.msg import JointState
    from std_msgs.msg import Float64MultiArray

    args = [float(a) for a in sys.argv[1:5] if not a.startswith("-")]
    x = tuple((args + [0.0] * 4)[:4])
    rclpy.init()
    node = rclpy.create_node("hold_last_torque_arm")
    qos = QoSProfile(depth=1, reliability=ReliabilityPolicy.RELIABLE)
    pub = node.create_publisher(JointState, "joint_states", qos)
    held = [0.0, 0.0]

    def on_command(msg):
        u = list(msg.data)
        if len(u) == 2 and all(math.isfinite(v) for v in u):
            held[:] = [min(max(v, -LIMIT), LIMIT) for v in u]

    node.create_subscription(Float64MultiArray, "effort_controller/commands", on_command, qos)
    start = time.monotonic()
    state = {"t": 0.0, "x": x}
    msg = JointState(name=["joint1", "joint2"])

    def tick():
        now = time.monotonic() - start
        t, xs = state["t"], state["x"]
        while t + SUBSTEP <= now:
            xs = rk4(xs, held, SUBSTEP)
            t += SUBSTEP
        state["t"], state["x"] = t, xs
        sec = int(t)
        msg.header.stamp.sec, msg.header.stamp.nanosec = sec, int(round((t - sec) * 1e9))
        msg.position, msg.velocity = list(xs[:2]), list(xs[2:])
        msg.effort = list(held)
        pub.publish(msg)

    node.create_timer(0.001, tick)
    stop = []
    signal.signal(signal.SIGINT, lambda *_: stop.append(1))
    signal.signal(signal.SIGTERM, lambda *_: stop.append(1))
    try:
        while not stop and rclpy.ok():
            rclpy.spin_once(node, timeout_sec=0.01)
    finally:
        node.destroy_node()
        rclpy.try_shutdown()
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
