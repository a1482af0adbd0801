"""An identification run recorded over DDS: `fblin run config/panda_identification.yaml` (the
sim's links 30 % heavier and a 1 kg payload the controller does not know, a 20 s excitation,
lockstep), then `fblin identify` on its bag: the base parameters of the simulated arm, and the
corrected URDF it writes. Minutes: `make test-long`."""
from __future__ import annotations

import subprocess
import sys

import numpy as np
import pytest
import yaml

from conftest import CONFIG
from fblin_ros.identify.bag import samples_from_bag
from fblin_ros.identify.core import base_of, identify, prepare
from fblin_ros.params.manipulator import manipulator_plant_from_params
from fblin_ros.plants.inertial import TorqueRegressor
from fblin_ros.plants.manipulator import ManipulatorModel


def fblin(*args, env=None, timeout=600):
    return subprocess.run([sys.executable, "-m", "fblin_ros.cli", *map(str, args)], env=env,
                          capture_output=True, text=True, timeout=timeout)


@pytest.mark.ros
@pytest.mark.long
def test_identification_run_recorded_over_dds(tmp_path, ros_env):
    params = CONFIG / "panda_identification.yaml"
    bag = tmp_path / "bag"
    proc = fblin("run", params, "--bag", bag, "--timeout", "500", "-q", env=ros_env)
    assert proc.returncode == 0, proc.stdout[-3000:] + proc.stderr[-3000:]
    out = tmp_path / "identified.urdf"
    # the nominal URDF from the bag's params.yaml; a noise-free sim: a 10 Hz cut-off keeps the
    # harmonics of the stiff (ω_n 20) loop (measured: 0.05 %; the default 5 Hz, for noisy data,
    # 0.31 %)
    proc = fblin("identify", bag, "-o", out, "--cutoff", "10")
    assert proc.returncode == 0, proc.stdout[-3000:] + proc.stderr[-3000:]
    doc = yaml.safe_load(params.read_text())
    sim = doc["manipulator_sim"]["ros__parameters"]
    true = manipulator_plant_from_params(sim).model
    nominal = ManipulatorModel.from_urdf(CONFIG / "robots/panda_arm.urdf")
    result = identify(nominal, samples_from_bag(bag, nominal.joint_names), cutoff=10.0)
    truth = base_of(result.regressor, result.base, true)
    err = result.relative_errors(truth)
    print(f"\nDDS bag: {result.rows} rows, max base-parameter error {err.max():.3g}")
    assert err.max() <= 0.01, result.base.names[int(err.argmax())]
    # the written URDF (consistent): its torques along the recorded motion are the true arm's
    # to 0.1 % of each joint's torque RMS (its base parameters move off β̂ where the data
    # hardly see them: the viscous terms, 0 in truth, come out at ~2e-4 N·m·s/rad)
    written = ManipulatorModel.from_urdf(out)
    assert np.all(result.regressor.consistency_margin(
        TorqueRegressor(written).parameters(written)) > 0)
    t, q, v, a, _ = prepare(samples_from_bag(bag, nominal.joint_names), nominal, cutoff=10.0)
    tau_true = np.array([true.inverse_dynamics(q[k], v[k], a[k]) for k in range(t.size)])
    tau_written = np.array([written.inverse_dynamics(q[k], v[k], a[k]) for k in range(t.size)])
    rms = np.sqrt(np.mean((tau_written - tau_true) ** 2, axis=0))
    print("written URDF: torque error RMS / torque RMS",
          np.round(rms / np.sqrt(np.mean(tau_true ** 2, axis=0)), 6).tolist())
    assert np.all(rms <= 1e-3 * np.sqrt(np.mean(tau_true ** 2, axis=0)))


@pytest.mark.ros
@pytest.mark.long
def test_identification_run_with_noisy_joint_states_recorded_over_dds(tmp_path, ros_env):
    """The same run, the sim's published states with Gaussian noise σ = 1e-4 (rad, rad/s; the
    controller runs on them too), ``fblin identify`` at its default 5 Hz cut-off (fit at 2 Hz):
    every base parameter within 5 %."""
    doc = yaml.safe_load((CONFIG / "panda_identification.yaml").read_text())
    doc["manipulator_sim"]["ros__parameters"]["noise_std"] = 1e-4
    doc["manipulator_sim"]["ros__parameters"]["urdf"] = str(CONFIG / "robots/panda_arm.urdf")
    doc["computed_torque"]["ros__parameters"]["urdf"] = str(CONFIG / "robots/panda_arm.urdf")
    params = tmp_path / "noisy.yaml"
    params.write_text(yaml.safe_dump(doc))
    bag = tmp_path / "bag"
    proc = fblin("run", params, "--bag", bag, "--timeout", "500", "-q", env=ros_env)
    assert proc.returncode == 0, proc.stdout[-3000:] + proc.stderr[-3000:]
    out = tmp_path / "identified.urdf"
    proc = fblin("identify", bag, "-o", out)
    assert proc.returncode == 0, proc.stdout[-3000:] + proc.stderr[-3000:]
    assert out.exists()
    true = manipulator_plant_from_params(doc["manipulator_sim"]["ros__parameters"]).model
    nominal = ManipulatorModel.from_urdf(CONFIG / "robots/panda_arm.urdf")
    result = identify(nominal, samples_from_bag(bag, nominal.joint_names))
    err = result.relative_errors(base_of(result.regressor, result.base, true))
    print(f"\nnoisy DDS bag: {result.rows} rows, max base-parameter error {err.max():.3g} "
          f"({result.base.names[int(err.argmax())]})")
    assert err.max() <= 0.05, result.base.names[int(err.argmax())]
