"""The parameters every controller node and every sim node has, beside their own, and the hold
parameters of every controller that predicts with a model (:data:`HOLD_PARAMS`)."""
from __future__ import annotations

from collections.abc import Mapping
from typing import Any

from fblin_ros.laws.hold import HOLD_MODES, STAGES, HoldConfig
from fblin_ros.params.spec import Param, one_of

#: every controller and sim node: applied by :func:`fblin_ros.ros.runner.run`
REALTIME_PRIORITY = Param(
    "realtime_priority", 0, "SCHED_FIFO priority (1-99) for every thread of the node's process, "
    "DDS threads included, as ros2_control's controller_manager runs its loop (needs "
    "CAP_SYS_NICE or an rtprio limit, e.g. ulimit -r; else a WARN and normal priority); 0: "
    "normal scheduling", kind="int", minimum=0, maximum=99)

#: every controller node (:class:`fblin_ros.ros.controller_node.ControllerNode`)
CONTROLLER_NODE_PARAMS = (
    REALTIME_PRIORITY,
    Param("state_timeout", 0.5, "seconds without a valid state before the safe command is sent "
          "[s]", minimum=1e-3),
    Param("reference_time", "relative", "'relative': reference t = stamp − first stamp; "
          "'absolute': reference t = stamp", kind="string", check=one_of("relative", "absolute")),
    Param("diagnostics_period", 0.2, "seconds between /diagnostics messages when nothing "
          "changes [s]", minimum=0.0),
    Param("message_io", "cdr", "'cdr': the loop's messages as CDR bytes where the node has a "
          "CDR path — the same bytes on the wire, without an rclpy message's conversion (the "
          "computed-torque node reads joint_states so and writes its command, telemetry and "
          "state age so; the other joint-space and mobile controllers write their telemetry and "
          "state age so); 'rclpy': rclpy messages throughout", kind="string",
          check=one_of("cdr", "rclpy")),
    Param("first_command_wait", 0.5, "the first command after a start (or a stamp reset) "
          "waits at most this long for this node's graph to show a reader of the command topic "
          "in the participant that sends the states — a command sent before the writer matched "
          "that reader is lost, and a lockstep sim republishes its state and gets it twice; "
          "behind a relay (no such reader) the wait runs out and the command goes; 0: at once "
          "[s]", minimum=0.0),
    Param("telemetry_every", 1, "publish the reference/error/ξ telemetry every N-th control step "
          "(1: every step, 0: never)", kind="int", minimum=0),
    Param("safe_period", 0.0, "while the state is stale, send the safe command again every "
          "this long [s]; 0: state_timeout/2. Short (e.g. 0.002) on a realtime robot when the "
          "safe command changes with time (computed torque's hold brakes open loop: refreshed "
          "every 2 ms it stops the arm, every 0.25 s the arm coasts); keep the default with a "
          "lockstep sim, which takes a stray command, while paused, for its next state's answer",
          minimum=0.0),
    Param("stamp_reset", 0.5, "a state stamped this far or further behind the newest one is a "
          "clock reset (sim restart, bag looped): the reference clock and the compensators "
          "restart, with a WARN; a smaller step back is an out-of-order state, dropped and counted "
          "[s]", minimum=1e-6),
    Param("delay_compensation", "none", "'none': act on the state as received; 'predict': "
          "predict it forward by its age (node clock now − header stamp; use_sim_time for a "
          "sim's stamps) with the controller's model under the commands sent meanwhile",
          kind="string", check=one_of("none", "predict")),
    Param("delay_grid", "sample", "delay_compensation predict: the horizon in whole state "
          "periods, as a sampled plant takes commands, from the median of the last 15 ages — "
          "'sample': rounded down (a plant that integrates each period with the newest command: "
          "fblin_ros's sims); 'next_sample': rounded up (a driver that latches the command at "
          "its next cycle); 'none': each state's age itself", kind="string",
          check=one_of("sample", "next_sample", "none")),
    Param("max_state_age", 0.1, "delay_compensation predict: an older state is acted on as "
          "received and reported (the stamps are not on this node's clock, or the link is lost) "
          "[s]", minimum=1e-6),
    Param("control_period", 0.001, "the state period the controller is designed for [s]: at "
          "start-up the gains are refused unless the sampled loop with the hold in use holds "
          "them at this period (spectral radius < 1), and a live gain change is checked at this "
          "and the measured period; 0: the start-up check is skipped", minimum=0.0),
    Param("timing_probe", 0.2, "at start-up, until the first state, a steady timer at "
          "control_period for this long measures whether this machine wakes the node on time: "
          "more than 0.5 % of its ticks late by over half a period is a WARN (the machine "
          "cannot hold the loop at this priority: realtime_priority, or fewer processes), else "
          "an INFO with the figures [s]; 0: off", minimum=0.0),
    Param("fill_in", 1, "realtime links: when no state has come 1.1 periods after the last "
          "one, command for the state the model predicts one period on under the command held "
          "(dead reckoning, fblin_ros.laws.fill_in), then every period, up to this many in a "
          "row; 0: off. By default (not given) only where the hold predicts with the "
          "controller's model (a zoh hold: none) and while the link is realtime: the states "
          "arrive on the wall clock at their stamps' period (within 20 %), so states sent by "
          "hand or a lockstep sim get none. Given, on any link. Never while a lockstep sim is "
          "on the graph (it advertises 'lockstep'): one paused by its recorder has lost "
          "nothing. Proven where the model is the plant's (computed torque on the robot's own "
          "URDF); set 0 for a plant far from its model", kind="int", minimum=0),
)

