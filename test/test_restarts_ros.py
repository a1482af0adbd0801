"""Must show: the controller SIGKILLed and restarted, then the sim SIGKILLed and
restarted, in realtime over DDS with the recorder running — the two-link computed-torque loop at
1 kHz, four processes on a domain of their own:

* while the controller is dead the sim's watchdog brakes the arm (``command_timeout``, ``brake``);
  the restarted controller (``reference_time: absolute``, ``resume_blend: 1``) commands no jump:
  its first command is within 10 N·m of ``C q̇ + N + D q̇`` at the state it met;
* while the sim is dead the controller reports stale state; the restarted sim starts again from
  ``t = 0`` and its initial state, the controller restarts its reference clock (WARN) and tracks;
* the error is bounded: 3 s after each restart it is under 1e-2 rad; no NaN anywhere;
* the bag holds it all: rosbags (an independent reader) reads counts equal to metadata.yaml's,
  and ``fblin analyze`` marks both outages — the dead controller (a gap, with the sim's
  "command timeout" in it) and the sim restart (stamps jumped back, with the controller's
  "stale state" in it) — each back inside the settling band.
"""
from __future__ import annotations

import re
import signal
import sys
import time

import numpy as np
import pytest
import yaml

from conftest import CONFIG, fresh_domain_id, script

pytest.importorskip("rclpy")
rosbags_rosbag2 = pytest.importorskip("rosbags.rosbag2")

pytestmark = [pytest.mark.ros, pytest.mark.slow]

PARAMS = CONFIG / "two_link_computed_torque.yaml"
MIN_RATE = 800.0  # states/s below which the machine, not the loop, is measured (test_faults_ros)


