"""Write a simulated manipulator run (:class:`fblin_ros.sim.Run`) as the bag its ROS loop records.

Per sample ``k`` the topics the sim node and the computed-torque node publish
(docs/architecture.md topic
contract and the node's telemetry), in the order they happen in a lockstep loop:
``/clock`` and ``/joint_states`` (sim) → ``/effort_controller/commands`` (controller, first) →
``/<controller>/reference``, ``/<controller>/error`` and, when due, ``/diagnostics``.
Stamps are the sim time ``t_k``; log times are ``t0_ns + t_k`` plus a few ns per step of that
order. Used by tests (a bag whose every number is known) and by the analysis benchmark.
ROS-free: the CDR is encoded by :mod:`fblin_ros.bag.encoders`.
"""
from __future__ import annotations

from collections.abc import Sequence
from pathlib import Path

import numpy as np

from fblin_ros.bag import encoders
from fblin_ros.bag.contracts import telemetry_topic
from fblin_ros.bag.writer import BagWriter
from fblin_ros import topics as tp

T0_NS = 1_700_000_000_000_000_000


def write_manipulator_run(run, bag_dir: str | Path, *, joint_names: Sequence[str],
                          reference=None, controller: str = "computed_torque",
                          command_order: Sequence[int] | None = None,
                          diagnostics_period: float = 0.2, t0_ns: int = T0_NS,
                          chunk_size: int = 1 << 20) -> Path:
    """Write ``run`` (state ``x = (q, q̇)``, command ``u``, error ``z = (e, ė)``) to ``bag_dir``.

    ``reference.derivatives(t)`` fills the reference telemetry (``q_d, q̇_d, q̈_d``); without it
    ``q_d = q − e`` and ``q̇_d = q̇ − ė`` (no accelerations). ``command_order`` maps URDF order to
    command order (default identity). Diagnostics follow the node's reporter: a message every
    ``diagnostics_period`` of sim time, and at once when the ``saturated`` flag changes.
    """
    n = len(joint_names)
    names = list(joint_names)
    order = np.arange(n) if command_order is None else np.asarray(command_order)
    t_ns = t0_ns + np.round(run.t * 1e9).astype(np.int64)
    stamps = np.round(run.t * 1e9).astype(np.int64)
    state_topic, command_topic = "/" + tp.JOINT_STATES, "/" + tp.EFFORT_COMMANDS
    err_topic = telemetry_topic(controller, tp.ERROR)
    ref_topic = telemetry_topic(controller, tp.REFERENCE)
    topics = {
        tp.CLOCK: tp.CLOCK_TYPE,
        state_topic: tp.JOINT_STATE_TYPE,
        command_topic: tp.FLOAT_ARRAY_TYPE,
        ref_topic: tp.JOINT_TRAJECTORY_TYPE,
        err_topic: tp.JOINT_STATE_TYPE,
        tp.DIAGNOSTICS: tp.DIAGNOSTIC_ARRAY_TYPE,
    }
    sat_all = [bool(f.get("saturated", False)) for f in run.flags] + \
        [False] * (len(run.t) - len(run.flags))
    t_s = run.t.tolist()

    def blocks(size: int = 4096):
        """Per-sample lists, computed a block at a time (vectorized, bounded memory)."""
        for s in range(0, len(t_s), size):
            sl = slice(s, s + size)
            x, err = run.x[sl], run.error[sl]
            q, v = x[:, :n].tolist(), x[:, n:2 * n].tolist()
            e, ed = err[:, :n].tolist(), err[:, n:2 * n].tolist()
            if reference is not None:
                refs = [reference.derivatives(float(tk)) for tk in run.t[sl]]
                ref = [(r[0].tolist(), r[1].tolist(), r[2].tolist()) for r in refs]
            else:
                ref = [(a, b, []) for a, b in zip((x[:, :n] - err[:, :n]).tolist(),
                                                  (x[:, n:2 * n] - err[:, n:2 * n]).tolist())]
            yield from zip(range(s, s + len(q)), q, v, e, ed, run.u[sl].tolist(),
                           run.u[sl][:, order].tolist(), ref)

    last_diag, last_flag = -np.inf, None
    with BagWriter(bag_dir, chunk_size=chunk_size, flush_period=1e9) as bag:
        for topic, msg_type in topics.items():
            bag.add_topic(topic, msg_type)
        write = bag.write
        for k, q, v, e, ed, u, cmd, ref in blocks():
            tk, sk = int(t_ns[k]), int(stamps[k])
            write(tp.CLOCK, encoders.encode_clock(sk), tk)
            write(state_topic, encoders.encode_joint_state(sk, names, q, v), tk + 1)
            write(command_topic, encoders.encode_float64_multi_array(cmd), tk + 2)
            write(ref_topic, encoders.encode_joint_trajectory_point(sk, names, *ref), tk + 3)
            write(err_topic, encoders.encode_joint_state(sk, names, e, ed, u), tk + 4)
            sat = sat_all[k]
            if t_s[k] - last_diag >= diagnostics_period or sat != last_flag:
                status = (1 if sat else 0, f"{controller}: controller",
                          "active: saturated" if sat else "tracking", "",
                          {"saturated": str(sat), "updates": str(k + 1)})
                write(tp.DIAGNOSTICS, encoders.encode_diagnostic_array(sk, [status]), tk + 5)
                last_diag, last_flag = t_s[k], sat
    return Path(bag_dir)
