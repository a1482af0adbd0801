"""A clean end, by hand: the recorder, the controller and the sim started as separate processes
(not ``fblin run``, which stops the others itself). When the lockstep sim reaches its duration it
says so on ``run_end``; the controller, still running past its state_timeout, stops commanding
without a stale-state ERROR, and the bag's analysis calls it a normal end. A sim killed
mid-run is the other case: the controller's stale-state ERROR stays open to the end and the
analysis calls it a lost link."""
from __future__ import annotations

import signal
import sys
import time

import pytest

from conftest import CONFIG, fresh_domain_id, script

pytestmark = [pytest.mark.ros, pytest.mark.slow]

PARAMS = CONFIG / "two_link_computed_torque.yaml"


def wait_for(proc, text, timeout=60.0):
    deadline = time.monotonic() + timeout
    while time.monotonic() < deadline:
        if text in proc.output():
            return
        assert proc.p.poll() is None, proc.output()[-3000:]
        time.sleep(0.05)
    pytest.fail(f"no {text!r} within {timeout} s:\n{proc.output()[-3000:]}")


def hand_run(procs, ros_env, tmp_path, sim_args):
    env = dict(ros_env, ROS_DOMAIN_ID=str(fresh_domain_id()))
    bag = tmp_path / "bag"
    rec = procs([script("recorder"), "--ros-args", "--params-file", str(PARAMS),
                 "-p", f"bag_dir:={bag}", "-p", "flush_period:=0.2"], env, "recorder")
    ctl = procs([sys.executable, "-m", "fblin_ros.ros.computed_torque_node", "--ros-args",
                 "--params-file", str(PARAMS), "-p", "state_timeout:=0.3"], env, "controller")
    sim = procs([sys.executable, "-m", "fblin_ros.ros.manipulator_sim_node", "--ros-args",
                 "--params-file", str(PARAMS), *sim_args], env, "sim")
    return bag, rec, ctl, sim


def analyse(bag):
    from fblin_ros.ros.analyze_cli import run_analysis

    return run_analysis(bag, PARAMS, outage_min=0.1)[0]


def stop(*ps):
    for p in ps:
        p.signal(signal.SIGINT)
    for p in ps:
        assert p.wait(20) == 0, p.output()[-3000:]


def test_a_hand_run_controller_ends_with_the_sim_without_an_error(procs, ros_env, tmp_path):
    bag, rec, ctl, sim = hand_run(procs, ros_env, tmp_path, ["-p", "duration:=0.5"])
    assert sim.wait(60) == 0, sim.output()[-3000:]
    wait_for(ctl, "commands stop", timeout=5)
    time.sleep(1.0)  # three state_timeouts with the controller still up: no stale state
    stop(ctl, rec)
    out = ctl.output()
    assert "stale state" not in out and "ERROR" not in out, out[-3000:]
    a = analyse(bag)
    assert a.end is not None and a.end.startswith("normal"), (a.end, a.episodes)
    assert a.episodes == [], a.episodes
    assert "end of run: **normal" in a.markdown()


def test_a_sim_lost_mid_run_is_a_lost_link_in_the_analysis(procs, ros_env, tmp_path):
    bag, rec, ctl, sim = hand_run(procs, ros_env, tmp_path, ["-p", "duration:=0.0"])
    wait_for(sim, "first controlled step")
    time.sleep(0.5)
    sim.signal(signal.SIGKILL)
    assert sim.wait(5) == -signal.SIGKILL
    wait_for(ctl, "stale state", timeout=5)
    time.sleep(0.5)
    stop(ctl, rec)
    a = analyse(bag)
    assert a.end is not None and a.end.startswith("lost link"), (a.end, a.episodes)
