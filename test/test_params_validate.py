"""Params files checked before anything starts: a typo named with the nearest known key, a wrong
type named, the real fault of a gain named; `fblin run` starts nothing on a fault and leaves no
bag directory; a live `kp` of the wrong length or zero is refused naming `kp`."""
from __future__ import annotations

import re
import subprocess
import sys

import pytest
import yaml

from conftest import CONFIG
from rosutil import overrides

TWO_LINK = str(CONFIG / "robots" / "two_link.urdf")


def two_link_doc() -> dict:
    return yaml.safe_load((CONFIG / "two_link_computed_torque.yaml").read_text())


def fblin(*args, env=None, timeout=120):
    return subprocess.run([sys.executable, "-m", "fblin_ros.cli", *map(str, args)], env=env,
                          capture_output=True, text=True, timeout=timeout)


# -- ROS-free: the validator ------------------------------------------------------------------
def test_a_misspelt_key_is_refused_by_name_with_the_nearest_known_one():
    from fblin_ros.params.validate import file_faults

    doc = two_link_doc()
    body = doc["computed_torque"]["ros__parameters"]
    body["natral_frequency"] = body.pop("natural_frequency")
    doc["manipulator_sim"]["ros__parameters"]["duraton"] = 2.0
    faults = file_faults(doc)
    assert sorted(faults) == [
        "computed_torque: unknown parameter 'natral_frequency'; did you mean "
        "'natural_frequency'?",
        "manipulator_sim: unknown parameter 'duraton'; did you mean 'duration'?"]
    # not "natural_frequency and damping must be given together": the typo is the fault


def test_a_wrong_type_list_is_refused_naming_the_key_and_integers_are_doubles():
    from fblin_ros.params.validate import file_faults, normalized

    doc = two_link_doc()
    doc["computed_torque"]["ros__parameters"]["damping"] = [1, "stiff"]
    assert file_faults(doc) == ["computed_torque: parameter 'damping' must be double array, "
                                "got [1, 'stiff']"]
    doc = two_link_doc()
    body = doc["computed_torque"]["ros__parameters"]
    body["natural_frequency"] = [8, 9.0]  # rcl alone refuses this list (mixed types)
    body["reference"]["offset"] = [0, 1]
    assert file_faults(doc) == []
    run = normalized(doc)["computed_torque"]["ros__parameters"]
    assert run["natural_frequency"] == [8.0, 9.0]
    assert all(type(v) is float for v in run["natural_frequency"] + run["reference"]["offset"])
    assert run["joints"] == body["joints"]  # strings untouched


@pytest.mark.parametrize("gains, message", [
    ({"kp": [100.0, 50.0, 10.0], "kd": [20.0]}, "kp needs 2 values (one per joint), got 3"),
    ({"kp": [0.0], "kd": [20.0]}, "kp must be > 0 on every joint, got 0 for joint1"),
    # the value given beside the other form: its own fault first, not "not both"
    ({"kp": [100.0, 50.0, 10.0]}, "kp needs 2 values (one per joint), got 3"),
    ({"kp": [100.0, 0.0]}, "kp must be > 0 on every joint, got 0 for joint2"),
    ({"kp": [100.0]}, "not both (natural_frequency and damping are set too"),
])
def test_a_gain_fault_names_the_real_fault(gains, message):
    from fblin_ros.params.validate import file_faults

    doc = two_link_doc()
    body = doc["computed_torque"]["ros__parameters"]
    if "kd" in gains:
        body.pop("natural_frequency")
        body.pop("damping")
    body.update(gains)
    faults = file_faults(doc)
    assert len(faults) == 1 and message in faults[0], faults


def test_what_a_node_refuses_at_start_up_is_refused_before_the_start():
    """The sim's period and a controller's gains its sampled loop cannot hold (the checks the
    nodes make at start-up) are faults of the file."""
    from fblin_ros.params.validate import file_faults

    doc = two_link_doc()
    doc["manipulator_sim"]["ros__parameters"]["publish_period"] = 0.0015
    doc["computed_torque"]["ros__parameters"]["natural_frequency"] = [3000.0]
    faults = sorted(file_faults(doc))
    assert faults[0].startswith("computed_torque: the gains are refused at start-up: the sampled "
                                "loop cannot hold them, spectral radius ")
    assert "≥ 1 at T = 1 ms" in faults[0] and "would hold" in faults[0]
    assert faults[1] == "manipulator_sim: publish_period 0.0015 must be a multiple of dt 0.001"


