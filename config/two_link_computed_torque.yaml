# The main demo: the lecture's two-link arm (Example 1) under computed torque, (7) and (10).
# `fblin run two_link_computed_torque` starts the three nodes below as separate processes;
# by hand: ros2 run fblin_ros <node> --ros-args --params-file two_link_computed_torque.yaml
manipulator_sim:
  ros__parameters:
    urdf: robots/two_link.urdf          # relative paths resolve in share/fblin_ros/config
    mode: lockstep                      # lockstep | realtime
    dt: 0.001                           # RK4 step [s]
    publish_period: 0.001               # joint_states every 1 ms = the control rate
    duration: 5.0                       # sim time [s]; 0 runs until Ctrl-C
    wait_for_subscribers: 1             # the controller (the recorder: wait_for_recorder)
    wait_for_recorder: /recorder/status   # the bag starts with the run
    initial_positions: [0.5, 0.6]       # q(0) [rad], off the reference on purpose
    initial_velocities: [0.0, 0.0]
    mass_scale: [1.0]                   # 1.2 = simulated links 20 % heavier than the model
    noise_std: 0.0
computed_torque:
  ros__parameters:
    urdf: robots/two_link.urdf
    joints: [joint1, joint2]            # command order of effort_controller/commands
    natural_frequency: [8.0]            # ω_n [rad/s]: k_p = ω_n², k_d = 2 ζ ω_n
    damping: [1.0]                      # ζ
    reference:
      type: sinusoid                    # sinusoid | setpoint | quintic
      offset: [0.3, 0.4]                # [rad]
      amplitude: [0.4, 0.3]             # [rad]
      frequency: [0.25, 0.4]            # [Hz]
    state_timeout: 0.5                  # [s] of silence before the safe command
    safe_mode: hold                     # hold (gravity + damping to rest) | gravity | zero
    hold: predictive                  # held command: predictive | midpoint (the law half a period ahead) | zoh
recorder:
  ros__parameters:
    topics: [/joint_states, /effort_controller/commands, /computed_torque/reference,
             /computed_torque/error]
    # types known up front: the recorder subscribes before the run starts
    types:
      - /joint_states:sensor_msgs/msg/JointState
      - /effort_controller/commands:std_msgs/msg/Float64MultiArray
      - /computed_torque/reference:trajectory_msgs/msg/JointTrajectory
      - /computed_torque/error:sensor_msgs/msg/JointState
    record_clock: true
    record_diagnostics: true
