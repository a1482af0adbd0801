"""What an analysis found (:class:`Analysis`), in its two forms: JSON-safe data
(:meth:`Analysis.to_dict`) and the Markdown report (:func:`markdown`: outputs table, inputs,
eigenvalues designed and identified, diagnostic flags and values, per-topic timing, missing
topics, notes)."""
from __future__ import annotations

import math
from dataclasses import asdict, dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

from fblin_ros.bag.attribution import EstimateSummary, ModelGap
from fblin_ros.bag.identify import Identified
from fblin_ros.bag.metrics import InputMetrics, OutputMetrics
from fblin_ros.bag.outages import Outage
from fblin_ros.bag.parameter_changes import ParameterChange
from fblin_ros.bag.plots import input_unit, output_unit
from fblin_ros.bag.reader import ReadReport
from fblin_ros.bag.streams import FlagTimes, TopicStats


@dataclass
class Analysis:
    """The result of :func:`fblin_ros.bag.analysis.analyze_bag`.

    ``roles`` maps each role (state, command, error, …) to its topic; ``topics`` holds the
    receive timing of every topic; ``outputs`` / ``inputs`` the tracking and effort metrics;
    ``series`` the decimated plot series (``error``: ``t − t0, e, ė, ê``; ``command``;
    ``reference``; ``names``); ``read`` what the pass over the file found.
    """

    bag: str
    loop: str | None
    controller: str | None
    topics: dict[str, TopicStats]
    outputs: list[OutputMetrics]
    roles: dict[str, str | None] = field(default_factory=dict)
    inputs: list[InputMetrics] = field(default_factory=list)
    missing: list[str] = field(default_factory=list)
    notes: list[str] = field(default_factory=list)
    flags: FlagTimes | None = None
    designed_eigenvalues: list[complex] | None = None
    #: a sampled loop's hold, its period [s] measured from the stamps, and the eigenvalues of the
    #: designed A discretized with the hold (as log(μ)/T) — what the prediction used
    hold: str | None = None
    sample_period: float | None = None
    sampled_eigenvalues: list[complex] | None = None
    identified: Identified | None = None
    #: why nothing was identified (``identified is None``), a sentence
    identify_reason: str | None = None
    read: ReadReport | None = None
    duration: float = 0.0
    series: dict[str, np.ndarray] = field(default_factory=dict, repr=False)
    planar: bool = False
    start_ns: int | None = None  # log time of the bag's first message
    end_ns: int | None = None  # log time of its last message
    #: the error telemetry's outages and restarts (:mod:`fblin_ros.bag.outages`)
    outages: list[Outage] = field(default_factory=list)
    #: ``/diagnostics`` ERROR episodes: (status, first message, start, length) [s from the bag's
    #: first message; length None: open at the end]
    episodes: list[tuple[str, str, float, float | None]] = field(default_factory=list)
    #: live parameter changes /parameter_events recorded, on the error's axis
    #: (:mod:`fblin_ros.bag.parameter_changes`)
    parameter_changes: list[ParameterChange] = field(default_factory=list)
    #: a computed-torque bag's gap from expm(A t) z0, the sampling's and the model's parts
    #: (:mod:`fblin_ros.bag.attribution`; needs the params file)
    model_gap: ModelGap | None = None
    #: the adaptive node's estimate ``~/xi``, its first and last values
    estimate: EstimateSummary | None = None

    @property
    def span(self) -> float:
        """The bag's first to last log time [s], whatever its topics (0 without messages)."""
        if self.start_ns is None or self.end_ns is None:
            return 0.0
        return (self.end_ns - self.start_ns) * 1e-9

    @property
    def end(self) -> str | None:
        """How the run ended: ``normal …`` when the sim reported the end of its run on
        /diagnostics, ``lost link …`` when a stale-state ERROR was open until the bag's end
        without it, else None."""
        if self.flags is not None and self.flags.run_end_ns is not None:
            at = (self.flags.run_end_ns - (self.start_ns or 0)) * 1e-9
            return f"normal: the sim finished its run at bag time {at:.3f} s{self.bag_clock}"
        stale = [e for e in self.episodes if e[3] is None and "stale" in e[1]]
        if stale:
            return (f"lost link: no valid state from bag time {stale[0][2]:.3f} s"
                    f"{self.bag_clock} to the end, "
                    "and no end of run from the sim")
        return None

    @property
    def sim_clock(self) -> bool:
        """The stamps are a sim's clock (the bag holds /clock)."""
        return "/clock" in self.topics

    @property
    def paced(self) -> bool:
        """Sim time and the wall clock of the log part ways (lockstep: the sim steps as fast as
        the loop answers): wall-clock rates and gaps say nothing of the loop."""
        return self.sim_clock and self.duration > 0 and abs(self.span - self.duration) > (
            0.05 * self.duration)

    @property
    def bag_clock(self) -> str:
        """What a "bag time" (log time since the first message) is on, said where it matters:
        on a lockstep bag it is not the sim time of the stamps."""
        return " (wall clock since the first log time)" if self.paced else ""

    def metric(self, output: str, name: str) -> Any:
        """One metric (an :class:`OutputMetrics` field) of the output named ``output``."""
        return getattr(next(o for o in self.outputs if o.name == output), name)

    def to_dict(self) -> dict[str, Any]:
        """The analysis as JSON-safe data (no series; inf/nan → None)."""

        def cplx(values):
            return None if values is None else [[v.real, v.imag] for v in values]

        d = {
            "bag": self.bag, "loop": self.loop, "controller": self.controller,
            "duration_s": self.duration, "span_s": self.span, "start_ns": self.start_ns,
            "end_ns": self.end_ns, "roles": self.roles, "missing_topics": self.missing,
            "notes": self.notes, "end": self.end,
            "outputs": [_output_dict(o) for o in self.outputs],
            "inputs": [asdict(i) for i in self.inputs],
            "topics": {k: v.to_dict() for k, v in self.topics.items()},
            "flags_seconds": dict(self.flags.seconds) if self.flags else {},
            "flags_activations": dict(self.flags.activations) if self.flags else {},
            "diagnostic_levels_seconds": dict(self.flags.level_seconds) if self.flags else {},
            "diagnostic_value_range": dict(self.flags.value_range) if self.flags else {},
            "outages": [o.to_dict() for o in self.outages],
            "diagnostic_error_episodes": [
                {"status": n, "message": m, "start_s": a, "length_s": b}
                for n, m, a, b in self.episodes],
            "designed_eigenvalues": cplx(self.designed_eigenvalues),
            "hold": self.hold, "sample_period_s": self.sample_period,
            "sampled_eigenvalues": cplx(self.sampled_eigenvalues),
            "identified": None if self.identified is None else {
                "eigenvalues": cplx(self.identified.eigenvalues),
                "sample_period_s": self.identified.sample_period,
                "samples": self.identified.samples, "condition": self.identified.condition},
            "parameter_changes": [c.to_dict() for c in self.parameter_changes],
            "model_gap": None if self.model_gap is None else self.model_gap.to_dict(),
            "adaptive_estimate": None if self.estimate is None else self.estimate.to_dict(),
            "identify_reason": self.identify_reason, "sim_clock": self.sim_clock,
            "paced": self.paced,
            # the topics' rate and gap figures are of the log times: say so where they mislead
            "topic_timing": ("wall clock (log times): sim time and the wall clock part ways on "
                             "this lockstep bag, so the topics' rates and gaps say nothing of "
                             "the loop" if self.paced else "log times"),
        }
        if self.read is not None:
            d["file"] = {"complete": self.read.complete, "error": self.read.error,
                         "readable_bytes": self.read.offset, "file_bytes": self.read.file_size,
                         "messages_read": self.read.messages}
        return _finite(d)

    def markdown(self) -> str:
        """The Markdown report (:func:`markdown`)."""
        return markdown(self)


