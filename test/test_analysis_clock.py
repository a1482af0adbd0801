"""Analysis that knows its clock: a lockstep bag's durations labelled (sim time, wall clock),
its wall-clock rates said to be so, wall-clock state ages on sim-time stamps left out with the
reason; a reason whenever nothing was identified; "no transient" instead of a fit or settling
time for a channel that started inside its band."""
from __future__ import annotations

import numpy as np
import pytest

from fblin_ros.bag.identify import Identifier
from fblin_ros.bag.metrics import OutputMetrics
from fblin_ros.bag.report import Analysis, markdown
from fblin_ros.bag.streams import FlagTimes, TopicStats


def _output(name, initial, fit):
    return OutputMetrics(name=name, rms_error=0.01, max_error=initial or 1e-4,
                         final_error=1e-6, initial_error=initial, settling_time=0.0 if not
                         initial else 0.6, settling_band=1e-3, prediction_fit=fit,
                         prediction_rms_deviation=1e-8)


def lockstep_analysis(**kw) -> Analysis:
    topics = {t: TopicStats(t, "x/msg/Y", count=1001) for t in ("/clock", "/joint_states")}
    flags = FlagTimes()
    flags.value_range = {"ct: controller: state_age": [1.798e9, 1.798e9],
                         "ct: controller: stamp_gap_max": [0.0, 0.001]}
    return Analysis(bag="b", loop="quadrotor", controller="ct", topics=topics,
                    outputs=[_output("x", 0.2, 0.9999), _output("z", 0.0, 0.0)], flags=flags,
                    duration=1.0, start_ns=0, end_ns=4_383_000_000, sample_period=0.001, **kw)


def test_a_lockstep_bag_says_which_clock_each_figure_is_on():
    text = markdown(lockstep_analysis(identify_reason="too few steps"))
    assert "duration 1.000 s (sim time, the stamps)" in text
    assert "logged over 4.383 s (wall clock, the log times)" in text
    assert "sim time ran 1.000 s in 4.383 s of wall clock (lockstep): topic rates and gaps " \
        "are left out" in text and "T = 0.001 s of sim time" in text
    assert "| topic | type | messages |\n" in text and "| /clock | x/msg/Y | 1001 |" in text
    assert "rate [Hz" not in text and "max gap" not in text  # no wall-clock timing at all
    assert "say nothing of the loop" in lockstep_analysis().to_dict()["topic_timing"]
    assert "1.798e+09" not in text and "left out: state_age" in text
    assert "| ct: controller: stamp_gap_max | 0 | 0.001 |" in text
    assert "identified from the data — not identified: too few steps" in text


def test_a_channel_without_initial_error_has_no_transient_not_a_zero_fit():
    text = markdown(lockstep_analysis())
    row = next(ln for ln in text.splitlines() if ln.startswith("| z |"))
    assert row.count("no transient") == 2 and "| 0 |" not in row
    row = next(ln for ln in text.splitlines() if ln.startswith("| x |"))
    assert "no transient" not in row and "| 1 |" in row


def test_the_json_of_a_channel_without_initial_error_has_no_fit_or_settling_and_says_why():
    import json

    d = json.loads(json.dumps(lockstep_analysis().to_dict(), allow_nan=False))
    x, z = d["outputs"]
    assert z["transient"] == "none" and z["settling_time"] is None and z["prediction_fit"] is None
    assert "started inside its settling band" in z["transient_reason"]
    assert x["transient"] == "settled" and x["settling_time"] == 0.6
    assert x["prediction_fit"] == 0.9999 and "transient_reason" not in x


def test_the_run_summary_gives_no_fit_for_a_channel_without_transient(monkeypatch, capsys,
                                                                      tmp_path):
    from fblin_ros.ros import analyze_cli, bringup, summary

    def no_table(bag):
        raise ValueError("no joint table")

    monkeypatch.setattr(summary, "print_tracking_summary", no_table)
    monkeypatch.setattr(analyze_cli, "run_analysis", lambda bag: (lockstep_analysis(), None))
    bringup.print_run_summary(tmp_path)
    out = capsys.readouterr().out
    assert "x: the measured error follows the designed expm(A t) z0 with fit 0.999900" in out
    assert "z: no transient" in out and "z: the measured" not in out


def test_a_realtime_bag_keeps_its_rates_unlabelled():
    a = lockstep_analysis()
    a.end_ns = 1_000_000_000  # sim time kept pace with the wall clock
    text = markdown(a)
    assert "| rate [Hz] |" in text and "lockstep" not in text and "wall clock since" not in text


