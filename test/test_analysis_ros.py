"""Analysis, replay and playback against a real demo bag: the lockstep two-link computed-torque
bringup (sim + controller + recorder as processes over DDS)."""
from __future__ import annotations

import subprocess
import sys

import numpy as np
import pytest
import yaml

from conftest import CONFIG, script
from rosutil import two_link_sampled_run

pytestmark = pytest.mark.ros
TWO_LINK = str(CONFIG / "robots" / "two_link.urdf")
DURATION = 2.0


def params_file(path, **ct):
    doc = yaml.safe_load((CONFIG / "two_link_computed_torque.yaml").read_text())
    doc["manipulator_sim"]["ros__parameters"].update(duration=DURATION, urdf=TWO_LINK)
    doc["computed_torque"]["ros__parameters"].update(urdf=TWO_LINK, **ct)
    doc["recorder"]["ros__parameters"]["subscribe_last"] = ["/joint_states"]
    path.write_text(yaml.safe_dump(doc))
    return path, doc


@pytest.fixture(scope="module")
def demo(tmp_path_factory):
    """One lockstep run, recorded: (bag, params file, params dict)."""
    import os

    from conftest import fresh_domain_id

    tmp = tmp_path_factory.mktemp("demo")
    params, doc = params_file(tmp / "params.yaml")
    env = dict(os.environ, ROS_DOMAIN_ID=str(fresh_domain_id()),
               ROS_AUTOMATIC_DISCOVERY_RANGE="LOCALHOST", RMW_IMPLEMENTATION="rmw_fastrtps_cpp",
               PYTHONUNBUFFERED="1")
    bag = tmp / "bag"
    proc = subprocess.run([sys.executable, "-m", "fblin_ros.cli", "run", str(params), "--bag",
                           str(bag), "--timeout", "120", "-q"], env=env, capture_output=True,
                          text=True, timeout=180)
    assert proc.returncode == 0, proc.stdout + proc.stderr
    return bag, params, doc


def sampled_run(doc):
    """The same loop in process: sim.py's sampled loop (what lockstep reproduces exactly)."""
    return two_link_sampled_run(doc, DURATION)


def test_demo_bag_analysis_reproduces_the_in_process_metrics(demo):
    from fblin_ros.ros.analyze_cli import run_analysis
    from fblin_ros.bag.metrics import metrics_from_arrays

    bag, params, doc = demo
    model, gains, run = sampled_run(doc)
    a, _ = run_analysis(bag, params)
    assert a.loop == "manipulator" and a.controller == "computed_torque" and a.read.complete
    A = gains.closed_loop_matrix()
    np.testing.assert_allclose(np.sort_complex(np.array(a.designed_eigenvalues)),
                               np.sort_complex(np.linalg.eigvals(A)))
    # the samples the bag holds (all of them unless the recorder fell behind a loaded machine:
    # a lockstep loop does not wait for the recorder)
    from fblin_ros.bag import BagReader, cdr

    stamps = np.array([cdr.joint_state(m.data)[0] for m in BagReader(bag).messages(
        ["/computed_torque/error"], decode=False)])
    rows = np.searchsorted(np.round(run.t * 1e9).astype(np.int64), stamps)
    assert len(rows) >= 0.9 * len(run.t) and rows[0] == 0
    np.testing.assert_array_equal(np.round(run.t[rows] * 1e9).astype(np.int64), stamps)
    # a sampled bag is predicted by the sampled loop: the designed A with the controller's hold
    from fblin_ros.params import sampled_loop_from_params

    loop = sampled_loop_from_params("computed_torque", doc["computed_torque"]["ros__parameters"],
                                    model.n)
    expected = metrics_from_arrays(run.t[rows], run.error[rows, :2], run.error[rows, 2:],
                                   run.u[rows], names=model.joint_names, A=loop.A, hold=loop.hold)
    for got, exp in zip(a.outputs, expected):
        for field in ("rms_error", "max_error", "final_error", "initial_error", "rms_effort",
                      "max_effort", "effort_integral", "prediction_rms_deviation",
                      "prediction_fit", "settling_band"):
            assert getattr(got, field) == pytest.approx(getattr(exp, field), rel=1e-9,
                                                        abs=1e-9), field
        assert got.settling_time == pytest.approx(exp.settling_time, abs=1e-9)
    assert a.flags is not None and a.flags.messages > 0


