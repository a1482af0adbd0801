"""`fblin analyze` marks the outages: a silence of the error telemetry, a restart whose
stamps jump back, the ERROR episodes of /diagnostics during them, and how the loop came back —
checked against the analytic error ``expm(A t) z`` on each side of the outage and a plain
sample-by-sample reading of the same numbers. ROS-free (bags written with BagWriter)."""
from __future__ import annotations

import json

import numpy as np
import pytest
import scipy.linalg

from fblin_ros import cli
from fblin_ros.bag import encoders
from fblin_ros.bag.analysis import analyze_bag
from fblin_ros.bag.metrics import ErrorAccumulator
from fblin_ros.bag.outages import OutageTracker
from fblin_ros.bag.writer import BagWriter
from fblin_ros.laws.computed_torque import joint_gains
from fblin_ros import topics as tp

T0 = 1_700_000_000_000_000_000
NAMES = ["shoulder", "elbow"]
A = joint_gains(n=2, natural_frequency=[6.0, 8.0], damping=[0.7, 1.0]).closed_loop_matrix()
Z0 = np.array([0.3, -0.3, 0.0, 0.0])
Z_AFTER = np.array([0.2, 0.1, -0.5, 0.4])  # where the arm is when control comes back
DT = 1e-3


def telemetry(t_end=3.0, gap=(1.0, 1.3)):
    """(t, z) at 1 kHz: z = expm(A t) z0 until ``gap[0]``, nothing inside the gap, then
    expm(A (t − gap[1])) Z_AFTER."""
    t = np.round(np.arange(0.0, t_end, DT), 9)
    keep = (t <= gap[0] + 1e-12) | (t >= gap[1] - 1e-12)
    t = t[keep]
    z = np.array([scipy.linalg.expm(A * tk) @ Z0 if tk <= gap[0] + 1e-12 else
                  scipy.linalg.expm(A * (tk - gap[1])) @ Z_AFTER for tk in t])
    return t, z


def expected_recovery(t, z, after, z0=Z0):
    """A plain reading: from the first sample at/after ``after``, the first time every |e_i| is
    inside its band max(1e-3, 0.02 |e_i(t0)|) (``z0`` the bag's first sample), and the peak of
    max |e_i| until then."""
    band = [max(1e-3, 0.02 * abs(z0[i])) for i in range(2)]
    peak = 0.0
    for tk, zk in zip(t.tolist(), z.tolist()):
        if tk < after - 1e-12:
            continue
        peak = max(peak, abs(zk[0]), abs(zk[1]))
        if abs(zk[0]) <= band[0] and abs(zk[1]) <= band[1]:
            return tk - after, peak
    return None, peak


def write_bag(path, t, z, diagnostics=(), log_offset=None):
    """The loop's state, command and error telemetry at the stamps ``t`` (log time = stamp +
    ``log_offset(t)``), and /diagnostics ``(log time [s], level, status, message)``."""
    with BagWriter(path, chunk_size=1 << 16) as bag:
        for topic, typ in (("/joint_states", tp.JOINT_STATE_TYPE),
                           ("/effort_controller/commands", tp.FLOAT_ARRAY_TYPE),
                           ("/computed_torque/error", tp.JOINT_STATE_TYPE),
                           (tp.DIAGNOSTICS, tp.DIAGNOSTIC_ARRAY_TYPE)):
            bag.add_topic(topic, typ)
        events = [(T0 + int(round(tk * 1e9)) + (0 if log_offset is None else
                                                  int(round(log_offset(tk) * 1e9))), "s", k)
                  for k, tk in enumerate(t.tolist())]
        events += [(T0 + int(round(tl * 1e9)), "d", d) for tl, *d in
                   [(x[0], *x[1:]) for x in diagnostics]]
        for log, kind, item in sorted(events, key=lambda e: e[0]):
            if kind == "s":
                k = item
                stamp = int(round(t[k] * 1e9))
                e, ed = z[k, :2].tolist(), z[k, 2:].tolist()
                bag.write("/joint_states", encoders.encode_joint_state(stamp, NAMES, e, ed), log)
                bag.write("/effort_controller/commands",
                          encoders.encode_float64_multi_array([1.0, 2.0]), log + 1)
                bag.write("/computed_torque/error",
                          encoders.encode_joint_state(stamp, NAMES, e, ed, [1.0, 2.0]), log + 2)
            else:
                level, name, message = item
                bag.write(tp.DIAGNOSTICS, encoders.encode_diagnostic_array(
                    log - T0, [(level, name, message, "", {})]), log)
    return path


