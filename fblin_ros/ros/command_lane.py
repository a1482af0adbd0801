"""The computed-torque node's steady state in one compiled call, from the state's CDR bytes to
the command's (issue 12, ``compiled_callback``).

In one process the command's round trip waits for everything the state callback does before
its publish; in Python that was the reading of the bytes, the checks, the stamp's order, the
clock and the state age, the predictive hold's bookkeeping around the kernel and the
``Evaluation``\\ s — ~40 µs in the running loop, for ~3 µs of arithmetic. The lane does that part
in one call of the controller's kernel (``lane_step`` in ``fblin_ros/laws/_kernels.c``): the
JointState in the layout the node's reader cached, the finite checks, the stamp newer than the
newest, the law (7), (10), the hold's period estimate, model correction, closed-form flow, the
law there and the blend, and the command's bytes, the same operations in the same order as the
Python path (bit for bit, ``test_command_lane.py``). The node publishes the bytes; the
bookkeeping — the stamp statistics, the hold's and the controller's state for the next state,
the ``Evaluation`` for telemetry — runs after the publish with the rest of the state's deferred
work (:meth:`CommandLane.commit`), and then arms the lane for the next state
(:meth:`CommandLane.arm`).

The Python path (:meth:`fblin_ros.ros.controller_node.ControllerNode._on_state`) stays the
readable version and takes every state the lane does not: the first states, a new layout, a
duplicate, late or reset stamp, a gap, a NaN, a saturated command, a period whose flow or hold
instant is not cached yet, any setter of the controller since the arming (the kernel's version),
and every configuration the lane does not run — a reference the kernel does not evaluate or one
being clipped, the ``midpoint`` hold, delay compensation, fill-in, simulated time, rclpy
messages (:meth:`CommandLane.why_not`: the start-up log says which runs). The reason of each
state it handed back is counted (:attr:`CommandLane.handed_back`).
"""
from __future__ import annotations

import numpy as np
from rclpy.clock import ClockType

from fblin_ros.laws.computed_torque import _EMPTY, _UNSATURATED, computed_torque
from fblin_ros.laws.controller import Evaluation

#: lane_step's reason codes (``_kernels.c``), in order from 1
REASONS = ("unarmed", "layout", "not finite", "not newer", "gap", "no reference", "saturated",
           "period moved", "command not finite")
#: the armed state's scalars before the period's intervals (``L_WIN`` in ``_kernels.c``), and
#: the most intervals it holds (``L_WIN_CAP``)
_SCALARS, _WINDOW_CAP = 15, 32


