"""The link_faults relay: its seeded fault model (ROS-free: rates and distributions as stated),
and the node over real DDS (delays, drops, duplicates, noise, counts on /diagnostics, signals)."""
from __future__ import annotations

import signal
import sys
import time

import numpy as np
import pytest

from conftest import CONFIG, Proc
from fblin_ros.faults import FaultConfig, LinkFaults
from fblin_ros.params.link_faults import link_faults_from_params


def run_model(config: FaultConfig, n=20000, period=1e-3):
    f = LinkFaults(config)
    return f, [f.decide(k * period) for k in range(n)]


# -- the model ----------------------------------------------------------------------------------
def test_drops_duplicates_and_reorders_happen_at_their_probabilities_and_repeat_with_the_seed():
    cfg = FaultConfig(drop=0.1, duplicate=0.05, reorder=0.02, seed=3)
    f, ds = run_model(cfg)
    n = len(ds)
    sigma = lambda p: 4 * np.sqrt(p * (1 - p) / n)  # noqa: E731  (4 standard errors)
    dropped = sum(d.fate == "dropped" for d in ds) / n
    assert abs(dropped - 0.1) < sigma(0.1)
    kept = [d for d in ds if d.fate == "forward"]
    assert abs(sum(d.copies == 2 for d in kept) / len(kept) - 0.05) < sigma(0.05)
    assert abs(sum(d.held for d in kept) / len(kept) - 0.02) < sigma(0.02)
    assert f.counts["dropped"] + f.counts["forwarded"] == f.counts["received"] == n
    _, again = run_model(cfg)
    assert [(d.fate, d.copies, d.held) for d in again] == [(d.fate, d.copies, d.held)
                                                            for d in ds]
    _, other = run_model(FaultConfig(drop=0.1, seed=4))
    assert [d.fate for d in other] != [d.fate for d in ds]


@pytest.mark.parametrize("dist, mean, std, lo, hi", [
    ("uniform", 0.002, 0.001 / np.sqrt(3), 0.001, 0.003),
    ("normal", 0.002, 0.001, 0.0, np.inf),
    ("exponential", 0.003, 0.001, 0.002, np.inf),
])
def test_delay_and_jitter_follow_the_stated_distribution(dist, mean, std, lo, hi):
    """``delay`` 2 ms, ``jitter`` 1 ms: uniform on ±1 ms, normal σ 1 ms, exponential of mean
    1 ms; with jitter_reorders the release is each message's own time (order may change)."""
    cfg = FaultConfig(delay=0.002, jitter=0.001, jitter_distribution=dist,
                      jitter_reorders=True, seed=1)
    _, ds = run_model(cfg)
    lag = np.array([d.release - k * 1e-3 for k, d in enumerate(ds)])
    assert lag.min() >= lo - 1e-12 and lag.max() <= hi
    if dist != "normal":  # the normal's clip at 0 is 2 σ away: a shift of 1e-5
        assert abs(lag.mean() - mean) < 4 * std / np.sqrt(lag.size)
        assert abs(lag.std() - std) < 0.03 * std
    assert any(np.diff([d.release for d in ds]) < 0)  # reordered by the jitter
    # in order (the default): never released before the previous one
    _, fifo = run_model(FaultConfig(delay=0.002, jitter=0.001, jitter_distribution=dist, seed=1))
    assert np.all(np.diff([d.release for d in fifo]) >= 0)


def test_burst_outages_and_freezes_are_poisson_windows_of_the_stated_length():
    """Bursts at 2/s of 50 ms: a fraction 0.1 / 1.1 of the time is lost (each burst is followed
    by an exponential gap of mean 0.5 s), in runs of 50 messages at 1 kHz; fixed outages too."""
    cfg = FaultConfig(burst_rate=2.0, burst_length=0.05, outages=((1.0, 0.2),), seed=7)
    _, ds = run_model(cfg, n=200_000)
    lost = np.array([d.fate == "burst" for d in ds])
    assert lost[1000:1200].all() and not lost[1200:1200] .any()
    edges = np.flatnonzero(np.diff(lost.astype(int)))
    runs = np.diff(edges)[::2] if lost[edges[0] + 1] else np.diff(edges)[1::2]
    assert np.median(runs) == 50
    assert abs(lost.mean() - 0.1 / 1.1) < 0.015
    f, ds = run_model(FaultConfig(freeze_rate=1.0, freeze_length=0.1, seed=2), n=50_000)
    frozen = np.mean([d.fate == "frozen" for d in ds])
    assert abs(frozen - 0.1 / 1.1) < 0.03 and f.counts["frozen"] == round(frozen * 50_000)


def test_bad_fault_parameters_are_refused_with_the_reason():
    with pytest.raises(ValueError, match="drop"):
        FaultConfig(drop=1.5)
    with pytest.raises(ValueError, match="needs noise_fields"):
        FaultConfig(noise_std=0.1)
    with pytest.raises(ValueError, match="jitter_distribution"):
        FaultConfig(jitter=1e-3, jitter_distribution="cauchy")
    with pytest.raises(ValueError, match="even count"):
        link_faults_from_params({"outages": [1.0]})
    f = link_faults_from_params({"outages": [1.0, 0.2, 3, 0.1], "delay": 0.002})
    assert f.config.outages == ((1.0, 0.2), (3.0, 0.1)) and f.config.delay == 0.002


