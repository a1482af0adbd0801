"""Cart-pole (Example 2, corrected): closed form vs pinocchio on the URDF, signs, (40)–(41)."""
from __future__ import annotations

from math import cos, sin

import numpy as np
import pinocchio as pin
import pytest

from fblin_ros.plants.cart_pole import CartPoleModel, CartPoleParams
from fblin_ros.plants.manipulator import ManipulatorModel, ManipulatorPlant, ModelError
from fblin_ros.laws.partial import JointSplit, partition
from fblin_ros.integrate import rk4_step

from conftest import CONFIG

URDF = CONFIG / "robots" / "cart_pole.urdf"


@pytest.fixture(scope="module")
def both():
    return CartPoleModel(), ManipulatorModel.from_urdf(URDF)


def test_urdf_matches_closed_form(both):
    closed, pino = both
    assert pino.joint_names == closed.joint_names == ("cart", "pole")
    rng = np.random.default_rng(1)
    for _ in range(50):
        q = rng.uniform(-4, 4, 2)
        v = rng.normal(size=2) * 3
        tau = rng.normal(size=2)
        assert np.allclose(closed.mass_matrix(q), pino.mass_matrix(q), atol=1e-12)
        assert np.allclose(closed.coriolis(q, v), pino.coriolis(q, v), atol=1e-12)
        assert np.allclose(closed.gravity(q), pino.gravity(q), atol=1e-12)
        assert np.allclose(closed.forward_dynamics(q, v, tau), pino.forward_dynamics(q, v, tau),
                           atol=1e-10)
    assert pino.limits.effort[0] == closed.limits.effort[0] == CartPoleParams().force_limit
    assert np.isinf(pino.limits.effort[1]) and np.isinf(closed.limits.effort[1])


def test_theta_is_from_the_upright_and_positive_towards_plus_x(both):
    """The pole tip is at (x + ℓ sin θ, ℓ cos θ) in the URDF: θ = 0 up, θ > 0 leans to +x."""
    _, pino = both
    p = CartPoleParams()
    model, data = pino.model, pino.data
    tip = model.getFrameId("pole_link")
    for x, th in [(0.0, 0.0), (0.3, 0.4), (-1.0, np.pi), (0.2, -1.1)]:
        pin.framesForwardKinematics(model, data, np.array([x, th]))
        com = data.oMf[tip].act(model.inertias[2].lever)
        assert np.allclose(com, [x + p.l * sin(th), 0.0, p.l * cos(th)], atol=1e-12)


def test_released_pole_falls_away_from_the_upright_and_pushes_the_cart_back(both):
    for model in both:
        a = model.forward_dynamics(np.array([0.0, 0.1]), np.zeros(2), np.zeros(2))
        assert a[1] > 0 and a[0] < 0
        # hanging down, pushing the cart +x swings the pole tip back (θ̈ > 0 at θ = π: towards −x)
        a = model.forward_dynamics(np.array([0.0, np.pi]), np.zeros(2), np.array([1.0, 0.0]))
        assert a[0] > 0 and a[1] > 0


def test_normalized_constants_give_the_lecture_40_41():
    """With m_c = m_p = ℓ = g = 1 and (q1, q2) = (θ, x): (40) q̈1 + cos q1 q̈2 − sin q1 = 0,
    (41) cos q1 q̈1 + 2 q̈2 − q̇1² sin q1 = u (errata 1: q̈2 in (40))."""
    model = CartPoleModel(CartPoleParams(1.0, 1.0, 1.0, 1.0, np.inf))
    split = JointSplit.from_names(model.joint_names, passive=["pole"])
    rng = np.random.default_rng(2)
    for _ in range(20):
        q, v, u = rng.normal(size=2) * 2, rng.normal(size=2), rng.normal()
        qdd = model.forward_dynamics(q, v, np.array([u, 0.0]))
        q1, q2dd, q1d, q1dd = q[1], qdd[0], v[1], qdd[1]
        assert q1dd + cos(q1) * q2dd - sin(q1) == pytest.approx(0.0, abs=1e-12)
        assert cos(q1) * q1dd + 2 * q2dd - q1d**2 * sin(q1) == pytest.approx(u, abs=1e-12)
        blk = partition(model.mass_matrix(q), model.coriolis(q, v), model.gravity(q), split)
        assert blk.M11[0, 0] == 1.0 and blk.M22[0, 0] == 2.0
        assert blk.M12[0, 0] == pytest.approx(cos(q1))


def test_energy_is_conserved_without_force(both):
    closed, pino = both
    for model in both:
        plant = ManipulatorPlant(model, ["cart"])
        x = np.array([0.0, 2.5, 0.3, -1.0])
        e0 = closed.energy(x[:2], x[2:])
        for k in range(2000):
            x = rk4_step(lambda t, w: plant.dynamics(t, w, np.zeros(1)), k * 1e-3, x, 1e-3)
        assert closed.energy(x[:2], x[2:]) == pytest.approx(e0, abs=1e-8)
    assert pino.source.endswith("cart_pole.urdf")


def test_force_limit_clips_in_the_plant():
    plant = ManipulatorPlant(CartPoleModel(), ["cart"])
    assert plant.clip_input(np.array([80.0]))[0] == CartPoleParams().force_limit


@pytest.mark.parametrize("kwargs, word", [({"m_c": 0.0}, "m_c"), ({"l": -1.0}, "l"),
                                          ({"m_p": float("nan")}, "m_p"), ({"g": -9.81}, "g"),
                                          ({"force_limit": 0.0}, "force_limit")])
def test_bad_parameters_are_rejected(kwargs, word):
    with pytest.raises(ModelError, match=word):
        CartPoleParams(**kwargs)
