"""Adaptive computed torque from a params file (ROS-free): the ``adaptive.*`` parameters of the
computed_torque section build the Slotine–Li law (fblin_ros.laws.adaptive) the node runs, a bad
update gain is refused naming ``adaptive.gamma``, and the sampled-gain check holds the adaptive
loop's linear part as it holds plain computed torque — it refuses the Panda at rate 15, whose
light wrist makes ``M(q)⁻¹ K_D`` reach 236× the rate on the reference, the run in which the
law bursts at 2 s."""
from __future__ import annotations

import numpy as np
import pytest
import yaml

from conftest import CONFIG
from fblin_ros.laws.adaptive import AdaptiveComputedTorqueController
from fblin_ros.laws.sampled_loop import check_sampled_loop, sampled_loop_of
from fblin_ros.params.manipulator import computed_torque_from_params
from fblin_ros.params.validate import section_faults


def section(name="two_link_adaptive", **adaptive):
    doc = yaml.safe_load((CONFIG / f"{name}.yaml").read_text())
    ct = doc["computed_torque"]["ros__parameters"]
    ct.setdefault("adaptive", {"enabled": True})
    ct["hold"] = "zoh"
    ct["adaptive"].update(adaptive)
    return ct


def test_the_section_builds_the_slotine_li_law_with_its_gains():
    ctl = computed_torque_from_params(section())
    assert isinstance(ctl, AdaptiveComputedTorqueController)
    n_params = ctl.regressor.n_params
    assert n_params == 2 * 10 + 2  # two bodies and their viscous friction
    np.testing.assert_allclose(ctl.lam, 15.0)
    M0 = ctl.model.mass_matrix(np.array([0.3, 0.4]))
    np.testing.assert_allclose(ctl.kd, 15.0 * np.diag(M0))
    # one γ for all: Γ_b = γ (TᵀT)⁻¹ per body, γ_friction on the friction block
    T = ctl._T
    np.testing.assert_allclose(ctl.gamma[:10, :10], 5.0 * np.linalg.inv(T.T @ T))
    np.testing.assert_allclose(ctl.gamma[20:, 20:], 5.0 * np.eye(2))
    # Γ's diagonal, and the whole Γ row-major, are taken as they are
    diag = np.linspace(1.0, 3.0, n_params)
    ctl = computed_torque_from_params(section(gamma=diag.tolist()))
    np.testing.assert_allclose(ctl.gamma, np.diag(diag))
    rng = np.random.default_rng(0)
    B = rng.normal(size=(n_params, n_params))
    G = B @ B.T + np.eye(n_params)
    ctl = computed_torque_from_params(section(gamma=G.ravel().tolist()))
    np.testing.assert_allclose(ctl.gamma, G)
    ctl = computed_torque_from_params(section(**{"lambda": [10.0, 12.0], "kd": [3.0]}))
    np.testing.assert_allclose(ctl.lam, [10.0, 12.0])
    np.testing.assert_allclose(ctl.kd, [3.0, 3.0])


def _not_pd(n):
    G = np.eye(n)
    G[3, 3] = -0.5
    return G.ravel().tolist()


def _not_symmetric(n):
    G = np.eye(n)
    G[0, 1] = 0.3
    return G.ravel().tolist()


@pytest.mark.parametrize("edit, message", [
    ({"gamma": [-1.0]}, "parameter 'adaptive.gamma' must be positive"),
    ({"gamma": [1.0, 0.0]}, "parameter 'adaptive.gamma' must be positive"),
    ({"gamma": [1.0, 2.0, 3.0]}, "parameter 'adaptive.gamma' has 3 values; it takes 1 or 2 "
                                 "(per body), 22 (Γ's diagonal) or 484"),
    ({"gamma": [1.0] * 21 + [-1.0]}, "parameter 'adaptive.gamma': Γ must be positive definite"),
    ({"gamma": _not_pd(22)}, "parameter 'adaptive.gamma': Γ must be positive definite: its "
                             "smallest eigenvalue is -0.5"),
    ({"gamma": _not_symmetric(22)}, "parameter 'adaptive.gamma': Γ must be symmetric"),
    ({"kd": [1.0, 2.0, 3.0]}, "parameter 'adaptive.kd' needs 1 or 2 values"),
    ({"lambda": [0.0]}, "adaptive.lambda"),
    ({"friction": "stiction"}, "must be one of"),
])
def test_a_bad_adaptive_parameter_is_refused_naming_it(edit, message):
    faults = section_faults("computed_torque", section(**edit))
    assert faults and message in faults[0], faults
    with pytest.raises(ValueError):
        computed_torque_from_params(section(**edit))


def test_the_adaptive_law_needs_the_zoh_hold():
    ct = section()
    ct["hold"] = "predictive"
    with pytest.raises(ValueError, match="set hold: zoh, not 'predictive'"):
        computed_torque_from_params(ct)


