"""Every topic name of the loops and their message types, defined once
(docs/architecture.md "Topic contracts").

Nodes create their publishers and subscriptions with these names (relative, so a namespace or a
remap moves them); ``fblin run``, the benchmarks and the bag analysis' loop contracts import them.
Types are spelled as rosbag2 stores them (``pkg/msg/Type``). Importing this module needs no ROS.
"""
from __future__ import annotations

# -- the loop contracts: state in (from sim or robot), command out (from the controller) ---------
JOINT_STATES = "joint_states"                   # sensor_msgs/msg/JointState
EFFORT_COMMANDS = "effort_controller/commands"  # std_msgs/msg/Float64MultiArray
JOINT_TRAJECTORY = "joint_trajectory"           # trajectory_msgs/msg/JointTrajectory (in)
ODOM = "odom"                                   # nav_msgs/msg/Odometry
CMD_VEL = "cmd_vel"                             # geometry_msgs/msg/Twist | TwistStamped
PATH = "path"                                   # nav_msgs/msg/Path (unicycle reference)
CMD_WRENCH = "cmd_wrench"                       # geometry_msgs/msg/WrenchStamped
WAYPOINTS = "waypoints"                         # nav_msgs/msg/Path (UAV min-snap reference)
STATE = "state"                                 # std_msgs/msg/Float64MultiArray (general model)
INPUT = "input"                                 # std_msgs/msg/Float64MultiArray (general model)

RUN_END = "run_end"                             # std_msgs/msg/Header: the sim ended its run
#                                                 (stamp: its last state's; frame_id: why)
#: the message of the sim's /diagnostics status at a normal end of its run (what an analysis
#: tells a normal end from a lost link by)
RUN_END_STATUS = "run finished"

#: advertised (never published) by a lockstep sim: a controller that sees a publisher of it on
#: the graph sends no fill-ins (a lockstep sim paused by its recorder has lost no state)
LOCKSTEP = "lockstep"                           # std_msgs/msg/Empty

LINK_IN = "link_in"                             # the link_faults relay: in (remap onto the topic)
LINK_OUT = "link_out"                           # and out (remap the consumer onto it)

# -- controller telemetry (in the node's namespace: /<controller>/reference, ...) ---------------
REFERENCE = "~/reference"
ERROR = "~/error"
XI = "~/xi"
COMPENSATOR = "~/compensator"                   # the model controller's ξ (stamped array)
STATE_AGE = "~/state_age"                       # sensor_msgs/TimeReference: stamp, received

# -- graph-wide -------------------------------------------------------------------------------------
DIAGNOSTICS = "/diagnostics"
CLOCK = "/clock"
ROSOUT = "/rosout"
PARAMETER_EVENTS = "/parameter_events"
RECORDER_STATUS = "~/status"                    # the recorder's own status (/recorder/status)

# -- message types, as a bag names them -----------------------------------------------------------
JOINT_STATE_TYPE = "sensor_msgs/msg/JointState"
FLOAT_ARRAY_TYPE = "std_msgs/msg/Float64MultiArray"
JOINT_TRAJECTORY_TYPE = "trajectory_msgs/msg/JointTrajectory"
ODOMETRY_TYPE = "nav_msgs/msg/Odometry"
PATH_TYPE = "nav_msgs/msg/Path"
TWIST_TYPE = "geometry_msgs/msg/Twist"
TWIST_STAMPED_TYPE = "geometry_msgs/msg/TwistStamped"
WRENCH_STAMPED_TYPE = "geometry_msgs/msg/WrenchStamped"
DIAGNOSTIC_ARRAY_TYPE = "diagnostic_msgs/msg/DiagnosticArray"
CLOCK_TYPE = "rosgraph_msgs/msg/Clock"
TIME_REFERENCE_TYPE = "sensor_msgs/msg/TimeReference"

#: loop → (state topic, state type), (command topic, command types): what a bag of that loop holds
#: (the planar UAV and the quadrotor share their topics: the controller's name tells them apart)
LOOPS = {
    "manipulator": ((JOINT_STATES, JOINT_STATE_TYPE), (EFFORT_COMMANDS, (FLOAT_ARRAY_TYPE,))),
    "unicycle": ((ODOM, ODOMETRY_TYPE), (CMD_VEL, (TWIST_TYPE, TWIST_STAMPED_TYPE))),
    "planar_uav": ((ODOM, ODOMETRY_TYPE), (CMD_WRENCH, (WRENCH_STAMPED_TYPE,))),
    "quadrotor": ((ODOM, ODOMETRY_TYPE), (CMD_WRENCH, (WRENCH_STAMPED_TYPE,))),
    "model": ((STATE, FLOAT_ARRAY_TYPE), (INPUT, (FLOAT_ARRAY_TYPE,))),
}
