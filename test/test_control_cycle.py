"""The control cycle's shortcuts against the textbook forms: the same
numbers, on the cases each shortcut skips or takes."""
from __future__ import annotations

import numpy as np
import pytest

from fblin_ros.laws.computed_torque import (ComputedTorqueController, computed_torque,
                                            computed_torque_x, joint_gains)
from fblin_ros.paths import package_config_dir
from fblin_ros.plants.manipulator import ManipulatorModel, ManipulatorPlant
from fblin_ros.references.joint import JointSinusoid, Setpoint

PANDA = package_config_dir() / "robots/panda_arm.urdf"
OFFSET = np.array([0.0, 0.2, 0.0, -1.5, 0.0, 1.8, 0.7])


@pytest.mark.parametrize("order", [2, 3, 4, 6])
@pytest.mark.parametrize("t", [0.0, 0.3, 7.1, 1234.5])
def test_sinusoid_one_sin_equals_the_explicit_cycle(order, t):
    ref = JointSinusoid(offset=OFFSET, amplitude=[0.3, 0.1, 0.0, 0.5, 0.2, 0.1, 0.4],
                        frequency=[0.4, 1.0, 0.0, 2.5, 0.1, 3.0, 0.7],
                        phase=[0.0, 1.0, 2.0, -0.5, 3.0, 0.2, 0.1], order=order)
    fast, slow = ref.derivatives(t), ref.derivatives_explicit(t)
    assert fast.shape == slow.shape == (order + 1, 7)
    # round-off of the argument w t + φ + kπ/2: relative to the row's scale w^k amplitude
    scale = np.maximum(np.abs(ref._scaled), 1.0)
    assert np.all(np.abs(fast - slow) <= 1e-12 * scale * max(1.0, t))
    assert fast is not ref.derivatives(t)  # a new array each call: callers may keep it


def test_setpoint_derivatives_are_read_only_and_shared():
    sp = Setpoint(position=OFFSET)
    a = sp.derivatives(0.0)
    assert a is sp.derivatives(5.0)
    assert np.array_equal(a[0], OFFSET) and not a[1:].any()
    with pytest.raises(ValueError):
        a[0, 0] = 1.0  # a caller that changes it must copy it


@pytest.mark.parametrize("damped", [False, True])
def test_law_of_x_equals_the_law_of_q_and_qdot(damped):
    model = ManipulatorModel.from_urdf(PANDA)
    if damped:
        model = ManipulatorModel(model.model, damping=np.array([10, 10, 5, 5, 5, 2, 2.0]))
    gains = joint_gains(n=7, kp=[100, 90, 80, 70, 60, 50, 40], kd=20.0)
    rng = np.random.default_rng(3)
    for _ in range(20):
        x = np.concatenate([OFFSET + rng.normal(0, 0.3, 7), rng.normal(0, 1, 7)])
        ref = rng.normal(0, 1, (5, 7))
        u1, z1 = computed_torque(model, x[:7], x[7:], ref, gains)
        u1 = u1.copy()
        u2, z2 = computed_torque_x(model, x, ref, gains)
        assert np.array_equal(u1, u2) and np.array_equal(z1, z2)
        # against the textbook form M v + C q̇ + N (+ D q̇), (7) and (10)
        e, de = x[:7] - ref[0], x[7:] - ref[1]
        v = ref[2] - gains.kd * de - gains.kp * e
        M = model.mass_matrix(x[:7])
        expect = M @ v + model.bias(x[:7], x[7:])
        assert np.allclose(u2, expect, rtol=1e-9, atol=1e-9)


def test_saturation_check_per_joint_limits():
    """The plain-float check takes each joint's own limit (the
    Panda's are 87 and 12 N·m): a torque between the smallest and the largest limit is
    saturated only where it exceeds its own."""
    model = ManipulatorModel.from_urdf(PANDA)
    ref = Setpoint(position=OFFSET)
    ctl = ComputedTorqueController(model, ref, joint_gains(n=7, kp=100.0, kd=20.0))
    lim = ctl.effort_limit
    assert lim.min() < lim.max()
    x = np.concatenate([OFFSET, np.zeros(7)])
    ev = ctl.evaluate(0.0, x, np.zeros(0))
    assert not ev.status["saturated"]  # gravity alone at the setpoint is within every limit
    # errors that ask more than some joints' own limit, and a torque above the smallest limit
    # on a joint whose own limit holds it (the shortcut must not flag or clip that one)
    rng = np.random.default_rng(0)
    for _ in range(200):
        x_far = x + np.concatenate([rng.normal(0, 0.5, 7), rng.normal(0, 3, 7)])
        u_free = computed_torque(model, x_far[:7], x_far[7:], ref.derivatives(0),
                                 ctl.gains)[0].copy()
        over = np.flatnonzero(np.abs(u_free) > lim)
        between = (np.abs(u_free) > lim.min()) & (np.abs(u_free) <= lim)
        if over.size and between.any():
            break
    else:
        pytest.fail("no state found with a torque between the limits")
    ev = ctl.evaluate(0.0, x_far, np.zeros(0))
    assert ev.status["saturated"]
    assert ev.status["saturated_joints"] == over.tolist()
    assert np.array_equal(ev.u, np.clip(u_free, -lim, lim))
    # a new limit set after construction is the one checked
    ctl.effort_limit = np.full(7, 1000.0)
    assert not ctl.evaluate(0.0, x_far, np.zeros(0)).status["saturated"]


