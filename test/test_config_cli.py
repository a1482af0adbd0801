"""``fblin config URDF``: a complete, commented params file that ``fblin run`` runs as it is —
three real arms (continuous joints, a mimic joint, plain revolute) in lockstep over DDS with a
small tracking error, the bag equal to sim.py's sampled loop; a floating joint or a missing file
gives one sentence and exit status 2."""
from __future__ import annotations

import subprocess
import sys

import numpy as np
import pytest
import yaml

from conftest import CONFIG, needs_erd
from fblin_ros.paths import example_arm
from rosutil import read_bag, stamps, two_link_sampled_run



def fblin(*args, env=None, timeout=120):
    return subprocess.run([sys.executable, "-m", "fblin_ros.cli", *map(str, args)], env=env,
                          capture_output=True, text=True, timeout=timeout)


@needs_erd
def test_the_file_is_complete_commented_and_builds_what_it_says(tmp_path):
    out = tmp_path / "xarm7.yaml"
    proc = fblin("config", example_arm("xarm7"), "--out", out, "--natural-frequency", "8",
                 "--damping", "0.9")
    assert proc.returncode == 0, proc.stderr
    text = out.read_text()
    doc = yaml.safe_load(text)
    assert set(doc) == {"manipulator_sim", "computed_torque", "recorder"}
    sim, ct = (doc[k]["ros__parameters"] for k in ("manipulator_sim", "computed_torque"))
    # what the comments state, and the checks they report
    for words in ("Joints read from the URDF", "damping D = 10", "Hurwitz",
                  "Sampled-data check at dt = 0.001 s", "k_d·dt = 0.0144", "ρ = ",
                  "RK4 step of the sim: dt = 0.000125 s (8 per control period",
                  "Offline run of these sections", "stiction at q̇ = 0 is not cancelled"):
        assert words in text, words
    assert ct["natural_frequency"] == [8.0] and ct["damping"] == [0.9]
    # rcl refuses a list that mixes ints and doubles ("Sequence should be of same type")
    def lists(node):
        if isinstance(node, dict):
            for v in node.values():
                yield from lists(v)
        elif isinstance(node, list):
            yield node
    for values in lists(doc):
        assert len({type(v) for v in values}) == 1, values
    assert sim["dt"] == 0.000125 and sim["publish_period"] == 0.001
    from fblin_ros.params.manipulator import computed_torque_from_params
    from fblin_ros.plants.manipulator import ManipulatorModel

    ctl = computed_torque_from_params(ct)
    model = ManipulatorModel.from_urdf(example_arm("xarm7"))
    lo, hi = ctl.reference.position_bounds()
    assert np.all(lo >= model.limits.position_lower) and np.all(hi <= model.limits.position_upper)
    q0 = np.array(sim["initial_positions"])
    assert np.all(q0 >= model.limits.position_lower) and np.all(q0 <= model.limits.position_upper)
    np.testing.assert_allclose(np.linalg.eigvals(ctl.closed_loop_matrix).real, -7.2, atol=1e-6)


@pytest.mark.parametrize("case, words", [
    ("floating", "joint 'joint2' is floating (6 DoF"),
    ("missing", "URDF file not found"),
    ("joints", "--joints leaves out ['joint2']"),
    ("gains", "natural frequency must be > 0"),
])
def test_an_unusable_urdf_or_option_gives_one_sentence_and_exit_status_2(tmp_path, capsys, case,
                                                                         words):
    from fblin_ros.cli import main

    urdf = tmp_path / "robot.urdf"
    text = (CONFIG / "robots/two_link.urdf").read_text()
    if case == "floating":
        text = text.replace('<joint name="joint2" type="revolute">',
                            '<joint name="joint2" type="floating">')
    if case != "missing":
        urdf.write_text(text)
    extra = {"joints": ["--joints", "joint1"], "gains": ["--natural-frequency", "-1"]}.get(case, [])
    assert main(["config", str(urdf), *extra]) == 2
    out, err = capsys.readouterr()
    err = err.strip()
    assert words in err and "Traceback" not in err
    assert err.count("\n") == 0 and err.startswith("fblin config: ")
    assert out == ""


@needs_erd
@pytest.mark.ros
@pytest.mark.slow
@pytest.mark.parametrize("arm", ["kinova", pytest.param("panda", marks=pytest.mark.long),
                                 pytest.param("ur5", marks=pytest.mark.long)])
def test_the_generated_file_runs_in_lockstep_over_dds_and_tracks(tmp_path, ros_env, arm):
    """Kinova (continuous joints), Panda (with its mimic finger), UR5: `fblin config` then
    `fblin run` (3 processes, lockstep); the bag's tracking error is small and equals the
    sampled loop of sim.py on the same sections (the figure the file's comment predicts)."""
    params = tmp_path / f"{arm}.yaml"
    proc = fblin("config", example_arm(arm), "--out", params, "--duration", "2")
    assert proc.returncode == 0, proc.stderr
    bag = tmp_path / "bag"
    proc = fblin("run", params, "--bag", bag, "--timeout", "300", "-q", env=ros_env, timeout=360)
    assert proc.returncode == 0, proc.stdout[-3000:] + proc.stderr[-3000:]
    msgs, counts, meta = read_bag(bag)
    errs = msgs["/computed_torque/error"]
    e = np.array([m.position for m in errs])
    t = stamps(errs)
    assert len(msgs["/joint_states"]) == 2001
    # every answer recorded (but on a loaded machine the first few telemetry samples can be sent
    # before the controller's writer has matched the recorder: a DDS discovery race)
    assert len(t) >= 1990 and t[-1] == pytest.approx(2.0)
    late = t >= 1.0
    print(f"\n{arm}: max |e| over the last second {np.max(np.abs(e[late])):.3g} rad (m), "
          f"final {np.max(np.abs(e[-1])):.3g}")
    assert np.max(np.abs(e[late])) < 5e-3
    doc = yaml.safe_load(params.read_text())
    _, _, run = two_link_sampled_run(doc, 2.0)  # (any arm: the builders of the sections)
    n = e.shape[1]
    k = np.rint(t / 1e-3).astype(int)  # the recorded steps
    np.testing.assert_allclose(e, run.error[k, :n], atol=1e-9)
