"""Bag analysis: a bag of a simulated computed-torque run gives back the run's own metrics, the
designed linear dynamics predict the continuous loop exactly, and what is missing or cut off is
reported. ROS-free (bags written with fblin_ros.bag.runbag)."""
from __future__ import annotations

import dataclasses
import json
import math

import numpy as np
import pytest
import yaml

from fblin_ros import cli
from fblin_ros.bag import encoders
from fblin_ros.bag.analysis import analyze_bag
from fblin_ros.ros.analyze_cli import load_ros_params
from fblin_ros.params import closed_loop_from_params
from fblin_ros.bag.contracts import find_loop
from fblin_ros.bag.metrics import ErrorAccumulator, metrics_from_arrays
from fblin_ros.bag.runbag import write_manipulator_run
from fblin_ros.bag.streams import Decimated
from fblin_ros.bag.writer import BagWriter
from fblin_ros.laws.computed_torque import ComputedTorqueController, joint_gains
from fblin_ros.plants.manipulator import ManipulatorModel, ManipulatorPlant
from fblin_ros.references.joint import JointSinusoid
from fblin_ros.sim import simulate

from conftest import CONFIG

URDF = CONFIG / "robots" / "two_link.urdf"
WN, ZETA = [6.0, 8.0], [0.7, 1.0]
REF = JointSinusoid(offset=[0.3, -0.2], amplitude=[0.2, 0.1], frequency=[0.5, 0.7])
X0 = np.array([0.6, -0.5, 0.0, 0.0])
PARAMS = f"""computed_torque:
  ros__parameters:
    urdf: {URDF}
    natural_frequency: {WN}
    damping: {ZETA}
manipulator_sim:
  ros__parameters:
    dt: 0.001
"""


def gains():
    return joint_gains(n=2, natural_frequency=WN, damping=ZETA)


def run_loop(mode: str, *, mass_scale: float = 1.0, effort_limit=None, t_final: float = 2.0):
    model = ManipulatorModel.from_urdf(URDF)
    plant = ManipulatorPlant(model, effort_limit=False)
    ctl_model = ManipulatorModel.from_urdf(URDF, mass_scale=mass_scale)
    ctl = ComputedTorqueController(ctl_model, REF, gains(), effort_limit=(
        np.full(2, np.inf) if effort_limit is None else np.asarray(effort_limit, float)))
    return model, simulate(plant=plant, controller=ctl, x0=X0, t_final=t_final, dt=1e-3,
                           mode=mode)


@pytest.fixture(scope="module")
def sampled(tmp_path_factory):
    model, run = run_loop("sampled")
    bag = write_manipulator_run(run, tmp_path_factory.mktemp("a") / "sampled",
                                joint_names=model.joint_names, reference=REF, chunk_size=32768)
    return model, run, bag


def in_process(run, names, A=None):
    return metrics_from_arrays(run.t, run.error[:, :2], run.error[:, 2:], run.u, names=names, A=A)


def assert_metrics_equal(got, expected, tol=1e-9):
    assert [o.name for o in got] == [o.name for o in expected]
    for g, e in zip(got, expected):
        for f in dataclasses.fields(g):
            a, b = getattr(g, f.name), getattr(e, f.name)
            if isinstance(a, float) or isinstance(b, float):
                assert a == pytest.approx(b, rel=tol, abs=tol), (g.name, f.name, a, b)
            else:
                assert a == b, (g.name, f.name)


