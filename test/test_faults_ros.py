"""Must show (issue 17, the controller side): the two-link computed-torque loop at 1 kHz in
realtime over DDS — sim, link_faults on joint_states, controller, three processes — against a
clean run (the same relay, no faults) measured in the same test, since realtime on this shared VM
is noisy.

The tracking error is the TRUE one: the sim's own joint_states (before the relay) against the
reference at their stamps (``reference_time: absolute``), over a window that starts 2 s after the
controller's first update (the realtime sim does not wait for it: the arm falls until then) and
lasts ``WINDOW`` s. The controller runs with ``use_sim_time`` so a state's age is measured on the
sim's clock (the relay delays the states, not /clock).
"""
from __future__ import annotations

import math
import sys
import time

import numpy as np
import pytest
import yaml

from conftest import CONFIG, fresh_domain_id

pytestmark = [pytest.mark.ros, pytest.mark.slow]

PARAMS = CONFIG / "two_link_computed_torque.yaml"
WARMUP = 2.0  # s after the controller's first update
WINDOW = 3.0  # s of measured tracking


def reference():
    from fblin_ros.params.manipulator import computed_torque_from_params

    doc = yaml.safe_load(PARAMS.read_text())
    return computed_torque_from_params(doc["computed_torque"]["ros__parameters"]).reference


def values_of(status) -> dict[str, str]:
    return {kv.key: kv.value for kv in status.values}


def faulty_run(procs, ros_env, name: str, faults: dict, ct: dict | None = None,
               window: float = WINDOW):
    """One realtime run; returns a dict: ``t``, ``q`` (the sim's states), ``e`` (true errors),
    ``rms`` and ``max`` over the window, the controller's diagnostics ``(stamp, level, message,
    values)`` and its last counts."""
    from diagnostic_msgs.msg import DiagnosticArray
    from sensor_msgs.msg import JointState

    from fblin_ros.ros import topics
    from rosutil import Peer

    dom = fresh_domain_id()
    env = dict(ros_env, ROS_DOMAIN_ID=str(dom))
    relay_args = [f"{k}:={v}" for k, v in faults.items()]
    ct_args = [f"{k}:={v}" for k, v in {"reference_time": "absolute", "use_sim_time": "true",
                                        **(ct or {})}.items()]

    def ros_args(params):
        return [a for p in params for a in ("-p", p)]

    peer = Peer("probe", domain_id=dom)
    states: list[tuple[float, np.ndarray, np.ndarray]] = []
    diags: list = []

    def on_state(m):
        states.append((m.header.stamp.sec + m.header.stamp.nanosec * 1e-9,
                       np.array(m.position), np.array(m.velocity)))

    def on_diag(arr):
        for s in arr.status:
            if s.name.startswith("computed_torque"):
                diags.append((arr.header.stamp.sec + arr.header.stamp.nanosec * 1e-9,
                              s.level[0], s.message, values_of(s)))

    from fblin_ros.ros.qos import CONTROL_QOS

    peer.node.create_subscription(JointState, topics.JOINT_STATES, on_state, CONTROL_QOS)
    peer.node.create_subscription(DiagnosticArray, topics.DIAGNOSTICS, on_diag, 100)
    try:
        procs([sys.executable, "-m", "fblin_ros.ros.link_faults_node", "--ros-args",
               *ros_args(relay_args), "-r", "link_in:=joint_states",
               "-r", "link_out:=joint_states_faulty"], env, f"{name}-relay")
        ctl = procs([sys.executable, "-m", "fblin_ros.ros.computed_torque_node", "--ros-args",
                     "--params-file", str(PARAMS), *ros_args(ct_args),
                     "-r", "joint_states:=joint_states_faulty"], env, f"{name}-controller")
        sim = procs([sys.executable, "-m", "fblin_ros.ros.manipulator_sim_node", "--ros-args",
                     "--params-file", str(PARAMS), "-p", "mode:=realtime",
                     "-p", "duration:=0.0", "-p", "wait_for_recorder:=''"], env, f"{name}-sim")
        deadline = time.monotonic() + 60.0
        started = None
        while time.monotonic() < deadline:
            peer.executor.spin_once(timeout_sec=0.01)
            if started is None:
                first = [d[0] for d in diags if d[3].get("updates", "0") not in ("0", "1")]
                if first:
                    started = first[0]
                    deadline = time.monotonic() + WARMUP + window + 20.0
            elif states and states[-1][0] > started + WARMUP + window + 0.05:
                break
        assert started is not None, "the controller never acted:\n" + ctl.output()[-3000:]
        assert states[-1][0] > started + WARMUP + window, (
            "the run did not reach the end of its window:\n" + sim.output()[-2000:])
    finally:
        peer.close()
    t = np.array([s[0] for s in states])
    q = np.array([s[1] for s in states])
    qd = np.array([s[2] for s in states])
    ref = reference()
    e = q - np.array([ref.derivatives(tt)[0] for tt in t])
    w = (t >= started + WARMUP) & (t <= started + WARMUP + window)
    last = [d[3] for d in diags if "state_age" in d[3]]
    return {"t": t, "q": q, "qd": qd, "e": e, "started": started, "window": w,
            "rms": float(np.sqrt(np.mean(e[w] ** 2))), "max": float(np.abs(e[w]).max()),
            "diags": diags, "counts": last[-1] if last else {}, "n": int(w.sum())}


