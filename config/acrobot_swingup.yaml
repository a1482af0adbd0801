# Spong's acrobot swung up from hanging and balanced upright (config/robots/acrobot.urdf: Spong's
# parameters, Drake's angles: q = (0, 0) hangs, (pi, 0) is up; continuous joints).
# `fblin run acrobot_swingup` starts the three processes below, in lockstep; by hand:
# ros2 run fblin_ros swingup_controller --ros-args --params-file acrobot_swingup.yaml (and
# manipulator_sim, recorder). Topics: joint_states (sensor_msgs/JointState) ->
# effort_controller/commands (std_msgs/Float64MultiArray, one value: the elbow torque).
manipulator_sim:
  ros__parameters:
    urdf: robots/acrobot.urdf
    actuated: [elbow]                   # the shoulder is passive: zero torque
    mode: lockstep                      # lockstep (deterministic) | realtime
    dt: 0.001                           # RK4 step [s]
    publish_period: 0.002               # the controller runs at 500 Hz
    duration: 16.0                      # sim time [s]
    wait_for_subscribers: 1             # the controller (the recorder: wait_for_recorder)
    wait_for_recorder: /recorder/status   # the bag starts with the run
    initial_positions: [0.1, 0.0]       # near hanging [rad] (Drake's example starts here)
    initial_velocities: [0.0, 0.0]
    effort_limit: true                  # |u| <= 20 N·m, the URDF's elbow limit
swingup_controller:
  ros__parameters:
    urdf: robots/acrobot.urdf
    passive: shoulder
    upright: [3.141592653589793, 0.0]   # q* [rad]
    hanging: [0.0, 0.0]                 # [rad]
    torque_limit: 20.0                  # |u| [N·m] (and at most the URDF's effort limit)
    k_e: 5.0                            # energy pump u_e = k_e sat(E* - E) q2_dot
    energy_clip: 100.0                  # [J]
    k_p: 50.0                           # elbow PD of the swing phase [1/s²]
    k_d: 5.0                            # [1/s]
    q_weights: [10.0, 10.0, 1.0, 1.0]   # LQR Q on (q1, q2, q1_dot, q2_dot)
    r_weight: 1.0                       # LQR R
    balance_threshold: 1000.0           # LQR while x~' S x~ is below this
recorder:
  ros__parameters:
    topics: [/joint_states, /effort_controller/commands, /swingup_controller/reference,
             /swingup_controller/error]
    types:
      - /joint_states:sensor_msgs/msg/JointState
      - /effort_controller/commands:std_msgs/msg/Float64MultiArray
      - /swingup_controller/reference:trajectory_msgs/msg/JointTrajectory
      - /swingup_controller/error:sensor_msgs/msg/JointState
    record_clock: true
    record_diagnostics: true
