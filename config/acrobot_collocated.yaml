# Acrobot (passive shoulder joint1, actuated elbow joint2) under collocated PFL (14)-(18): the
# elbow tracks a sinusoid; the shoulder (internal state, (20)-(21)) swings about hanging down.
# Zero dynamics at the setpoint: stable (a pendulum).
# One file for the three processes: `fblin run config/acrobot_collocated.yaml`, or per node with
# `ros2 run fblin_ros manipulator_sim --ros-args --params-file config/acrobot_collocated.yaml` (and likewise
# pfl_controller, recorder). Topics: joint_states (sensor_msgs/JointState) ->
# effort_controller/commands (std_msgs/Float64MultiArray, the actuated joints only).
# `fblin zero-dynamics config/acrobot_collocated.yaml` prints its zero dynamics and Theorem 1 verdict.
manipulator_sim:
  ros__parameters:
    urdf: robots/two_link.urdf
    actuated: [joint2]              # the passive joints get zero torque
    mode: lockstep              # lockstep (deterministic) | realtime (wall clock)
    dt: 0.001                   # RK4 step [s]
    publish_period: 0.001       # joint_states every step: the controller runs at 1 kHz [s]
    duration: 5.0                # sim time after which the run ends [s]
    wait_for_subscribers: 1             # the controller (the recorder: wait_for_recorder)
    wait_for_recorder: /recorder/status   # the bag starts with the run
    initial_positions: [-1.47, 0.2]
    initial_velocities: [0.0, 0.0]
pfl_controller:
  ros__parameters:
    urdf: robots/two_link.urdf
    mode: collocated           # collocated: y = actuated joints (18); noncollocated: y = passive (29)
    passive: [joint1]
    actuated: [joint2]              # command order
    kp: [25.0]                    # [1/s²]
    kd: [10.0]                    # [1/s]
    coupling_threshold: 0.01    # noncollocated: sigma_min(M12)/trace(M) below this is flagged
    hold: predictive            # held command: predictive | midpoint | zoh
    reference:                  # for the output joint(s)
      type: sinusoid
      offset: [0.0]
      amplitude: [0.5]
      frequency: [0.5]              # [Hz]
recorder:
  ros__parameters:
    topics: [/joint_states, /effort_controller/commands, /pfl_controller/reference,
             /pfl_controller/error]
    types:
      - /joint_states:sensor_msgs/msg/JointState
      - /effort_controller/commands:std_msgs/msg/Float64MultiArray
      - /pfl_controller/reference:trajectory_msgs/msg/JointTrajectory
      - /pfl_controller/error:sensor_msgs/msg/JointState
    record_clock: true
    record_diagnostics: true
    subscribe_last: [/joint_states]   # the sim starts once the recorder hears the controller