def summary(name, r) -> str:
    c = r["counts"]
    return (f"{name}: RMS {r['rms']:.3g} rad, max {r['max']:.3g} rad over {r['n']} states; "
            f"age {c.get('state_age_mean', '?')} s mean, {c.get('state_age_max', '?')} max; "
            f"dup {c.get('duplicate_states')}, out of order {c.get('out_of_order_states')}")


def test_ten_percent_drops_cost_at_most_twenty_percent_of_the_clean_rms(procs, ros_env, capsys):
    clean = faulty_run(procs, ros_env, "clean", {})
    drops = faulty_run(procs, ros_env, "drops", {"drop": 0.1, "seed": 1})
    with capsys.disabled():
        print("\n" + summary("clean", clean) + "\n" + summary("10 % drops", drops))
    assert np.isfinite(drops["e"]).all()
    assert drops["rms"] <= 1.2 * clean["rms"], (drops["rms"], clean["rms"])


def test_a_two_ms_delay_is_stable_and_predicting_it_away_restores_the_tracking(
        procs, ros_env, capsys):
    """2 ms fixed delay (40x inside the 80 ms margin of the default gains, test_delay.py): stable
    with the defaults; with delay_compensation predict the RMS is within 1.5x of no delay and
    smaller than without the prediction. The measured age (on the sim's /clock, quantized to its
    1 ms ticks) is reported."""
    clean = faulty_run(procs, ros_env, "clean", {})
    late = faulty_run(procs, ros_env, "delay", {"delay": 0.002})
    pred = faulty_run(procs, ros_env, "predict", {"delay": 0.002},
                      {"delay_compensation": "predict"})
    with capsys.disabled():
        print("\n" + "\n".join(summary(n, r) for n, r in
                               (("clean", clean), ("2 ms delay", late),
                                ("2 ms delay, predict", pred))))
    for r in (late, pred):
        assert np.isfinite(r["e"]).all() and r["max"] < 0.05  # stable: bounded, no blow-up
    age = float(pred["counts"]["state_age_mean"])
    assert 0.0005 < age < 0.004, age  # the relay's 2 ms, measured
    assert pred["rms"] <= 1.5 * clean["rms"], (pred["rms"], clean["rms"])
    assert pred["rms"] < late["rms"], (pred["rms"], late["rms"])


def test_a_reordering_jitter_of_one_ms_is_stable_and_out_of_order_states_are_dropped(
        procs, ros_env, capsys):
    """±1 ms uniform jitter, each message at its own time (so some arrive out of order): no
    instability (bounded error, within 3x of the clean run's RMS), and the controller drops and
    counts the out-of-order states instead of acting on them."""
    clean = faulty_run(procs, ros_env, "clean", {})
    jit = faulty_run(procs, ros_env, "jitter", {"delay": 0.001, "jitter": 0.001,
                                                "jitter_reorders": "true", "seed": 2})
    with capsys.disabled():
        print("\n" + summary("clean", clean) + "\n" + summary("jitter ±1 ms", jit))
    assert np.isfinite(jit["e"]).all() and jit["max"] < 0.05
    assert jit["rms"] <= 3.0 * clean["rms"], (jit["rms"], clean["rms"])
    assert int(jit["counts"]["out_of_order_states"]) > 0


def test_a_200_ms_outage_is_reported_stale_held_and_recovered(procs, ros_env, capsys):
    """A burst outage of 200 ms on joint_states, 3.5 s after the relay's first message, with
    state_timeout 0.1 s: the controller reports stale state (ERROR) within the outage, holds, and
    when states return tracks again (a non-stale report, the error back under 1e-3 rad); no NaN
    anywhere."""
    r = faulty_run(procs, ros_env, "outage", {"outages": "[3.5, 0.2]"},
                   {"state_timeout": 0.1}, window=6.0)
    stale = [d for d in r["diags"] if "stale state" in d[2]]
    assert stale, "no stale-state report"
    assert all(d[1] == 2 for d in stale)
    t_stale = stale[0][0]
    after = [d for d in r["diags"] if d[0] > t_stale + 0.05 and "stale" not in d[2]]
    assert after, "no report after the outage"
    assert np.isfinite(r["q"]).all() and np.isfinite(r["qd"]).all()
    e = np.abs(r["e"]).max(axis=1)
    t = r["t"]
    # the error during the outage and the recovery after it
    gap = (t > t_stale - 0.2) & (t < t_stale + 0.3)
    peak = float(e[gap].max())
    back = t[(t > t_stale) & (e < 1e-3)]
    recovered = [tt for tt in back if np.all(e[(t >= tt) & (t < tt + 0.5)] < 1e-3)]
    assert recovered, f"the error did not come back under 1e-3 rad (peak {peak:.3g})"
    with capsys.disabled():
        print(f"\n200 ms outage: stale reported at stamp {t_stale:.3f} s; peak error "
              f"{peak:.3g} rad; back under 1e-3 rad {recovered[0] - t_stale:.3f} s after the "
              f"stale report; {summary('outage run', r)}")
    assert math.isfinite(peak)
