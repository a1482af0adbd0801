"""Computed torque (6)–(10): the closed loop against expm(A t) z0, mismatch, gains, saturation."""
import numpy as np
import pytest

from fblin_ros.laws.computed_torque import (ComputedTorqueController, computed_torque,
                                            joint_gains)
from fblin_ros.laws.gains import GainError
from fblin_ros.plants.manipulator import ManipulatorModel, ManipulatorPlant
from fblin_ros.plants.two_link import TwoLinkModel
from fblin_ros.references.joint import JointSinusoid
from fblin_ros.sim import ExitStatus, linear_error_prediction, simulate
from conftest import CONFIG

ARMS = {
    "two_link": (CONFIG / "robots/two_link.urdf", np.array([0.3, 0.4])),
    "panda": (CONFIG / "robots/panda_arm.urdf", np.array([0.0, 0.2, 0.0, -1.5, 0.0, 1.8, 0.7])),
}


def setup_arm(name, *, mass_scale=1.0, gains=None, law="computed_torque", limit=False,
              amplitude=0.3, frequency=(0.2, 0.5), **hold):
    urdf, offset = ARMS[name]
    model = ManipulatorModel.from_urdf(urdf)
    n = model.n
    ref = JointSinusoid(offset=offset, amplitude=amplitude, frequency=np.linspace(*frequency, n))
    gains = gains or joint_gains(n=n, natural_frequency=6.0, damping=0.7)
    ctl = ComputedTorqueController(model, ref, gains, law=law,
                                   effort_limit=None if limit else np.full(n, np.inf), **hold)
    plant = ManipulatorPlant(ManipulatorModel.from_urdf(urdf, mass_scale=mass_scale),
                             effort_limit=limit)
    d0 = ref.derivatives(0.0)
    x0 = np.concatenate([d0[0] + np.linspace(0.1, -0.1, n), d0[1] + 0.05])
    return ctl, plant, x0


@pytest.mark.parametrize("arm", ["two_link", "panda"])
def test_continuous_loop_error_is_expm_of_A(arm):
    ctl, plant, x0 = setup_arm(arm)
    run = simulate(plant=plant, controller=ctl, x0=x0, t_final=5.0, dt=1e-3)
    assert run.status is ExitStatus.COMPLETED
    z0 = run.error[0]
    predicted = linear_error_prediction(ctl.closed_loop_matrix, z0, run.t)
    deviation = np.max(np.abs(run.error - predicted))
    print(f"{arm}: max |z − expm(A t) z0| = {deviation:.2e} (|z0| = {np.linalg.norm(z0):.3f})")
    assert deviation <= 1e-6 * np.linalg.norm(z0)
    # and the error really decays as designed (not a trivially-zero comparison)
    assert np.linalg.norm(run.error[-1]) < 1e-3 * np.linalg.norm(z0)


@pytest.mark.parametrize("arm, bound", [("two_link", 2e-2), ("panda", 1e-1)])
def test_sampled_loop_at_1khz_is_first_order_in_the_period(arm, bound):
    """Zero-order hold at 1 kHz: the deviation from expm(A t) z0 is O(period), stated here as a
    bound relative to |z0|, and halves when the period halves."""
    ctl, plant, x0 = setup_arm(arm, hold="zoh")
    devs = []
    for period in (1e-3, 5e-4):
        run = simulate(plant=plant, controller=ctl, x0=x0, t_final=3.0, dt=period,
                       mode="sampled")
        assert run.ok
        pred = linear_error_prediction(ctl.closed_loop_matrix, run.error[0], run.t)
        devs.append(np.max(np.abs(run.error - pred)) / np.linalg.norm(run.error[0]))
    print(f"{arm}: sampled deviation / |z0| at 1 kHz {devs[0]:.2e}, at 2 kHz {devs[1]:.2e}")
    assert devs[0] <= bound
    assert 0.4 < devs[1] / devs[0] < 0.6


