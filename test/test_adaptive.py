"""Adaptive computed torque (Slotine–Li, fblin_ros.laws.adaptive) in the sampled 1 kHz loop of
sim.py, from the wrong model (links +30 %, a 1 kg payload the controller does not know): the
law against an independent evaluation of its equation, the error falling where plain computed
torque's stays, the estimate physically consistent and bounded at every tick."""
from __future__ import annotations

import numpy as np
import pinocchio as pin
import pytest

from conftest import needs_erd
from fblin_ros.laws.adaptive import AdaptiveComputedTorqueController, slotine_li_gains
from fblin_ros.laws.computed_torque import ComputedTorqueController, joint_gains
from fblin_ros.paths import example_arm
from fblin_ros.plants.inertial import consistency_margin, pseudo_inertia
from fblin_ros.plants.manipulator import ManipulatorModel, ManipulatorPlant, Payload
from fblin_ros.references.joint import JointSinusoid
from fblin_ros.sim import simulate

pytestmark = needs_erd

PAYLOAD_LINK = {"ur5": "tool0", "panda": "panda_hand"}
RATE, GAMMA = 15.0, 5.0  # Λ = K_D / M_ii = 15 1/s; γ per body


def setup(arm):
    path = example_arm(arm)
    nominal = ManipulatorModel.from_urdf(path)
    true = ManipulatorModel.from_urdf(path, mass_scale=1.3, payload=Payload(
        PAYLOAD_LINK[arm], 1.0, (0.0, 0.01, 0.05), (1e-3, 0.0, 1e-3, 0.0, 0.0, 1e-3)))
    from fblin_ros.params.generate import reference_amplitude, start_pose

    q0 = start_pose(nominal)
    ref = JointSinusoid(offset=q0, amplitude=reference_amplitude(nominal, q0),
                        frequency=np.linspace(0.2, 0.5, nominal.n))
    return nominal, true, ref, q0


def adaptive(nominal, ref, q0, gamma=GAMMA):
    lam, kd = slotine_li_gains(nominal, q0, RATE)
    return AdaptiveComputedTorqueController(nominal, ref, lam=lam, kd=kd, gamma=gamma,
                                            gamma_friction=gamma,
                                            effort_limit=np.full(nominal.n, np.inf))


def run(controller, true, ref, t_final):
    d0 = ref.derivatives(0.0)
    r = simulate(plant=ManipulatorPlant(true, effort_limit=False), controller=controller,
                 x0=np.concatenate([d0[0], d0[1]]), t_final=t_final, dt=1e-3, mode="sampled",
                 control_period=1e-3)
    assert r.ok, r.message
    return r


def windows(r, n, width=0.5):
    """max |e| over consecutive windows of ``width`` [s]."""
    e = np.abs(r.error[:, :n]).max(axis=1)
    edges = np.arange(0.0, r.t[-1] + 1e-9, width)
    return np.array([e[(r.t >= a) & (r.t < a + width)].max() for a in edges[:-1]])


def fmt(values) -> str:
    return " ".join(f"{v:.2g}" for v in values)


def test_the_law_is_slotine_li_evaluated_independently():
    """``τ = M q̈_r + C q̇_r + N + D q̇_r − K_D s`` with pinocchio's crba and Christoffel
    ``C`` (computeCoriolisMatrix) at the estimate, and ``π̂̇ = −Γ Yᵀ s``; Γ = 0 adapts nothing."""
    nominal, true, ref, q0 = setup("ur5")
    ctl = adaptive(nominal, ref, q0)
    rng = np.random.default_rng(2)
    t = 0.7
    x = np.concatenate([ref.derivatives(t)[0] + rng.normal(0, 0.05, 6), rng.normal(0, 0.3, 6)])
    ev = ctl.evaluate(t, x, ctl.initial_compensator(0.0, x))
    d = ref.derivatives(t)
    q, v = x[:6], x[6:]
    e, de = q - d[0], v - d[1]
    s = de + ctl.lam * e
    vr, ar = d[1] - ctl.lam * e, d[2] - ctl.lam * de
    data = nominal.model.createData()
    M = pin.crba(nominal.model, data, q)
    M = np.triu(M) + np.triu(M, 1).T
    C = pin.computeCoriolisMatrix(nominal.model, data, q, v)
    expected = M @ ar + C @ vr + nominal.gravity(q) + nominal.damping * vr - ctl.kd * s
    assert np.allclose(ev.u, expected, atol=1e-9)
    Y = ctl.regressor.passivity(q, v, vr, ar)
    assert np.allclose(ev.xi_dot, -ctl.gamma @ Y.T @ s)
    still = AdaptiveComputedTorqueController(nominal, ref, lam=ctl.lam, kd=ctl.kd, gamma=0.0,
                                             gamma_friction=0.0)
    assert np.allclose(still.evaluate(t, x, still.initial_compensator(0.0, x)).xi_dot, 0.0)