def _finite(obj):
    """JSON-safe: inf/nan → None, numpy scalars → Python."""
    if isinstance(obj, dict):
        return {k: _finite(v) for k, v in obj.items()}
    if isinstance(obj, (list, tuple)):
        return [_finite(v) for v in obj]
    if isinstance(obj, (float, np.floating)):
        return float(obj) if math.isfinite(obj) else None
    if isinstance(obj, np.integer):
        return int(obj)
    return obj


# -- Markdown -------------------------------------------------------------------------------------
def _fmt(v, unit: str = "", digits: int = 4) -> str:
    if v is None:
        return "—"
    if isinstance(v, float) and not math.isfinite(v):
        return "∞" if v > 0 else ("−∞" if v < 0 else "nan")
    return f"{v:.{digits}g}{unit}"


def _eigs(values) -> str:
    if not values:
        return "—"
    out = []
    for v in values:
        out.append(f"{v.real:.4g}" if abs(v.imag) < 1e-9 * max(1.0, abs(v)) else
                   f"{v.real:.4g}{v.imag:+.4g}j")
    return ", ".join(out)


def _clock(ns: int) -> str:
    """A log time as UTC date and time and epoch seconds."""
    import datetime

    sec, nsec = divmod(int(ns), 1_000_000_000)
    stamp = datetime.datetime.fromtimestamp(sec, datetime.timezone.utc)
    return f"{stamp:%Y-%m-%d %H:%M:%S}.{nsec // 1000:06d} UTC ({sec}.{nsec:09d})"


