# A typical differential-drive base behind its velocity loop (diff_drive_controller): cmd_vel
# answered in ~0.1 s, acceleration limits 1 m/s² and 3 rad/s², odometry at 100 Hz with 2 mm of
# pose noise. The controller runs the lagged-base law (base.tau_v > 0: relative degree 3, cmd_vel
# through the inverse of the base's response, a disturbance observer on the measured twist).
# `fblin run diff_drive_base`; for a real base drop unicycle_sim and set base.* from its
# diff_drive_controller parameters (tau from `fblin_ros.bag.base_identify` on a recorded run).
unicycle_sim:
  ros__parameters:
    mode: lockstep
    dt: 0.001                   # RK4 step [s]
    publish_period: 0.01        # odometry at 100 Hz [s]
    duration: 21.0              # one period of the figure-eight [s]
    wait_for_subscribers: 1
    wait_for_recorder: /recorder/status
    initial_pose: [0.0, 0.5, 0.8]   # at rest, 0.5 m off the reference's start
    max_speed: 1.0              # linear.x.max_velocity [m/s]
    max_turn_rate: 3.0          # angular.z.max_velocity [rad/s]
    max_accel: 1.0              # linear.x.max_acceleration [m/s²]
    max_angular_accel: 3.0      # angular.z.max_acceleration [rad/s²]
    base:
      tau_v: 0.1                # the wheel velocity loop's time constant [s]
      tau_w: 0.1
      speed_scale: 1.0          # 1 + the wheel-radius error
      turn_scale: 1.0
    odom_noise:
      position: 0.002           # [m]
      yaw: 0.0                  # [rad]
      twist: 0.0                # [m/s], [rad/s]
      seed: 1
    use_stamped_cmd_vel: false
    odom_frame: odom
    base_frame: base_link

unicycle_controller:
  ros__parameters:
    control_period: 0.01        # the odometry period: the gains are checked there [s]
    xi_min: 0.05                # the speed kept away from the singularity [m/s]
    max_speed: 1.0              # the base's velocity limits [m/s], [rad/s]
    max_turn_rate: 3.0
    hold: predictive
    hold_correction: 0.0        # noisy odometry: do not difference the pose into the model
    max_gap: 0.5
    state_timeout: 0.5
    use_stamped_cmd_vel: false  # true for diff_drive_controller on Jazzy
    base_frame: base_link
    base:
      tau_v: 0.1                # the controller's model of the base [s]
      tau_w: 0.1
      max_accel: 1.0            # [m/s²]
      max_angular_accel: 3.0    # [rad/s²]
      poles: [-2.0, -2.0, -2.0] # each axis: e''' + k2 e'' + k1 e' + k0 e = 0 [1/s]
      observer: true
      observer_poles: [-20.0, -20.0, -20.0]
      measured_twist: true
      margin: 0.9               # the reference may use 90 % of each limit
    reference:
      type: figure_eight
      center: [0.0, 0.0]
      a: 2.0
      b: 2.0
      omega: 0.3
      phase: 0.0

recorder:
  ros__parameters:
    topics: [/odom, /cmd_vel, /unicycle_controller/reference, /unicycle_controller/error,
             /unicycle_controller/xi]
    types:
      - /odom:nav_msgs/msg/Odometry
      - /cmd_vel:geometry_msgs/msg/Twist
      - /unicycle_controller/reference:trajectory_msgs/msg/JointTrajectory
      - /unicycle_controller/error:sensor_msgs/msg/JointState
      - /unicycle_controller/xi:sensor_msgs/msg/JointState
    record_clock: true
    record_diagnostics: true
