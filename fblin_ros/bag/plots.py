"""PNG plots of an :class:`fblin_ros.bag.report.Analysis` (matplotlib, headless Agg backend).

* ``tracking.png`` — reference against actual: joint curves ``q_d(t)``, ``q(t) = q_d + e`` for
  an arm; the path in the plane (``y_1`` against ``y_0``) for the unicycle and the planar UAV;
* ``error.png`` — ``|e_i(t)|`` on a log scale against the predicted envelope
  ``|expm(A t) z0|_i`` of the designed linear error dynamics;
* ``commands.png`` — the commands ``u(t)`` with their limits when known;

each with the telemetry's outages shaded and its restarts marked (:mod:`fblin_ros.bag.outages`),
live parameter changes (a gain set while running, from ``/parameter_events``) as labelled
vertical lines on the error and command plots,
units on the axes (:func:`output_unit`, :data:`COMMAND_UNITS`) and the legend beside the axes,
not over the data. A planar path with more outputs (the quadrotor's z and yaw) gets those over
time beside the path.

Series come decimated from the streaming analysis, so plotting a long bag costs the same as a
short one.
"""
from __future__ import annotations

from collections.abc import Sequence
from pathlib import Path

import numpy as np


#: the command's unit per loop contract (an arm's joints may be prismatic: N·m or N)
COMMAND_UNITS = {"manipulator": "N·m | N", "unicycle": "m/s | rad/s", "planar_uav": "N | N·m",
                 "quadrotor": "N | N·m"}


def output_unit(loop: str | None, name: str) -> str:
    """The unit of an output's error: an angle (a yaw, an arm's joint) in rad, a position in m;
    a model's outputs have the model's own units."""
    lowered = name.lower()
    if any(k in lowered for k in ("yaw", "psi", "theta", "roll", "pitch", "heading")):
        return "rad"
    return {"manipulator": "rad (m if prismatic)", "unicycle": "m", "planar_uav": "m",
            "quadrotor": "m"}.get(loop or "", "model units")


def input_unit(loop: str | None, name: str) -> str:
    """The unit of a command input by its contract field: a force in N, a torque (an arm's
    joint effort) in N·m, a twist's linear part in m/s and angular part in rad/s; a model's
    inputs have the model's own units."""
    lowered = name.lower()
    for key, unit in (("force", "N"), ("torque", "N·m"), ("linear", "m/s"),
                      ("angular", "rad/s")):
        if key in lowered:
            return unit
    return "N·m" if loop == "manipulator" else "model units"


def _legend_outside(ax, **kw) -> None:
    """The legend right of the axes, where it covers no data."""
    if ax.get_legend_handles_labels()[0]:
        ax.legend(loc="upper left", bbox_to_anchor=(1.01, 1.0), borderaxespad=0.0, **kw)


def _pyplot():
    import matplotlib

    matplotlib.use("Agg", force=True)
    import matplotlib.pyplot as plt

    return plt


