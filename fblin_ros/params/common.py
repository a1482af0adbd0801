"""The parameters every controller node and every sim node has, beside their own."""
from __future__ import annotations

from fblin_ros.params.spec import Param, one_of

#: every controller node (:class:`fblin_ros.ros.controller_node.ControllerNode`)
CONTROLLER_NODE_PARAMS = (
    Param("state_timeout", 0.5, "seconds without a valid state before the safe command is sent "
          "[s]", minimum=1e-3),
    Param("reference_time", "relative", "'relative': reference t = stamp − first stamp; "
          "'absolute': reference t = stamp", kind="string", check=one_of("relative", "absolute")),
    Param("diagnostics_period", 0.2, "seconds between /diagnostics messages when nothing "
          "changes [s]", minimum=0.0),
    Param("telemetry_every", 1, "publish the reference/error/ξ telemetry every N-th control step "
          "(1: every step, 0: never)", kind="int", minimum=0),
)

#: every sim node (:class:`fblin_ros.ros.sim_node.SimNode`)
SIM_NODE_PARAMS = (
    Param("mode", "lockstep", "'lockstep' (deterministic, as fast as possible) or 'realtime' "
          "(wall clock, zero-order hold)", kind="string", check=one_of("lockstep", "realtime")),
    Param("dt", 0.001, "integrator step (RK4) [s]", minimum=1e-6, maximum=1.0),
    Param("publish_period", 0.001, "state publication period, a multiple of dt [s]",
          minimum=1e-6),
    Param("duration", 0.0, "sim time after which the node exits; 0 runs until stopped [s]",
          minimum=0.0),
    Param("wait_for_subscribers", 1, "lockstep: state-topic subscribers to wait for before the "
          "first step (controller, recorder, ...)", kind="int", minimum=0),
    Param("lockstep_timeout", 1.0, "lockstep: republish an unanswered state after [s]",
          minimum=1e-3),
    Param("start_delay", 0.5, "lockstep: wait this long after the peers appear, so every "
          "subscription (the recorder's too) is matched before the first state [s]", minimum=0.0),
    Param("wait_for_recorder", "", "lockstep: a recorder's status topic (e.g. /recorder/status); "
          "the first state waits until it reports every publisher matched, so the bag starts "
          "with the run, and stepping pauses while it lags more than recorder_max_lag states "
          "behind. Empty: do not wait", kind="string"),
    Param("recorder_max_lag", 200, "lockstep: states the recorder may lag behind", kind="int",
          minimum=1),
    Param("start_timeout", 30.0, "lockstep: give up waiting for peers after [s]; 0 waits forever",
          minimum=0.0),
    Param("noise_std", 0.0, "std. dev. of Gaussian noise added to published states", minimum=0.0),
    Param("seed", 0, "seed of the measurement noise", kind="int"),
)
