"""The attribution of a computed-torque bag's error (fblin_ros.bag.attribution) on bags recorded
over DDS: `fblin run config/two_link_computed_torque.yaml` in lockstep (recorder, controller and
sim, each its own process), the sim's arm the URDF or its links 30 % heavier, then
`fblin analyze` of the bag with the params.yaml the run wrote beside it."""
from __future__ import annotations

import json
import subprocess
import sys

import pytest
import yaml

from conftest import CONFIG

pytestmark = pytest.mark.ros


@pytest.mark.slow
@pytest.mark.parametrize("mass_scale, verdict", [(1.0, "sampling"), (1.3, "model")])
def test_a_lockstep_bag_is_attributed_to_sampling_or_the_model(tmp_path, ros_env, mass_scale,
                                                               verdict):
    doc = yaml.safe_load((CONFIG / "two_link_computed_torque.yaml").read_text())
    sim = doc["manipulator_sim"]["ros__parameters"]
    sim["duration"] = 1.5
    sim["mass_scale"] = [mass_scale]
    params = tmp_path / "params.yaml"
    params.write_text(yaml.safe_dump(doc))
    bag = tmp_path / "bag"
    proc = subprocess.run([sys.executable, "-m", "fblin_ros.cli", "run", str(params), "--bag",
                           str(bag), "--timeout", "120", "-q"], env=ros_env,
                          capture_output=True, text=True, timeout=180)
    assert proc.returncode == 0, proc.stdout[-3000:] + proc.stderr[-3000:]
    out = tmp_path / "a.json"
    proc = subprocess.run([sys.executable, "-m", "fblin_ros.cli", "analyze", str(bag),
                           "--no-progress", "--json", str(out)], capture_output=True, text=True,
                          timeout=120)
    assert proc.returncode == 0, proc.stdout[-3000:] + proc.stderr[-3000:]
    gap = json.loads(out.read_text())["model_gap"]
    assert gap is not None, proc.stdout
    print(f"\nmass_scale {mass_scale}: {gap}")
    assert gap["verdict"] == verdict
    assert gap["hold"] == "predictive" and gap["period"] == pytest.approx(1e-3)
    assert gap["window"] >= 1.4
    if verdict == "sampling":
        # the DDS loop is the sampled sim to round-off: nothing beyond the sampling
        assert gap["remainder"] < 1e-8 and gap["sampling"] == pytest.approx(gap["gap"], rel=1e-3)
        assert "model is off" not in proc.stdout
    else:
        assert gap["remainder"] > 1e3 * gap["sampling"] and gap["remainder"] > 0.05
        assert "the controller's model is off" in proc.stdout and "fblin identify" in proc.stdout
