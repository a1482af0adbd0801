"""The ROS loop with rotorpy behind ``quadrotor_sim`` (``dynamics: rotorpy``): ``fblin run
config/quadrotor_rotorpy_crazyflie.yaml`` over DDS (recorder, controller and sim, each its own
process), the bag read back with ``rosbags``, the odometry compared with the same loop run
offline by ``sim.py`` on the same rotorpy plant, and ``fblin analyze`` on the bag."""
from __future__ import annotations

import numpy as np
import pytest
import yaml

pytest.importorskip("rclpy")
pytest.importorskip("rotorpy")

from conftest import script  # noqa: E402
from rosutil import config, odometry_states, read_bag, rows_by_stamp  # noqa: E402

pytestmark = [pytest.mark.ros, pytest.mark.slow]

NAME = "quadrotor_rotorpy_crazyflie"
PERIOD = 0.01


def test_rotorpy_behind_quadrotor_sim_over_dds_recorded_and_analysed(procs, ros_env, tmp_path):
    from fblin_ros.params.quadrotor import (quadrotor_from_params, quadrotor_initial_state,
                                            quadrotor_plant_from_params)
    from fblin_ros.plants.quadrotor import odometry_to_state
    from fblin_ros.plants.rotorpy_quadrotor import RotorpyQuadrotor
    from fblin_ros.ros.analyze_cli import run_analysis
    from fblin_ros.sim import simulate

    duration = 3.0
    bag = tmp_path / "bag"
    cfg = config(NAME, quadrotor_sim={"duration": duration}, recorder={"bag_dir": str(bag)})
    params = tmp_path / f"{NAME}.yaml"
    params.write_text(yaml.safe_dump(cfg))
    run_all = procs([script("fblin"), "run", params, "--bag", bag, "--timeout", "240"], ros_env,
                    "fblin-run")
    assert run_all.wait(250) == 0, run_all.output()
    msgs, counts, meta_counts = read_bag(bag)
    assert counts == meta_counts

    sim_p = cfg["quadrotor_sim"]["ros__parameters"]
    plant = quadrotor_plant_from_params(sim_p)
    assert isinstance(plant, RotorpyQuadrotor) and plant.aero
    odom, k = rows_by_stamp(msgs, "/odom", PERIOD)
    x_bag = odometry_states(odom, odometry_to_state)
    assert len(odom) >= int(duration / PERIOD)

    # the same loop offline: sim.py's sampled loop on the same rotorpy plant, the controller
    # built from the same file, fed the odometry's 13 states
    ctl = quadrotor_from_params(cfg["quadrotor_controller"]["ros__parameters"])
    run = simulate(plant=plant, controller=ctl, x0=quadrotor_initial_state(sim_p),
                   t_final=duration, dt=sim_p["dt"], mode="sampled", control_period=PERIOD,
                   record_every=int(round(PERIOD / sim_p["dt"])), measure=lambda t, x: x[:13])
    assert run.ok, run.message
    n = min(len(k), len(run.t))
    dev = np.abs(x_bag[:n, :6] - run.x[k[:n], :6]).max()
    print(f"rotorpy behind quadrotor_sim: {len(odom)} odometry messages, max |bag − sim.py| "
          f"(p, v) = {dev:.2e}")
    assert dev < 1e-6

    # tracking in rotorpy over DDS: the 1 m circle at 100 Hz, RMS after 1 s
    assert len(msgs["/quadrotor_controller/reference"]) >= int(duration / PERIOD)
    t_odom = k * PERIOD
    p_ref = np.array([ctl.reference.derivatives(t)[0, :3] for t in t_odom])
    late = t_odom >= 1.0
    rms = float(np.sqrt(np.mean(np.sum((x_bag[late, :3] - p_ref[late]) ** 2, axis=1))))
    print(f"RMS position error after 1 s over DDS in rotorpy: {rms * 1e3:.3f} mm")
    assert rms < 1e-3

    analysis, _ = run_analysis(bag)
    assert analysis.loop == "quadrotor"
    assert [o.name for o in analysis.outputs] == ["x", "y", "z", "yaw"]
