"""How well did a recorded loop track, and why not: the metrics of a bag, in one streaming pass.

The bag holds a loop's contract topics (docs/architecture.md: state and command) and the
controller's
telemetry (``<controller>/error``: sensor_msgs/JointState with position ``e = y − y_d``, velocity
``ė`` and effort ``u``, stamped like the state it answers; ``<controller>/reference``: a one-point
JointTrajectory ``y_d, ẏ_d, ÿ_d``; ``/diagnostics``). :func:`analyze_bag` finds which topic plays
which role (:mod:`fblin_ros.bag.contracts`), then reads the bag once
(:meth:`fblin_ros.bag.reader.BagReader.scan`), handing each message to the handler of its topic's
role (:mod:`fblin_ros.bag.handlers`):

* the error telemetry → tracking metrics, the ``expm(A t) z0`` prediction (for a sampled loop:
  the designed ``A`` discretized with its hold, at the bag's own period) and the identified
  eigenvalues (:mod:`fblin_ros.bag.metrics`, :mod:`fblin_ros.bag.identify`);
* the command topic → effort, when the error telemetry carries none (WrenchStamped
  ``(force.z, torque.x)``, Twist ``(linear.x, angular.z)``, arrays);
* the reference telemetry → a decimated plot series;
* ``/diagnostics`` → time with each flag set and in each level, diagnostic value ranges;

and the receive times of every topic, a chunk at a time, to its count, rate and gaps
(:mod:`fblin_ros.bag.streams`). The result is an :class:`fblin_ros.bag.report.Analysis`
(Markdown and JSON).

Every controller's telemetry is read (:class:`fblin_ros.bag.contracts.ErrorLayout`): ``(e, ė)``
JointStates (computed torque, PFL, unicycle), the planar UAV's ``(e, ë) / (ė, e⃛)`` rows reordered
to ``z = (e, ė, ë, e⃛)``, and the model controller's labelled ``[t, z…]`` arrays (output-major,
the order of its ``A``).

Memory does not grow with the bag: samples are processed in fixed-size batches and plot series
are decimated to a bounded length.
"""
from __future__ import annotations

from collections.abc import Callable
from functools import partial
from pathlib import Path

import numpy as np

from fblin_ros.bag.contracts import (CONTRACTS, TELEMETRY, LoopTopics, command_decoder, find_loop,
                                     input_names)
from fblin_ros.bag.handlers import CommandRole, DiagnosticsRole, ErrorRole, ReferenceRole, Timing
from fblin_ros.bag import msgdefs
from fblin_ros.bag.outages import MIN_GAP, attach_episodes
from fblin_ros.bag.reader import CDR, BagReader
from fblin_ros.bag.report import Analysis
from fblin_ros.bag.parameter_changes import parameter_changes
from fblin_ros.bag.streams import PLOT_POINTS, TopicStats
from fblin_ros.laws.hold import HoldConfig
from fblin_ros.laws.sampled_loop import SampledLoop
from fblin_ros.sim import SETTLE_ABS, SETTLE_FRACTION
from fblin_ros import topics


def _missing(analysis: Analysis, roles: LoopTopics) -> None:
    """What the bag lacks, in :attr:`Analysis.notes` / :attr:`Analysis.missing`."""
    if roles.contract is None:
        found = ", ".join(f"{c.state[0]} + {c.command[0]}" for c in CONTRACTS)
        analysis.notes.append(f"no loop contract found ({found})")
    else:
        c = roles.contract
        if roles.state is None:
            analysis.missing.append(f"{c.state[0]} [{c.state[1]}] (state)")
        if roles.command is None:
            analysis.missing.append(f"{c.command[0]} [{c.command[1]}] (command)")
    if roles.error is None:
        name, types = TELEMETRY["error"]
        analysis.missing.append(f"<controller>/{name} [{types[0]}] (error telemetry: no "
                                "tracking metrics without it)")
    if roles.reference is None:
        name, types = TELEMETRY["reference"]
        analysis.missing.append(f"<controller>/{name} [{types[0]}] (reference telemetry: no "
                                "reference plot)")
    if roles.diagnostics is None:
        analysis.missing.append(f"{topics.DIAGNOSTICS} (no saturation / singularity times)")


