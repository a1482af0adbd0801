# The link_faults relay: a faulty link on one topic (here the joint states of the two-link demo).
# Between a sim (or robot) and a controller by remapping:
#   link_faults --ros-args --params-file link_faults.yaml -r link_in:=joint_states -r link_out:=joint_states_faulty
#   computed_torque --ros-args --params-file two_link_computed_torque.yaml -r joint_states:=joint_states_faulty
# Every fault is off by default (a perfect link); the distributions are fblin_ros/faults.py's.
link_faults:
  ros__parameters:
    type: sensor_msgs/msg/JointState
    drop: 0.1                     # probability a message is lost
    burst_rate: 0.0               # burst outages per second (Poisson) [1/s]
    burst_length: 0.2             # each burst [s]
    outages: [2.0, 0.2]           # fixed outages: (start, length) pairs since the first message [s]
    delay: 0.002                  # fixed delay [s]
    jitter: 0.001                 # uniform on +-jitter (or normal sigma / exponential mean) [s]
    jitter_distribution: uniform  # uniform | normal | exponential
    jitter_reorders: false        # false: jitter keeps the order
    reorder: 0.0                  # probability a message swaps with the next
    duplicate: 0.0                # probability a message is sent twice
    noise_std: 0.0                # Gaussian noise on noise_fields
    noise_fields: [position]
    freeze_rate: 0.0              # frozen-sensor windows per second [1/s]
    freeze_length: 0.1            # [s]
    seed: 0