def test_replay_reproduces_the_recorded_commands(demo, tmp_path):
    from fblin_ros.ros.replay import replay

    bag, params, _ = demo
    same = replay(bag, params)
    err = same.topics["/computed_torque/error"]  # stamped: paired by stamp; effort = u
    assert err.compared >= 0.9 * same.states and err.max_abs_diff <= 1e-9, same.markdown()
    assert same.topics["/computed_torque/reference"].max_abs_diff <= 1e-9
    cmd = same.topics["/effort_controller/commands"]  # unstamped: paired in order
    steps = int(round(DURATION / 0.001)) + 1
    if same.states == steps and cmd.recorded >= steps:  # nothing lost by the recorder
        assert same.ok, same.markdown()
        assert cmd.compared == steps and cmd.max_abs_diff <= 1e-9

    changed, _ = params_file(tmp_path / "changed.yaml", natural_frequency=[9.0])
    diff = replay(bag, changed)
    assert not diff.ok
    d = diff.topics["/computed_torque/error"]
    assert d.first_over == 0 and d.max_abs_diff > 1e-3  # the first command already differs
    # through the CLI: the report, and exit status 1 for a difference
    bad = subprocess.run([script("fblin"), "replay", str(bag), "--params", str(changed)],
                         capture_output=True, text=True, timeout=60)
    assert bad.returncode == 1 and "differs" in bad.stdout, bad.stdout + bad.stderr
    assert "/computed_torque/error" in bad.stdout


def test_replay_refuses_bad_input(demo, tmp_path):
    from fblin_ros.ros.replay import replay

    bag, params, _ = demo
    only_sim = tmp_path / "sim.yaml"
    only_sim.write_text("manipulator_sim:\n  ros__parameters:\n    dt: 0.001\n")
    with pytest.raises(ValueError, match="controller"):
        replay(bag, only_sim)
    with pytest.raises(FileNotFoundError):
        replay(bag, tmp_path / "nope.yaml")
    with pytest.raises(ValueError, match="no section"):
        replay(bag, params, node="unicycle_controller")


def test_play_republishes_bytes_on_the_original_timing(demo, procs, ros_env, tmp_path):
    from fblin_ros.bag import BagReader, cdr

    src, _, _ = demo
    topics = ["/joint_states", "/effort_controller/commands", "/computed_torque/error"]
    rec_params = tmp_path / "rec.yaml"
    rec_params.write_text(yaml.safe_dump({"recorder": {"ros__parameters": {
        "topics": topics + ["/clock"], "bag_dir": str(tmp_path / "copy"),
        "types": ["/joint_states:sensor_msgs/msg/JointState",
                  "/effort_controller/commands:std_msgs/msg/Float64MultiArray",
                  "/computed_torque/error:sensor_msgs/msg/JointState",
                  "/clock:rosgraph_msgs/msg/Clock"]}}}))
    rec = procs([script("recorder"), "--ros-args", "--params-file", str(rec_params)], ros_env,
                "recorder")
    player = procs([script("fblin"), "play", str(src), "--topics", *topics, "--delay", "0.5",
                    "--wait-for-subscribers", "1"], ros_env, "player")
    assert player.wait(60) == 0, player.output()
    rec.signal()
    assert rec.wait(10) == 0, rec.output()

    def load(bag):
        out = {}
        for m in BagReader(bag).messages(decode=False):
            out.setdefault(m.topic, []).append((m.log_time, m.data))
        return out

    a, b = load(src), load(tmp_path / "copy")
    for t in topics:
        assert [d for _, d in b[t]] == [d for _, d in a[t]], t  # same bytes, same order
        ta, tb = np.array([x for x, _ in a[t]]), np.array([x for x, _ in b[t]])
        jitter = np.abs(np.diff(tb) - np.diff(ta)) * 1e-9
        assert np.median(jitter) < 2e-3, t
        # the span, past the first messages (whose receipt also creates the recorder's channels)
        assert abs((tb[-1] - tb[20]) - (ta[-1] - ta[20])) * 1e-9 < 0.1, t
    clock = np.array([cdr.clock(d) for _, d in b["/clock"]])
    assert len(clock) > 10 and np.all(np.diff(clock) > 0)
    t_first = min(a[t][0][0] for t in topics)
    t_last = max(a[t][-1][0] for t in topics)
    assert t_first - 20_000_000 <= clock[0] and clock[-1] <= t_last + 20_000_000  # bag time


def test_play_refuses_bad_input(demo):
    from fblin_ros.ros.play import make_player

    bag, _, _ = demo
    with pytest.raises(ValueError, match="no topic"):
        make_player(bag, topics=["/nope"])
    with pytest.raises(ValueError, match="rate"):
        make_player(bag, rate=0.0)