def test_bag_reproduces_in_process_metrics(sampled):
    model, run, bag = sampled
    A = gains().closed_loop_matrix()
    a = analyze_bag(bag, A=A)
    assert a.loop == "manipulator" and a.controller == "computed_torque"
    assert a.missing == [] and a.read.complete
    assert_metrics_equal(a.outputs, in_process(run, model.joint_names, A))
    # independent checks of the definitions on the raw arrays
    e = run.error[:, :2]
    np.testing.assert_allclose([o.rms_error for o in a.outputs], np.sqrt(np.mean(e**2, axis=0)),
                               rtol=1e-12)
    np.testing.assert_allclose([o.max_effort for o in a.outputs], np.abs(run.u).max(axis=0))
    np.testing.assert_allclose([o.effort_integral for o in a.outputs],
                               np.sum(run.u[:-1] ** 2 * np.diff(run.t)[:, None], axis=0))
    for i, o in enumerate(a.outputs):
        outside = np.flatnonzero(np.abs(e[:, i]) > o.settling_band)
        assert o.settling_time == pytest.approx(run.t[outside[-1]], abs=1e-9)
        assert o.settling_band == pytest.approx(0.02 * abs(X0[i] - REF.derivatives(0)[0, i]))
    assert a.duration == pytest.approx(2.0)
    assert {t: s.count for t, s in a.topics.items()}["/computed_torque/error"] == len(run.t)
    st = a.topics["/joint_states"]
    assert st.rate == pytest.approx(1000.0) and st.gaps == 0 and st.max_gap == pytest.approx(1e-3)
    # the sampled loop is O(dt) away from the designed one: a good but not perfect fit
    assert all(0.99 < o.prediction_fit < 1.0 for o in a.outputs)


def test_continuous_loop_is_the_designed_linear_system(tmp_path):
    """Exact model, continuous loop: measured error = expm(A t) z0 to integrator precision,
    and the eigenvalues identified from the data are the designed ones."""
    model, run = run_loop("continuous")
    bag = write_manipulator_run(run, tmp_path / "cont", joint_names=model.joint_names)
    A = gains().closed_loop_matrix()
    a = analyze_bag(bag, A=A)
    for o in a.outputs:
        assert o.prediction_max_deviation < 1e-9 and o.prediction_fit > 1 - 1e-9
    designed = np.sort_complex(np.linalg.eigvals(A))
    identified = np.sort_complex(np.array(a.identified.eigenvalues))
    np.testing.assert_allclose(identified, designed, atol=2e-3)  # -8 is a double pole
    assert a.identified.sample_period == pytest.approx(1e-3)

    # a 30 % mass error in the controller's model: the prediction no longer holds
    _, run_bad = run_loop("continuous", mass_scale=1.3)
    bad = analyze_bag(write_manipulator_run(run_bad, tmp_path / "bad",
                                            joint_names=model.joint_names), A=A)
    dev_good = max(o.prediction_rms_deviation for o in a.outputs)
    dev_bad = max(o.prediction_rms_deviation for o in bad.outputs)
    assert dev_bad > 1e6 * dev_good and min(o.prediction_fit for o in bad.outputs) < 0.99


def test_saturation_time_from_diagnostics(tmp_path):
    model, run = run_loop("sampled", effort_limit=[22.0, 8.0])
    sat = np.array([f["saturated"] for f in run.flags])
    assert 0 < sat.sum() < len(sat)
    bag = write_manipulator_run(run, tmp_path / "sat", joint_names=model.joint_names)
    a = analyze_bag(bag, A=gains().closed_loop_matrix())
    key = "computed_torque: controller: saturated"
    # a sample's flag holds until the next sample (ZOH), as the diagnostics report it
    dt = np.diff(np.append(run.t, run.t[-1]))
    assert a.flags.seconds[key] == pytest.approx(float(np.sum(dt[sat])), abs=1e-9)
    assert a.flags.activations[key] == int(np.sum(np.diff(sat.astype(int)) == 1) + sat[0])
    # saturation breaks the linear loop: the prediction explains less
    assert min(o.prediction_fit for o in a.outputs) < 0.99
    assert "saturated" in a.markdown()


def test_missing_topics_are_reported(tmp_path):
    with BagWriter(tmp_path / "bare") as w:
        w.add_topic("/joint_states", "sensor_msgs/msg/JointState")
        w.add_topic("/odom_not_used", "nav_msgs/msg/Odometry")
        for k in range(10):
            w.write("/joint_states", encoders.encode_joint_state(k, ["a"], [0.0], [0.0]), k + 1)
    a = analyze_bag(tmp_path / "bare")
    assert a.outputs == [] and a.loop == "manipulator"
    text = " ".join(a.missing)
    assert "effort_controller/commands" in text and "/error" in text and "/diagnostics" in text
    assert any("/odom_not_used: declared but no message" in n for n in a.notes)
    assert "missing topics" in a.markdown()
    assert cli.main(["analyze", str(tmp_path / "bare"), "--no-progress"]) == 1


