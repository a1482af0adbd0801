"""PFL laws (14)–(18), (25)–(29): the output acceleration is v, checked by forward dynamics, on
acrobot / pendubot / cart-pole in closed form and through pinocchio; splits; bad input; the
near-singular M12 of the non-collocated law (reported, bounded, never NaN)."""
from __future__ import annotations

import numpy as np
import pytest

from fblin_ros.laws.computed_torque import joint_gains
from fblin_ros.laws.gains import GainError
from fblin_ros.laws.partial import (JointSplit, PartialLinearizationError, PFLController,
                                    collocated_pfl, noncollocated_pfl, partition,
                                    right_pseudo_inverse)
from fblin_ros.plants.acrobot import ACROBOT, PENDUBOT, TwoLinkUnderactuated, underactuated_plant
from fblin_ros.plants.cart_pole import CartPoleModel
from fblin_ros.plants.manipulator import ManipulatorModel
from fblin_ros.references.joint import JointSinusoid, Setpoint
from fblin_ros.sim import ExitStatus, simulate

from conftest import CONFIG

TWO_LINK = ManipulatorModel.from_urdf(CONFIG / "robots" / "two_link.urdf")
CART_POLE = ManipulatorModel.from_urdf(CONFIG / "robots" / "cart_pole.urdf")
#: (label, model, passive joints)
ROBOTS = [
    ("acrobot closed form", TwoLinkUnderactuated(), ACROBOT[0]),
    ("acrobot pinocchio", TWO_LINK, ACROBOT[0]),
    ("pendubot closed form", TwoLinkUnderactuated(), PENDUBOT[0]),
    ("pendubot pinocchio", TWO_LINK, PENDUBOT[0]),
    ("cart-pole closed form", CartPoleModel(), ("pole",)),
    ("cart-pole pinocchio", CART_POLE, ("pole",)),
]
IDS = [r[0] for r in ROBOTS]
#: an acrobot elbow angle where m12 = 1/3 + cos(q2)/2 vanishes (default two-link parameters)
Q2_DECOUPLED = float(np.arccos(-2.0 / 3.0))


def full_torque(split, u, n):
    tau = np.zeros(n)
    tau[split.actuated] = u
    return tau


def test_split_by_name_acrobot_pendubot_cart_pole():
    s = JointSplit.from_names(("joint1", "joint2"), passive=["joint1"])
    assert s.passive.tolist() == [0] and s.actuated.tolist() == [1] and (s.ell, s.m) == (1, 1)
    s = JointSplit.from_names(("joint1", "joint2"), actuated=["joint1"])
    assert s.passive_names == ("joint2",) and s.actuated_names == ("joint1",)
    s = JointSplit.from_names(("cart", "pole"), passive=["pole"], actuated=["cart"])
    assert s.output("collocated").tolist() == [0] and s.output("noncollocated").tolist() == [1]
    assert s.internal("collocated").tolist() == [1] and s.internal("noncollocated").tolist() == [0]
    # actuated order is the order given (the order of u)
    s = JointSplit.from_names(("a", "b", "c"), passive=["b"], actuated=["c", "a"])
    assert s.actuated.tolist() == [2, 0]


@pytest.mark.parametrize("kwargs, word", [
    (dict(passive=["joint3"]), "unknown passive"),
    (dict(passive=["joint1"], actuated=["joint1"]), "both passive and actuated"),
    (dict(passive=["joint1", "joint1"]), "repeat"),
    (dict(passive=["joint1", "joint2"]), "no actuated"),
    (dict(actuated=["joint1", "joint2"]), "no passive"),
    (dict(passive="joint1"), "list of joint names"),
    (dict(), "give the passive"),
])
def test_bad_splits_are_rejected_with_the_reason(kwargs, word):
    with pytest.raises(PartialLinearizationError, match=word):
        JointSplit.from_names(("joint1", "joint2"), **kwargs)