def test_plant_dynamics_fully_actuated_shortcut_equals_the_torque_vector():
    model = ManipulatorModel.from_urdf(PANDA)
    full = ManipulatorPlant(model)
    names = list(model.joint_names)
    permuted = ManipulatorPlant(model, actuated=names[::-1])  # all joints, another order
    x = np.concatenate([OFFSET, np.full(7, 0.2)])
    u = np.arange(7.0)
    a = full.dynamics(0.0, x, u)
    b = permuted.dynamics(0.0, x, u[::-1].copy())
    assert np.allclose(a, b, rtol=1e-12, atol=1e-12)
    tau = full.torque(u)
    assert np.allclose(a[7:], model.forward_dynamics(x[:7], x[7:], tau), rtol=1e-12)


@pytest.mark.parametrize("damped", [False, True])
def test_closed_form_flow_equals_the_integrated_closed_loop(damped):
    """Computed torque's closed-form prediction (``z(t+h) = Φ z + Γ d``) against the predictor
    integrating the law through the model (RK4, 50 steps) — what the predictive hold did; the
    held evaluation fused in one pass."""
    from fblin_ros.laws.predictor import Predictor

    model = ManipulatorModel.from_urdf(PANDA)
    if damped:
        model = ManipulatorModel(model.model, damping=np.array([10, 10, 5, 5, 5, 2, 2.0]))
    ref = JointSinusoid(offset=OFFSET, amplitude=0.3, frequency=0.4)
    ctl = ComputedTorqueController(model, ref, joint_gains(n=7, kp=100.0, kd=20.0),
                                   effort_limit=np.full(7, 1e6))
    pred = Predictor(ctl.prediction_model(), stages=4, max_horizon=1.0)
    rng = np.random.default_rng(1)
    for h in (5e-4, 5e-3):
        for _ in range(5):
            t = float(rng.uniform(0, 5))
            x = np.concatenate([ref.derivatives(t)[0] + rng.normal(0, 0.05, 7),
                                rng.normal(0, 0.3, 7)])
            d = rng.normal(0, 0.5, 14)
            ev = ctl.evaluate(t, x, np.zeros(0))
            flow = ctl.closed_loop_flow(t, x, ev, h, d)
            xs, k = x.copy(), 50
            for i in range(k):
                xs, _ = pred.predict(t + i * h / k, xs, np.zeros(0), ctl.evaluate, h / k,
                                     disturbance=d)
            # measured: 4e-16 to 4e-15 (RK4's own error at these steps is below round-off)
            assert np.abs(flow - xs).max() <= 1e-12, h
            # the fused held evaluation: the law at the flow's state, its error the flow's own
            x_h, held = ctl.closed_loop_held(t, x, ev, h, d)
            twin = ctl.evaluate(t + h, flow, np.zeros(0))
            np.testing.assert_array_equal(x_h, flow)
            np.testing.assert_allclose(held.error, twin.error, rtol=0, atol=1e-14)
            np.testing.assert_allclose(held.u, twin.u, rtol=1e-12, atol=1e-10)
            np.testing.assert_array_equal(held.reference, twin.reference)
            assert held.status == twin.status


def test_closed_form_flow_is_not_used_where_the_loop_is_not_linear():
    model = ManipulatorModel.from_urdf(PANDA)
    ref = Setpoint(position=OFFSET)
    ctl = ComputedTorqueController(model, ref, joint_gains(n=7, kp=100.0, kd=20.0))
    x = np.concatenate([OFFSET + 1.0, np.zeros(7)])  # far enough to saturate
    ev = ctl.evaluate(0.0, x, np.zeros(0))
    assert ev.status["saturated"]
    assert ctl.closed_loop_flow(0.0, x, ev, 5e-4, None) is None
    assert ctl.closed_loop_held(0.0, x, ev, 5e-4, None) is None
    pd = ComputedTorqueController(model, ref, joint_gains(n=7, kp=100.0, kd=20.0),
                                  law="pd_gravity")
    x = np.concatenate([OFFSET, np.zeros(7)])
    assert pd.closed_loop_flow(0.0, x, pd.evaluate(0.0, x, np.zeros(0)), 5e-4, None) is None


