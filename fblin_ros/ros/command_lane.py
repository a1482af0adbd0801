"""The computed-torque node's steady state in one compiled call, from the state's CDR bytes to
the command's (``compiled_callback``).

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

from fblin_ros.laws.computed_torque import _EMPTY, _UNSATURATED
from fblin_ros.laws.controller import Evaluation

#: lane_step's reason codes (``_kernels.c``), in order from 1
REASONS = ("unarmed", "layout", "not finite", "not newer", "gap", "no reference", "saturated",
           "period moved", "command not finite")
# the armed state's scalars (L_T0 ... L_WINMAX in _kernels.c), then the period's intervals
# (L_WIN, room for L_WIN_CAP), then d, x_prev and the rate (2n each)
(_T0, _NEWEST, _TLAST, _T, _C, _MAXGAP, _H, _THETA_T, _B, _HAS_D, _HAS_RATE, _MODE, _REFINE,
 _NWIN, _WINMAX) = range(15)
_SCALARS, _WINDOW_CAP = 15, 32


def _out_slices(n: int, rows: int) -> dict[str, slice]:
    """Where lane_step puts its results in ``lane_out`` (``Kernel_lane_step``), R = rows n: x,
    z, ref (R), x_h, z_h, ref_h (R), u_law, u_h, u, d, then seven scalars."""
    sizes = (("x", 2 * n), ("z", 2 * n), ("ref", rows * n), ("x_h", 2 * n), ("z_h", 2 * n),
             ("ref_h", rows * n), ("u_law", n), ("u_h", n), ("u", n), ("d", 2 * n),
             ("scalars", 7))
    out, at = {}, 0
    for name, size in sizes:
        out[name] = slice(at, at + size)
        at += size
    return out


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
        self._slices: tuple[int, dict] = (-1, {})  # (rows, _out_slices) of lane_out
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
        values = self.node.controller.lane_values()
        if values is None or self.why_not() or not self._set_layout():
            kernel.lane_disarm()  # the Python path takes the next state (and caches its flow)
            return
        node, ctl = self.node, self.node.controller
        n, b = self.n, self._block
        b[:_SCALARS] = 0.0
        b[_T0], b[_NEWEST], b[_TLAST] = node.t0, node.stamps.newest, ctl.t_last
        b[_MAXGAP] = ctl.hold_config.max_gap
        b[_WINMAX] = 1.0
        hold, b[_H] = values
        if hold is not None:
            T, c, d, x_prev, rate, intervals, window, instant = hold
            b[_T], b[_C], b[_MODE] = T, c, 1.0
            if instant is not None:
                b[_REFINE], b[_THETA_T], b[_B] = 1.0, instant[0], 2.0 * instant[1]
            b[_HAS_D], b[_HAS_RATE] = d is not None, rate is not None
            b[_NWIN], b[_WINMAX] = len(intervals), window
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
        layout = self.node.reader.cached_layout()
        if layout is None:
            return False
        if layout != self._layout:
            key, length, count_at, counts, pos_at, vel_at, idx = layout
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
        if self._slices[0] != rows:
            self._slices = rows, _out_slices(n, rows)
        at = {k: o[v] for k, v in self._slices[1].items()}
        t_abs, t, dt, T, sec, nsec, corrected = at["scalars"].tolist()
        x, z, ref = at["x"], at["z"], at["ref"].reshape(rows, n)
        now = node._now(recv_ns)
        node.stamps.accept(t_abs, now - t_abs)
        hold = ctl._hold
        if hold is None:
            ev = Evaluation(at["u_law"], _EMPTY, z, ref, _UNSATURATED)
        else:
            hold.lane_advance(x.copy(), dt, at["d"] if corrected else None, t + 0.5 * T,
                              at["x_h"], at["u_h"])
            ev = Evaluation(at["u"], _EMPTY, z, ref, {**_UNSATURATED, "hold_fallback": False})
        if ctl.t_last is None or t >= ctl.t_last:
            ctl.t_last = t
        ctl.last = ev
        ctl.x_last = x
        node._last_u = ev.u
        recovered = node._accepted(sent)
        self.steps += 1
        self._stepped = True
        return msg, t, ev, (int(sec), int(nsec)), now, recovered
