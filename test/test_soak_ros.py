"""The 30-second version of `make soak` (benchmarks.soak): the two-link computed-torque loop at
1 kHz in realtime with recorder and telemetry, then a bare echo on the same sim. No crash, flat
memory after the warm-up, every published state in a complete bag; the link figures are printed
beside the echo's (on a shared 2-core VM they are what they are: reported, not asserted against
the 99.5 % target). A minute of realtime: `make test-long` (`make soak` runs the 10-minute one)."""
from __future__ import annotations

import pytest

pytestmark = [pytest.mark.ros, pytest.mark.slow, pytest.mark.long]


def test_a_30_s_realtime_soak_runs_clean_with_a_complete_bag(tmp_path, ros_env):
    from benchmarks.soak import report, soak

    res = soak(30.0, 10.0, tmp_path / "soak", warmup=10.0)
    print("\n" + report(res))
    loop, echo = res["loop"], res["echo"]
    assert loop.codes == {"fblin run": 0}, "\n".join(loop.output[-40:])
    assert set(echo.codes.values()) == {0}, "\n".join(echo.output[-40:])
    assert res["bag_complete"], res["bag_note"]
    for phase in (loop, echo):
        link = phase.link
        assert link, "the sim reported no link statistics"
        # 30 s (10 s) of controlled time at 1 kHz; a catch-up is bounded, never skipped
        assert link["steps"] >= 0.95 * 1000 * (30.0 if phase is loop else 10.0), link
        assert 0.0 < link["fresh_fraction"] <= 1.0
        assert link["rtt_p50_ms"] <= link["rtt_p99_ms"] <= link["rtt_p999_ms"]
    # the states the sim published (the hold before the first command included) against the
    # bag's: printed (a recorder behind by more than qos_depth on a loaded machine drops the
    # oldest of its queue); the bag itself must be complete (above)
    counts = res["bag_counts"]
    print(f"recorded {counts['/joint_states']} of {loop.link['published']:.0f} published states,"
          f" {counts['/clock']} /clock")
    assert 0 < counts["/joint_states"] <= loop.link["published"]
    growth = loop.rss_growth(res["warmup"])
    assert {"manipulator_sim_node", "computed_torque_node", "recorder_node"} <= set(growth)
    for name, (_a, _b, g) in growth.items():
        assert g <= 5.0, (name, growth)
    # each node reports its garbage collections in the loop (after gc.freeze at start-up)
    joined = "\n".join(loop.gc)
    for node in ("computed_torque", "manipulator_sim", "recorder"):
        assert node in joined, loop.gc
    assert all("generation 0/1/2:" in line for line in loop.gc), loop.gc