#: a diagnostic value farther than this from zero on a sim-time bag is a wall-clock age [s]
_OTHER_CLOCK = 3600.0


def no_transient(o: OutputMetrics) -> bool:
    """The output started inside its settling band: there is no transient to settle or to fit
    (a fit or a settling time of 0 would read as a failure)."""
    return o.initial_error <= o.settling_band


#: why a channel has no settling time or fit (JSON ``transient_reason``)
NO_TRANSIENT = ("no transient: the error started inside its settling band (|e(0)| <= band), so "
                "there is nothing to settle or to fit")


def _output_dict(o: OutputMetrics) -> dict[str, Any]:
    """One output's metrics; ``transient`` says whether there was one, and a channel without
    (:func:`no_transient`) has null settling time and fit, with ``transient_reason``."""
    d = asdict(o)
    if no_transient(o):
        d.update(transient="none", transient_reason=NO_TRANSIENT, settling_time=None,
                 prediction_fit=None)
    else:
        d["transient"] = "settled" if o.settling_time is not None else "not settled"
    return d


def diagnostic_values(a: Analysis) -> tuple[list[tuple[str, list[float]]], list[str]]:
    """The diagnostic value ranges to show, and the names left out: ages that are a wall clock
    minus sim-time stamps (a controller without use_sim_time on a sim's clock)."""
    shown, left = [], []
    for k, (lo, hi) in sorted(a.flags.value_range.items()):
        if a.sim_clock and "age" in k.rsplit(":", 1)[-1] and min(abs(lo), abs(hi)) > _OTHER_CLOCK:
            left.append(k.rsplit(": ", 1)[-1])
        else:
            shown.append((k, [lo, hi]))
    return shown, sorted(set(left))


