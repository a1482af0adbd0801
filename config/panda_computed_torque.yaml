# A 7-DOF arm (Panda kinematics and limits, config/robots/panda_arm.urdf) under computed torque.
manipulator_sim:
  ros__parameters:
    urdf: robots/panda_arm.urdf
    mode: lockstep
    dt: 0.001
    publish_period: 0.001
    duration: 5.0
    wait_for_subscribers: 1             # the controller (the recorder: wait_for_recorder)
    wait_for_recorder: /recorder/status   # the bag starts with the run
    initial_positions: [0.1, 0.1, 0.0, -1.4, 0.0, 1.9, 0.8]
    mass_scale: [1.0]
computed_torque:
  ros__parameters:
    urdf: robots/panda_arm.urdf
    joints: [panda_joint1, panda_joint2, panda_joint3, panda_joint4, panda_joint5, panda_joint6,
             panda_joint7]
    kp: [100.0]                         # [1/s²]
    kd: [20.0]                          # [1/s]
    reference:
      type: sinusoid
      offset: [0.0, 0.2, 0.0, -1.5, 0.0, 1.8, 0.7]
      amplitude: [0.3]
      frequency: [0.3]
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