def test_contract_only_bag_gets_its_telemetry_by_replay(demo, tmp_path):
    """A bag with only joint_states and the commands (what a robot's rosbag2 record holds):
    with the controller's parameters the analysis computes the error offline — the same
    metrics as from the recorded telemetry."""
    from fblin_ros.bag import BagReader, BagWriter
    from fblin_ros.ros.analyze_cli import run_analysis

    bag, params, _ = demo
    contract = tmp_path / "contract"
    with BagWriter(contract) as w:
        for m in BagReader(bag).messages(["/joint_states", "/effort_controller/commands"],
                                         decode=False):
            w.add_topic(m.topic, m.type)
            w.write(m.topic, m.data, m.log_time)
    without, _ = run_analysis(contract)
    assert without.outputs == [] and any("error" in m for m in without.missing)
    full, _ = run_analysis(bag, params)
    derived, _ = run_analysis(contract, params)
    assert any("computed offline" in n for n in derived.notes)
    assert set(derived.topics) == {"/joint_states", "/effort_controller/commands"}
    n_full = full.topics["/computed_torque/error"].count
    if n_full == full.topics["/joint_states"].count:  # nothing lost by the recorder
        for a, b in zip(derived.outputs, full.outputs):
            assert a.rms_error == pytest.approx(b.rms_error, rel=1e-12)
            assert a.settling_time == pytest.approx(b.settling_time, abs=1e-12)
            assert a.prediction_fit == pytest.approx(b.prediction_fit, rel=1e-9)


def test_replay_and_analysis_with_topics_of_unknown_types(demo, tmp_path):
    """The demo bag plus a topic whose type is not installed here (a camera's, say): replay
    and analysis give what they give on the demo bag itself; play leaves that topic out."""
    from fblin_ros.ros.analyze_cli import run_analysis
    from fblin_ros.ros.play import make_player
    from fblin_ros.ros.replay import replay
    from test_bag_foreign import make_typestore, with_foreign_topic

    ts = make_typestore()
    bag, params, _ = demo
    plus = with_foreign_topic(bag, tmp_path / "plus", ts)
    a, b = replay(bag, params), replay(plus, params)
    assert b.states == a.states and b.ok == a.ok
    assert {t: (d.compared, d.max_abs_diff) for t, d in b.topics.items()} == \
        {t: (d.compared, d.max_abs_diff) for t, d in a.topics.items()}
    x, _ = run_analysis(bag, params)
    y, _ = run_analysis(plus, params)
    assert y.outputs == x.outputs and y.topics["/camera/basic"].count == 50
    out = subprocess.run([script("fblin"), "analyze", str(plus), "--params", str(params)],
                         capture_output=True, text=True, timeout=120)
    assert out.returncode == 0 and "/camera/basic" in out.stdout, out.stderr
    with pytest.raises(ValueError, match="not installed"):
        make_player(plus, topics=["/camera/basic"])


def test_unicycle_bag_dynamic_controller_replays_exactly(tmp_path, ros_env):
    """A dynamic law (the unicycle's compensator ξ integrates across states): replay through
    the node reproduces command, reference, error and ξ; the analysis plots the path."""
    from fblin_ros.ros.analyze_cli import run_analysis
    from fblin_ros.bag.plots import plot_analysis
    from fblin_ros.ros.replay import replay

    doc = yaml.safe_load((CONFIG / "unicycle.yaml").read_text())
    doc["unicycle_sim"]["ros__parameters"]["duration"] = 2.0
    params = tmp_path / "unicycle.yaml"
    params.write_text(yaml.safe_dump(doc))
    bag = tmp_path / "uni"
    proc = subprocess.run([sys.executable, "-m", "fblin_ros.cli", "run", str(params), "--bag",
                           str(bag), "--timeout", "90", "-q"], env=ros_env, capture_output=True,
                          text=True, timeout=120)
    assert proc.returncode == 0, proc.stdout + proc.stderr
    rep = replay(bag, params)
    for topic in ("/unicycle_controller/error", "/unicycle_controller/xi"):
        d = rep.topics[topic]
        assert d.compared >= 0.9 * rep.states and d.max_abs_diff <= 1e-9, rep.markdown()
    a, _ = run_analysis(bag, params)
    assert a.loop == "unicycle" and [o.name for o in a.outputs] == ["x", "y"]
    assert [i.name for i in a.inputs] == ["linear.x", "angular.z"]
    assert a.designed_eigenvalues is not None
    paths = plot_analysis(a, tmp_path / "plots")
    assert "tracking.png" in [p.name for p in paths]
