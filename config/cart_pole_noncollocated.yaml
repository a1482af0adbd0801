# Cart-pole under non-collocated PFL (25)-(29): the pole angle tracks a small sinusoid about the
# upright while the cart drifts away. Zero dynamics: unstable (x'' = 0, a double integrator).
# One file for the three processes: `fblin run config/cart_pole_noncollocated.yaml`, or per node with
# `ros2 run fblin_ros manipulator_sim --ros-args --params-file config/cart_pole_noncollocated.yaml` (and likewise
# pfl_controller, recorder). Topics: joint_states (sensor_msgs/JointState) ->
# effort_controller/commands (std_msgs/Float64MultiArray, the actuated joints only).
# `fblin zero-dynamics config/cart_pole_noncollocated.yaml` prints its zero dynamics and Theorem 1 verdict.
manipulator_sim:
  ros__parameters:
    urdf: robots/cart_pole.urdf
    actuated: [cart]              # the passive joints get zero torque
    mode: lockstep              # lockstep (deterministic) | realtime (wall clock)
    dt: 0.001                   # RK4 step [s]
    publish_period: 0.001       # joint_states every step: the controller runs at 1 kHz [s]
    duration: 5.0                # sim time after which the run ends [s]
    wait_for_subscribers: 1             # the controller (the recorder: wait_for_recorder)
    wait_for_recorder: /recorder/status   # the bag starts with the run
    initial_positions: [0.0, 0.1]
    initial_velocities: [0.0, 0.0]
pfl_controller:
  ros__parameters:
    urdf: robots/cart_pole.urdf
    mode: noncollocated           # collocated: y = actuated joints (18); noncollocated: y = passive (29)
    passive: [pole]
    actuated: [cart]              # command order
    kp: [25.0]                    # [1/s²]
    kd: [10.0]                    # [1/s]
    coupling_threshold: 0.01    # noncollocated: sigma_min(M12)/trace(M) below this is flagged
    hold: predictive            # held command: predictive | midpoint | zoh
    reference:                  # for the output joint(s)
      type: sinusoid
      offset: [0.0]
      amplitude: [0.05]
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
