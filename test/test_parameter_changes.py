"""Live gain changes in a bag: `fblin run` records /parameter_events, the analysis puts each
change on the error's time axis (sim time on a lockstep bag) and the error and command plots
mark it with a labelled vertical line."""
from __future__ import annotations

import sys

import numpy as np
import pytest

from fblin_ros.bag import plots
from fblin_ros.bag.parameter_changes import ParameterChange
from fblin_ros.bag.report import markdown

from conftest import script


def _figures(monkeypatch):
    figures = {}

    def keep(fig, path, dpi, plt):
        fig.canvas.draw()
        figures[path.name] = fig
        return path

    monkeypatch.setattr(plots, "_save", keep)
    return figures


def _markers(fig):
    """(x of each marker line, texts of the labels) of a figure's first axes."""
    ax = fig.axes[0]
    lines = [ln for ln in ax.get_lines() if ln.get_gid() == plots.PARAMETER_CHANGE_GID]
    xs = [float(np.unique(ln.get_xdata())[0]) for ln in lines
          if len(np.unique(ln.get_xdata())) == 1]
    texts = [t.get_text() for t in ax.texts if t.get_gid() == plots.PARAMETER_CHANGE_GID]
    return xs, texts


@pytest.mark.ros
@pytest.mark.slow
def test_a_gain_changed_live_over_dds_is_in_the_bag_and_marked_on_the_plots(
        tmp_path, ros_env, procs, peer, monkeypatch):
    """A lockstep two-link run; once its states are past 1 s of sim time, the test sets the
    controller's natural_frequency over the parameter service. The bag's change sits between
    the sim times seen before the call and after its answer, and error.png / commands.png carry
    its line at that time with the change as label. The sim waits for the test's state reader
    too (``wait_for_subscribers`` 3: controller, recorder, test): a lockstep run is over in
    seconds, and a reader matched late (the error telemetry's, once on a loaded machine) saw
    none of it."""
    from sensor_msgs.msg import JointState

    from fblin_ros.ros.analyze_cli import run_analysis
    from rosutil import parameter_setter

    bag = tmp_path / "bag"
    peer.listen(JointState, "/joint_states")
    box = peer.received["/joint_states"]
    run = procs([script("fblin"), "run", "two_link_computed_torque", "--bag", bag, "-q",
                 "--no-progress", "-p", "manipulator_sim.duration:=4.0",
                 "-p", "manipulator_sim.wait_for_subscribers:=3"], ros_env, "fblin-run")

    def sim_time() -> float:
        return max((m.header.stamp.sec + 1e-9 * m.header.stamp.nanosec for m in box[-50:]),
                   default=-1.0)

    set_array = parameter_setter(peer, "computed_torque")
    peer.spin_until(lambda: sim_time() >= 1.0, 90.0, "1 s of sim time in the states")
    before = sim_time()
    res = set_array("natural_frequency", [12.0])
    assert res.successful, res.reason
    peer.spin_for(0.3)
    after = sim_time()
    assert run.wait(120) == 0, run.output()[-3000:]

    analysis, _ = run_analysis(bag)
    (change,) = analysis.parameter_changes
    assert change.node == "/computed_torque"
    assert change.changes == (("natural_frequency", "[12]"),)
    t0 = 0.0  # the run's first error stamp is sim time 0
    print(f"sim time before the call {before:.3f} s, the change {change.t:.3f} s, "
          f"after the answer {after:.3f} s")
    assert before - t0 - 0.02 <= change.t <= after - t0, (before, change.t, after)
    assert f"| computed_torque: natural_frequency = [12] | {change.t:.3f} |" in markdown(analysis)
    assert analysis.to_dict()["parameter_changes"] == [
        {"t_s": change.t, "node": "/computed_torque", "changes": {"natural_frequency": "[12]"}}]

    figures = _figures(monkeypatch)
    plots.plot_analysis(analysis, tmp_path / "plots")
    for name in ("error.png", "commands.png"):
        xs, texts = _markers(figures[name])
        assert xs == [pytest.approx(change.t, abs=1e-12)], (name, xs)
        assert texts == ["computed_torque: natural_frequency = [12]"], (name, texts)
    labels = figures["error.png"].axes[0].get_legend_handles_labels()[1]
    assert labels.count("live parameter change") == 1