@pytest.mark.parametrize("label, model, passive", ROBOTS, ids=IDS)
def test_collocated_law_makes_the_actuated_acceleration_v(label, model, passive):
    split = JointSplit.from_names(model.joint_names, passive=passive)
    rng = np.random.default_rng(3)
    for _ in range(25):
        q, qd, v = rng.uniform(-3, 3, 2), rng.normal(size=2) * 2, rng.normal(size=1) * 5
        M, h, phi = model.mass_matrix(q), model.coriolis(q, qd), model.gravity(q)
        u = collocated_pfl(M, h, phi, v, split)
        # the sum h + φ may be passed as h (one RNEA pass)
        assert np.allclose(u, collocated_pfl(M, model.bias(q, qd), 0.0, v, split), atol=1e-12)
        qdd = model.forward_dynamics(q, qd, full_torque(split, u, 2))
        assert np.allclose(qdd[split.actuated], v, atol=1e-9)
        # Drake's form of the same law: u = (a2 b_p + v)/a3 + b_a with M⁻¹ = [[a1, a2], [a2, a3]]
        Minv = np.linalg.inv(M)
        i, j = split.passive[0], split.actuated[0]
        b = h + phi
        assert u[0] == pytest.approx((Minv[i, j] * b[i] + v[0]) / Minv[j, j] + b[j], abs=1e-9)


@pytest.mark.parametrize("label, model, passive", ROBOTS, ids=IDS)
def test_noncollocated_law_makes_the_passive_acceleration_v(label, model, passive):
    split = JointSplit.from_names(model.joint_names, passive=passive)
    rng = np.random.default_rng(4)
    checked = 0
    for _ in range(40):
        q, qd, v = rng.uniform(-3, 3, 2), rng.normal(size=2) * 2, rng.normal(size=1) * 5
        M, h, phi = model.mass_matrix(q), model.coriolis(q, qd), model.gravity(q)
        u, c = noncollocated_pfl(M, h, phi, v, split)
        if c.singular:
            continue
        checked += 1
        qdd = model.forward_dynamics(q, qd, full_torque(split, u, 2))
        assert np.allclose(qdd[split.passive], v, atol=1e-8)
        blk = partition(M, h, phi, split)
        # the internal acceleration of (32): q̈2 = −M12† (M11 v + h1 + φ1)
        assert np.allclose(qdd[split.actuated], -c.pinv @ (blk.M11 @ v + blk.b1), atol=1e-8)
    assert checked > 30


def test_noncollocated_needs_ell_at_most_m():
    names = ("a", "b", "c")
    split = JointSplit.from_names(names, actuated=["c"])
    M = np.eye(3) + 0.1
    with pytest.raises(PartialLinearizationError, match="ℓ ≤ m"):
        noncollocated_pfl(M, np.zeros(3), 0.0, np.zeros(2), split)


def test_noncollocated_with_more_actuated_than_passive_joints():
    """ℓ = 1 < m = 2 on a random SPD robot: the right pseudo-inverse still gives q̈1 = v."""
    rng = np.random.default_rng(5)
    R = rng.normal(size=(3, 3))
    M = R @ R.T + 3 * np.eye(3)
    b = rng.normal(size=3)
    split = JointSplit.from_names(("a", "b", "c"), passive=["b"])
    v = np.array([0.7])
    u, c = noncollocated_pfl(M, b, 0.0, v, split)
    assert not c.singular and c.pinv.shape == (2, 1)
    tau = full_torque(split, u, 3)
    qdd = np.linalg.solve(M, tau - b)
    assert qdd[1] == pytest.approx(0.7, abs=1e-12)
    blk = partition(M, b, 0.0, split)
    assert np.allclose(blk.M12 @ c.pinv, np.eye(1))