def _file_notes(analysis: Analysis, reader: BagReader) -> None:
    """Truncation, a message count that disagrees with metadata.yaml, silent topics."""
    analysis.read = report = reader.report
    analysis.start_ns, analysis.end_ns = report.first_time, report.last_time
    if not report.complete:
        analysis.notes.append(f"file truncated: {report.summary()}; the metrics cover the "
                              "readable part")
    if reader.message_count is not None and report.complete and \
            report.messages != reader.message_count:
        analysis.notes.append(f"metadata.yaml counts {reader.message_count} messages, the file "
                              f"holds {report.messages}")
    for t, st in analysis.topics.items():
        if st.count == 0:
            analysis.notes.append(f"{t}: declared but no message recorded")


def _results(analysis: Analysis, roles: LoopTopics, error: ErrorRole | None,
             command: CommandRole | None, reference: ReferenceRole | None) -> None:
    """The metrics and series of the error telemetry (and of the commands, the reference)."""
    acc = error.acc if error is not None else None
    if acc is None or not acc.n:
        return
    names = error.layout.names
    analysis.outputs = acc.metrics()
    effort = command.effort if command is not None else None
    if acc.m is not None:
        analysis.inputs = acc.input_metrics(input_names(roles, acc.m, names))
    elif effort is not None and effort.n:
        analysis.inputs = effort.metrics(input_names(roles, effort.m, names))
        if effort.series is not None:
            analysis.series["command"] = effort.series.array()
        if effort.other_clock:
            analysis.notes.append(f"{roles.command}: {effort.other_clock} command(s) stamped "
                                  "on another clock (safe commands?) left out of the effort")
    analysis.duration = (acc.t_last_ns - acc.t0_ns) * 1e-9
    if acc.A is not None:
        analysis.designed_eigenvalues = sorted(
            (complex(v) for v in np.linalg.eigvals(acc.A)), key=lambda v: (v.real, v.imag))
        if acc.sampled is not None and acc.period:
            analysis.hold = acc.sampled.hold.mode
            analysis.sample_period = acc.period
            analysis.sampled_eigenvalues = acc.sampled.eigenvalues(acc.period)
    else:
        analysis.notes.append("no closed-loop matrix (pass the controller's parameter file): "
                              "no expm(A t) z0 prediction")
    analysis.identified = acc.identified()
    if analysis.identified is None:
        analysis.identify_reason = getattr(getattr(acc, "identifier", None), "reason", None)
    analysis.series["error"] = acc.series.array()
    if acc.u_series is not None:
        analysis.series["command"] = acc.u_series.array()
    analysis.series["names"] = np.array(acc.names)
    if reference is not None and reference.width:
        ref = reference.series.array()
        ref[:, 0] = ref[:, 0] * 1e-9 - acc.t0
        analysis.series["reference"] = ref


def _outages(analysis: Analysis, error: ErrorRole | None) -> None:
    """The error telemetry's outages, on the bag's clock, with the ERROR episodes in them."""
    acc = error.acc if error is not None else None
    if acc is None or not acc.n:
        return
    tracker = acc.outages
    tracker.rebase(analysis.start_ns)
    attach_episodes(tracker.outages, analysis.episodes)
    analysis.outages = tracker.outages
    restarts = [o for o in tracker.outages if o.kind == "restart"]
    if restarts:
        at = ", ".join(f"{o.start:.3f} s (back {-o.length:.3f} s)" for o in restarts[:5])
        analysis.notes.append(f"{error.topic}: stamps jumped back at {at} — a restart; the time "
                              "axis continues one period after the last sample before it")
    if tracker.dropped:
        analysis.notes.append(f"{tracker.dropped} more outages than listed")
    if tracker.out_of_order:
        analysis.notes.append(f"{error.topic}: {tracker.out_of_order} sample(s) stamped before "
                              "the one before them")


