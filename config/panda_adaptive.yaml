# Adaptive computed torque (Slotine–Li) on the 7-DOF arm of config/robots/panda_arm.urdf whose
# model is wrong: the simulated links are 30 % heavier than the URDF and a 1 kg payload sits on
# the flange, unknown to the controller. Plain computed torque on this model (kp 100, kd 20)
# tracks to 0.13–0.27 rad; the adaptive loop's estimate (on /computed_torque/xi, recorded)
# converges and the error falls below 1e-3 rad (docs/identification.md).
#   fblin run config/panda_adaptive.yaml
manipulator_sim:
  ros__parameters:
    urdf: robots/panda_arm.urdf
    mode: lockstep
    dt: 0.001
    publish_period: 0.001
    duration: 12.0
    wait_for_subscribers: 1
    wait_for_recorder: /recorder/status
    # q_d(0), q̇_d(0) of the reference below: starting on it
    initial_positions: [0.0, 0.2, 0.0, -1.5, 0.0, 1.8, 0.7]
    initial_velocities: [0.5654867, 0.5654867, 0.5654867, 0.5654867, 0.5654867, 0.5654867,
                         0.5654867]
    mass_scale: [1.3]                  # the model error: links 30 % heavier
    payload:                           # ... and a load the controller does not know
      link: panda_link7
      mass: 1.0                        # [kg]
      com: [0.0, 0.0, 0.1]             # [m], in panda_link7's frame
      inertia: [0.001, 0.0, 0.001, 0.0, 0.0, 0.001]   # about the com [kg·m²]
computed_torque:
  ros__parameters:
    urdf: robots/panda_arm.urdf
    joints: [panda_joint1, panda_joint2, panda_joint3, panda_joint4, panda_joint5, panda_joint6,
             panda_joint7]
    kp: [100.0]                        # what plain CT would run (adaptive.enabled: false)
    kd: [20.0]
    reference:
      type: sinusoid
      offset: [0.0, 0.2, 0.0, -1.5, 0.0, 1.8, 0.7]
      amplitude: [0.3]
      frequency: [0.3]
    hold: zoh                          # the adaptive law holds its command zoh
    adaptive:
      enabled: true
      rate: 15.0                       # Λ = 15 1/s
      # K_D = 15·M(q_d(0)), the full matrix: with the diagonal 15·M_ii the light wrist, coupled
      # through M, makes K = M⁻¹K_D reach 236× the rate on this reference, and the sampled-gain
      # check refuses it at 1 ms (rate 8 would hold); with the matrix K stays within 7.7×
      kd_shape: mass
      gamma: [20.0]                    # Γ_b = 20 (TᵀT)⁻¹ per body
      gamma_friction: 20.0
      friction: viscous
      bound: 10.0
recorder:
  ros__parameters:
    topics: [/joint_states, /effort_controller/commands, /computed_torque/reference,
             /computed_torque/error, /computed_torque/xi]
    types:
      - /joint_states:sensor_msgs/msg/JointState
      - /effort_controller/commands:std_msgs/msg/Float64MultiArray
      - /computed_torque/reference:trajectory_msgs/msg/JointTrajectory
      - /computed_torque/error:sensor_msgs/msg/JointState
      - /computed_torque/xi:sensor_msgs/msg/JointState
    record_clock: true
    record_diagnostics: true
