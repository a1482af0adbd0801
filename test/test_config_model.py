"""`fblin config MODEL.yaml`: a params file for model_controller + model_sim on a model file of
one's own, its poles Hurwitz and its sampled loop checked at the control period, refused with
the poles that would hold; the error it promises is what `fblin run` records."""
from __future__ import annotations

import re
import subprocess
import sys

import numpy as np
import pytest
import yaml

from conftest import CONFIG
from rosutil import read_bag

MODELS = CONFIG / "models"


def fblin(*args, env=None, timeout=300):
    return subprocess.run([sys.executable, "-m", "fblin_ros.cli", *map(str, args)], env=env,
                          capture_output=True, text=True, timeout=timeout)


@pytest.mark.slow
def test_a_mimo_model_gets_a_file_that_validates_with_its_checks_in_comments(tmp_path):
    from fblin_ros.params.validate import file_faults

    out = tmp_path / "mimo.yaml"
    proc = fblin("config", MODELS / "mimo.yaml", "-o", out, "--duration", "2")
    assert proc.returncode == 0, proc.stderr
    text = out.read_text()
    doc = yaml.safe_load(text)
    assert set(doc) == {"model_sim", "model_controller", "recorder"}
    assert file_faults(doc) == []
    assert re.search(r"relative degrees \[\d+, \d+\]", text)
    assert "spectral radius 0." in text and "< 1 at T = 2 ms" in text
    assert "max |e| over the last second" in text


def test_poles_the_sampled_loop_cannot_hold_are_refused_with_the_ones_that_would(tmp_path):
    from fblin_ros.laws.gains import GainError
    from fblin_ros.params.generate_model import generate_model

    with pytest.raises(GainError, match=r"spectral radius \d+\.\d+ ≥ 1 at T = 20 ms.*poles "
                       r"scaled by 0\.\d+ would hold \(--poles -\d"):
        generate_model(MODELS / "example3.yaml", poles=[-300.0, -400.0], control_period=0.02,
                       check_run=False)
    with pytest.raises(GainError, match="real and negative"):
        generate_model(MODELS / "example3.yaml", poles=[-3.0, 4.0], check_run=False)


@pytest.mark.ros
@pytest.mark.slow
def test_the_model_file_runs_and_records_the_promised_error(tmp_path, ros_env):
    params = tmp_path / "example3.yaml"
    proc = fblin("config", MODELS / "example3.yaml", "-o", params, "--duration", "3")
    assert proc.returncode == 0, proc.stderr
    promised = float(re.search(r"max \|e\| over the last second ([0-9.e+-]+);",
                               params.read_text()).group(1))
    bag = tmp_path / "bag"
    proc = fblin("run", params, "--bag", bag, "-q", "--timeout", "200", env=ros_env)
    assert proc.returncode == 0, proc.stdout[-3000:] + proc.stderr[-3000:]
    msgs, _, _ = read_bag(bag)
    rows = np.array([m.data for m in msgs["/model_controller/error"]])
    t, e = rows[:, 0], rows[:, 1]  # [t, e, ė]
    measured = float(np.max(np.abs(e[t >= t[-1] - 1.0])))
    print(f"\nexample3: promised {promised:.3g}, recorded {measured:.6g}")
    assert measured == pytest.approx(promised, rel=6e-3)
