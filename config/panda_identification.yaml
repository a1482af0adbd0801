# An identification run (fblin identify): the 7-DOF arm of config/robots/panda_arm.urdf follows a
# 20 s exciting trajectory (two periods of a 0.1 Hz, 5-harmonic Fourier series per joint) under
# computed torque on its URDF, while the simulated arm is not its URDF: every link 30 % heavier
# and a 1 kg payload on the flange the controller does not know.
#   fblin run config/panda_identification.yaml
#   fblin identify bags/<run>          # writes bags/<run>/identified.urdf and the report
# Then point computed_torque's urdf at the identified URDF. The seed is the best-conditioned of
# 12 (fblin_ros.identify.excitation.design_excitation), within 70 % of the velocity limits.
manipulator_sim:
  ros__parameters:
    urdf: robots/panda_arm.urdf
    mode: lockstep
    dt: 0.001
    publish_period: 0.001
    duration: 20.0
    wait_for_subscribers: 1
    wait_for_recorder: /recorder/status
    # q_d(0) of the excitation below (it starts at rest there): a start elsewhere saturates
    initial_positions: [0.5153, 0.4108, -1.1967, -2.3794, 1.1104, 1.1143, -0.8632]
    mass_scale: [1.3]                  # the model error: links 30 % heavier
    payload:                           # ... and a load the controller does not know
      link: panda_link7
      mass: 1.0                        # [kg]
      com: [0.0, 0.0, 0.1]             # [m], in panda_link7's frame
      inertia: [0.001, 0.0, 0.001, 0.0, 0.0, 0.001]   # about the com [kg·m²]
computed_torque:
  ros__parameters:
    urdf: robots/panda_arm.urdf
    natural_frequency: [20.0]          # [rad/s]: stiff, the model error stays small
    damping: [0.9]
    hold: zoh
    reference:
      type: excitation
      offset: [0.0, 0.0, 0.0, -1.571, 0.0, 1.868, 0.0]   # the centre of the motion [rad]
      amplitude: [1.2, 1.2, 1.2, 1.051, 1.2, 1.2, 1.2]   # half-span per joint [rad]
      frequency: [0.1]                 # base frequency [Hz]: the period is 10 s
      harmonics: 5
      seed: 6
recorder:
  ros__parameters:
    topics: [/joint_states, /effort_controller/commands, /computed_torque/reference,
             /computed_torque/error]
    types:
      - /joint_states:sensor_msgs/msg/JointState
      - /effort_controller/commands:std_msgs/msg/Float64MultiArray
      - /computed_torque/reference:trajectory_msgs/msg/JointTrajectory
      - /computed_torque/error:sensor_msgs/msg/JointState
    record_clock: true
    record_diagnostics: true