def test_the_sampled_check_holds_the_linear_part():
    """The linear part ``ë = −KΛe − (Λ+K)ė``, ``K = M(q)⁻¹K_D``, at the reference's worst pose:
    the two-link at rate 15 holds at 1 ms; the Panda at rate 15 does not (spectral radius
    2.59 with zoh — ``M⁻¹ diag M`` reaches 236 at q_d(2 s)), at rate 8 it does. Cross-check:
    the linear part is the lecture's (10) with ``k_p = KΛ``, ``k_d = Λ + K``, its poles
    ``−Λ`` and ``−eig K``."""
    ctl = computed_torque_from_params(section())
    check = check_sampled_loop(sampled_loop_of(ctl), [1e-3])
    assert check.holds and check.hold == "zoh"
    panda = yaml.safe_load((CONFIG / "panda_computed_torque.yaml").read_text())
    ct = panda["computed_torque"]["ros__parameters"]
    ct.update(hold="zoh", adaptive={"enabled": True, "rate": 15.0})
    fast = computed_torque_from_params(ct)
    faults = section_faults("computed_torque", ct)
    assert faults and "spectral radius 2.5888 ≥ 1 at T = 1 ms with the zoh hold" in faults[0]
    q2 = fast.reference.derivatives(2.0)[0]
    M = fast.model.mass_matrix(q2)
    worst = np.max(np.abs(np.linalg.eigvals(np.linalg.solve(M, np.diag(np.diag(
        fast.model.mass_matrix(fast.reference.derivatives(0.0)[0])))))))
    assert 230 < worst < 240
    ct["adaptive"]["rate"] = 8.0
    assert section_faults("computed_torque", ct) == []
    # the linear part at rest, by hand
    A = ctl.linear_part(np.array([0.3, 0.4]))
    K = np.linalg.solve(ctl.model.mass_matrix(np.array([0.3, 0.4])), np.diag(ctl.kd))
    n = 2
    np.testing.assert_allclose(A[n:, :n], -K @ np.diag(ctl.lam))
    np.testing.assert_allclose(A[n:, n:], -(np.diag(ctl.lam) + K))
    np.testing.assert_allclose(A[:n, n:], np.eye(n))
    # in (e, s) it is block-triangular [[−Λ, I], [0, −K]]: the poles −Λ and K's, which the
    # coupling spreads (two-link at q_d(0): 8.1 and 103 1/s, not 15 and 15)
    eig = np.sort_complex(np.linalg.eigvals(A))
    expected = np.sort_complex(np.concatenate([-ctl.lam, -np.linalg.eigvals(K)]).astype(complex))
    np.testing.assert_allclose(eig, expected, rtol=1e-9)
    assert np.all(eig.real < 0)


def test_kd_shape_mass_makes_the_linear_part_the_rate_at_the_start():
    """``adaptive.kd_shape: mass``: ``K_D = rate · M(q_d(0))``, so at ``q_d(0)`` the linear
    part's poles are all ``−rate`` (``K = M⁻¹ K_D = rate I``); the law with that matrix is
    ``τ = Y π̂ − K_D s`` (pinocchio's crba and Christoffel C, not the regressor); and it lets
    the Panda run at rate 15 where the diagonal K_D is refused."""
    import pinocchio as pin

    ctl = computed_torque_from_params(section(kd_shape="mass"))
    q0 = np.array([0.3, 0.4])
    M0 = ctl.model.mass_matrix(q0)
    assert ctl.kd_full
    np.testing.assert_allclose(ctl.KD, 15.0 * M0, rtol=1e-12)
    np.testing.assert_allclose(np.linalg.eigvals(ctl.linear_part(q0)), -15.0, rtol=1e-6)
    rng = np.random.default_rng(3)
    q, v = q0 + rng.normal(0, 0.1, 2), rng.normal(0, 0.5, 2)
    t = 0.3
    ev = ctl.evaluate(t, np.concatenate([q, v]), ctl.initial_compensator(0.0, None))
    d = ctl.reference.derivatives(t)
    e, de = q - d[0], v - d[1]
    s = de + ctl.lam * e
    vr, ar = d[1] - ctl.lam * e, d[2] - ctl.lam * de
    data = ctl.model.model.createData()
    M = pin.crba(ctl.model.model, data, q)
    M = np.triu(M) + np.triu(M, 1).T
    C = pin.computeCoriolisMatrix(ctl.model.model, data, q, v)
    expected = (M @ ar + C @ vr + ctl.model.gravity(q) + ctl.model.damping * vr
                - 15.0 * M0 @ s)
    np.testing.assert_allclose(ev.u, expected, atol=1e-9)
    panda = yaml.safe_load((CONFIG / "panda_computed_torque.yaml").read_text())
    ct = panda["computed_torque"]["ros__parameters"]
    ct.update(hold="zoh", adaptive={"enabled": True, "rate": 15.0, "kd_shape": "mass"})
    assert section_faults("computed_torque", ct) == []
    with pytest.raises(ValueError, match="must be one of"):
        computed_torque_from_params(section(kd_shape="full"))


def test_dead_reckoning_is_refused_with_the_reason():
    """``fill_in`` predicts lost states with the controller's fixed model; the adaptive law has
    none: a clear refusal, not a predictor on a stale model."""
    from fblin_ros.laws.fill_in import FillIn

    with pytest.raises(ValueError, match="fill_in needs a model to predict with: adaptive "
                                         "computed torque has no fixed model"):
        FillIn(computed_torque_from_params(section()), 1)
