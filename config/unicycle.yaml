# Unicycle tracking by dynamic feedback linearization (lecture 2.2.1, (42)-(47)).
# One file for the three processes: `fblin run unicycle` (this file), or per node with
# `ros2 run fblin_ros unicycle_sim --ros-args --params-file config/unicycle.yaml` (and likewise
# unicycle_controller, recorder). Topics: odom (nav_msgs/Odometry) -> cmd_vel (Twist).
unicycle_sim:
  ros__parameters:
    mode: lockstep              # lockstep (deterministic) | realtime (wall clock)
    dt: 0.001                   # RK4 step [s]
    publish_period: 0.01        # odometry every 10 ms of sim time: 100 Hz [s]
    duration: 20.0              # sim time after which the run ends; 0 = until stopped [s]
    wait_for_subscribers: 1             # the controller (the recorder: wait_for_recorder)
    wait_for_recorder: /recorder/status   # the bag starts with the run
    initial_pose: [0.0, 0.5, 0.8]   # x(0) [m, m, rad]; the reference starts at (0, 0), yaw 0.785
    max_speed: 1.5              # drive limits [m/s], [rad/s]; 0 = none
    max_turn_rate: 4.0
    max_accel: 0.0              # [m/s²]; 0 = none
    max_angular_accel: 0.0      # [rad/s²]; 0 = none
    use_stamped_cmd_vel: false
    odom_frame: odom
    base_frame: base_link

unicycle_controller:
  ros__parameters:
    poles: [-1.5, -1.5]         # each axis: e'' + kd e' + kp e = 0 with these roots [1/s]
    # kp: [2.25, 2.25]          # or the gains directly [1/s²], [1/s] (1, 2 or 4 values)
    # kd: [3.0, 3.0]
    xi_min: 0.05                # |xi| = |u1| >= xi_min, sign of travel [m/s]
    max_speed: 1.0              # |cmd_vel.linear.x| [m/s]
    max_turn_rate: 3.0          # |cmd_vel.angular.z| [rad/s]
    reverse: false
    stop_radius: 0.05           # stand still within this of a reference at rest [m]
    hold: predictive            # held command: predictive | midpoint (the law half a period ahead) | zoh
    max_gap: 0.5                # a longer gap between odom stamps restarts xi, holds the plain law [s]
    state_timeout: 0.5          # no odometry for this long -> zero Twist + ERROR [s]
    use_stamped_cmd_vel: false  # true for diff_drive_controller on Jazzy
    base_frame: base_link
    reference:
      type: figure_eight        # figure_eight | circle | line | stop_and_restart | hold
      center: [0.0, 0.0]
      a: 2.0                    # half-width along x [m]
      b: 2.0                    # loops reach y = ±b/2 [m]
      omega: 0.3                # [rad/s]: a period of 21 s
      phase: 0.0
    path:
      speed: 0.3                # for a nav_msgs/Path on `path` without stamps [m/s]
      kind: rest

recorder:
  ros__parameters:
    topics: [/odom, /cmd_vel, /unicycle_controller/reference, /unicycle_controller/error,
             /unicycle_controller/xi]
    # types known up front: the recorder subscribes before the run starts
    types:
      - /odom:nav_msgs/msg/Odometry
      - /cmd_vel:geometry_msgs/msg/Twist
      - /unicycle_controller/reference:trajectory_msgs/msg/JointTrajectory
      - /unicycle_controller/error:sensor_msgs/msg/JointState
      - /unicycle_controller/xi:sensor_msgs/msg/JointState
    record_clock: true
    record_diagnostics: true