def plot_analysis(analysis, out_dir: str | Path, *,
                  effort_limits: Sequence[float] | None = None, dpi: int = 110) -> list[Path]:
    """Write the PNGs of ``analysis`` into ``out_dir``; returns their paths (none without error
    telemetry)."""
    out = Path(out_dir)
    out.mkdir(parents=True, exist_ok=True)
    series = analysis.series
    if "error" not in series or len(series["error"]) == 0:
        return []
    plt = _pyplot()
    names = [str(n) for n in series["names"]]
    p = len(names)
    err = series["error"]
    t = err[:, 0]
    e, pred = err[:, 1:1 + p], err[:, 1 + 2 * p:1 + 3 * p]
    title = Path(analysis.bag).name
    written = []

    # reference vs actual
    ref = series.get("reference")
    fig = None
    if ref is not None and len(ref) and ref.shape[1] - 1 == p:
        # actual = reference + error, the error interpolated onto the reference's times
        y_d = ref[:, 1:]
        y = y_d + np.column_stack([np.interp(ref[:, 0], t, e[:, i]) for i in range(p)])
        if analysis.planar or (analysis.loop in ("unicycle", "planar_uav") and p == 2):
            rest = list(range(2, p))  # the quadrotor's z and yaw: over time, beside the path
            if rest:
                fig = plt.figure(figsize=(12.0, max(6.0, 2.2 * len(rest))))
                grid = fig.add_gridspec(len(rest), 2, width_ratios=(1.1, 1.0))
                ax = fig.add_subplot(grid[:, 0])
                side = [fig.add_subplot(grid[k, 1]) for k in range(len(rest))]
            else:
                fig, ax = plt.subplots(figsize=(7.6, 6.0))
                side = []
            ax.plot(y_d[:, 0], y_d[:, 1], "--", color="0.4", label="reference")
            ax.plot(y[:, 0], y[:, 1], color="C0", label="actual")
            ax.plot(y[0, 0], y[0, 1], "o", color="C0", label="start")
            ax.set_xlabel(f"{names[0]} [{output_unit(analysis.loop, names[0])}]")
            ax.set_ylabel(f"{names[1]} [{output_unit(analysis.loop, names[1])}]")
            ax.set_aspect("equal", adjustable="datalim")
            ax.legend(loc="lower center", bbox_to_anchor=(0.5, 1.01), ncol=3, borderaxespad=0.0)
            for k, i in enumerate(rest):
                sax = side[k]
                sax.plot(ref[:, 0], y_d[:, i], "--", color="0.4", label="reference")
                sax.plot(ref[:, 0], y[:, i], color=f"C{i}", label="actual")
                sax.set_ylabel(f"{names[i]} [{output_unit(analysis.loop, names[i])}]")
                sax.grid(True, alpha=0.3)
                _mark_outages(sax, analysis)
            if side:
                side[-1].set_xlabel("t [s]")
                _legend_outside(side[0], fontsize="small")
        else:
            fig, axes = plt.subplots(p, 1, figsize=(8.0, 1.0 + 2.0 * p), sharex=True,
                                     squeeze=False)
            for i, ax in enumerate(axes[:, 0]):
                ax.plot(ref[:, 0], y_d[:, i], "--", color="0.4", label="reference")
                ax.plot(ref[:, 0], y[:, i], color=f"C{i}", label="actual")
                ax.set_ylabel(f"{names[i]} [{output_unit(analysis.loop, names[i])}]")
                ax.grid(True, alpha=0.3)
            for ax in axes[:, 0]:
                _mark_outages(ax, analysis)
            _legend_outside(axes[0, 0])
            axes[-1, 0].set_xlabel("t [s]")
        fig.suptitle(f"{title}: reference vs actual")
        written.append(_save(fig, out / "tracking.png", dpi, plt))

    # error on a log scale against the predicted envelope
    fig, ax = plt.subplots(figsize=(10.0, 4.5))
    floor = 1e-16
    for i in range(p):
        ax.semilogy(t, np.maximum(np.abs(e[:, i]), floor), color=f"C{i}",
                    label=f"|e| {names[i]}")
        if np.all(np.isfinite(pred[:, i])):
            ax.semilogy(t, np.maximum(np.abs(pred[:, i]), floor), "--", color=f"C{i}",
                        alpha=0.7, label=f"|expm(A t) z0| {names[i]}")
    _mark_outages(ax, analysis)
    _mark_parameter_changes(ax, analysis)
    ax.set_xlabel("t [s]")
    units = sorted({output_unit(analysis.loop, n) for n in names})
    ax.set_ylabel(f"|tracking error| [{', '.join(units)}]")
    ax.grid(True, which="both", alpha=0.3)
    _legend_outside(ax, fontsize="small")
    ax.set_title(f"{title}: measured error vs the designed linear dynamics")
    written.append(_save(fig, out / "error.png", dpi, plt))

    # commands with limits
    cmd = series.get("command")
    if cmd is not None and len(cmd):
        m = cmd.shape[1] - 1
        fig, ax = plt.subplots(figsize=(10.0, 4.0))
        in_names = [i.name for i in getattr(analysis, "inputs", [])]
        for j in range(m):
            label = in_names[j] if len(in_names) == m else (names[j] if m == p else f"u{j}")
            ax.plot(cmd[:, 0], cmd[:, 1 + j], color=f"C{j}", label=label)
            if effort_limits is not None and j < len(effort_limits) and \
                    np.isfinite(effort_limits[j]):
                ax.axhline(effort_limits[j], color=f"C{j}", ls=":", lw=1)
                ax.axhline(-effort_limits[j], color=f"C{j}", ls=":", lw=1)
        _mark_outages(ax, analysis)
        _mark_parameter_changes(ax, analysis)
        ax.set_xlabel("t [s]")
        ax.set_ylabel(f"command [{COMMAND_UNITS.get(analysis.loop or '', 'model units')}]")
        ax.grid(True, alpha=0.3)
        _legend_outside(ax, fontsize="small")
        ax.set_title(f"{title}: commands" + (" and limits" if effort_limits is not None else ""))
        written.append(_save(fig, out / "commands.png", dpi, plt))
    return written


def _mark_outages(ax, analysis) -> None:
    """Shade the telemetry's outages (grey, labelled once) and mark its restarts (a red line)
    on a plot against ``t − t0``."""
    labelled = set()
    for o in getattr(analysis, "outages", [])[:200]:
        if o.kind == "gap":
            label = None if "gap" in labelled else "outage (no telemetry)"
            ax.axvspan(o.start, o.start + o.length, color="0.5", alpha=0.25, lw=0, label=label)
        else:
            label = None if "restart" in labelled else "restart (stamps jumped back)"
            ax.axvline(o.start, color="red", ls="--", lw=1, label=label)
        labelled.add(o.kind)


#: the gid of a live parameter change's marker line (and of its label)
PARAMETER_CHANGE_GID = "parameter_change"


def _mark_parameter_changes(ax, analysis) -> None:
    """A vertical line at each live parameter change (a gain set while running), labelled with
    what changed at the top of the axes, on a plot against ``t − t0``."""
    import matplotlib.transforms as mtransforms

    top = mtransforms.blended_transform_factory(ax.transData, ax.transAxes)
    for k, c in enumerate(getattr(analysis, "parameter_changes", [])[:50]):
        ax.axvline(c.t, color="tab:purple", ls="-.", lw=1.2, gid=PARAMETER_CHANGE_GID,
                   label=None if k else "live parameter change")
        label = c.label()
        ax.text(c.t, 0.98, label if len(label) <= 60 else label[:57] + "…", transform=top,
                rotation=90, ha="right", va="top", fontsize="x-small", color="tab:purple",
                gid=PARAMETER_CHANGE_GID)


def _save(fig, path: Path, dpi: int, plt) -> Path:
    fig.tight_layout()
    fig.savefig(path, dpi=dpi, bbox_inches="tight")  # the legends beside the axes included
    plt.close(fig)
    return path