def analyze_bag(path: str | Path, *, A: np.ndarray | None = None,
                hold: HoldConfig | str | None = None,
                closed_loop: Callable[[LoopTopics, list[str]],
                                      np.ndarray | SampledLoop | None] | None = None,
                loop: str | None = None, controller: str | None = None,
                settle_fraction: float = SETTLE_FRACTION, settle_abs: float = SETTLE_ABS,
                progress: bool = False, plot_points: int = PLOT_POINTS,
                outage_min: float = MIN_GAP) -> Analysis:
    """Analyze a bag directory or ``.mcap`` in one streaming pass.

    Parameters
    ----------
    path : str or Path
        The bag (run directory or ``.mcap``).
    A : ndarray (n_z, n_z), optional
        The designed closed-loop matrix of the error state ``z`` (``z = (e, ė)`` for the
        JointState telemetry of a relative-degree-2 loop).
    hold : HoldConfig or str, optional
        With ``A``: the bag is a sampled loop's with this hold; the prediction is the designed
        ``A`` discretized with it at the bag's own period (None: ``expm(A t) z0``).
    closed_loop : callable, optional
        ``closed_loop(roles, output_names) -> A, SampledLoop or None``, asked once the outputs
        are known (e.g. from the controller's parameter file: :mod:`fblin_ros.ros.analyze_cli`).
    loop, controller : str, optional
        Force a loop contract / pick one controller's telemetry (:func:`find_loop`).
    settle_fraction, settle_abs : float
        The settling band ``max(settle_abs, settle_fraction · |e_i(t0)|)``.
    progress : bool
        A progress bar (tqdm) on stderr.
    plot_points : int
        Bound of the decimated plot series.
    outage_min : float
        The shortest silence of the error telemetry [s] marked as an outage
        (:mod:`fblin_ros.bag.outages`; at least 10 of its periods): :attr:`Analysis.outages`,
        with the ``/diagnostics`` ERROR episodes during each (:attr:`Analysis.episodes`).

    Returns
    -------
    Analysis
        Missing topics and a truncated file are reported in :attr:`Analysis.missing` /
        :attr:`Analysis.notes` / :attr:`Analysis.read`, not raised.
    """
    reader = BagReader(path)
    # roles go to cdr topics only (another format cannot be decoded), by canonical type name
    types = {name: msgdefs.canonical_type(info.type) for name, info in reader.topics.items()
             if info.serialization_format == CDR}
    roles = find_loop(types, loop, controller)
    analysis = Analysis(bag=str(path), loop=roles.contract.loop if roles.contract else None,
                        controller=roles.controller, topics={}, outputs=[],
                        planar=bool(roles.contract and roles.contract.planar))
    analysis.roles = roles.as_dict()
    _missing(analysis, roles)
    for t, info in reader.topics.items():
        analysis.topics[t] = TopicStats(t, info.type)
        if info.serialization_format != CDR:
            count = "" if info.count is None else f", {info.count} messages"
            analysis.notes.append(f"{t}: serialization format {info.serialization_format}"
                                  f"{count}: timing only, not decoded (only cdr is)")

    error = None if roles.error is None else ErrorRole(
        roles.error, types[roles.error], roles, analysis.notes, A=A, closed_loop=closed_loop,
        settle_fraction=settle_fraction, settle_abs=settle_abs, plot_points=plot_points,
        hold=hold, outage_min=outage_min)
    data_topics: set[str] = set()  # the topics whose payloads are read (scan)
    decode = command_decoder(types.get(roles.command),
                             roles.contract.loop if roles.contract else None
                             ) if roles.command else None
    command = None if decode is None else CommandRole(
        decode, error, plot_points, unwanted=partial(data_topics.discard, roles.command))
    reference = None if roles.reference is None else ReferenceRole(plot_points)
    diagnostics = None if roles.diagnostics is None else DiagnosticsRole()
    handlers = {topic: role.add for topic, role in (
        (roles.error, error), (roles.command, command), (roles.reference, reference),
        (roles.diagnostics, diagnostics)) if role is not None}
    data_topics.update(handlers)

    bar = _progress(progress, reader.message_count)
    for topic, t_log, _t_pub, data in reader.scan(data_topics,
                                                  Timing(analysis.topics, reader, bar).add):
        handlers[topic](t_log, data)
    if command is not None:
        command.flush()
    if error is not None:
        error.finish()
    if bar is not None:
        bar.close()

    for st in analysis.topics.values():
        st.finish()
    _file_notes(analysis, reader)
    if diagnostics is not None:
        diagnostics.flags.finish(error.t_max_stamp if error is not None else None)
        analysis.flags = diagnostics.flags
        analysis.episodes = diagnostics.episodes.finish(analysis.start_ns)
        if diagnostics.episodes.dropped:
            analysis.notes.append(f"{diagnostics.episodes.dropped} more ERROR episodes in "
                                  "/diagnostics than listed")
    _results(analysis, roles, error, command, reference)
    _outages(analysis, error)
    if error is not None and error.acc is not None and error.acc.n:
        analysis.parameter_changes = parameter_changes(path, error.acc.t0_ns, analysis.sim_clock)
    if not analysis.outputs:
        analysis.duration = analysis.span  # no tracking: the bag's own span
    return analysis


def _progress(enabled: bool, total: int | None):
    if not enabled:
        return None
    try:
        from tqdm import tqdm
    except ImportError:
        return None
    return tqdm(total=total, unit="msg", unit_scale=True, desc="analyze", leave=False)