def test_an_outage_is_marked_with_its_recovery_and_the_diagnostics_during_it(tmp_path):
    t, z = telemetry()
    diag = [(0.5, 0, "computed_torque: controller", "tracking"),
            (0.5, 0, "manipulator_sim: sim", "running")]
    diag += [(1.1 + 0.05 * i, 2, "computed_torque: controller", "stale state: safe command sent")
             for i in range(4)]
    diag += [(1.15, 2, "manipulator_sim: sim", "command timeout: safe action brake"),
             (1.3005, 0, "computed_torque: controller", "tracking"),
             (1.3006, 0, "manipulator_sim: sim", "commands resumed")]
    a = analyze_bag(write_bag(tmp_path / "outage", t, z, diag), A=A)
    assert len(a.outages) == 1, a.outages
    o = a.outages[0]
    assert o.kind == "gap"
    assert o.start == pytest.approx(1.0, abs=1e-9) and o.length == pytest.approx(0.3, abs=1e-9)
    assert o.log_start == pytest.approx(1.0, abs=1e-6)  # the bag's first message is at t = 0
    assert o.error_before == pytest.approx(np.abs(z[t <= 1.0][-1, :2]).max(), rel=1e-12)
    assert o.error_after == pytest.approx(0.2, rel=1e-12)
    rec, peak = expected_recovery(t, z, 1.3)
    assert rec is not None and 0.3 < rec < 1.5
    assert o.recovered_after == pytest.approx(rec, abs=1e-9)
    assert o.peak_error == pytest.approx(peak, rel=1e-12)
    assert set(o.diagnostics) == {"computed_torque: controller: stale state: safe command sent",
                                  "manipulator_sim: sim: command timeout: safe action brake"}
    assert [(n, m) for n, m, _, _ in a.episodes] == [
        ("computed_torque: controller", "stale state: safe command sent"),
        ("manipulator_sim: sim", "command timeout: safe action brake")]
    assert a.episodes[0][2] == pytest.approx(1.1, abs=1e-6)
    assert a.episodes[0][3] == pytest.approx(0.2005, abs=1e-6)
    md = a.markdown()
    assert "| gap | 1.000 | 0.3 |" in md and "stale state: safe command sent" in md
    d = a.to_dict()
    json.dumps(d, allow_nan=False)
    assert d["outages"][0]["recovered_after"] == pytest.approx(rec, abs=1e-9)
    assert d["diagnostic_error_episodes"][1]["message"] == "command timeout: safe action brake"


def test_a_clean_bag_and_short_stalls_have_no_outage(tmp_path):
    t, z = telemetry(t_end=1.0, gap=(2.0, 2.0))
    # 60 ms stalls (under the default 0.1 s) are not outages; a larger --outage keeps a 0.3 s
    # gap out too
    t2, z2 = telemetry(t_end=2.0, gap=(0.50, 0.56))
    assert analyze_bag(write_bag(tmp_path / "clean", t, z), A=A).outages == []
    assert analyze_bag(write_bag(tmp_path / "stall", t2, z2), A=A).outages == []
    t3, z3 = telemetry()
    assert analyze_bag(write_bag(tmp_path / "long", t3, z3), A=A, outage_min=0.5).outages == []
    got = analyze_bag(write_bag(tmp_path / "short", t2, z2), A=A, outage_min=0.05).outages
    assert len(got) == 1 and got[0].length == pytest.approx(0.06, abs=1e-9)


def test_the_end_of_the_bag_inside_the_band_or_not(tmp_path):
    t, z = telemetry(t_end=1.5)  # 0.2 s after the outage: not back in the band
    o = analyze_bag(write_bag(tmp_path / "short", t, z), A=A).outages[0]
    assert o.recovered_after is None
    assert o.peak_error == pytest.approx(np.abs(z[t >= 1.3 - 1e-12][:, :2]).max(), rel=1e-12)
    assert "not by the end" in analyze_bag(tmp_path / "short", A=A).markdown()