def test_computed_torque_beats_pd_gravity_under_mass_mismatch():
    """Sim links 20 % heavier than the controller's model; same gains for both laws; a brisk
    sinusoid (0.5 rad at 0.6 and 0.78 Hz) so that the dynamics, not only gravity, matter."""
    rms = {}
    for law in ("computed_torque", "pd_gravity"):
        ctl, plant, x0 = setup_arm("two_link", mass_scale=1.2, law=law,
                                   gains=joint_gains(n=2, kp=64.0, kd=16.0), amplitude=0.5,
                                   frequency=(0.6, 0.78))
        run = simulate(plant=plant, controller=ctl, x0=x0, t_final=8.0, dt=1e-3,
                       mode="sampled")
        assert run.ok
        e = run.error[run.t > 2.0, :2]  # after the transient
        rms[law] = float(np.sqrt(np.mean(e**2)))
    ratio = rms["computed_torque"] / rms["pd_gravity"]
    print(f"RMS tracking error with 20 % mass mismatch: CT {rms['computed_torque']:.3e} rad, "
          f"PD+g {rms['pd_gravity']:.3e} rad, ratio {ratio:.3f}")
    assert ratio < 1.0
    assert ratio < 0.5  # measured 0.18: computed torque is several times better here


def test_law_matches_the_closed_form_dynamics():
    """u = M v + C q̇ + N through pinocchio equals the closed form of Example 1."""
    pin_model = ManipulatorModel.from_urdf(CONFIG / "robots/two_link.urdf")
    closed = TwoLinkModel()
    g = joint_gains(n=2, kp=[50.0, 30.0], kd=[10.0, 8.0])
    rng = np.random.default_rng(3)
    for _ in range(50):
        q, v = rng.uniform(-2, 2, 2), rng.uniform(-2, 2, 2)
        ref = rng.uniform(-1, 1, (3, 2))
        u, z = computed_torque(pin_model, q, v, ref, g)
        vv = ref[2] - g.k[:, 1] * (v - ref[1]) - g.k[:, 0] * (q - ref[0])
        expected = closed.mass_matrix(q) @ vv + closed.coriolis(q, v) + closed.gravity(q)
        np.testing.assert_allclose(u, expected, atol=1e-9)
        np.testing.assert_allclose(z, np.concatenate([q - ref[0], v - ref[1]]))


def test_closed_loop_matrix_and_gain_forms():
    g = joint_gains(n=2, natural_frequency=[2.0, 3.0], damping=1.0)
    np.testing.assert_allclose(g.k, [[4.0, 4.0], [9.0, 6.0]])
    A = g.closed_loop_matrix()
    np.testing.assert_allclose(A, [[0, 0, 1, 0], [0, 0, 0, 1], [-4, 0, -4, 0], [0, -9, 0, -6]])
    np.testing.assert_allclose(np.sort(g.eigenvalues().real), [-3, -3, -2, -2], atol=1e-6)


@pytest.mark.parametrize("kwargs, match", [
    ({"kp": [10.0, -1.0], "kd": 5.0}, "not Hurwitz"),
    ({"kp": 10.0, "kd": 0.0}, "not Hurwitz"),
    ({"kp": [1.0, 2.0, 3.0], "kd": 1.0}, "needs 2 values"),
    ({"kp": 1.0}, "together"),
    ({"kp": 1.0, "kd": 1.0, "damping": 1.0}, "not both"),
    ({"natural_frequency": -2.0, "damping": 1.0}, "natural frequency must be > 0"),
    ({"kp": float("nan"), "kd": 1.0}, "finite"),
])
def test_bad_gains_are_rejected_with_the_reason(kwargs, match):
    with pytest.raises(GainError, match=match):
        joint_gains(n=2, **kwargs)


def test_saturation_clips_at_the_urdf_limits_and_is_reported():
    ctl, plant, x0 = setup_arm("panda", limit=True,
                               gains=joint_gains(n=7, kp=2500.0, kd=100.0))
    x0 = x0.copy()
    x0[:7] += 0.5  # a large error: the wrist joints (12 N·m) must saturate
    ev = ctl.evaluate(0.0, x0, np.zeros(0))
    assert ev.status["saturated"]
    assert np.all(np.abs(ev.u) <= ctl.model.limits.effort + 1e-12)
    assert set(ev.status["saturated_joints"]) & {4, 5, 6}
    run = simulate(plant=plant, controller=ctl, x0=x0, t_final=0.5, dt=1e-3, mode="sampled")
    assert run.ok and any(f["saturated"] for f in run.flags)


def test_nan_in_the_loop_ends_the_run_with_a_status():
    class Diverging:
        n_x, n_u = 4, 2

        def dynamics(self, t, x, u):
            return np.full(4, np.nan) if t > 0.01 else np.zeros(4)

    ctl, _, x0 = setup_arm("two_link")
    run = simulate(plant=Diverging(), controller=ctl, x0=x0, t_final=1.0, dt=1e-3)
    assert run.status is ExitStatus.NAN_VALUE
    assert run.t[-1] < 0.1