def test_pseudo_inverse_is_exact_above_and_damped_continuous_below_the_threshold():
    scale = 2.0
    for s in (1.0, 0.5, 0.03):
        c = right_pseudo_inverse(np.array([[s, 0.0]]), scale, threshold=0.01)
        assert not c.singular and np.allclose(c.pinv, [[1 / s], [0.0]])
    eps = 0.01 * scale
    below = right_pseudo_inverse(np.array([[eps * (1 - 1e-9), 0.0]]), scale, 0.01)
    above = right_pseudo_inverse(np.array([[eps * (1 + 1e-9), 0.0]]), scale, 0.01)
    assert below.singular and not above.singular
    assert np.allclose(below.pinv, above.pinv, rtol=1e-6)
    zero = right_pseudo_inverse(np.zeros((1, 2)), scale, 0.01)
    assert zero.singular and zero.ratio == 0.0 and np.all(np.isfinite(zero.pinv))
    for s in np.linspace(-eps, eps, 41):  # bounded by 1/ε through the singularity
        assert np.abs(right_pseudo_inverse(np.array([[s, 0.0]]), scale, 0.01).pinv).max() \
            <= 1 / eps + 1e-9


def gains():
    return joint_gains(n=1, kp=25.0, kd=10.0)


def test_near_singular_m12_is_reported_and_the_command_stays_finite_and_bounded():
    """Acrobot non-collocated: m12 = 0 at q2 = arccos(−2/3). Sweep q2 through it."""
    model = TwoLinkUnderactuated()
    ctl = PFLController(model, Setpoint([-np.pi / 2]), gains(), passive=["joint1"],
                        mode="noncollocated")
    us, flagged = [], []
    for q2 in Q2_DECOUPLED + np.linspace(-0.05, 0.05, 201):
        ev = ctl.evaluate(0.0, np.array([-1.4, q2, 0.3, -0.2]), np.zeros(0))
        assert np.all(np.isfinite(ev.u)) and np.isfinite(ev.status["coupling"])
        us.append(ev.u[0])
        flagged.append(ev.status["singular"])
    assert any(flagged) and not all(flagged)
    at = ctl.evaluate(0.0, np.array([-1.4, Q2_DECOUPLED, 0.3, -0.2]), np.zeros(0))
    assert at.status["singular"] and at.status["coupling"] < 1e-12
    assert at.status["coupling_threshold"] == ctl.coupling_threshold
    # bounded and continuous through the singularity: no jump bigger than the neighbours' trend
    assert np.max(np.abs(np.diff(us))) < 0.2 * (np.max(us) - np.min(us)) + 1e-9


def test_cart_pole_noncollocated_is_singular_with_the_pole_horizontal():
    ctl = PFLController(CartPoleModel(), Setpoint([0.0]), gains(), passive=["pole"],
                        mode="noncollocated")
    ev = ctl.evaluate(0.0, np.array([0.0, np.pi / 2, 0.0, 1.0]), np.zeros(0))
    assert ev.status["singular"] and np.all(np.isfinite(ev.u))
    ev = ctl.evaluate(0.0, np.array([0.0, 0.2, 0.0, 0.0]), np.zeros(0))
    assert not ev.status["singular"] and ev.status["coupling"] > 0.1


def test_closed_loop_through_the_decoupled_configuration_has_no_nan():
    """Start the acrobot non-collocated loop right at m12 = 0 with the elbow moving: the damped
    inverse keeps every command finite; the singular steps are flagged in the run."""
    plant = underactuated_plant("joint1")
    ctl = PFLController(TwoLinkUnderactuated(), Setpoint([-np.pi / 2]), gains(),
                        passive=["joint1"], mode="noncollocated")
    x0 = np.array([-np.pi / 2, Q2_DECOUPLED - 0.01, 0.0, 0.5])
    run = simulate(plant=plant, controller=ctl, x0=x0, t_final=1.0, dt=1e-3)
    assert run.status in (ExitStatus.COMPLETED, ExitStatus.DIVERGED)
    assert run.status is not ExitStatus.NAN_VALUE
    assert np.all(np.isfinite(run.x)) and np.all(np.isfinite(run.u))
    assert any(f["singular"] for f in run.flags)


