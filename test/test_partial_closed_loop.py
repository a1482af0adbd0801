"""Per demo config, the continuous closed loop of sim.py: the linearized output's error equals
expm(A t) z0 to ≤ 1e-6·|z0|, and the internal state follows η̇ = w(z, η, t) ((20)–(21), (31)–(32))
integrated independently from z(t) = expm(A t) z0."""
from __future__ import annotations

import numpy as np
import pytest
from scipy.integrate import solve_ivp

from fblin_ros.reports.zero_dynamics import DEMOS, load_demo
from fblin_ros.sim import ExitStatus, linear_error_prediction, simulate


@pytest.fixture(scope="module", params=DEMOS)
def demo_run(request):
    demo = load_demo(request.param)
    run = simulate(plant=demo.plant, controller=demo.controller, x0=demo.x0,
                   t_final=demo.duration, dt=demo.dt, mode="continuous")
    return demo, run


def test_output_error_is_expm_A_t_z0(demo_run):
    demo, run = demo_run
    assert run.status is ExitStatus.COMPLETED, run.message
    assert not any(f["saturated"] or f["singular"] for f in run.flags)
    z0 = run.error[0]
    assert np.linalg.norm(z0) > 1e-2  # the run starts off the reference
    pred = linear_error_prediction(demo.controller.closed_loop_matrix, z0, run.t)
    assert np.max(np.linalg.norm(run.error - pred, axis=1)) <= 1e-6 * np.linalg.norm(z0)
    # and the error really decays (A Hurwitz), while the internal state keeps moving
    assert np.linalg.norm(run.error[-1]) < 1e-2 * np.linalg.norm(z0)


def test_internal_state_follows_w(demo_run):
    demo, run = demo_run
    w = demo.internal_dynamics()
    A = demo.controller.closed_loop_matrix
    z0, eta0 = w.coordinates(run.t[0], run.x[0])
    assert np.allclose(z0, run.error[0])
    p = z0.size

    def normal_form(t, s):  # (22)–(23): ż = A z, η̇ = w(z, η, t)
        return np.concatenate([A @ s[:p], w(s[:p], s[p:], t)])

    sol = solve_ivp(normal_form, (run.t[0], run.t[-1]), np.concatenate([z0, eta0]),
                    method="DOP853", rtol=1e-10, atol=1e-12, t_eval=run.t[::50])
    assert sol.success
    eta_sim = np.array([w.coordinates(t, x)[1] for t, x in zip(run.t[::50], run.x[::50])])
    scale = max(1.0, np.abs(eta_sim).max())
    assert np.max(np.abs(sol.y[p:].T - eta_sim)) <= 1e-6 * scale
    # the internal state is not trivially constant: it moves by a visible amount
    assert np.ptp(eta_sim[:, 0]) > 0.05


def test_sampled_loop_error_is_order_dt(demo_run):
    """The ROS-like loop (zero-order hold at the sim step) stays within O(dt) of the prediction."""
    demo, run = demo_run
    t_final = min(demo.duration, 2.0)
    sampled = simulate(plant=demo.plant, controller=demo.controller, x0=demo.x0,
                       t_final=t_final, dt=demo.dt, mode="sampled")
    assert sampled.status is ExitStatus.COMPLETED
    z0 = sampled.error[0]
    pred = linear_error_prediction(demo.controller.closed_loop_matrix, z0, sampled.t)
    dev = np.max(np.linalg.norm(sampled.error - pred, axis=1)) / np.linalg.norm(z0)
    assert 1e-9 < dev < 50 * demo.dt


@pytest.mark.parametrize("mode, passive", [
    ("collocated", ["panda_joint6", "panda_joint2"]),   # ℓ = 2, m = 5: the matrix path
    ("noncollocated", ["panda_joint4"]),                # ℓ = 1 < m = 6: the pseudo-inverse
])
def test_any_split_of_a_7_dof_arm(mode, passive):
    """PFL on the Panda-kinematics arm with passive joints named in any order: the output error
    is expm(A t) z0 and the coupling stays above the threshold."""
    from conftest import CONFIG

    from fblin_ros.laws.computed_torque import joint_gains
    from fblin_ros.laws.partial import PFLController
    from fblin_ros.plants.manipulator import ManipulatorModel, ManipulatorPlant
    from fblin_ros.references.joint import JointSinusoid

    urdf = CONFIG / "robots" / "panda_arm.urdf"
    model = ManipulatorModel.from_urdf(urdf)
    actuated = [n for n in model.joint_names if n not in passive]
    output = actuated if mode == "collocated" else passive
    q0 = np.array([0.0, 0.2, 0.0, -1.5, 0.0, 1.8, 0.7])
    ref = JointSinusoid(q0[model.joint_indices(output)], 0.1, 0.3)
    ctl = PFLController(model, ref, joint_gains(n=len(output), kp=25.0, kd=10.0),
                        passive=passive, mode=mode, effort_limit=np.full(len(actuated), np.inf))
    plant = ManipulatorPlant(ManipulatorModel.from_urdf(urdf), actuated, effort_limit=False)
    run = simulate(plant=plant, controller=ctl, x0=np.concatenate([q0 + 0.05, np.zeros(7)]),
                   t_final=1.0, dt=1e-3)
    assert run.ok and not any(f["singular"] for f in run.flags)
    z0 = run.error[0]
    pred = linear_error_prediction(ctl.closed_loop_matrix, z0, run.t)
    assert np.max(np.linalg.norm(run.error - pred, axis=1)) <= 1e-6 * np.linalg.norm(z0)