def test_every_shipped_config_validates():
    from fblin_ros.params.validate import file_faults

    for path in sorted(CONFIG.glob("*.yaml")):
        assert file_faults(yaml.safe_load(path.read_text())) == [], path.name


# -- fblin run --------------------------------------------------------------------------------
def test_fblin_run_starts_nothing_on_a_fault_and_leaves_no_bag(tmp_path):
    doc = two_link_doc()
    body = doc["computed_torque"]["ros__parameters"]
    body["natral_frequency"] = body.pop("natural_frequency")
    params = tmp_path / "typo.yaml"
    params.write_text(yaml.safe_dump(doc))
    bag = tmp_path / "bag"
    proc = fblin("run", params, "--bag", bag, "-p", "manipulator_sim.dt:=fast")
    assert proc.returncode == 2
    assert "nothing was started" in proc.stderr
    assert "unknown parameter 'natral_frequency'; did you mean 'natural_frequency'?" in proc.stderr
    assert "manipulator_sim: parameter 'dt' must be double, got 'fast'" in proc.stderr
    assert "Traceback" not in proc.stdout + proc.stderr
    assert proc.stdout == ""  # no node said anything: none was started
    assert not bag.exists()


def test_a_shipped_config_name_gets_a_suggestion_and_list_shows_them():
    proc = fblin("run", "unicylce")
    assert proc.returncode == 2 and "did you mean unicycle?" in proc.stderr
    proc = fblin("run", "--list")
    assert proc.returncode == 0
    assert {"two_link_computed_torque", "unicycle", "quadrotor"} <= set(proc.stdout.split())
    proc = fblin("run", "two_link_computed_torque", "-p", "manipulatr_sim.mode:=realtime")
    assert proc.returncode == 2 and "did you mean manipulator_sim?" in proc.stderr


@pytest.mark.ros
def test_a_node_failing_at_start_leaves_no_bag_and_no_sibling_tracebacks(tmp_path, ros_env):
    """The sim refuses its start (a check only the node makes: the length of its initial
    positions): the others are stopped, no KeyboardInterrupt trace of a sibling is printed, the
    bag directory is gone."""
    bag = tmp_path / "bag"
    proc = fblin("run", "two_link_computed_torque", "--bag", bag, "-p",
                 "manipulator_sim.initial_positions:=[0.1, 0.2, 0.3]", env=ros_env)
    out = proc.stdout + proc.stderr
    assert proc.returncode == 1, out[-3000:]
    assert "needs 2 values" in out and "manipulator_sim exited with status 2" in out
    assert "Traceback" not in out and "KeyboardInterrupt" not in out, out[-3000:]
    assert "[gc]" not in out  # node chatter only with --verbose
    assert not bag.exists()


@pytest.mark.ros
def test_fblin_run_applies_overrides_and_reads_integers_in_a_list_of_doubles(tmp_path, ros_env):
    """`natural_frequency: [8, 8.0]` (rcl alone refuses it) runs, a -p override shortens the run,
    the bag keeps the parameters as run, and the run ends with the summary."""
    doc = two_link_doc()
    doc["computed_torque"]["ros__parameters"]["natural_frequency"] = [8, 8.0]
    params = tmp_path / "mixed.yaml"
    params.write_text(yaml.safe_dump(doc))
    bag = tmp_path / "bag"
    proc = fblin("run", params, "--bag", bag, "-q", "-p", "manipulator_sim.duration:=0.5",
                 env=ros_env, timeout=180)
    assert proc.returncode == 0, proc.stdout[-3000:] + proc.stderr[-3000:]
    kept = yaml.safe_load((bag / "params.yaml").read_text())
    assert kept["manipulator_sim"]["ros__parameters"]["duration"] == 0.5
    assert kept["computed_torque"]["ros__parameters"]["natural_frequency"] == [8.0, 8.0]
    assert "501 control steps over 0.500 s" in proc.stdout
    assert "fit 1.0000" in proc.stdout