def test_controller_rejects_bad_configuration():
    model = TwoLinkUnderactuated()
    with pytest.raises(PartialLinearizationError, match="dimension"):
        PFLController(model, Setpoint([0.0, 0.0]), gains(), passive=["joint1"])
    with pytest.raises(PartialLinearizationError, match="mode"):
        PFLController(model, Setpoint([0.0]), gains(), passive=["joint1"], mode="sideways")
    with pytest.raises(PartialLinearizationError, match="coupling_threshold"):
        PFLController(model, Setpoint([0.0]), gains(), passive=["joint1"],
                      mode="noncollocated", coupling_threshold=0.0)
    with pytest.raises(GainError, match="output"):
        PFLController(model, Setpoint([0.0]), joint_gains(n=2, kp=1.0, kd=1.0),
                      passive=["joint1"])
    with pytest.raises(PartialLinearizationError, match="unknown"):
        PFLController(model, Setpoint([0.0]), gains(), passive=["elbow"])


def test_saturation_is_flagged_and_clipped():
    model = TwoLinkUnderactuated(effort_limit=(np.inf, 1.0))
    ctl = PFLController(model, JointSinusoid([1.0], [0.0], [0.0]), gains(), passive=["joint1"])
    assert ctl.effort_limit.tolist() == [1.0]
    ev = ctl.evaluate(0.0, np.array([-np.pi / 2, -1.0, 0.0, 0.0]), np.zeros(0))
    assert ev.status["saturated"] and abs(ev.u[0]) == 1.0


def random_robot(n, seed):
    rng = np.random.default_rng(seed)
    R = rng.normal(size=(n, n))
    return R @ R.T + n * np.eye(n), rng.normal(size=n), rng


@pytest.mark.parametrize("passive", [["a", "c"], ["b", "d"], ["d", "a"]])
def test_several_passive_joints_general_path(passive):
    """ℓ = 2 (the general, non-scalar code path): collocated q̈2 = v; non-collocated q̈1 = v with
    m = 2; and the damped inverse of a rank-deficient M12 stays bounded and flagged."""
    names = ("a", "b", "c", "d")
    M, b, rng = random_robot(4, 11)
    split = JointSplit.from_names(names, passive=passive)
    v2 = rng.normal(size=2)
    u = collocated_pfl(M, b, 0.0, v2, split)
    qdd = np.linalg.solve(M, full_torque(split, u, 4) - b)
    assert np.allclose(qdd[split.actuated], v2, atol=1e-12)
    u, c = noncollocated_pfl(M, b, 0.0, v2, split)
    assert not c.singular
    qdd = np.linalg.solve(M, full_torque(split, u, 4) - b)
    assert np.allclose(qdd[split.passive], v2, atol=1e-10)
    # rank-deficient coupling: rows of M12 parallel
    M12 = np.array([[1.0, 2.0], [2.0, 4.0]])
    c = right_pseudo_inverse(M12, scale=10.0, threshold=0.01)
    assert c.singular and c.ratio < 1e-12 and np.all(np.isfinite(c.pinv))
    assert np.abs(c.pinv).max() <= 1 / (0.01 * 10.0) + 1e-9


def test_scalar_fast_path_equals_the_general_formula():
    """The ℓ = 1 shortcuts give the lecture's matrix expressions (15)–(17) and (26)–(28)."""
    from fblin_ros.laws.partial import collocated_terms, noncollocated_terms

    M, b, _ = random_robot(3, 12)
    split = JointSplit.from_names(("a", "b", "c"), passive=["b"])
    blk = partition(M, b, 0.0, split)
    M22_bar, b2_bar = collocated_terms(blk)
    M11inv = np.linalg.inv(blk.M11)
    assert np.allclose(M22_bar, blk.M22 - blk.M21 @ M11inv @ blk.M12, atol=1e-12)
    assert np.allclose(b2_bar, blk.b2 - blk.M21 @ M11inv @ blk.b1, atol=1e-12)
    M21_t, b2_t, c = noncollocated_terms(M, blk)
    P = blk.M12.T @ np.linalg.inv(blk.M12 @ blk.M12.T)
    assert np.allclose(c.pinv, P, atol=1e-12)
    assert np.allclose(M21_t, blk.M21 - blk.M22 @ P @ blk.M11, atol=1e-12)
    assert np.allclose(b2_t, blk.b2 - blk.M22 @ P @ blk.b1, atol=1e-12)
    assert c.ratio == pytest.approx(np.linalg.norm(blk.M12) / np.trace(M))


