"""The closed-form Example 1 against pinocchio on config/robots/two_link.urdf."""
import numpy as np
import pytest

from fblin_ros.plants.manipulator import ManipulatorModel, ModelError
from fblin_ros.plants.two_link import TwoLinkModel, TwoLinkParams
from conftest import CONFIG


@pytest.fixture(scope="module")
def models():
    return ManipulatorModel.from_urdf(CONFIG / "robots/two_link.urdf"), TwoLinkModel()


def test_closed_form_matches_pinocchio_on_random_states(models):
    pin_model, closed = models
    rng = np.random.default_rng(1)
    for _ in range(200):
        q, v, a = rng.uniform(-np.pi, np.pi, 2), rng.uniform(-5, 5, 2), rng.uniform(-5, 5, 2)
        np.testing.assert_allclose(pin_model.mass_matrix(q), closed.mass_matrix(q), atol=1e-9)
        np.testing.assert_allclose(pin_model.gravity(q), closed.gravity(q), atol=1e-9)
        np.testing.assert_allclose(pin_model.coriolis(q, v), closed.coriolis(q, v), atol=1e-9)
        np.testing.assert_allclose(pin_model.inverse_dynamics(q, v, a),
                                   closed.inverse_dynamics(q, v, a), atol=1e-9)
        np.testing.assert_allclose(pin_model.forward_dynamics(q, v, a),
                                   closed.forward_dynamics(q, v, a), atol=1e-9)


def test_gravity_is_in_cos_of_angles_from_horizontal(models):
    pin_model, _ = models
    # arm hanging straight down: no gravity torque; horizontal: the full static moment
    np.testing.assert_allclose(pin_model.gravity(np.array([-np.pi / 2, 0.0])), 0.0, atol=1e-12)
    p = TwoLinkParams()
    expected = (p.m1 * p.lc1 + p.m2 * p.l1 + p.m2 * p.lc2) * p.g
    assert pin_model.gravity(np.zeros(2))[0] == pytest.approx(expected, rel=1e-12)


def test_mass_matrix_symmetric_positive_definite(models):
    pin_model, _ = models
    M = pin_model.mass_matrix(np.array([0.3, -1.2]))
    np.testing.assert_allclose(M, M.T)
    assert np.all(np.linalg.eigvalsh(M) > 0)


def test_limits_come_from_the_urdf():
    m = ManipulatorModel.from_urdf(CONFIG / "robots/panda_arm.urdf")
    assert m.n == 7
    np.testing.assert_allclose(m.limits.effort, [87, 87, 87, 87, 12, 12, 12])
    np.testing.assert_allclose(m.limits.velocity[:4], 2.175)
    assert m.limits.position_upper[3] == pytest.approx(-0.0698)


def test_mass_scale_scales_the_inertia():
    a = ManipulatorModel.from_urdf(CONFIG / "robots/two_link.urdf")
    b = ManipulatorModel.from_urdf(CONFIG / "robots/two_link.urdf", mass_scale=1.2)
    q = np.array([0.4, 0.9])
    np.testing.assert_allclose(b.mass_matrix(q), 1.2 * a.mass_matrix(q), rtol=1e-12)
    np.testing.assert_allclose(b.gravity(q), 1.2 * a.gravity(q), rtol=1e-12)


def test_bad_models_are_refused_with_the_reason(tmp_path):
    with pytest.raises(ModelError, match="URDF file not found"):
        ManipulatorModel.from_urdf(tmp_path / "nope.urdf")
    bad = tmp_path / "bad.urdf"
    bad.write_text("<robot name='x'><link name='a'/><joint name='j' type='revolute'>")
    with pytest.raises(ModelError, match="cannot parse URDF"):
        ManipulatorModel.from_urdf(bad)
    with pytest.raises(ModelError, match="mass_scale must be positive"):
        ManipulatorModel.from_urdf(CONFIG / "robots/two_link.urdf", mass_scale=-1)
    m = ManipulatorModel.from_urdf(CONFIG / "robots/two_link.urdf")
    with pytest.raises(ModelError, match="unknown joint"):
        m.joint_indices(["joint1", "elbow"])
    with pytest.raises(ModelError, match="must be > 0"):
        TwoLinkParams(m1=0.0)
