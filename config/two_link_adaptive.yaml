# Adaptive computed torque (Slotine–Li) on the lecture's two-link arm whose model is wrong: the
# simulated links are 30 % heavier than the URDF and carry a 1 kg payload the controller does
# not know. Plain computed torque on this model tracks to ~0.5 rad; the adaptive loop's
# estimate (published on /computed_torque/xi and recorded) converges and the error falls below
# 1e-3 rad within seconds (docs/identification.md).
#   fblin run config/two_link_adaptive.yaml
manipulator_sim:
  ros__parameters:
    urdf: robots/two_link.urdf
    mode: lockstep
    dt: 0.001
    publish_period: 0.001
    duration: 12.0
    wait_for_subscribers: 1
    wait_for_recorder: /recorder/status
    initial_positions: [0.3, 0.4]       # q_d(0) [rad] of the reference below
    initial_velocities: [0.6283185, 0.7539822]   # q̇_d(0) [rad/s]: starting on the reference
    mass_scale: [1.3]                   # the model error: links 30 % heavier
    payload:                            # ... and a load the controller does not know
      link: link2
      mass: 1.0                         # [kg]
      com: [0.0, 0.0, 0.1]              # [m], in link2's frame
      inertia: [0.001, 0.0, 0.001, 0.0, 0.0, 0.001]   # about the com [kg·m²]
computed_torque:
  ros__parameters:
    urdf: robots/two_link.urdf
    joints: [joint1, joint2]
    natural_frequency: [8.0]            # what plain CT would run (adaptive.enabled: false)
    damping: [1.0]
    reference:
      type: sinusoid
      offset: [0.3, 0.4]                # [rad]
      amplitude: [0.4, 0.3]             # [rad]
      frequency: [0.25, 0.4]            # [Hz]
    hold: zoh                           # the adaptive law holds its command zoh
    adaptive:
      enabled: true
      rate: 15.0                        # Λ = 15 1/s, K_D = 15·M_ii(q_d(0))
      gamma: [5.0]                      # Γ_b = 5 (TᵀT)⁻¹ per body
      gamma_friction: 5.0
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