def test_no_change_no_marker_and_each_change_its_own(monkeypatch, tmp_path):
    from test_analysis_clock import lockstep_analysis

    t = np.linspace(0.0, 2.0, 201)
    decay = np.exp(-3 * t)
    e = np.column_stack([decay, 0.5 * decay])
    a = lockstep_analysis()
    a.series = {"error": np.column_stack([t, e, 0 * e, e]), "names": np.array(["x", "z"])}
    figures = _figures(monkeypatch)
    plots.plot_analysis(a, tmp_path)
    assert _markers(figures["error.png"]) == ([], [])
    a.parameter_changes = [ParameterChange(0.5, "/ct", (("kp", "[49]"),)),
                           ParameterChange(1.25, "/ct", (("kp", "[64]"), ("kd", "[16]")))]
    plots.plot_analysis(a, tmp_path)
    xs, texts = _markers(figures["error.png"])
    assert xs == [0.5, 1.25] and texts == ["ct: kp = [49]", "ct: kp = [64], kd = [16]"]


def test_a_change_is_placed_by_the_bags_own_clock(tmp_path):
    """On a lockstep bag the change's wall-clock log time maps to the sim time /clock had last
    published (the controller's stamp is on another clock); without /clock, its own stamp.
    Declarations (new_parameters) are no change."""
    from builtin_interfaces.msg import Time
    from rcl_interfaces.msg import Parameter, ParameterEvent, ParameterType, ParameterValue
    from rosgraph_msgs.msg import Clock

    from fblin_ros.bag.parameter_changes import parameter_changes
    from fblin_ros.bag.writer import BagWriter
    from fblin_ros.ros.bag_io import serialize

    def event(stamp_ns: int, changed: bool = True) -> bytes:
        p = Parameter(name="kp", value=ParameterValue(
            type=ParameterType.PARAMETER_DOUBLE_ARRAY, double_array_value=[49.0]))
        ev = ParameterEvent(stamp=Time(sec=stamp_ns // 10**9, nanosec=stamp_ns % 10**9),
                            node="/ct")
        (ev.changed_parameters if changed else ev.new_parameters).append(p)
        return serialize(ev)

    wall0 = 1_800_000_000 * 10**9
    set_at = wall0 + 2_500_000_001  # wall clock: 2.5 s into the log, sim time 1.25 s
    with BagWriter(tmp_path / "lock") as w:
        w.add_topic("/clock", "rosgraph_msgs/msg/Clock")
        w.add_topic("/parameter_events", "rcl_interfaces/msg/ParameterEvent")
        w.write("/parameter_events", event(wall0, changed=False), wall0)
        for k in range(2001):  # 1 ms of sim time per 2 ms of wall clock
            t_log = wall0 + 2 * k * 10**6
            if t_log > set_at and k and wall0 + 2 * (k - 1) * 10**6 <= set_at:
                w.write("/parameter_events", event(set_at), set_at)
            w.write("/clock", serialize(Clock(clock=Time(sec=k // 1000,
                                                          nanosec=(k % 1000) * 10**6))), t_log)
    (change,) = parameter_changes(tmp_path / "lock", 0, sim_clock=True)
    assert change.t == pytest.approx(1.25, abs=1e-12) and change.node == "/ct"
    assert change.changes == (("kp", "[49]"),)
    (change,) = parameter_changes(tmp_path / "lock", wall0, sim_clock=False)
    assert change.t == pytest.approx(2.500000001, abs=1e-12)  # the event's own stamp
    with BagWriter(tmp_path / "none") as w:
        w.add_topic("/clock", "rosgraph_msgs/msg/Clock")
        w.write("/clock", serialize(Clock()), wall0)
    assert parameter_changes(tmp_path / "none", 0, sim_clock=True) == []


def test_a_parameter_value_reads_as_it_was_set():
    from types import SimpleNamespace as V

    from fblin_ros.bag.parameter_changes import value_text

    assert value_text(V(type=8, double_array_value=[12.0, 9.5])) == "[12, 9.5]"
    assert value_text(V(type=3, double_value=0.25)) == "0.25"
    assert value_text(V(type=4, string_value="hold")) == "'hold'"
    assert value_text(V(type=1, bool_value=True)) == "True"
    assert value_text(V(type=0)) == "(not set)"


if __name__ == "__main__":  # pragma: no cover
    sys.exit(pytest.main([__file__, "-v"]))
