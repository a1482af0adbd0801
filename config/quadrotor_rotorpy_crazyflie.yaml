# The quadrotor law flying rotorpy's Crazyflie behind quadrotor_sim (dynamics: rotorpy): rotorpy's
# own Multirotor with its defaults on (rotor drag and induced inflow, 72 ms motor lag), stepped
# with its own integrator, the cmd_wrench held over each 10 ms. The controller's model is the
# Crazyflie (fblin_ros.plants.rotorpy_quadrotor.vehicle_params): rotorpy's mass and inertia,
# its rotor drag linearized at hover (Q51d)-(Q53d), its motor lag led (QL), and a disturbance
# observer (QD) for what the linearization leaves. `fblin run config/quadrotor_rotorpy_crazyflie.yaml`
# (rotorpy must be installed: pip install rotorpy==3.0.0, in the test extra).
quadrotor_sim:
  ros__parameters:
    mode: lockstep              # lockstep (deterministic) | realtime (wall clock)
    dynamics: rotorpy           # rotorpy's Multirotor; the vehicle parameters are rotorpy's
    rotorpy_vehicle: crazyflie
    rotorpy_aero: true          # rotorpy's rotor drag and induced inflow (its default)
    dt: 0.002                   # rotorpy steps [s], the command held over publish_period
    publish_period: 0.01        # odometry every 10 ms of sim time: 100 Hz [s]
    duration: 8.0               # [s]
    wait_for_subscribers: 1
    wait_for_recorder: /recorder/status
    initial_command: hover
    start_on_reference: true    # on the flat state of the reference below, at t = 0
    reference:                  # keep equal to the controller's reference
      type: circle
      center: [0.0, 0.0, 1.0]
      radius: 1.0
      omega: 1.2566370614359172   # 0.2 Hz
      yaw_mode: fixed
    odom_frame: odom
    base_frame: base_link

quadrotor_controller:
  ros__parameters:
    mass: 0.03                  # rotorpy's crazyflie_params [kg]
    inertia: [1.43e-05, 0.0, 0.0, 0.0, 1.43e-05, 0.0, 0.0, 0.0, 2.89e-05]   # [kg·m²]
    gravity: 9.81
    thrust_max: 0.575           # 4 k_eta w_max² [N]
    torque_max: [0.0087416, 0.0087416, 0.00975]   # what the rotors reach [N·m]
    drag: [0.0073335, 0.0073335, 0.0054036]       # diag(k_d, k_d, k_z) · 4 w_hover [N·s/m]
    motor_time_constant: 0.072  # rotorpy's tau_m [s]: the command leads it
    observer_poles: [-12.0, -15.0, -18.0]         # the ramp disturbance observer [1/s]
    poles: [-6.0, -7.0, -8.0, -9.0]
    yaw_poles: [-8.0, -9.0]
    thrust_min: 0.014715        # 0.05 m g [N]
    tilt_max: 1.4
    refuse_infeasible: true
    safe_mode: hover
    hold: predictive
    state_timeout: 0.5
    base_frame: base_link
    reference:
      type: circle
      center: [0.0, 0.0, 1.0]
      radius: 1.0
      omega: 1.2566370614359172
      yaw_mode: fixed

recorder:
  ros__parameters:
    topics: [odom, cmd_wrench, /quadrotor_controller/reference, /quadrotor_controller/error,
             /quadrotor_controller/xi]
    record_clock: true
    record_diagnostics: true
