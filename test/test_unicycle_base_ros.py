"""The lagged base over real DDS: ``fblin run`` of config/diff_drive_base.yaml in lockstep
(recorder, unicycle_controller, unicycle_sim with its base options, each a process).

The bag is read back with rosbags; the odometry's pose noise is regenerated from the sim's seed
(it draws 5 normals per odometry, in order) so the *true* pose, and so the true tracking error,
is recovered from the bag; the same loop run offline in sim.py matches it step for step.
"""
from __future__ import annotations

import copy

import numpy as np
import pytest
import yaml

pytest.importorskip("rclpy")

from conftest import CONFIG, script  # noqa: E402
from rosutil import read_bag, stamp_sec  # noqa: E402

pytestmark = pytest.mark.ros


def shipped(**overrides) -> dict:
    """config/diff_drive_base.yaml with ``overrides = {"node.a.b": value}`` (dotted, nested)."""
    cfg = yaml.safe_load((CONFIG / "diff_drive_base.yaml").read_text())
    for path, value in overrides.items():
        node, *keys = path.split(".")
        d = cfg[node]["ros__parameters"]
        for k in keys[:-1]:
            d = d.setdefault(k, {})
        d[keys[-1]] = value
    return cfg


def flat(section: dict, prefix: str = "") -> dict:
    """A nested ``ros__parameters`` section as dotted names (what the builders take)."""
    out = {}
    for k, v in section.items():
        if isinstance(v, dict):
            out.update(flat(v, f"{prefix}{k}."))
        else:
            out[f"{prefix}{k}"] = v
    return out


def noise_measure(sim_p: dict):
    """The sim's odometry noise as sim.py's ``measure``: the same draws in the same order."""
    sp, sy, st = (sim_p.get(f"odom_noise.{k}", 0.0) for k in ("position", "yaw", "twist"))
    rng = np.random.default_rng(sim_p.get("odom_noise.seed", 0))
    draws = []

    def measure(t, x):
        n = rng.normal(0.0, 1.0, 5)
        draws.append(n)
        y = np.array(x, dtype=float)
        y[:2] += sp * n[:2]
        y[2] += sy * n[2]
        y[3:] += st * n[3:]
        return y

    return measure, draws, (sp, sy, st)


def run_over_dds(procs, ros_env, tmp_path, cfg, duration):
    from fblin_ros.params.unicycle import (unicycle_from_params, unicycle_initial_state,
                                           unicycle_plant_from_params)
    from fblin_ros.sim import simulate

    cfg = copy.deepcopy(cfg)
    cfg["unicycle_sim"]["ros__parameters"]["duration"] = duration
    params = tmp_path / "base.yaml"
    params.write_text(yaml.safe_dump(cfg))
    bag = tmp_path / "run"
    run_all = procs([script("fblin"), "run", params, "--bag", bag, "--timeout", "120"],
                    ros_env, "fblin-run")
    assert run_all.wait(130) == 0, run_all.output()
    assert "Traceback" not in run_all.output(), run_all.output()
    msgs = read_bag(bag)[0]

    sim_p = flat(cfg["unicycle_sim"]["ros__parameters"])
    ctl_p = flat(cfg["unicycle_controller"]["ros__parameters"])
    controller = unicycle_from_params(ctl_p)
    measure, draws, sigma = noise_measure(sim_p)
    period = sim_p["publish_period"]
    offline = simulate(plant=unicycle_plant_from_params(sim_p), controller=controller,
                       x0=unicycle_initial_state(sim_p), t_final=duration, dt=sim_p["dt"],
                       mode="sampled", control_period=period, measure=measure,
                       record_every=int(round(period / sim_p["dt"])))
    assert offline.ok, offline.message

    odom = msgs["/odom"]
    t = np.array([stamp_sec(m.header.stamp) for m in odom])
    np.testing.assert_allclose(t, offline.t[:len(odom)], atol=1e-9)
    measured = np.array([(m.pose.pose.position.x, m.pose.pose.position.y) for m in odom])
    true = measured - sigma[0] * np.array(draws)[:len(odom), :2]
    np.testing.assert_allclose(true, offline.x[:len(odom), :2], atol=1e-7)
    twist = np.array([(m.twist.twist.linear.x, m.twist.twist.angular.z) for m in odom])
    np.testing.assert_allclose(twist, offline.x[:len(odom), 3:5], atol=1e-7)
    ref = controller.reference
    err = true - np.array([ref.derivatives(tk)[0] for tk in t])
    late = t >= 0.5 * duration
    rms = float(np.sqrt(np.mean(np.sum(err[late] ** 2, axis=1))))
    run_over_dds.bag = bag  # the last run's bag, for the identification
    return msgs, rms, offline