class CommandLane:
    """The compiled steady state of a :class:`~fblin_ros.ros.computed_torque_node.
    ComputedTorqueNode` (module docstring); build it with :meth:`for_node`."""

    def __init__(self, node, kernel) -> None:
        self.node = node
        self.kernel = kernel
        #: lane_step itself: the node calls it with the state's bytes
        self.step = kernel.lane_step
        self.n = kernel.n
        #: states commanded by the lane, and those it handed to the Python path by reason
        self.steps = 0
        self.handed_back = dict.fromkeys(REASONS, 0)
        self._layout = None
        self._stepped = False  # the last state was the lane's: the kernel advanced its copy
        self._block = np.zeros(_SCALARS + _WINDOW_CAP + 6 * self.n)
        order = node.command_order
        ctl = node.controller
        angles = ctl._hold.predictor.angles if ctl._hold is not None else ()
        prefix = node._cmd_cdr.fill([0.0] * self.n)[:-8 * self.n]
        kernel.lane_setup(prefix, list(range(self.n)) if order is None else list(order),
                          list(angles))

    @classmethod
    def for_node(cls, node) -> tuple[CommandLane | None, str]:
        """``(lane, "")`` for a node whose configuration the lane runs, else ``(None, why
        not)``."""
        ctl = node.controller
        kernel = ctl._kernel
        why = (
            "compiled_callback: false" if not node.params["compiled_callback"] else
            "message_io: rclpy" if not node.raw_state else
            f"no kernel ({ctl.compiled_reason})" if kernel is None else
            "delay_compensation: predict" if node._compensator is not None else
            "fill_in" if node._fill is not None else
            f"hold: {ctl.hold}" if ctl.hold not in ("zoh", "predictive") else "")
        return (None, why) if why else (cls(node, kernel), "")

    def why_not(self) -> str:
        """Why the next state cannot be the lane's (``""``: it can)."""
        node, ctl = self.node, self.node.controller
        clock = node.get_clock()
        return (
            "the controller's kernel changed" if ctl._kernel is not self.kernel else
            "a reference the kernel does not evaluate, or clipped"
            if ctl._clip or not ctl._sinusoid or ctl.law is not computed_torque else
            "no state yet" if node.t0 is None or node.stamps.newest is None
            or ctl.t_last is None else
            "the first command waits for the state sender" if not node._peer_heard else
            "simulated time" if clock.clock_type == ClockType.ROS_TIME
            and clock.ros_time_is_active else "")

    def arm(self) -> None:
        """The node's and the hold's state for the next state, given to the kernel (after the
        last state's deferred work); disarmed where :meth:`why_not` or the hold says no. After
        the lane's own step the kernel has advanced its copy itself (``lane_advance``): only
        the model's rate at the held state, which ``Hold.finish`` has just computed, is given."""
        kernel = self.kernel
        if self._stepped:
            self._stepped = False
            hold = self.node.controller._hold
            if hold is None or hold.config.correction <= 0.0:
                return  # armed by the step
            if hold._rate_mid is not None and kernel.lane_rate(hold._rate_mid):
                return
        if self.why_not() or not self._set_layout():
            kernel.lane_disarm()
            return
        node, ctl = self.node, self.node.controller
        n, b = self.n, self._block
        hold = ctl._hold
        b[:_SCALARS] = 0.0
        b[0:3] = node.t0, node.stamps.newest, ctl.t_last
        b[5] = ctl.hold_config.max_gap
        b[14] = 1.0
        if hold is not None:
            values = hold.lane_values()
            flow = ctl.__dict__.get("_flow_key")
            instant = hold._instant_key
            if (values is None or flow is None or flow[0] is not ctl.gains
                    or (hold._refine and (instant is None or instant[0] is not ctl.gains))):
                kernel.lane_disarm()  # the Python path computes what is missing
                return
            T, c, d, x_prev, rate, intervals, window = values
            b[3], b[4], b[6] = T, c, flow[1]
            if hold._refine:
                b[7], b[8] = instant[1], 2.0 * instant[2]
            b[9], b[10], b[11], b[12] = d is not None, rate is not None, 1.0, hold._refine
            b[13], b[14] = len(intervals), window
            b[_SCALARS:_SCALARS + len(intervals)] = intervals
            at = _SCALARS + _WINDOW_CAP
            if d is not None:
                b[at:at + 2 * n] = d
            b[at + 2 * n:at + 4 * n] = x_prev
            if rate is not None:
                b[at + 4 * n:at + 6 * n] = rate
        kernel.lane_arm(b)

    def _set_layout(self) -> bool:
        """The reader's cached JointState layout given to the kernel (when it changed); False
        when there is none the lane can read."""
        reader = self.node.reader
        layout = reader._decoder.layout
        if layout is None or reader._names != reader._decoder._names:
            return False
        if layout is not self._layout and layout != self._layout:
            key, length, count_at, counts, pos_at, vel_at = layout
            m = len(reader._names)
            if counts[0] != m or counts[1] != m:
                return False
            idx = reader._idx
            idx = list(range(self.n)) if idx is None else idx[:self.n].tolist()
            self.kernel.lane_layout(key, length, list(count_at), list(counts), pos_at, vel_at,
                                    idx)
        self._layout = layout
        return True

    def handed(self, reason: int) -> None:
        """Count a state the lane handed to the Python path (``lane_step``'s reason code)."""
        self.handed_back[REASONS[reason - 1]] += 1

    def commit(self, msg: bytes, recv_ns: int, sent: float) -> tuple:
        """The bookkeeping of the state the lane just commanded (received at ``recv_ns``,
        ``time.time_ns()``; its command out at ``sent``, ``time.monotonic()``), as the Python
        path does it: the stamp statistics, the hold's and the controller's state, the node's;
        returns the deferred work's ``(msg, t, ev, stamp, now, recovered)``."""
        node, ctl = self.node, self.node.controller
        n, o = self.n, self.kernel.lane_out.copy()  # one copy: the arrays below are views
        rows = (o.size - 13 * n - 7) // (2 * n)  # lane_out: 13 n + 2 rows n + 7 values
        R = rows * n
        t_abs, t, dt, T, sec, nsec, corrected = o[13 * n + 2 * R:].tolist()
        x, z = o[:2 * n], o[2 * n:4 * n]
        ref = o[4 * n:4 * n + R].reshape(rows, n)
        now = node._now(recv_ns)
        node.stamps.accept(t_abs, now - t_abs)
        hold = ctl._hold
        if hold is None:
            ev = Evaluation(o[8 * n + 2 * R:9 * n + 2 * R], _EMPTY, z, ref, _UNSATURATED)
        else:
            at = 4 * n + R
            hold.lane_advance(x.copy(), dt, o[11 * n + 2 * R:13 * n + 2 * R] if corrected
                              else None, t + 0.5 * T, o[at:at + 2 * n],
                              o[9 * n + 2 * R:10 * n + 2 * R])
            ev = Evaluation(o[10 * n + 2 * R:11 * n + 2 * R], _EMPTY, z, ref,
                            {**_UNSATURATED, "hold_fallback": False})
        if ctl.t_last is None or t >= ctl.t_last:
            ctl.t_last = t
        ctl.last = ev
        ctl.x_last = x
        node._last_u = ev.u
        recovered = node._accepted(sent)
        self.steps += 1
        self._stepped = True
        return msg, t, ev, (int(sec), int(nsec)), now, recovered