@pytest.mark.parametrize("name", ["acrobot_collocated", "pendubot_collocated",
                                  "cart_pole_collocated", "cart_pole_noncollocated"])
def test_pfl_float_path_equals_the_array_law(name):
    from fblin_ros.reports.zero_dynamics import load_demo

    c = load_demo(name).controller
    assert c._pair is not None
    rng = np.random.default_rng(7)
    seen = set()
    for k in range(30):
        x = rng.normal(0, 1.0, 4)
        t = float(rng.uniform(0, 10))
        if k == 0:
            c.effort_limit = np.full(c.split.m, 0.5)  # and saturated, both ways
        elif k == 15:
            c.effort_limit = np.full(c.split.m, np.inf)
        fast, slow = c.evaluate(t, x, np.zeros(0)), c.evaluate_arrays(t, x, np.zeros(0))
        assert np.allclose(fast.u, slow.u, rtol=1e-13, atol=1e-12), (name, x)
        assert np.allclose(fast.error, slow.error, rtol=0, atol=1e-15)
        assert np.array_equal(fast.reference, slow.reference)
        for key in ("mode", "saturated", "singular", "coupling_threshold"):
            assert fast.status[key] == slow.status[key], key
        assert fast.status["coupling"] == pytest.approx(slow.status["coupling"], nan_ok=True)
        seen.add(fast.status["saturated"])
    assert seen == {True, False}


def test_numpy_expm_equals_scipys():
    import scipy.linalg

    from fblin_ros.laws.sampled_loop import expm

    rng = np.random.default_rng(5)
    gains = joint_gains(n=7, kp=[100, 90, 400, 70, 60, 50, 2500], kd=[20, 19, 40, 17, 16, 15, 100])
    A = gains.closed_loop_matrix()
    for M in [A * 5e-4, A * 0.5, A * 3.0, rng.normal(0, 1, (6, 6)), rng.normal(0, 30, (4, 4)),
              np.zeros((3, 3)), np.array([[0.0, 1.0], [0.0, 0.0]])]:
        ref = scipy.linalg.expm(M)
        # normwise (squaring a stiff chain's decay spreads round-off; measured ≤ 7e-13)
        assert np.abs(expm(M) - ref).max() <= 1e-11 * max(np.abs(ref).max(), 1e-300), M
    with pytest.raises(ValueError):
        expm(np.array([[np.nan]]))


def test_the_controller_node_imports_no_scipy():
    """scipy (~0.5–1 s of a node's start-up on a 2-core VM) loads in the background after
    start-up, not on the import path (a received trajectory's spline and the bag analysis
    import it when used)."""
    import subprocess
    import sys

    code = ("import sys, fblin_ros.ros.computed_torque_node, fblin_ros.ros.manipulator_sim_node;"
            "print(sorted({m.split('.')[0] for m in sys.modules if m.startswith('scipy')}))")
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True,
                         check=True).stdout.strip()
    assert out == "[]", out


def test_finish_after_the_command_gives_the_same_commands_as_without_it():
    """``Controller.finish`` (a node calls it once the command is out) only moves the predictive
    hold's model rate off the round trip: commands are bit-identical with and without it."""
    model = ManipulatorModel.from_urdf(PANDA)
    ref = JointSinusoid(offset=OFFSET, amplitude=0.3, frequency=0.4)
    ctls = [ComputedTorqueController(model, ref, joint_gains(n=7, kp=100.0, kd=20.0),
                                     hold="predictive") for _ in range(2)]
    rng = np.random.default_rng(4)
    x0 = np.concatenate([ref.derivatives(0.0)[0] + 0.01, np.zeros(7)])
    for c in ctls:
        c.reset(0.0, x0)
    for k in range(1, 200):
        t = k * 1e-3
        x = np.concatenate([ref.derivatives(t)[0] + rng.normal(0, 1e-3, 7),
                            ref.derivatives(t)[1] + rng.normal(0, 1e-3, 7)])
        a, b = ctls[0].update(t, x), ctls[1].update(t, x)
        ctls[0].finish()
        np.testing.assert_array_equal(a.u, b.u)
    assert ctls[1].model_correction is not None  # the correction ran in both
    np.testing.assert_array_equal(ctls[0].model_correction, ctls[1].model_correction)