def markdown(a: Analysis) -> str:
    """The report of one bag as Markdown: outputs table, flags, topics, notes."""
    lines = [f"## {Path(a.bag).name}", ""]
    stamps = "sim time, the stamps" if a.sim_clock else "the stamps"
    lines.append(f"loop: **{a.loop or 'unknown'}**, controller: **{a.controller or '—'}**, "
                 f"duration {a.duration:.3f} s ({stamps})")
    if a.start_ns is not None:
        messages = f"{a.read.messages} messages" if a.read is not None else "messages"
        lines.append(f"{messages} logged over {a.span:.3f} s (wall clock, the log times), from "
                     f"{_clock(a.start_ns)} to {_clock(a.end_ns)}")
    if a.end is not None:
        lines.append(f"end of run: **{a.end}**")
    lines.append("")
    if a.outputs:
        lines += ["| output | unit | RMS error | max error | final error | settling time [s] | "
                  "RMS effort | max effort | ∫u² dt | prediction RMS dev. | prediction fit |",
                  "|---|---|---|---|---|---|---|---|---|---|---|"]
        for o in a.outputs:
            settle = "not settled" if o.settling_time is None else _fmt(o.settling_time)
            fit = _fmt(o.prediction_fit, "", 3)
            if no_transient(o):
                settle = fit = "no transient"  # started inside its band: nothing to settle or fit
            unit = output_unit(a.loop, o.name)
            lines.append(f"| {o.name} | {unit} | {_fmt(o.rms_error)} | "
                         f"{_fmt(o.max_error)} | "
                         f"{_fmt(o.final_error)} | {settle} | {_fmt(o.rms_effort)} | "
                         f"{_fmt(o.max_effort)} | {_fmt(o.effort_integral)} | "
                         f"{_fmt(o.prediction_rms_deviation)} | {fit} |")
        lines.append("")
    if a.inputs and not all(o.rms_effort is not None for o in a.outputs):
        lines += ["| input | unit | RMS | max abs | ∫u² dt [unit²·s] |", "|---|---|---|---|---|"]
        for i in a.inputs:
            lines.append(f"| {i.name} | {input_unit(a.loop, i.name)} | {_fmt(i.rms)} | "
                         f"{_fmt(i.max_abs)} | {_fmt(i.integral_u2)} |")
        lines.append("")
    ident = f"— not identified: {a.identify_reason}" if a.identify_reason else "—"
    if a.identified:
        ident = (f"{_eigs(a.identified.eigenvalues)} (least squares over "
                 f"{a.identified.samples} steps of {a.identified.sample_period:.4g} s, "
                 f"condition {a.identified.condition:.1e})")
    sampled = ""
    if a.sampled_eigenvalues is not None:
        sampled = (f"; sampled with the {a.hold} hold at T = {a.sample_period:.4g} s (what the "
                   f"prediction uses) {_eigs(a.sampled_eigenvalues)}")
    lines.append(f"closed-loop eigenvalues: designed {_eigs(a.designed_eigenvalues)}{sampled}; "
                 f"identified from the data {ident}")
    lines.append("")
    if a.model_gap is not None:
        lines += [f"sampling or model: {a.model_gap.sentence()}", ""]
    if a.estimate is not None:
        est = a.estimate
        lines += [f"adaptive estimate {est.topic}: {est.messages} messages over "
                  f"{est.duration:.3f} s, {len(est.names)} parameters; the most changed "
                  "(all in the JSON):", "",
                  "| parameter | first | last |", "|---|---|---|"]
        lines += [f"| {name} | {_fmt(f0, '', 6)} | {_fmt(f1, '', 6)} |"
                  for name, f0, f1 in est.largest_changes()]
        lines.append("")
    if a.parameter_changes:
        lines += ["| live parameter change | at t [s] |", "|---|---|"]
        for c in a.parameter_changes[:50]:
            lines.append(f"| {c.label()} | {c.t:.3f} |")
        if len(a.parameter_changes) > 50:
            lines.append(f"| … {len(a.parameter_changes) - 50} more (JSON) | |")
        lines.append("")
    if a.flags and a.flags.seconds:
        lines += ["| diagnostic flag | time set [s] | activations |", "|---|---|---|"]
        for k, v in sorted(a.flags.seconds.items()):
            lines.append(f"| {k} | {v:.3f} | {a.flags.activations.get(k, 0)} |")
        lines.append("")
    if a.flags and a.flags.value_range:
        values, other_clock = diagnostic_values(a)
        lines += ["| diagnostic value | min | max |", "|---|---|---|"]
        for k, (lo, hi) in values:
            lines.append(f"| {k} | {lo:.4g} | {hi:.4g} |")
        lines.append("")
        if other_clock:
            lines.append(f"left out: {', '.join(other_clock)} — the controller measured these "
                         "ages on its wall clock against sim-time stamps (run it with "
                         "use_sim_time: true for ages in sim time)")
            lines.append("")
    if a.flags and a.flags.level_seconds:
        lines.append("diagnostic levels: " + ", ".join(
            f"{k} {v:.3f} s" for k, v in sorted(a.flags.level_seconds.items())))
        lines.append("")
    if a.outages:
        bag_time = "at bag time [s, wall clock]" if a.paced else "at bag time [s]"
        lines += [f"| outage | at t [s] | length [s] | {bag_time} | max \\|e\\| before / "
                  "after / peak | back in the band after [s] | diagnostics during it |",
                  "|---|---|---|---|---|---|---|"]
        for o in a.outages[:50]:
            rec = "not by the end" if o.recovered_after is None else _fmt(o.recovered_after)
            diag = "; ".join(dict.fromkeys(o.diagnostics)) or "—"
            length = _fmt(o.length) if o.kind == "gap" else f"jumped back {_fmt(-o.length)}"
            lines.append(f"| {o.kind} | {o.start:.3f} | {length} | {_fmt(o.log_start)} | "
                         f"{_fmt(o.error_before)} / {_fmt(o.error_after)} / "
                         f"{_fmt(o.peak_error)} | {rec} | {diag} |")
        if len(a.outages) > 50:
            lines.append(f"| … {len(a.outages) - 50} more (JSON) | | | | | | |")
        lines.append("")
    if a.episodes:
        bag_time = "from bag time [s, wall clock]" if a.paced else "from bag time [s]"
        lines += [f"| diagnostic ERROR episode | {bag_time} | for [s] |", "|---|---|---|"]
        for name, message, start, length in a.episodes[:50]:
            dur = "until the end" if length is None else f"{length:.3f}"
            lines.append(f"| {name}: {message} | {start:.3f} | {dur} |")
        if len(a.episodes) > 50:
            lines.append(f"| … {len(a.episodes) - 50} more (JSON) | | |")
        lines.append("")
    if a.paced:
        # the log times are wall clock: their rates and gaps would describe the machine's pace,
        # not the loop's, so only the counts are shown
        lines.append(f"sim time ran {a.duration:.3f} s in {a.span:.3f} s of wall clock (lockstep): "
                     "topic rates and gaps are left out, as the log times they would come from "
                     "are wall clock and say nothing of the loop"
                     + (f", whose period is T = {a.sample_period:.4g} s of sim time"
                        if a.sample_period else "")
                     + ("; the error telemetry's silences in sim time (its stamps) are the "
                        "outages above" if a.outages else "; by its stamps (sim time) the error "
                        "telemetry had no outage"))
        lines.append("")
        lines += ["| topic | type | messages |", "|---|---|---|"]
        lines += [f"| {t} | {st.type} | {st.count} |" for t, st in sorted(a.topics.items())]
    else:
        lines += ["| topic | type | messages | rate [Hz] | max gap [s] | gaps |",
                  "|---|---|---|---|---|---|"]
        for t, st in sorted(a.topics.items()):
            lines.append(f"| {t} | {st.type} | {st.count} | {st.rate:.1f} | {st.max_gap:.4f} | "
                         f"{st.gaps} |")
    lines.append("")
    if a.missing:
        lines.append("missing topics: " + "; ".join(a.missing))
        lines.append("")
    if a.read is not None and not a.read.complete:
        lines.append(f"**file truncated**: {a.read.summary()}")
        lines.append("")
    for note in a.notes:
        lines.append(f"- {note}")
    return "\n".join(lines).rstrip() + "\n"