CIRCLE = {"unicycle_controller.reference.type": "circle",
          "unicycle_controller.reference.radius": 1.0,
          "unicycle_controller.reference.omega": 0.5}


@pytest.mark.long
@pytest.mark.parametrize("reference", ["figure_eight", "circle"])
def test_shipped_base_tau_known_over_dds(procs, ros_env, tmp_path, reference):
    """config/diff_drive_base.yaml without pose noise, τ = 0.1 s known, 21 s (a period of the
    figure-eight): late RMS ≤ 1e-4 m."""
    pytest.importorskip("rosbags")
    extra = CIRCLE if reference == "circle" else {}
    cfg = shipped(**{"unicycle_sim.odom_noise.position": 0.0}, **extra)
    msgs, rms, _ = run_over_dds(procs, ros_env, tmp_path, cfg, 21.0)
    print(f"DDS lockstep, lagged base, {reference}, τ known: late RMS {rms:.3g} m")
    assert rms <= 1e-4
    xi = msgs["/unicycle_controller/xi"]
    assert list(xi[0].name)[:2] == ["a", "v_hat"]


def misset(**extra) -> dict:
    """The shipped base (accel limits 1 m/s², 3 rad/s², 2 mm pose noise) with the controller's
    τ 30 % short."""
    return shipped(**{"unicycle_controller.base.tau_v": 0.07,
                      "unicycle_controller.base.tau_w": 0.07}, **extra)


def check_misset(procs, ros_env, tmp_path, cfg, duration, what):
    msgs, rms, offline = run_over_dds(procs, ros_env, tmp_path, cfg, duration)
    print(f"DDS lockstep, lagged base, {what}, τ mis-set 30 %, limits, 2 mm noise: "
          f"late RMS {rms:.3g} m")
    assert rms <= 1e-3
    late = offline.t >= 0.5 * duration
    assert any(f.get("saturated") for f in offline.flags[:50])  # a saturated start
    assert not any(f.get("saturated") for f, keep in zip(offline.flags, late) if keep)


def test_shipped_base_tau_misset_limits_noise_over_dds(procs, ros_env, tmp_path):
    """10 s of the shipped figure-eight (the late half from 5 s): late RMS ≤ 1e-3 m of the true
    pose, the start saturated, the late half not."""
    pytest.importorskip("rosbags")
    check_misset(procs, ros_env, tmp_path, misset(), 10.0, "figure-eight 10 s")


@pytest.mark.long
def test_the_base_time_constants_identified_from_the_recorders_dds_bag(procs, ros_env,
                                                                      tmp_path):
    """The base's τ (0.1 s, which the controller had at 0.07 s) identified from the recorder's
    bag of the 10 s run to 5 %. Long, not in make test: the fit pairs each odometry with the
    command the recorder logged after it, and on a loaded machine the recorder can log a
    command after the next odometry (DDS orders no two topics), which biased τ_w to 0.12 s
    once in a CI run; the ROS-free fit on a sim-made bag is in test_unicycle_base.py."""
    pytest.importorskip("rosbags")
    from fblin_ros.bag.base_identify import fit_base_time_constants

    check_misset(procs, ros_env, tmp_path, misset(), 10.0, "figure-eight 10 s")
    fit = fit_base_time_constants(run_over_dds.bag, max_accel=1.0, max_angular_accel=3.0)
    print(f"identified from the DDS bag: {fit.describe()}")
    assert fit.linear.tau == pytest.approx(0.1, rel=0.05)
    assert fit.angular.tau == pytest.approx(0.1, rel=0.05)
    assert fit.linear.scale == pytest.approx(1.0, abs=0.01)


@pytest.mark.long
@pytest.mark.parametrize("reference", ["figure_eight", "circle"])
def test_shipped_base_tau_misset_a_full_period_over_dds(procs, ros_env, tmp_path, reference):
    pytest.importorskip("rosbags")
    extra = CIRCLE if reference == "circle" else {}
    check_misset(procs, ros_env, tmp_path, misset(**extra), 21.0,
                 reference)


def test_a_reference_the_base_cannot_follow_is_refused_at_start_up(tmp_path):
    """``fblin run`` validates the file first: a figure-eight three times as fast needs
    2.1 m/s² where the base has 1 m/s²; nothing starts and the limit is named."""
    import subprocess

    cfg = shipped(**{"unicycle_controller.reference.omega": 0.9})
    params = tmp_path / "fast.yaml"
    params.write_text(yaml.safe_dump(cfg))
    out = subprocess.run([script("fblin"), "run", str(params), "--bag", str(tmp_path / "b")],
                         capture_output=True, text=True, timeout=120)
    text = out.stdout + out.stderr
    assert out.returncode != 0, text
    assert "max_speed" in text or "max_accel" in text, text
    assert "linear.x.max_" in text, text
    assert not (tmp_path / "b").exists()
