# The quadrotor in 3-D: dynamic feedback linearization with snap control (fblin_ros.laws.quadrotor,
# (Q48)-(Q57), the 3-D planar UAV). One file for the three processes: `fblin run quadrotor`, or per
# node `ros2 run fblin_ros quadrotor_sim --ros-args --params-file config/quadrotor.yaml` (and
# likewise quadrotor_controller, recorder). Topics: odom (nav_msgs/Odometry, REP-105: pose in odom,
# twist in base_link) -> cmd_wrench (geometry_msgs/WrenchStamped in base_link: force.z = thrust
# u1 [N], torque = body moments [N·m]); waypoints (nav_msgs/Path) -> a min-snap of (x, y, z, yaw).
quadrotor_sim:
  ros__parameters:
    mode: lockstep              # lockstep (deterministic) | realtime (wall clock)
    dt: 0.001                   # RK4 step [s]
    publish_period: 0.002       # odometry every 2 ms of sim time: 500 Hz [s]
    duration: 12.0              # sim time after which the run ends; 0 = until stopped [s]
    wait_for_subscribers: 1             # the controller (the recorder: wait_for_recorder)
    wait_for_recorder: /recorder/status   # the bag starts with the run
    mass: 1.0                   # m [kg]   (the vehicle; the controller's model is below)
    inertia: [0.01, 0.0, 0.0, 0.0, 0.01, 0.0, 0.0, 0.0, 0.02]   # J [kg·m²], row-major
    gravity: 9.81               # g [m/s²]
    thrust_max: 24.525          # 0 <= u1 <= thrust_max [N] (2.5 m g)
    torque_max: [1.0, 1.0, 0.5] # |tau_i| <= torque_max_i [N·m]
    motor_time_constant: 0.0    # first-order motor lag [s]; 0 = none
    drag: [0.0, 0.0, 0.0]       # linear rotor drag in base_link [N·s/m]; 0 = none
    limits: true
    initial_command: hover      # held until the first cmd_wrench: hover (m g, 0) | zero
    start_on_reference: true    # start on the flat state of the reference below, at t = 0 ...
    initial_offset: [1.0, 0.0, 0.0, 0.5235987755982988]   # ... 1 m off along x, turned 30°
    reference:                  # keep equal to the controller's reference
      type: figure_eight
      center: [0.0, 0.0, 1.5]
      a: 1.0
      b: 0.8
      omega: 0.6
      yaw_mode: rate
      yaw_rate: 0.2
    odom_frame: odom
    base_frame: base_link

quadrotor_controller:
  ros__parameters:
    mass: 1.0                   # the controller's model: m [kg], J [kg·m²], g [m/s²]
    inertia: [0.01, 0.0, 0.0, 0.0, 0.01, 0.0, 0.0, 0.0, 0.02]
    gravity: 9.81
    thrust_max: 24.525          # limits it checks the reference against and reports [N], [N·m]
    torque_max: [1.0, 1.0, 0.5]
    poles: [-2.0, -2.5, -3.0, -3.5]   # each position axis: e'''' + k3 e''' + k2 e'' + k1 e' + k0 e = 0
    # k: [52.5, 79.75, 44.75, 11.0]   # or K0..K3 directly (4 for all axes, or 12: x, y, z rows)
    yaw_poles: [-3.0, -4.0]     # heading: e_psi'' + k1 e_psi' + k0 e_psi = 0 [1/s]
    # k_yaw: [12.0, 7.0]
    thrust_min: 0.4905          # singularity guard: xi1 = u1 >= thrust_min [N] (0.05 m g)
    tilt_max: 1.2217            # tilt guard and reference limit [rad] (70°), keeps R33 > 0
    refuse_infeasible: true     # refuse a reference needing negative / excess thrust, tilt, torque
    check_horizon: 0.0          # [s] of reference checked at start; 0 = one period
    path_average_speed: 1.0     # waypoints (nav_msgs/Path) without stamps [m/s]
    safe_mode: hover            # bad or stale odom -> hover (u1 = m g, tau = 0) | zero
    hold: predictive            # held command: predictive | midpoint (the law half a period ahead) | zoh
    state_timeout: 0.5          # [s]
    base_frame: base_link
    reference:
      type: figure_eight        # hover | circle | figure_eight | min_snap
      center: [0.0, 0.0, 1.5]   # (x, y, z) [m]
      a: 1.0                    # half-width along x [m]
      b: 0.8                    # lobes reach y = ± 0.4 [m]
      omega: 0.6                # [rad/s]: a loop every 10.5 s
      phase: 0.0
      yaw: 0.0                  # heading [rad] ...
      yaw_mode: rate            # ... fixed | rate (yaw + yaw_rate t) | forward (along the velocity)
      yaw_rate: 0.2             # [rad/s]
      # type: min_snap
      # waypoints: [0, 0, 1, 0,  1, 1, 1.5, 1.57,  2, 0, 2, 3.14]   # x, y, z, yaw per pose
      # average_speed: 1.0      # or times: [0.0, 2.0, 4.0] [s]

recorder:
  ros__parameters:
    topics: [odom, cmd_wrench, /quadrotor_controller/reference, /quadrotor_controller/error,
             /quadrotor_controller/xi]
    record_clock: true
    record_diagnostics: true
