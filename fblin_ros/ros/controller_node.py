"""The base of every controller node: state in, command out first, telemetry after.

NaN, malformed and stale states give a documented safe command and a diagnostic; gains that may
change at run time are re-validated (Hurwitz) and applied in one place. The command is the
controller's held command (its ``hold``, :mod:`fblin_ros.laws.hold`); a state after a gap longer
than ``max_gap`` holds the plain law, with a WARN (``hold_fallback``) and a throttled log.
"""
from __future__ import annotations

import math
import time
from collections.abc import Sequence
from typing import Any

import numpy as np
from rclpy.node import Node

from fblin_ros.params.common import CONTROLLER_NODE_PARAMS
from fblin_ros.params.spec import Param
from fblin_ros.ros.conversions import StateError
from fblin_ros.ros.diagnostics import ERROR, OK, WARN, DiagnosticsReporter
from fblin_ros.ros.params import Parameters
from fblin_ros.ros.qos import LATEST_QOS

__all__ = ["ControllerNode", "StateError"]


class ControllerNode(Node):
    """The thin adapter every controller node is: state in, command out, telemetry after.

    Subclasses set ``self.controller`` (a :class:`fblin_ros.laws.controller.Controller`) and
    implement :meth:`parse_state` (message → ``(t, x)``, raising :class:`StateError`),
    :meth:`publish_command` (publish ``u``), :meth:`publish_safe_command` (the documented command
    for a bad or stale state) and :meth:`publish_telemetry` (reference, error, ξ).

    Time is the state message's header stamp; the reference clock starts at the first valid
    state's stamp (``reference_time: relative``, the default) or at stamp 0 (``absolute``).
    A stale state — nothing valid for ``state_timeout`` seconds of wall time after the first one —
    gives the safe command at every watchdog tick and an ERROR diagnostic.
    """

    #: the node's :class:`fblin_ros.ros.telemetry.Telemetry` writer (None: the node overrides
    #: :meth:`publish_telemetry`, or publishes none)
    telemetry = None

    def __init__(self, name: str, state_type, state_topic: str, *, hardware_id: str = "",
                 extra_params: Sequence[Param] = (), **node_kwargs) -> None:
        super().__init__(name, **node_kwargs)
        self.controller = None
        self.params = Parameters(self, [*CONTROLLER_NODE_PARAMS, *extra_params],
                                 self._on_params_change)
        self.diag = DiagnosticsReporter(self, "controller", hardware_id,
                                        self.params["diagnostics_period"])
        self.t0: float | None = None
        self._telemetry_every = self.params["telemetry_every"]
        self._last_valid_wall = None
        self.n_rejected = 0
        self.n_updates = 0
        self.state_sub = self.create_subscription(state_type, state_topic, self._on_state,
                                                  LATEST_QOS)
        period = self.params["state_timeout"] / 2.0
        self._watchdog = self.create_timer(period, self._on_watchdog)

    # -- to implement -------------------------------------------------------------------------
    def parse_state(self, msg) -> tuple[float, np.ndarray]:
        raise NotImplementedError

    def publish_command(self, u: np.ndarray) -> None:
        raise NotImplementedError

    def publish_safe_command(self) -> None:
        """The controller's ``safe_command(safe_mode)`` for a bad or stale state."""
        self.publish_command(self.controller.safe_command(self.params.get("safe_mode")))

    def publish_telemetry(self, msg, t: float, ev) -> None:
        """Reference, error and compensator topics through :attr:`telemetry`, if set."""
        if self.telemetry is not None:
            self.telemetry.publish(msg.header.stamp, ev, self.controller.xi)

    def gains_from(self, values: dict[str, Any]):
        """The controller's gains from a candidate set of parameter values (``ValueError`` —
        ``GainError`` included — rejects a change); ``None`` when the node has no live gains."""
        return None

    # -- parameters ---------------------------------------------------------------------------
    def _on_params_change(self, values: dict[str, Any]) -> None:
        """Validate and apply gains that change at run time (a ValueError rejects the change)."""
        if self.controller is None:
            return  # still declaring: the builder validates the start-up values
        gains = self.gains_from(values)
        if gains is None:
            return
        self.controller.set_gains(gains)
        eig = np.linalg.eigvals(self.controller.closed_loop_matrix)
        self.get_logger().info(f"new gains; closed-loop eigenvalues "
                               f"{np.round(np.unique(eig), 4).tolist()}")

    def status_values(self, ev) -> tuple[int, str, dict[str, Any]]:
        """Diagnostic level, message and values for an evaluation; override to add more."""
        flags = ev.status
        bad = [k for k, v in flags.items() if isinstance(v, bool) and v]
        level = WARN if bad else OK
        msg = ("active: " + ", ".join(bad)) if bad else "tracking"
        return level, msg, {"updates": self.n_updates, "rejected_states": self.n_rejected,
                            **{k: v for k, v in flags.items()}}

    # -- the loop -----------------------------------------------------------------------------
    def _reject(self, reason: str, stamp=None) -> None:
        self.n_rejected += 1
        self.publish_safe_command()
        self.diag.report(ERROR, f"state rejected: {reason}", {"rejected_states": self.n_rejected},
                         stamp)
        self.get_logger().warning(f"state rejected, safe command sent: {reason}",
                                  throttle_duration_sec=1.0)

    def _on_state(self, msg) -> None:
        stamp = getattr(getattr(msg, "header", None), "stamp", None)
        try:
            t_abs, x = self.parse_state(msg)
            if not math.isfinite(x.sum()):  # a NaN or inf anywhere makes the sum non-finite
                raise StateError("the state has NaN or inf values")
            if not math.isfinite(t_abs):
                raise StateError("the state stamp is not finite")
        except StateError as exc:
            self._reject(str(exc), stamp)
            return
        if self.t0 is None:
            self.t0 = t_abs if self.params["reference_time"] == "relative" else 0.0
            self.controller.reset(t_abs - self.t0, x)
        t = t_abs - self.t0
        try:
            ev = self.controller.update(t, x)
        except (ValueError, ArithmeticError, np.linalg.LinAlgError) as exc:
            self._reject(f"the law failed: {exc}", stamp)
            return
        if not math.isfinite(ev.u.sum()):
            self._reject("the law returned a non-finite command", stamp)
            return
        self.publish_command(ev.u)  # first: telemetry must not delay the loop
        self._last_valid_wall = time.monotonic()
        self.n_updates += 1
        every = self._telemetry_every
        if every and self.n_updates % every == 0:
            self.publish_telemetry(msg, t, ev)
        if ev.status.get("hold_fallback"):
            self.get_logger().warning(
                f"a gap of more than max_gap = {self.controller.max_gap:g} s between states: "
                "the plain law is held (zoh) for this state", throttle_duration_sec=1.0)
        changed = self._flags_changed(ev)  # a flag raised or cleared is reported at once
        if changed or self.diag.due():
            level, text, values = self.status_values(ev)
            self.diag.report(level, text, values, stamp)

    def _flags_changed(self, ev) -> bool:
        flags = tuple(k for k, v in ev.status.items() if isinstance(v, bool) and v)
        changed = flags != getattr(self, "_flags", ())
        self._flags = flags
        return changed

    def _on_watchdog(self) -> None:
        if self._last_valid_wall is None:
            self.diag.report(WARN, "waiting for the first state", {"updates": 0})
            return
        silent = time.monotonic() - self._last_valid_wall
        if silent > self.params["state_timeout"]:
            self.publish_safe_command()
            self.diag.report(ERROR, f"stale state: nothing valid for {silent:.2f} s, safe "
                             "command sent", {"seconds_since_state": silent})