#: every sim node (:class:`fblin_ros.ros.sim_node.SimNode`)
SIM_NODE_PARAMS = (
    REALTIME_PRIORITY,
    Param("mode", "lockstep", "'lockstep' (deterministic, as fast as possible) or 'realtime' "
          "(wall clock, zero-order hold)", kind="string", check=one_of("lockstep", "realtime")),
    Param("dt", 0.001, "integrator step (RK4) [s]", minimum=1e-6, maximum=1.0),
    Param("publish_period", 0.001, "state publication period, a multiple of dt [s]",
          minimum=1e-6),
    Param("duration", 0.0, "sim time after which the node exits, counted from the first "
          "controlled step (realtime waits for a command first); 0 runs until stopped [s]",
          minimum=0.0),
    Param("wait_for_subscribers", 1, "lockstep: state-topic subscribers to wait for before the "
          "first step (controller, recorder, ...)", kind="int", minimum=0),
    Param("lockstep_timeout", 1.0, "lockstep: republish an unanswered state after [s]",
          minimum=1e-3),
    Param("start_delay", 0.5, "lockstep without wait_for_recorder: wait this long after the "
          "peers appear, so every subscription (a recorder's too) is matched before the first "
          "state [s]", minimum=0.0),
    Param("recorder_start_delay", 0.05, "lockstep with wait_for_recorder: wait this long after "
          "the peers appear and the recorder reports every publisher matched [s]. The "
          "controller's own command writer is not covered by that report: our controllers hold "
          "their first command until their graph shows the sim's command reader "
          "(first_command_wait), and the recorder subscribes its 'types' topics transient local "
          "from the start (types_durability), so a short delay loses no step; raise it for a "
          "controller of your own without such a wait", minimum=0.0),
    Param("wait_for_recorder", "", "lockstep and realtime: a recorder's status topic (e.g. "
          "/recorder/status); the first (lockstep) or first controlled (realtime) step waits "
          "until it reports every publisher matched, so the bag starts with the run, and "
          "lockstep stepping pauses while it lags more than recorder_max_lag states behind. "
          "Empty: do not wait", kind="string"),
    Param("recorder_max_lag", 200, "lockstep: states the recorder may lag behind", kind="int",
          minimum=1),
    Param("start_timeout", 30.0, "lockstep: give up waiting for peers after [s]; 0 waits forever",
          minimum=0.0),
    Param("wait_for_command", True, "realtime: hold the initial state (published every "
          "publish_period, stamped with the running sim time) until the first valid command "
          "and, with wait_for_recorder, the recorder's 'every publisher matched'; then the "
          "plant starts. false: integrate from the start, holding the initial command",
          kind="bool"),
    Param("command_timeout", 0.2, "realtime: seconds without a valid command after which the "
          "sim applies its safe_action (reported on /diagnostics) until commands return; 0: "
          "hold the last command forever [s]", minimum=0.0),
    Param("noise_std", 0.0, "std. dev. of Gaussian noise added to published states", minimum=0.0),
    Param("stamp_clock", "sim", "'sim': states and /clock stamped with sim time from 0; "
          "'system': with the system clock's time at the start plus sim time, as a robot "
          "driver stamps (a controller on the system clock then measures each state's age)",
          kind="string", check=one_of("sim", "system")),
    Param("seed", 0, "seed of the measurement noise", kind="int"),
)


