"""`fblin run` in lockstep, 20 times in a row (two-link and Panda alternating): every bag holds
every step — states, /clock, commands and telemetry alike (once 2 of 5 bags lost their first
~20 commands and telemetry; the controller's writers matched the recorder's readers after the
recorder had matched them, and the loop had begun). Short runs; the counts are what is checked."""
from __future__ import annotations

import pytest
import yaml

from conftest import CONFIG, fresh_domain_id
from rosutil import read_bag

pytestmark = [pytest.mark.ros, pytest.mark.slow]

RUNS = 20
DURATION = 0.2  # s of sim time: 200 lockstep steps
PER_STEP = ("/joint_states", "/clock", "/effort_controller/commands",
            "/computed_torque/reference", "/computed_torque/error")


def _params(tmp_path, name: str):
    doc = yaml.safe_load((CONFIG / f"{name}.yaml").read_text())
    doc["manipulator_sim"]["ros__parameters"]["duration"] = DURATION
    for section in doc.values():
        p = section["ros__parameters"]
        if "urdf" in p:
            p["urdf"] = str(CONFIG / p["urdf"])
    path = tmp_path / f"{name}.yaml"
    path.write_text(yaml.safe_dump(doc))
    return path


@pytest.mark.parametrize("runs", [3, pytest.param(RUNS, marks=pytest.mark.long)])
def test_twenty_consecutive_lockstep_bags_hold_every_step(tmp_path, ros_env, monkeypatch,
                                                          capsys, runs):
    """``runs`` consecutive lockstep bags (``make test``: 3; ``make test-long``: 20, the issue's
    figure) each hold every step of every recorded topic."""
    from fblin_ros.ros.bringup import run_bringup

    steps = int(round(DURATION / 0.001)) + 1  # the initial state and one per period
    files = {n: _params(tmp_path, n) for n in ("two_link_computed_torque",
                                              "panda_computed_torque")}
    bad = []
    for k in range(runs):
        name = list(files)[k % 2]
        monkeypatch.setenv("ROS_DOMAIN_ID", str(fresh_domain_id()))
        code, bag = run_bringup(files[name], bag_dir=str(tmp_path / f"bag{k}"), echo=False,
                                timeout=120)
        assert code == 0, f"run {k} ({name}) failed"
        msgs, counts, meta_counts = read_bag(bag)
        assert counts == meta_counts == {t: len(m) for t, m in msgs.items()}, k
        got = {t: counts.get(t, 0) for t in PER_STEP}
        if any(n != steps for n in got.values()):
            bad.append((k, name, got))
    out = capsys.readouterr().out
    starts = [float(ln.split("step ")[1].split(" s")[0]) for ln in out.splitlines()
              if "first controlled step" in ln]
    print(f"{runs} lockstep bags of {steps} steps; first controlled step after start: "
          f"{min(starts):.2f}-{max(starts):.2f} s" if starts else "")
    assert not bad, f"bags with a topic count != {steps} steps: {bad}"
    assert len(starts) == runs, "the bringup did not print the time to the first step"