def test_controller_and_sim_restarts_are_survived_bounded_and_marked_in_the_bag(
        procs, ros_env, tmp_path, capsys):
    from rosbags.typesys import Stores, get_typestore

    from fblin_ros.ros.analyze_cli import run_analysis
    from fblin_ros.params.manipulator import computed_torque_from_params

    dom = fresh_domain_id()
    env = dict(ros_env, ROS_DOMAIN_ID=str(dom))
    bag = tmp_path / "bag"
    rec = procs([script("recorder"), "--ros-args", "--params-file", str(PARAMS),
                 "-p", f"bag_dir:={bag}", "-p", "flush_period:=0.2"], env, "recorder")
    ct = [sys.executable, "-m", "fblin_ros.ros.computed_torque_node", "--ros-args",
          "--params-file", str(PARAMS), "-p", "reference_time:=absolute",
          "-p", "resume_blend:=1.0", "-p", "state_timeout:=0.3",
          "-p", "recovery_speed:=0.0"]  # the blend alone (the brake first: test_recovery_ros)
    sim_cmd = [sys.executable, "-m", "fblin_ros.ros.manipulator_sim_node", "--ros-args",
               "--params-file", str(PARAMS), "-p", "mode:=realtime", "-p", "duration:=0.0",
               "-p", "wait_for_recorder:=''", "-p", "command_timeout:=0.1"]

    def wait_for(proc, text, timeout=60.0, after=0):
        deadline = time.monotonic() + timeout
        while time.monotonic() < deadline:
            if text in proc.output()[after:]:
                return
            assert proc.p.poll() is None, proc.output()[-3000:]
            time.sleep(0.05)
        pytest.fail(f"no {text!r} within {timeout} s:\n{proc.output()[-3000:]}")

    ctl_a = procs(ct, env, "controller-a")
    sim_a = procs(sim_cmd, env, "sim-a")
    wait_for(sim_a, "first controlled step")
    time.sleep(1.5)
    ctl_a.signal(signal.SIGKILL)  # mid-run
    assert ctl_a.wait(5) == -signal.SIGKILL
    time.sleep(0.5)  # the sim's watchdog brakes (command_timeout 0.1 s)
    wait_for(sim_a, "safe action", timeout=5)
    ctl_b = procs(ct, env, "controller-b")
    wait_for(sim_a, "commands resumed")
    # the blend (1 s), 2 s more, then 3 s measured: the bag's gap may end later than the sim's
    # "commands resumed" (a loaded machine: 2.5 s later once, which left nothing to measure
    # after 4.5 s here)
    time.sleep(6.0)
    sim_a.signal(signal.SIGKILL)
    assert sim_a.wait(5) == -signal.SIGKILL
    wait_for(ctl_b, "stale state", timeout=5)
    sim_b = procs(sim_cmd, env, "sim-b")
    n_b = len(ctl_b.output())
    wait_for(ctl_b, "state stamp jumped back", after=n_b)
    # the new sim holds its first state until a valid command: its first controlled step came
    # 0-2.4 s after its first state in the bag over 12 runs (0.15-1.8 s in 6 with fblin run's
    # fast-discovery profile: not discovery alone; not diagnosed). The loop is measured from
    # that step on
    wait_for(sim_b, "first controlled step", timeout=10)
    time.sleep(4.5)
    rec.signal(signal.SIGINT)
    assert rec.wait(20) == 0, rec.output()[-3000:]
    for p in (ctl_b, sim_b):
        assert p.p.poll() is None, p.output()[-3000:]

    # the bag, read by rosbags: counts = metadata, every value finite
    meta = yaml.safe_load((bag / "metadata.yaml").read_text())["rosbag2_bagfile_information"]
    counts = {e["topic_metadata"]["name"]: e["message_count"]
              for e in meta["topics_with_message_count"]}
    store = get_typestore(Stores.ROS2_JAZZY)
    got: dict[str, int] = {}
    states = []
    commands = []
    with rosbags_rosbag2.Reader(bag) as reader:
        assert {c.topic: c.msgcount for c in reader.connections} == counts
        for conn, t_log, raw in reader.messages():
            got[conn.topic] = got.get(conn.topic, 0) + 1
            if conn.topic == "/joint_states":
                m = store.deserialize_cdr(raw, conn.msgtype)
                states.append((t_log, m.header.stamp.sec + m.header.stamp.nanosec * 1e-9,
                               *m.position, *m.velocity, *m.effort))
            elif conn.topic == "/effort_controller/commands":
                commands.append((t_log, *store.deserialize_cdr(raw, conn.msgtype).data))
    assert got == counts and sum(got.values()) == meta["message_count"]
    S, C = np.array(states), np.array(commands)
    assert np.isfinite(S).all() and np.isfinite(C).all()

    ctl = computed_torque_from_params(yaml.safe_load(PARAMS.read_text())["computed_torque"][
        "ros__parameters"])
    a = run_analysis(bag, PARAMS, outage_min=0.1)[0]
    gaps = [o for o in a.outages if o.kind == "gap" and o.length > 0.5]
    restarts = [o for o in a.outages if o.kind == "restart"]
    with capsys.disabled():
        print("\n" + "\n".join(line for line in a.markdown().splitlines()
                               if line.startswith(("| gap", "| restart", "| outage"))))
    # the loop's rate: states per second of the bag's clock over its last 2 s
    rate = float(np.sum(S[:, 0] >= S[-1, 0] - 2e9)) / 2.0
    assert len(gaps) >= 1, a.markdown()
    dead = max(gaps, key=lambda o: o.length)  # the controller's death (a stall is shorter)
    assert any("command timeout" in d for d in dead.diagnostics), dead
    assert len(restarts) == 1, a.markdown()
    assert any("stale state" in d for d in restarts[0].diagnostics), restarts[0]
    # the first command after the controller's death: from the bag, the command received first
    # after the gap's end on the receive clock, against the state just before it
    t_gap_end = a.start_ns + int((dead.log_start + dead.log_length) * 1e9)
    i_c = int(np.searchsorted(C[:, 0], t_gap_end - 5_000_000))
    i_s = max(int(np.searchsorted(S[:, 0], C[i_c, 0])) - 1, 0)
    q, qd = S[i_s, 2:4], S[i_s, 4:6]
    cont = ctl.model.inverse_dynamics(q, qd, np.zeros(2))
    jump = float(np.abs(C[i_c, 1:] - cont).max())
    with capsys.disabled():
        print(f"restarts: {len(S)} states at {rate:.0f}/s; controller dead "
              f"{dead.log_length:.2f} s, first command {np.round(C[i_c, 1:], 2).tolist()} vs "
              f"C q̇ + N + D q̇ {np.round(cont, 2).tolist()} (|Δ| {jump:.3g} N·m, |q̇| "
              f"{np.abs(qd).max():.3g} rad/s); back in the band after "
              f"{dead.recovered_after} / {restarts[0].recovered_after} s")
    if rate < MIN_RATE:
        pytest.xfail(f"the machine ran the 1 kHz realtime loop at {rate:.0f} states/s")
    assert jump < 10.0
    assert dead.recovered_after is not None and restarts[0].recovered_after is not None
    # bounded: from 3 s after each restart the true error q − q_d(stamp) is under 1e-2 rad
    ref = ctl.reference
    e = np.abs(S[:, 2:4] - np.array([ref.derivatives(float(tk))[0] for tk in S[:, 1]])).max(1)
    t_sim_dead = a.start_ns + int(restarts[0].log_start * 1e9)
    t_sim_back = t_sim_dead + int(restarts[0].log_length * 1e9)
    after_ctl = (S[:, 0] > t_gap_end + 3e9) & (S[:, 0] < t_sim_dead)
    # the restarted sim holds its first state until a valid command (wait_for_command): the
    # loop runs again from its first controlled step (wall clock, as the bag's log times; an
    # anchor at its first state made the window start up to 1.5 s early: 0.012 rad once)
    marks = re.findall(r"first controlled step .*wall=([0-9.]+)", sim_b.output())
    t_resumed = max(int(float(marks[-1]) * 1e9), t_sim_back) if marks else t_sim_back
    resume_delay = (t_resumed - t_sim_back) * 1e-9
    after_sim = S[:, 0] > t_resumed + 3e9
    assert after_ctl.sum() > 100 and after_sim.sum() > 100, (
        after_ctl.sum(), after_sim.sum(), (S[-1, 0] - a.start_ns) * 1e-9, restarts[0], dead)
    with capsys.disabled():
        print(f"the restarted sim's first controlled step {resume_delay:.3f} s after its first "
              "state in the bag")
        print(f"max |q − q_d| from 3 s after the controller's / the sim's restart: "
              f"{e[after_ctl].max():.3g} / {e[after_sim].max():.3g} rad; bag {meta['message_count']}"
              f" messages, counts = metadata")
    assert marks and resume_delay < 5.0, (marks, resume_delay)  # sanity: the run went on
    assert e[after_ctl].max() < 1e-2 and e[after_sim].max() < 1e-2, (
        e[after_ctl].max(), e[after_sim].max())
    assert "Traceback" not in ctl_b.output() + sim_b.output()