@pytest.mark.parametrize("label, model, passive", ROBOTS, ids=IDS)
@pytest.mark.parametrize("mode", ["collocated", "noncollocated"])
def test_float_fast_path_equals_the_array_law(label, model, passive, mode):
    """The controller's one-passive-joint float path and the general array functions agree,
    including where the coupling is damped."""
    from fblin_ros.laws.partial import pfl_one_passive

    split = JointSplit.from_names(model.joint_names, passive=passive)
    i, j = split.passive[0], split.actuated[0]
    rng = np.random.default_rng(13)
    states = [rng.uniform(-3, 3, 4) for _ in range(30)]
    if mode == "noncollocated":  # and configurations where M12 vanishes
        q_sing = [0.3, Q2_DECOUPLED] if "cart" not in label else [0.3, np.pi / 2]
        states += [np.array(q_sing + [0.2, -0.1])]
    singular_seen = False
    for x in states:
        q, qd, v = x[:2], x[2:], 1.7
        M, b = model.mass_matrix(q), model.bias(q, qd)
        u, ratio, singular = pfl_one_passive(M[i, i], M[i, j], M[j, j], b[i], b[j], v, mode,
                                             np.trace(M))
        if mode == "collocated":
            ref = collocated_pfl(M, b, 0.0, np.array([v]), split)[0]
        else:
            ref_u, c = noncollocated_pfl(M, b, 0.0, np.array([v]), split)
            ref = ref_u[0]
            assert singular == c.singular and ratio == pytest.approx(c.ratio, abs=1e-15)
            singular_seen |= singular
        assert u == pytest.approx(ref, rel=1e-12, abs=1e-12)
    assert singular_seen or mode == "collocated"


@pytest.mark.parametrize("passive", ["joint1", "joint2"])
def test_acrobot_and_pendubot_plants_agree_closed_form_and_pinocchio(passive):
    closed = underactuated_plant(passive, torque_limit=7.0)
    pino = underactuated_plant(passive, torque_limit=7.0, pinocchio=True)
    assert closed.actuated_names == pino.actuated_names
    rng = np.random.default_rng(17)
    for _ in range(20):
        x, u = rng.uniform(-3, 3, 4), rng.normal(size=1) * 5
        assert np.allclose(closed.dynamics(0.0, x, u), pino.dynamics(0.0, x, u), atol=1e-10)
        assert np.allclose(closed.clip_input(u * 10), pino.clip_input(u * 10))
    # the passive joint gets no torque: its row of M q̈ + h + φ is zero
    model = TwoLinkUnderactuated()
    x, u = np.array([0.4, -0.7, 0.3, 0.2]), np.array([2.0])
    qdd = closed.dynamics(0.0, x, u)[2:]
    tau = model.inverse_dynamics(x[:2], x[2:], qdd)
    k = 0 if passive == "joint1" else 1
    assert tau[k] == pytest.approx(0.0, abs=1e-12) and tau[1 - k] == pytest.approx(2.0)


@pytest.mark.parametrize("passive, mode", [("joint1", "collocated"), ("joint2", "collocated"),
                                           ("joint1", "noncollocated")])
def test_sampled_loop_closed_form_plant_equals_pinocchio_plant(passive, mode):
    """The ROS-like sampled loop (zero-order hold) on the closed-form plant (generic RK4) and on
    the pinocchio plant (its own RK4 step) give the same run."""
    y_d = [0.2] if mode == "collocated" else [-1.4]
    runs = []
    for pino in (False, True):
        ctl = PFLController(TwoLinkUnderactuated(), JointSinusoid(y_d, [0.2], [0.5]), gains(),
                            passive=[passive], mode=mode)
        runs.append(simulate(plant=underactuated_plant(passive, pinocchio=pino), controller=ctl,
                             x0=np.array([-1.5, 0.1, 0.0, 0.0]), t_final=1.0, dt=1e-3,
                             mode="sampled", control_period=2e-3))
    assert runs[0].ok and runs[1].ok
    np.testing.assert_allclose(runs[0].x, runs[1].x, atol=1e-9)
    np.testing.assert_allclose(runs[0].error, runs[1].error, atol=1e-9)
