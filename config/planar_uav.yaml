# Planar UAV tracking by dynamic extension and snap control (lecture 2.2.2, (48)-(57)).
# One file for the three processes: `fblin run config/planar_uav.yaml`, or per node with
# `ros2 run fblin_ros planar_uav_sim --ros-args --params-file config/planar_uav.yaml` (and likewise
# planar_uav_controller, recorder). Topics: odom (nav_msgs/Odometry) -> cmd_wrench
# (geometry_msgs/WrenchStamped in base_link: force.z = thrust u1 [N], torque.x = torque u2 [N·m]).
# Frames: the lecture's (x1, x2) are world (y, z); x3 is the roll about world x.
planar_uav_sim:
  ros__parameters:
    mode: lockstep              # lockstep (deterministic) | realtime (wall clock)
    dt: 0.001                   # RK4 step [s]
    publish_period: 0.002       # odometry every 2 ms of sim time: 500 Hz [s]
    duration: 12.0              # sim time after which the run ends; 0 = until stopped [s]
    wait_for_subscribers: 1             # the controller (the recorder: wait_for_recorder)
    wait_for_recorder: /recorder/status   # the bag starts with the run
    mass: 1.0                   # m [kg]   (the vehicle; the controller's model is below)
    inertia: 0.01               # J [kg·m²]
    gravity: 9.81               # g [m/s²]
    thrust_max: 24.525          # 0 <= u1 <= thrust_max [N] (2.5 m g)
    torque_max: 2.0             # |u2| <= torque_max [N·m]
    limits: true
    initial_command: hover      # held until the first cmd_wrench: hover (m g, 0) | zero
    start_on_reference: true    # start on the flat state of the reference below, at t = 0 ...
    initial_offset: [0.5, 0.0, 0.0, 0.0, 0.0, 0.0]   # ... 0.5 m off along y
    reference:                  # keep equal to the controller's reference
      type: figure_eight
      center: [0.0, 1.5]
      a: 1.0
      b: 0.8
      omega: 0.6
    odom_frame: odom
    base_frame: base_link

planar_uav_controller:
  ros__parameters:
    mass: 1.0                   # the controller's model: m [kg], J [kg·m²], g [m/s²]
    inertia: 0.01
    gravity: 9.81
    thrust_max: 24.525          # limits it checks the reference against and reports [N], [N·m]
    torque_max: 2.0
    poles: [-2.0, -2.5, -3.0, -3.5]   # each axis: e'''' + k3 e''' + k2 e'' + k1 e' + k0 e = 0 [1/s]
    # poles_imag: [1.0, -1.0, 0.0, 0.0]   # complex pairs: imaginary parts [1/s]
    # k: [52.5, 79.75, 44.75, 11.0]       # or K0..K3 directly (4 for both axes, or 8: y row, z row)
    thrust_min: 0.4905          # singularity guard: xi1 = u1 >= thrust_min [N] (0.05 m g)
    refuse_infeasible: true     # refuse a reference needing negative / excess thrust or torque
    check_horizon: 0.0          # [s] of reference checked at start; 0 = one period
    path_average_speed: 1.0     # waypoints (nav_msgs/Path) without stamps [m/s]
    safe_mode: hover            # bad or stale odom -> hover (u1 = m g, u2 = 0) | zero
    hold: predictive                  # held command: predictive | midpoint (the law half a period ahead) | zoh
    state_timeout: 0.5          # [s]
    base_frame: base_link
    reference:
      type: figure_eight        # hover | circle | figure_eight | min_snap
      center: [0.0, 1.5]        # (y, z) [m]
      a: 1.0                    # half-width along y [m]
      b: 0.8                    # lobes reach z = 1.5 ± 0.4 [m]
      omega: 0.6                # [rad/s]: a loop every 10.5 s
      phase: 0.0
      # type: min_snap
      # waypoints: [0.0, 1.0, 1.5, 2.5, 3.0, 1.5, 4.0, 3.0, 5.5, 1.0]   # y0, z0, y1, z1, ... [m]
      # average_speed: 1.0      # or times: [0.0, 2.0, 4.0, 6.0, 8.0] [s]

recorder:
  ros__parameters:
    topics: [odom, cmd_wrench, /planar_uav_controller/reference, /planar_uav_controller/error,
             /planar_uav_controller/xi]
    record_clock: true
    record_diagnostics: true