def test_projection_keeps_the_estimate_consistent_and_bounded():
    nominal, true, ref, q0 = setup("ur5")
    ctl = adaptive(nominal, ref, q0)
    pi = ctl.nominal.copy()
    pi[0] = -3.0  # a negative mass on the first body
    pi[10 * 2 + 4] = 1e6  # an absurd inertia on the third
    out = ctl.constrain_compensator(pi)
    nb = ctl.regressor.n_bodies
    assert np.all(consistency_margin(out, nb) > 0)
    assert out[0] > 0
    assert np.allclose(out[10:20], pi[10:20])  # a consistent body is left as it is
    ceiling = ctl.bound * np.linalg.eigvalsh(pseudo_inertia(ctl.nominal[20:30]))[-1]
    assert np.linalg.eigvalsh(pseudo_inertia(out[20:30]))[-1] <= ceiling * (1 + 1e-9)
    with pytest.raises(ValueError, match="gamma must be >= 0"):
        AdaptiveComputedTorqueController(nominal, ref, lam=1.0, kd=1.0, gamma=-1.0)
    with pytest.raises(ValueError, match="lam"):
        AdaptiveComputedTorqueController(nominal, ref, lam=0.0, kd=1.0)


def test_adaptation_reduces_the_wrong_model_error_ur5_fast():
    """3 s on the UR5: the error falls (last half second < 1/10 of the first), far below plain
    CT's, never worse than CT's by more than 10 % in any half second, and the estimate is
    physically consistent at every tick."""
    nominal, true, ref, q0 = setup("ur5")
    ctl = adaptive(nominal, ref, q0)
    r_ad = run(ctl, true, ref, 3.0)
    ct = ComputedTorqueController(nominal, ref, joint_gains(n=nominal.n, natural_frequency=6.0,
                                                            damping=0.7),
                                  effort_limit=np.full(nominal.n, np.inf), hold="zoh")
    r_ct = run(ct, true, ref, 3.0)
    w_ad, w_ct = windows(r_ad, nominal.n), windows(r_ct, nominal.n)
    print("\nadaptive", fmt(w_ad), "\nCT", fmt(w_ct))
    assert w_ad[-1] < 0.1 * w_ad[0]
    assert w_ad[-1] < 0.05 * w_ct[-1]
    assert np.all(w_ad <= 1.1 * w_ct)
    nb = ctl.regressor.n_bodies
    margins = np.array([consistency_margin(xi, nb).min() for xi in r_ad.xi[::50]])
    assert np.all(margins > 0)
    assert np.all(np.isfinite(r_ad.xi)) and np.abs(r_ad.xi).max() < 1e3


@pytest.mark.long
@pytest.mark.parametrize("arm", ["ur5", "panda"])
def test_adaptive_ct_tracks_within_1e_3_after_10_s(arm):
    """15 s: max |e| ≤ 1e-3 rad after 10 s, each 5 s envelope below the last; never worse
    than plain CT by more than 10 % in any half second; the estimate consistent throughout."""
    nominal, true, ref, q0 = setup(arm)
    ctl = adaptive(nominal, ref, q0)
    r_ad = run(ctl, true, ref, 15.0)
    ct = ComputedTorqueController(nominal, ref, joint_gains(n=nominal.n, natural_frequency=6.0,
                                                            damping=0.7),
                                  effort_limit=np.full(nominal.n, np.inf), hold="zoh")
    r_ct = run(ct, true, ref, 15.0)
    w_ad, w_ct = windows(r_ad, nominal.n), windows(r_ct, nominal.n)
    print(f"\n{arm} adaptive", fmt(w_ad), "\nCT", fmt(w_ct))
    late = w_ad[20:].max()
    assert late <= 1e-3
    # decreasing: the envelope of each 5 s below the one before (not monotone within them:
    # the error rises where the sinusoids visit poses the estimate has not been fitted to yet)
    assert late < w_ad[10:20].max() < w_ad[:10].max()
    assert np.all(w_ad <= 1.1 * w_ct)
    nb = ctl.regressor.n_bodies
    assert all(consistency_margin(xi, nb).min() > 0 for xi in r_ad.xi[::100])