def test_a_restart_jumps_back_and_the_time_axis_continues():
    """A sim restarted at raw stamp 2.0 s: stamps start again at 0; the accumulator's axis
    goes on one period after the last sample, the outage says how far back they jumped."""
    t1 = np.round(np.arange(0.0, 2.0, DT), 9)
    t2 = np.round(np.arange(0.0, 1.0, DT), 9)
    raw = np.concatenate([t1, t2])
    z = np.vstack([np.array([scipy.linalg.expm(A * tk) @ Z0 for tk in t1]),
                   np.array([scipy.linalg.expm(A * tk) @ Z_AFTER for tk in t2])])
    for block in (7, 1000, 8192):
        acc = ErrorAccumulator(NAMES, A)
        t_ns = np.round(raw * 1e9).astype(np.int64)
        for s in range(0, len(raw), block):
            acc.add_batch(t_ns[s:s + block], z[s:s + block], None)
        (o,) = acc.outages.outages
        assert o.kind == "restart" and o.start == pytest.approx(1.999, abs=1e-9)
        assert o.length == pytest.approx(-1.999, abs=1e-9)  # from 1.999 back to 0.0
        assert acc.t_last_ns * 1e-9 - acc.t0 == pytest.approx(1.999 + DT + 0.999, abs=1e-9)
        rec, peak = expected_recovery(t2, z[len(t1):], 0.0)
        assert o.recovered_after == pytest.approx(rec, abs=1e-9)
        assert o.peak_error == pytest.approx(peak, rel=1e-12)
        assert acc.outages.out_of_order == 0


def test_outages_do_not_depend_on_the_block_size_and_small_reorders_are_counted():
    t, z = telemetry(t_end=3.0, gap=(1.0, 1.3))
    t = t.copy()
    t[100], t[101] = t[101], t[100]  # one swapped pair: out of order, not a restart
    t_ns = np.round(t * 1e9).astype(np.int64)
    results = []
    for block in (3, 256, 8192):
        tr = OutageTracker()
        acc = ErrorAccumulator(NAMES, A)
        acc.outages = tr
        for s in range(0, len(t), block):
            acc.add_batch(t_ns[s:s + block], z[s:s + block], None)
        results.append([o.to_dict() for o in tr.outages])
        assert tr.out_of_order == 1
    assert results[0] == results[1] == results[2] and len(results[0]) == 1
    with pytest.raises(ValueError, match="min_gap"):
        OutageTracker(0.0)


def test_cli_outage_option_and_its_errors(tmp_path, capsys):
    t, z = telemetry()
    bag = write_bag(tmp_path / "b", t, z)
    assert cli.main(["analyze", str(bag), "--json", "-", "--no-progress"]) == 0
    out = json.loads(capsys.readouterr().out)
    assert len(out["outages"]) == 1 and out["outages"][0]["length"] == pytest.approx(0.3)
    assert cli.main(["analyze", str(bag), "--outage", "0.5", "--json", "-"]) == 0
    assert json.loads(capsys.readouterr().out)["outages"] == []
    for bad in ("0", "-1", "nan", "x"):
        with pytest.raises(SystemExit) as exc:
            cli.main(["analyze", str(bag), "--outage", bad])
        assert exc.value.code == 2
        assert "--outage" in capsys.readouterr().err


def test_plots_mark_the_outage(tmp_path):
    pytest.importorskip("matplotlib")
    from fblin_ros.bag.plots import _mark_outages, _pyplot, plot_analysis

    t, z = telemetry()
    a = analyze_bag(write_bag(tmp_path / "b", t, z), A=A)
    assert "error.png" in {p.name for p in plot_analysis(a, tmp_path / "plots")}
    plt = _pyplot()
    fig, ax = plt.subplots()
    _mark_outages(ax, a)
    (span,) = ax.patches
    x = np.asarray(span.get_path().transformed(span.get_patch_transform()).vertices)[:, 0] \
        if hasattr(span, "get_patch_transform") else np.asarray(span.get_xy())[:, 0]
    assert x.min() == pytest.approx(1.0) and x.max() == pytest.approx(1.3)
    assert span.get_label() == "outage (no telemetry)"
    plt.close(fig)