def _stages(v) -> None:
    if v not in STAGES:
        raise ValueError(f"must be one of {list(STAGES)} (Euler, midpoint method, RK4), got {v}")


_HOLD = HoldConfig()  # the law's defaults
#: how a controller holds its command between states (:mod:`fblin_ros.laws.hold`); a controller
#: that predicts with its model lists these in its spec and builds with :func:`hold_from`
HOLD_PARAMS = (
    Param("hold", _HOLD.mode, "command held until the next state: predictive (the law half a "
          "period ahead of the closed loop predicted with the controller's model; O(T²) "
          "sampled error) | midpoint (half a period ahead of the plain command's open loop; "
          "O(T²)) | zoh (the plain law; O(T)). T is measured from the state stamps",
          kind="string", check=one_of(*HOLD_MODES)),
    Param("max_gap", _HOLD.max_gap, "a stamp interval longer than this is a gap [s]: that update "
          "holds the plain law and warns hold_fallback (the unicycle also restarts ξ); longer "
          "intervals never enter the measured period", minimum=1e-6),
    Param("hold_stages", _HOLD.stages, "Runge–Kutta stages of the prediction over half a period: "
          "1 (Euler) | 2 (midpoint method) | 4 (RK4)", kind="int", check=_stages),
    Param("hold_correction", _HOLD.correction, "weight of the newest interval's residual in the "
          "model correction the prediction adds (0: the model alone, 1: the last residual)",
          minimum=0.0, maximum=1.0),
    Param("hold_refine", _HOLD.refine, "predictive, static laws: hold the continuous command at "
          "the instant θT (θ = 1/2 − O(T), from the gains) that leaves the steady output error "
          "unchanged to first order, instead of at T/2", kind="bool"),
)

#: a controller whose law can cancel its model's error in the held command (computed torque)
#: lists this beside :data:`HOLD_PARAMS`
HOLD_CANCEL = Param(
    "hold_cancel", _HOLD.cancel, "predictive: cancel the model's error in the command — the "
    "robot's departure from the model's one-period prediction, measured at every state, "
    "removed as u − M̂(q) d̂ (a disturbance observer; hold_correction its weight c, 1 "
    "recommended; stable while the model's inertia is under 2/c times the robot's). For clean "
    "joint states: its noise is the velocity noise over the period",
    kind="bool")


def hold_from(values: Mapping[str, Any]) -> HoldConfig:
    """The :class:`~fblin_ros.laws.hold.HoldConfig` of resolved :data:`HOLD_PARAMS` values (and
    :data:`HOLD_CANCEL`'s, where the spec has it)."""
    return HoldConfig(mode=values["hold"], max_gap=values["max_gap"],
                      stages=values["hold_stages"], correction=values["hold_correction"],
                      refine=values["hold_refine"], cancel=values.get("hold_cancel", False))