def test_a_lockstep_bags_times_since_its_first_log_say_they_are_wall_clock():
    from fblin_ros.bag.streams import FlagTimes

    a = lockstep_analysis()
    a.flags.run_end_ns = 4_000_000_000
    assert a.end == ("normal: the sim finished its run at bag time 4.000 s (wall clock since "
                     "the first log time)")
    a.episodes = [("ct: controller", "stale state", 1.5, 0.25)]
    assert "| diagnostic ERROR episode | from bag time [s, wall clock] | for [s] |" in markdown(a)
    a.end_ns, a.flags = 1_000_000_000, FlagTimes()  # realtime: bag time and sim time keep pace
    a.flags.run_end_ns = 1_000_000_000
    assert a.end == "normal: the sim finished its run at bag time 1.000 s"


def test_the_identifier_says_why_it_identified_nothing():
    ident = Identifier(2)
    ident.z0 = np.array([1.0, 0.0])
    t = np.arange(3) * 1_000_000
    ident.add_batch(t, np.array([[1.0, 0.0], [0.9, -0.1], [0.8, -0.2]]))
    assert ident.result() is None and "needed" in ident.reason
    ident = Identifier(2)
    ident.z0 = np.array([1.0, 1.0])
    t = np.arange(200) * 1_000_000
    e = np.exp(-8 * t * 1e-9)
    ident.add_batch(t, np.column_stack([e, e]))  # two components that move alike
    assert ident.result() is None and "not excited independently" in ident.reason


@pytest.mark.ros
@pytest.mark.slow
def test_a_model_bag_names_its_inputs_as_the_model_file_does(tmp_path, ros_env):
    """`fblin run model_example3 -p model_sim.duration:=1.0` ends with the summary (a loop
    without a joint table), and the analysis calls the input `u`, as config/models/example3.yaml
    does, not `u0`."""
    import subprocess
    import sys

    from fblin_ros.ros.analyze_cli import run_analysis

    bag = tmp_path / "bag"
    proc = subprocess.run([sys.executable, "-m", "fblin_ros.cli", "run", "model_example3", "--bag",
                           str(bag), "-q", "-p", "model_sim.duration:=1.0"], env=ros_env,
                          capture_output=True, text=True, timeout=240)
    assert proc.returncode == 0, proc.stdout[-3000:] + proc.stderr[-3000:]
    assert "| output | RMS error | max error | final error |" in proc.stdout
    assert "y: the measured error follows the designed expm(A t) z0 with fit" in proc.stdout
    analysis, _ = run_analysis(bag)
    assert [i.name for i in analysis.inputs] == ["u"]
    assert "| u |" in markdown(analysis)


def test_plots_have_units_legends_beside_the_axes_and_the_quadrotors_z_and_yaw(tmp_path,
                                                                                 monkeypatch):
    from fblin_ros.bag import plots

    figures = {}

    def keep(fig, path, dpi, plt):
        fig.canvas.draw()
        figures[path.name] = fig
        return path

    monkeypatch.setattr(plots, "_save", keep)
    t = np.linspace(0.0, 2.0, 201)
    decay = np.exp(-3 * t)
    e = np.column_stack([decay, 0.5 * decay, 0 * t, 0.2 * decay])
    err = np.column_stack([t, e, 0 * e, e])  # t | e | ė | expm(A t) z0
    ref = np.column_stack([t, np.cos(t), np.sin(t), 1.5 + 0 * t, 0.3 * t])
    cmd = np.column_stack([t, 9.81 + 0 * t, 0 * t, 0 * t, 0 * t])
    a = lockstep_analysis()
    a.planar = True
    a.series = {"error": err, "reference": ref, "command": cmd,
                "names": np.array(["x", "y", "z", "yaw"])}
    plots.plot_analysis(a, tmp_path)
    track = figures["tracking.png"]
    labels = [ax.get_ylabel() for ax in track.axes]
    assert labels == ["y [m]", "z [m]", "yaw [rad]"]  # the path, then z and yaw over time
    assert track.axes[0].get_xlabel() == "x [m]" and track.axes[-1].get_xlabel() == "t [s]"
    for name in ("error.png", "commands.png"):
        ax = figures[name].axes[0]
        assert "[" in ax.get_ylabel(), ax.get_ylabel()  # a unit
        legend = ax.get_legend().get_window_extent()
        assert legend.x0 >= ax.get_window_extent().x1  # beside the data, not over it
    assert figures["commands.png"].axes[0].get_ylabel() == "command [N | N·m]"