# -- nodes started by hand ----------------------------------------------------------------------
@pytest.mark.ros
def test_a_hand_run_node_refuses_a_misspelt_key_and_names_a_mixed_list(tmp_path, ros_env):
    text = (CONFIG / "two_link_computed_torque.yaml").read_text()
    typo = tmp_path / "typo.yaml"
    typo.write_text(text.replace("natural_frequency:", "natral_frequency:"))
    mixed = tmp_path / "mixed.yaml"
    mixed.write_text(text.replace("natural_frequency: [8.0]", "natural_frequency: [8, 8.0]"))
    line = 1 + text.splitlines().index(next(ln for ln in text.splitlines()
                                             if "natural_frequency: [8.0]" in ln))
    for path, message in [
            (typo, "unknown parameter 'natral_frequency'; did you mean 'natural_frequency'?"),
            (mixed, f"line {line}: parameter 'natural_frequency' mixes integers and decimals")]:
        proc = subprocess.run([sys.executable, "-m", "fblin_ros.ros.computed_torque_node",
                               "--ros-args", "--params-file", str(path)], env=ros_env,
                              capture_output=True, text=True, timeout=60)
        assert proc.returncode == 2 and message in proc.stderr, proc.stderr
        assert "Traceback" not in proc.stderr


@pytest.mark.ros
def test_a_live_kp_of_the_wrong_length_or_zero_is_refused_naming_kp(harness):
    """Beside natural_frequency (set at start), a live kp's own fault is the reason given."""
    from rclpy.parameter import Parameter

    from fblin_ros.ros.computed_torque_node import ComputedTorqueNode

    node = ComputedTorqueNode(context=harness.context, parameter_overrides=overrides(
        urdf=TWO_LINK, natural_frequency=[5.0], damping=[1.0], reference__type="setpoint",
        reference__offset=[0.2, 0.1], control_period=0.0))
    try:
        before = node.controller.gains.k.copy()
        for value, reason in [([100.0, 50.0, 10.0], "kp needs 2 values (one per joint), got 3"),
                              ([0.0], "kp must be > 0 on every joint, got 0 for joint1")]:
            res = node.set_parameters([Parameter("kp", value=value)])[0]
            assert not res.successful and reason in res.reason, res.reason
        res = node.set_parameters([Parameter("natural_frequency", value=[6])])[0]
        assert res.successful, res.reason  # an integer list for a double array
        assert node.controller.gains.k[0, 0] == pytest.approx(36.0)
        assert before[0, 0] == pytest.approx(25.0)
    finally:
        node.destroy_node()


@pytest.mark.ros
def test_a_live_change_of_an_unknown_parameter_is_refused_by_name(harness):
    """rclpy's own refusal reads "Invalid access to undeclared parameter(s): []"."""
    from rclpy.parameter import Parameter

    from fblin_ros.ros.computed_torque_node import ComputedTorqueNode

    node = ComputedTorqueNode(context=harness.context, parameter_overrides=overrides(
        urdf=TWO_LINK, kp=[25.0], kd=[10.0], reference__type="setpoint",
        reference__offset=[0.2, 0.1], control_period=0.0))
    try:
        with pytest.raises(Exception) as info:
            node.set_parameters([Parameter("natral_frequency", value=[6.0])])
        assert str(info.value) == ("computed_torque: unknown parameter 'natral_frequency'; did "
                                   "you mean 'natural_frequency'?; nothing was changed")
        assert "[]" not in str(info.value)
        assert node.controller.gains.k[0, 0] == pytest.approx(25.0)
    finally:
        node.destroy_node()


@pytest.mark.ros
def test_fblin_run_shows_the_sim_time_against_the_duration(tmp_path, ros_env, monkeypatch):
    """The progress bar (on a terminal; here a stream) follows the sim's reported time to its
    duration, and the sim's progress lines are not echoed."""
    import io

    from fblin_ros.ros.bringup import run_bringup

    for k, v in ros_env.items():
        monkeypatch.setenv(k, v)
    stream = io.StringIO()
    code, bag = run_bringup("two_link_computed_torque", bag_dir=str(tmp_path / "bag"),
                            echo=True, overrides={"manipulator_sim": {"duration": 1.0}},
                            progress=stream, timeout=120)
    assert code == 0
    text = stream.getvalue()
    assert "sim time: 1.00/1.00 s" in text, text[-2000:]
    assert re.search(r"sim time: 0\.[2-9]\d/1\.00 s", text), text[-2000:]  # on the way
    assert "[progress]" not in text
