# The general case over ROS: the lecture's Example 3 (config/models/example3.yaml), its law derived
# at start-up by model_controller, the same model integrated by model_sim, tracking a sinusoid.
# `fblin run model_example3` starts the three nodes below as separate processes; by hand:
# ros2 run fblin_ros <node> --ros-args --params-file model_example3.yaml
model_sim:
  ros__parameters:
    model: models/example3.yaml       # relative paths resolve in share/fblin_ros/config
    mode: lockstep                    # lockstep | realtime
    dt: 0.001                         # RK4 step [s]
    publish_period: 0.002             # state every 2 ms = the control rate
    duration: 5.0                     # sim time [s]; 0 runs until Ctrl-C
    wait_for_subscribers: 1             # the controller (the recorder: wait_for_recorder)
    wait_for_recorder: /recorder/status   # the bag starts with the run
    recorder_start_delay: 1.0         # [s] after the recorder's all-matched: the model controller's telemetry
    initial_state: [0.5, 0.0]         # x(0) = (x1, x2), off the reference on purpose
    model_parameters: []              # e.g. ["w=1.1"]: the simulated system differs from the model
model_controller:
  ros__parameters:
    model: models/example3.yaml
    poles: [-3.0, -4.0]               # closed-loop poles of e'' + k1 e' + k0 e = 0 [1/s]
    reference:
      type: sinusoid                  # sinusoid | setpoint
      offset: [0.0]                   # y_d = offset + amplitude sin(2 pi f t + phase)
      amplitude: [0.8]
      frequency: [0.3]                # [Hz]
      phase: [0.0]
    state_timeout: 0.5                # [s] of silence before the safe command
    safe_mode: zero                   # zero | equilibrium
    hold: predictive                  # held command: predictive | midpoint (the law half a period ahead) | zoh
recorder:
  ros__parameters:
    topics: [/state, /input, /model_controller/reference, /model_controller/error]
    types:
      - /state:std_msgs/msg/Float64MultiArray
      - /input:std_msgs/msg/Float64MultiArray
      - /model_controller/reference:std_msgs/msg/Float64MultiArray
      - /model_controller/error:std_msgs/msg/Float64MultiArray
    record_clock: true
    record_diagnostics: true
    # subscribe the lockstep state topic only once the controller's topics have matched, so the
    # sim (which waits for the recorder on /state) cannot start before every topic is recorded
    subscribe_last: [/state]