# -- the node -------------------------------------------------------------------------------------
@pytest.mark.ros
def test_the_relay_delays_drops_duplicates_noises_and_counts(harness):
    """200 joint states at ~200 Hz through a relay with a 20 ms delay, 20 % drops, 10 %
    duplicates and position noise σ 0.01: every message out is ≥ 20 ms late, in order, with its
    stamp; the counts on /diagnostics add up with what arrived."""
    from diagnostic_msgs.msg import DiagnosticArray
    from sensor_msgs.msg import JointState

    from fblin_ros import topics
    from fblin_ros.ros.conversions import sec_to_stamp
    from fblin_ros.ros.link_faults_node import LinkFaultsNode
    from rosutil import diagnostics_of, overrides

    node = harness.add(LinkFaultsNode(context=harness.context, parameter_overrides=overrides(
        delay=0.02, drop=0.2, duplicate=0.1, noise_std=0.01, noise_fields=["position"],
        seed=5, diagnostics_period=0.2, depth=1000)))
    arrivals: list[tuple[float, JointState]] = []
    harness.node.create_subscription(JointState, topics.LINK_OUT,
                                     lambda m: arrivals.append((time.monotonic(), m)), 1000)
    harness.listen(DiagnosticArray, topics.DIAGNOSTICS)
    pub = harness.publisher(JointState, topics.LINK_IN)
    assert harness.wait_matched(pub)
    harness.spin_until(lambda: node.sub.get_publisher_count() >= 1)
    sent = {}
    for k in range(200):
        m = JointState(name=["a", "b"], position=[0.5, -0.5], velocity=[0.0, 0.0])
        m.header.stamp = sec_to_stamp(k * 0.005)
        sent[k] = time.monotonic()
        pub.publish(m)
        harness.spin_for(0.005)
    harness.spin_for(0.5)
    c = node.counts()
    assert c["received"] == 200 and c["pending"] == 0
    assert 20 < c["dropped"] < 60  # 40 expected
    assert len(arrivals) == c["published"] == c["forwarded"] + c["duplicated"]
    ks = [round((m.header.stamp.sec + m.header.stamp.nanosec * 1e-9) / 0.005) for _, m in arrivals]
    assert ks == sorted(ks) and len(set(ks)) == c["forwarded"]
    late = [t - sent[k] for (t, _), k in zip(arrivals, ks)]
    assert min(late) >= 0.02 and np.median(late) < 0.04, (min(late), np.median(late))
    noise = np.array([np.array(m.position) - [0.5, -0.5] for _, m in arrivals]).ravel()
    assert 0.007 < noise.std() < 0.013 and np.all([list(m.velocity) == [0, 0]
                                                   for _, m in arrivals])
    harness.spin_until(lambda: any(kv.key == "received" and kv.value == "200"
                                   for s in diagnostics_of(harness, "link_faults")
                                   for kv in s.values), 5.0, "the counts on /diagnostics")


@pytest.mark.ros
def test_a_noise_field_that_does_not_exist_is_refused(harness):
    from fblin_ros.ros.link_faults_node import LinkFaultsNode
    from rosutil import overrides

    with pytest.raises(ValueError, match="no field 'positions'"):
        LinkFaultsNode(context=harness.context, parameter_overrides=overrides(
            noise_std=0.1, noise_fields=["positions"]))
    with pytest.raises(ValueError, match="unknown message type"):
        LinkFaultsNode(context=harness.context, parameter_overrides=overrides(
            type="sensor_msgs/msg/JointStat"))


@pytest.mark.ros
@pytest.mark.parametrize("sig", [signal.SIGINT, signal.SIGTERM], ids=["SIGINT", "SIGTERM"])
def test_the_relay_stops_on_the_signal_with_pending_messages(tmp_path, ros_env, sig):
    """A relay with a long delay holds messages in its scheduler; the signal still ends it at
    once with status 0 and its counts logged."""
    p = Proc([sys.executable, "-m", "fblin_ros.ros.link_faults_node", "--ros-args",
              "--params-file", str(CONFIG / "link_faults.yaml"), "-p", "delay:=5.0"],
             ros_env, tmp_path / "relay.log")
    try:
        deadline = time.monotonic() + 30
        while "relaying" not in p.output() and time.monotonic() < deadline:
            time.sleep(0.1)
        assert "relaying" in p.output(), p.output()
        from sensor_msgs.msg import JointState

        from fblin_ros import topics
        from rosutil import Peer

        peer = Peer()
        try:
            pub = peer.publisher(JointState, topics.LINK_IN)
            peer.spin_until(lambda: pub.get_subscription_count() >= 1, 20.0, "the relay")
            for _ in range(20):
                pub.publish(JointState(name=["a"], position=[0.0]))
                peer.spin_for(0.01)
            peer.spin_for(0.5)
        finally:
            peer.close()
        p.signal(sig)
        assert p.wait(10) == 0, p.output()
        assert "link_faults: {'received': " in p.output()
    finally:
        p.stop()