def test_truncated_bag_reports_the_readable_part(sampled, tmp_path):
    model, run, bag = sampled
    mcap = bag / "sampled_0.mcap"
    data = mcap.read_bytes()
    cut_dir = tmp_path / "cut"
    cut_dir.mkdir()
    (cut_dir / "metadata.yaml").write_text((bag / "metadata.yaml").read_text())
    (cut_dir / "sampled_0.mcap").write_bytes(data[: len(data) // 2])
    A = gains().closed_loop_matrix()
    a = analyze_bag(cut_dir, A=A)
    assert not a.read.complete and any("truncated" in n for n in a.notes)
    n_read = a.topics["/computed_torque/error"].count
    assert 0 < n_read < len(run.t)
    # the metrics are those of the readable prefix
    sl = slice(0, n_read)
    expected = metrics_from_arrays(run.t[sl], run.error[sl, :2], run.error[sl, 2:], run.u[sl],
                                   names=model.joint_names, A=A)
    assert_metrics_equal(a.outputs, expected)
    d = a.to_dict()
    assert d["file"]["complete"] is False and d["file"]["readable_bytes"] <= len(data) // 2
    json.dumps(d, allow_nan=False)


def test_plots_are_written(sampled, tmp_path):
    import matplotlib.image

    from fblin_ros.bag.plots import plot_analysis

    _, _, bag = sampled
    a = analyze_bag(bag, A=gains().closed_loop_matrix())
    paths = plot_analysis(a, tmp_path / "plots", effort_limits=[200.0, 200.0])
    assert sorted(p.name for p in paths) == ["commands.png", "error.png", "tracking.png"]
    for p in paths:
        img = matplotlib.image.imread(p)
        h, w = img.shape[:2]
        assert w >= 600 and h >= 400, (p.name, img.shape)
        assert img[..., :3].std() > 0.01  # not blank


def test_cli_analyze_and_compare(sampled, tmp_path, capsys):
    model, run, bag = sampled
    params = tmp_path / "ct.yaml"
    params.write_text(PARAMS)
    out_json = tmp_path / "a.json"
    assert cli.main(["analyze", str(bag), "--params", str(params), "--json", str(out_json),
                     "--plots", str(tmp_path / "p"), "--no-progress"]) == 0
    text = capsys.readouterr().out
    assert "| joint1 |" in text and "prediction fit" in text and "wrote" in text
    d = json.loads(out_json.read_text())
    A = gains().closed_loop_matrix()
    expected = in_process(run, model.joint_names, A)
    assert d["outputs"][0]["rms_error"] == pytest.approx(expected[0].rms_error, rel=1e-12)
    assert d["designed_eigenvalues"] is not None and d["loop"] == "manipulator"

    # a second gain set, its own params.yaml inside the bag directory
    slow = joint_gains(n=2, natural_frequency=3.0, damping=1.0)
    model2 = ManipulatorModel.from_urdf(URDF)
    ctl = ComputedTorqueController(model2, REF, slow, effort_limit=np.full(2, np.inf))
    run2 = simulate(plant=ManipulatorPlant(model2, effort_limit=False), controller=ctl, x0=X0,
                    t_final=2.0, dt=1e-3, mode="sampled")
    bag2 = write_manipulator_run(run2, tmp_path / "slow", joint_names=model2.joint_names)
    (bag2 / "params.yaml").write_text(
        "computed_torque:\n  ros__parameters:\n    natural_frequency: 3.0\n    damping: 1.0\n")
    assert cli.main(["compare", str(bag), str(bag2), "--no-progress", "--json", "-"]) == 0
    both = json.loads(capsys.readouterr().out)
    assert [x["bag"] for x in both] == [str(bag), str(bag2)]
    assert both[0]["designed_eigenvalues"] is None  # no params for the first bag
    assert both[1]["designed_eigenvalues"] is not None
    assert both[1]["outputs"][0]["rms_error"] > both[0]["outputs"][0]["rms_error"]
    assert cli.main(["compare", str(bag), str(bag2), "--params", str(params), str(params),
                     "--no-progress"]) == 0
    table = capsys.readouterr().out
    assert "| joint1 | settling time [s] |" in table and "slow" in table


def test_params_loading():
    p = yaml.safe_load(PARAMS)
    assert p["computed_torque"]["ros__parameters"]["damping"] == ZETA
    two_link = {"urdf": "robots/two_link.urdf"}
    A = closed_loop_from_params("computed_torque", {**two_link, "kp": [36.0, 64.0],
                                                    "kd": [8.4, 16.0]}, 2)
    np.testing.assert_allclose(A, gains().closed_loop_matrix())
    # the robot's URDF is not on this machine: A of a joint-space law from its gains alone
    A = closed_loop_from_params("computed_torque", {"urdf": "elsewhere/arm.urdf",
                                                    "kp": [36.0, 64.0], "kd": [8.4, 16.0]}, 2)
    np.testing.assert_allclose(A, gains().closed_loop_matrix())
    A = closed_loop_from_params("unicycle_controller", {"poles": [-2.0, -3.0]}, 2)
    assert sorted(np.linalg.eigvals(A).real) == pytest.approx([-3, -3, -2, -2])
    with pytest.raises(ValueError, match="Hurwitz|> 0"):
        closed_loop_from_params("computed_torque", {**two_link, "kp": [-1.0], "kd": [1.0]}, 2)


def test_params_file_errors(tmp_path):
    bad = tmp_path / "bad.yaml"
    bad.write_text("a: [unclosed\n")
    with pytest.raises(ValueError, match="not YAML"):
        load_ros_params(bad)
    with pytest.raises(FileNotFoundError):
        load_ros_params(tmp_path / "nope.yaml")
    nested = tmp_path / "ns.yaml"
    nested.write_text("robot1:\n  computed_torque:\n    ros__parameters:\n      reference:\n"
                      "        type: setpoint\n      kp: 4.0\n      kd: 4.0\n")
    assert load_ros_params(nested) == {"computed_torque": {"reference.type": "setpoint",
                                                           "kp": 4.0, "kd": 4.0}}


def test_gainless_params_give_a_note(sampled, tmp_path):
    _, _, bag = sampled
    params = tmp_path / "nogains.yaml"
    params.write_text("manipulator_sim:\n  ros__parameters:\n    dt: 0.001\n")
    from fblin_ros.ros.analyze_cli import run_analysis

    a, _ = run_analysis(bag, params)
    assert a.outputs and a.designed_eigenvalues is None
    assert any("no controller gains" in n for n in a.notes)


def test_streaming_state_is_bounded():
    """Series stay bounded however long the stream (decimation), and batches give the same
    metrics as one pass over all samples."""
    d = Decimated(2, max_points=50)
    for k in range(100_000):
        d.add((k, 2 * k))
    arr = d.array()
    assert len(arr) < 100 and arr[0, 0] == 0 and np.all(np.diff(arr[:, 0]) == d.stride)
    rng = np.random.default_rng(1)
    t = np.arange(30_000) * 1e-3
    e = rng.normal(size=(30_000, 2)) * np.exp(-t)[:, None]
    ed = rng.normal(size=(30_000, 2))
    u = rng.normal(size=(30_000, 2))
    acc = ErrorAccumulator(["a", "b"], plot_points=100)
    for s in range(0, len(t), 977):  # odd batch size
        acc.add_batch(np.round(t[s:s + 977] * 1e9).astype(np.int64),
                      np.hstack([e[s:s + 977], ed[s:s + 977]]), u[s:s + 977])
    assert_metrics_equal(acc.metrics(), metrics_from_arrays(t, e, ed, u, names=["a", "b"]),
                         tol=1e-12)
    assert len(acc.series.rows) < 200


def test_loop_detection():
    t = {"/robot1/joint_states": "sensor_msgs/msg/JointState",
         "/robot1/effort_controller/commands": "std_msgs/msg/Float64MultiArray",
         "/robot1/computed_torque/error": "sensor_msgs/msg/JointState",
         "/robot1/pfl_controller/error": "sensor_msgs/msg/JointState"}
    roles = find_loop(t)
    assert roles.contract.loop == "manipulator" and roles.state == "/robot1/joint_states"
    assert find_loop(t, controller="pfl_controller").error == "/robot1/pfl_controller/error"
    uni = find_loop({"/odom": "nav_msgs/msg/Odometry", "/cmd_vel": "geometry_msgs/msg/Twist"})
    assert uni.contract.loop == "unicycle"
    uav = find_loop({"/odom": "nav_msgs/msg/Odometry",
                     "/cmd_wrench": "geometry_msgs/msg/WrenchStamped"})
    assert uav.contract.loop == "planar_uav" and uav.contract.planar
    # the quadrotor shares odom + cmd_wrench: its controller's telemetry tells them apart
    quad = find_loop({"/odom": "nav_msgs/msg/Odometry",
                      "/cmd_wrench": "geometry_msgs/msg/WrenchStamped",
                      "/quadrotor_controller/error": "sensor_msgs/msg/JointState"})
    assert quad.contract.loop == "quadrotor" and quad.controller == "quadrotor_controller"
    assert find_loop({"/odom": "nav_msgs/msg/Odometry",
                      "/cmd_wrench": "geometry_msgs/msg/WrenchStamped"},
                     controller="quadrotor_controller").contract.loop == "quadrotor"
    assert find_loop({}).contract is None
    with pytest.raises(ValueError, match="unknown loop"):
        find_loop(t, loop="hovercraft")
    assert math.isfinite(0.0)


def test_bare_mcap_file_gives_the_same_metrics(sampled):
    _, _, bag = sampled
    A = gains().closed_loop_matrix()
    from_dir = analyze_bag(bag, A=A)
    from_file = analyze_bag(bag / "sampled_0.mcap", A=A)
    assert_metrics_equal(from_file.outputs, from_dir.outputs, tol=0.0)
    assert from_file.topics.keys() == from_dir.topics.keys()


def test_a_sampled_bag_is_predicted_by_its_own_sampled_loop(tmp_path):
    """A 100 Hz zero-order-hold loop: the eigenvalues identified from its bag are the sampled
    loop's (the designed A discretized with the zoh at the bag's 10 ms: −10.3, −6.8, −4.3±4.4j),
    not the designed ones (−8 twice, −4.2±4.3j); given the hold, the analysis predicts with that
    loop and its deviation drops, over the transient most of all."""
    model = ManipulatorModel.from_urdf(URDF)
    ctl = ComputedTorqueController(model, REF, gains(), hold="zoh")
    run = simulate(plant=ManipulatorPlant(ManipulatorModel.from_urdf(URDF), effort_limit=False),
                   controller=ctl, x0=X0, t_final=2.0, dt=1e-2, mode="sampled")
    bag = write_manipulator_run(run, tmp_path / "zoh100", joint_names=model.joint_names)
    A = gains().closed_loop_matrix()
    plain, sampled = analyze_bag(bag, A=A), analyze_bag(bag, A=A, hold="zoh")
    assert plain.hold is None and plain.sampled_eigenvalues is None
    assert sampled.hold == "zoh" and sampled.sample_period == pytest.approx(1e-2)
    ident = np.array(sampled.identified.eigenvalues)
    near_sampled = np.abs(ident - np.array(sampled.sampled_eigenvalues)).max()
    near_designed = np.abs(ident - np.array(sampled.designed_eigenvalues)).max()
    print(f"identified {np.round(ident, 2)}; sampled loop {np.round(sampled.sampled_eigenvalues, 2)}"
          f" (max distance {near_sampled:.2f}); designed {np.round(plain.designed_eigenvalues, 2)}"
          f" ({near_designed:.2f})")
    assert near_sampled < 0.3 < 2.0 < near_designed
    for p, s in zip(plain.outputs, sampled.outputs):
        assert s.prediction_rms_deviation < 0.6 * p.prediction_rms_deviation
    early = run.t <= 0.5  # the transient: what the sampled loop's matrix explains
    pred = {h: metrics_from_arrays(run.t[early], run.error[early, :2], run.error[early, 2:],
                                   A=A, hold=h) for h in (None, "zoh")}
    for p, s in zip(pred[None], pred["zoh"]):
        assert s.prediction_max_deviation < 0.5 * p.prediction_max_deviation
