"""``unicycle_sim``: the kinematic unicycle (42) integrated with RK4, cmd_vel in, odom out.

Subscribes ``cmd_vel`` (geometry_msgs/Twist, or TwistStamped with ``use_stamped_cmd_vel: true``;
``linear.x`` = u1 [m/s], ``angular.z`` = u2 [rad/s], the other components are ignored — a unicycle
cannot move sideways). Publishes ``odom`` (nav_msgs/Odometry, REP-105: ``header.frame_id`` =
``odom_frame``, ``child_frame_id`` = ``base_frame``; the pose of ``base_link`` in ``odom``, yaw as a
quaternion about ``z``; the twist — the speeds actually applied after the drive limits — in
``base_link``) every ``publish_period`` seconds of sim time (the odometry rate is
``1/publish_period``), ``/clock`` and ``/diagnostics``.

Drive limits on the sim side (0 = none): ``max_speed``, ``max_turn_rate`` clip the command;
``max_accel``, ``max_angular_accel`` ramp the applied speeds towards it at every RK4 step.
``initial_pose`` = ``[x, y, yaw]`` [m, m, rad].

The base (``base.tau_v > 0``): the speeds answer the command through a first-order response
(:class:`~fblin_ros.plants.unicycle_base.LaggedUnicycle`: ``base.tau_v``, ``base.tau_w``, the
wheel-radius error as ``base.speed_scale``, ``base.turn_scale``); the acceleration limits then
bound ``v̇, ẇ`` and the odometry's twist is the base's speed. ``odom_noise.*``: Gaussian noise
on the reported position, yaw and twist (the state integrated stays exact). Modes ``lockstep`` / ``realtime``: see SimNode; in
realtime, ``command_timeout`` without a command sets a zero twist (diff_drive_controller's
``cmd_vel_timeout``).
The parameters and the plant's builder are in :mod:`fblin_ros.params.unicycle`.
"""
from __future__ import annotations

import numpy as np
from geometry_msgs.msg import Twist, TwistStamped
from nav_msgs.msg import Odometry

from fblin_ros.params.unicycle import (UNICYCLE_SIM_PARAMS, unicycle_initial_state,
                                       unicycle_plant_from_params)
from fblin_ros.plants.unicycle import quaternion_from_yaw, rate_limit
from fblin_ros.plants.unicycle_base import LaggedUnicycle
from fblin_ros import topics
from fblin_ros.ros.conversions import sec_to_stamp
from fblin_ros.ros.qos import LATEST_QOS
from fblin_ros.ros.runner import run
from fblin_ros.ros.sim_node import SimNode
from fblin_ros.integrate import rk4_step


class UnicycleSimNode(SimNode):
    """Unicycle simulation node (see the module docstring for topics and parameters)."""

    def __init__(self, **node_kwargs) -> None:
        super().__init__("unicycle_sim", Odometry, topics.ODOM, Twist, topics.CMD_VEL,
                         extra_params=UNICYCLE_SIM_PARAMS, **node_kwargs)
        p = self.params
        self.stamped = stamped = p["use_stamped_cmd_vel"]
        if stamped:  # the command type is a parameter: replace the base's Twist subscription
            self.destroy_subscription(self.cmd_sub)
            self.cmd_sub = self.create_subscription(TwistStamped, topics.CMD_VEL,
                                                    self._on_command, LATEST_QOS)
        self.plant = unicycle_plant_from_params(p.values)
        self.lagged = isinstance(self.plant, LaggedUnicycle)
        self.limits = None if self.lagged else self.plant.limits
        self._noise = tuple(p[f"odom_noise.{k}"] for k in ("position", "yaw", "twist"))
        self._noise_rng = np.random.default_rng(p["odom_noise.seed"])
        self.u_applied = np.zeros(2)
        self._odom = Odometry()
        self._odom.header.frame_id = p["odom_frame"]
        self._odom.child_frame_id = p["base_frame"]
        self.start()
        self.get_logger().info(f"unicycle sim, mode {p['mode']}, odom every "
                               f"{p['publish_period']} s, cmd_vel as "
                               f"{'TwistStamped' if stamped else 'Twist'}")

    def initial_state(self) -> np.ndarray:
        return unicycle_initial_state(self.params.values)

    def _advance(self, steps: int) -> None:
        """RK4 steps with the command held, after the drive's speed and acceleration limits."""
        if self.lagged:  # the base's own response and limits are in its dynamics
            super()._advance(steps)
            return
        if not self.limits.has_accel_limit:
            super()._advance(steps)
            self.u_applied = self.plant.clip_input(self.u)
            return
        f = self.plant.dynamics
        for _ in range(steps):
            u = rate_limit(self.u, self.u_applied, self.dt, self.limits)
            self.u_applied = u
            self.x = rk4_step(lambda tt, xx: f(tt, xx, u), self.t, self.x, self.dt)
            self.k += 1
            self.t = self.k * self.dt
        if not np.all(np.isfinite(self.x)):
            self.get_logger().error("the simulated state became non-finite; stopping")
            self.finished = True

    def safe_action_name(self) -> str:
        return "zero twist"  # as diff_drive_controller's cmd_vel_timeout; the drive's ramps apply

    def state_message(self, t: float, x: np.ndarray) -> Odometry:
        msg = self._odom
        msg.header.stamp = sec_to_stamp(t)
        twist = (x[3], x[4]) if self.lagged else self.u_applied
        sp, sy, st = self._noise
        if sp or sy or st:
            n = self._noise_rng.normal(0.0, 1.0, 5)
            x = (x[0] + sp * n[0], x[1] + sp * n[1], x[2] + sy * n[2])
            twist = (twist[0] + st * n[3], twist[1] + st * n[4])
        pos = msg.pose.pose.position
        pos.x, pos.y = float(x[0]), float(x[1])
        q = msg.pose.pose.orientation
        q.x, q.y, q.z, q.w = quaternion_from_yaw(float(x[2]))
        msg.twist.twist.linear.x = float(twist[0])
        msg.twist.twist.angular.z = float(twist[1])
        return msg

    def parse_command(self, msg) -> np.ndarray:
        tw = msg.twist if self.stamped else msg
        return np.array((tw.linear.x, tw.angular.z))


def main(args=None) -> int:
    return run(UnicycleSimNode, args)


if __name__ == "__main__":
    raise SystemExit(main())
