"""`fblin config` keeps its promise: the max |e| over the last second its comment states is what
`fblin run` then records, on arms whose RK4 runs several sub-steps per control period (the
offline check runs the controller at the control period, not at the RK4 step); and a joint that
does not settle is named, with the natural frequency that would settle it."""
from __future__ import annotations

import re
import subprocess
import sys

import numpy as np
import pytest
import yaml

from conftest import needs_erd
from fblin_ros.paths import example_arm
from rosutil import read_bag, stamps

PROMISE = re.compile(r"max \|e\| over the last second ([0-9.e+-]+);")


def fblin(*args, env=None, timeout=300):
    return subprocess.run([sys.executable, "-m", "fblin_ros.cli", *map(str, args)], env=env,
                          capture_output=True, text=True, timeout=timeout)


@needs_erd
@pytest.mark.ros
@pytest.mark.slow
@pytest.mark.parametrize("arm", ["xarm7", pytest.param("z1", marks=pytest.mark.long),
                                 pytest.param("ur5", marks=pytest.mark.long)])
def test_the_promised_error_is_the_recorded_one(tmp_path, ros_env, arm):
    params = tmp_path / f"{arm}.yaml"
    proc = fblin("config", example_arm(arm), "-o", params, "--duration", "2")
    assert proc.returncode == 0, proc.stderr
    text = params.read_text()
    promised = float(PROMISE.search(text).group(1))
    doc = yaml.safe_load(text)
    sp = doc["manipulator_sim"]["ros__parameters"]
    if arm == "xarm7":
        assert sp["dt"] < sp["publish_period"]  # the case the old check got wrong (8 sub-steps)
    bag = tmp_path / "bag"
    proc = fblin("run", params, "--bag", bag, "--timeout", "240", "-q", env=ros_env,
                 timeout=300)
    assert proc.returncode == 0, proc.stdout[-3000:] + proc.stderr[-3000:]
    msgs, _, _ = read_bag(bag)
    errs = msgs["/computed_torque/error"]
    t, e = stamps(errs), np.array([m.position for m in errs])
    measured = float(np.max(np.abs(e[t >= t[-1] - 1.0])))
    print(f"\n{arm}: promised {promised:.3g}, recorded {measured:.6g}")
    # the comment prints 3 significant digits
    assert measured == pytest.approx(promised, rel=6e-3)


@needs_erd
@pytest.mark.slow
def test_a_joint_that_does_not_settle_is_named_with_the_gain_that_would():
    """xArm7, 2 s at the default ω_n = 10: joint7 ends outside the analysis's settling band; the
    warning names it and a natural frequency whose offline run settles every joint."""
    from fblin_ros.params.generate import _offline_run, _unsettled, generate

    text = generate(example_arm("xarm7"), duration=2.0)
    warning = re.search(r"# WARNING: 'joint7' does not settle.*\n#   --natural-frequency "
                        r"([0-9.]+) settles every joint", text)
    assert warning, text[:3000]
    assert "'joint1'" not in warning.group(0)
    wn = float(warning.group(1))
    doc = yaml.safe_load(generate(example_arm("xarm7"), duration=2.0, natural_frequency=wn,
                                  check_run=False))
    sp, ct = (doc[k]["ros__parameters"] for k in ("manipulator_sim", "computed_torque"))
    run = _offline_run(sp, ct)
    assert run.ok and _unsettled(run, 7).size == 0


@pytest.mark.parametrize("name, sentence", [
    ("README.md", "is not a URDF: it is not XML"),
    ("config/fastdds_discovery.xml", "is not a URDF: its root element is"),
])
def test_a_file_that_is_not_a_urdf_gets_one_sentence_without_the_parsers_chatter(name,
                                                                                 sentence):
    from pathlib import Path

    path = Path(__file__).resolve().parents[1] / name
    proc = fblin("config", path, timeout=60)
    assert proc.returncode == 2
    assert proc.stderr.count("\n") == 1 and sentence in proc.stderr, proc.stderr
    assert "XML_ERROR" not in proc.stderr and "urdf_parser" not in proc.stderr
