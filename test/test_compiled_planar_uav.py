"""The compiled planar-UAV snap law (fblin_ros.laws.compiled.planar_uav_kernel) against
its readable twin, the float code of PlanarUAVController: bit for bit on sampled runs (every hold
and stage count, circle / figure-eight / hover references, higher reference orders, the thrust
guard and the actuator limits active), on the hold's prediction with a model correction and a
prediction model of its own, after the setters, across a copy; minimum snap runs the twin; bad
input is a clear error."""
from __future__ import annotations

import numpy as np
import pytest

from conftest import assert_copies_follow, assert_held_twins
from fblin_ros.laws.compiled import UNAVAILABLE
from fblin_ros.laws.hold import HoldConfig
from fblin_ros.laws.planar_uav import PlanarUAVController, planar_uav_gains
from fblin_ros.plants.planar_uav import PlanarUAV, PlanarUAVParams
from fblin_ros.references.minsnap import MinimumSnap
from fblin_ros.references.planar_uav_refs import circle, figure_eight, hover
from fblin_ros.sim import simulate

pytestmark = pytest.mark.skipif(bool(UNAVAILABLE), reason=UNAVAILABLE or "built")
P = PlanarUAVParams()
GAINS = planar_uav_gains()
OFFSET = np.array([0.1, -0.05, 0.02, 0.0, 0.1, -0.1])
REFERENCES = {
    "figure_eight": figure_eight(),
    "circle, clockwise": circle(radius=0.8, omega=-0.7, phase=0.3),
    "hover": hover(0.2, 1.2),
    "figure_eight, order 6": figure_eight(a=0.6, omega=0.9, order=6),
    # fast enough to hit the thrust and torque limits and the guard
    "aggressive circle": circle(radius=1.5, omega=2.5),
}


def _pair(reference, **kw) -> tuple[PlanarUAVController, PlanarUAVController]:
    ctl = PlanarUAVController(P, GAINS, reference, **kw)
    twin = PlanarUAVController(P, GAINS, reference, compiled=False, **kw)
    assert ctl._compiled and ctl.compiled_reason == "compiled kernel"
    assert not twin._compiled and twin.compiled_reason == "float law: compiled=False"
    return ctl, twin


@pytest.mark.parametrize("reference", REFERENCES, ids=str)
@pytest.mark.parametrize("hold", ["zoh", "midpoint", "predictive-1", "predictive-2",
                                  "predictive-4"])
def test_a_sampled_run_is_the_float_laws_bit_for_bit(hold, reference):
    """2 s at 1 kHz from an offset start: every state, command, error and status equal."""
    mode, _, stages = hold.partition("-")
    config = HoldConfig(mode, stages=int(stages or 2))
    runs = []
    for ctl in _pair(REFERENCES[reference], hold=config):
        x0 = ctl.feedforward(0.0).x + OFFSET
        runs.append(simulate(plant=PlanarUAV(P), controller=ctl, x0=x0, t_final=2.0,
                             dt=1e-3, mode="sampled", control_period=1e-3))
    a, b = runs
    assert a.status == b.status
    assert np.array_equal(a.x, b.x) and np.array_equal(a.u, b.u)
    assert np.array_equal(a.error, b.error) and np.array_equal(a.xi, b.xi)
    assert a.flags == b.flags


@pytest.mark.parametrize("stages", [1, 2, 4])
def test_the_held_prediction_is_the_float_twins_with_a_correction(stages):
    """closed_loop_held on random states, compensators (the guard's side of thrust_min too),
    horizons and model corrections, with a prediction model of other figures than the law's
    and one without limits: (x_h, command, ξ̇, error, reference, status) equal."""
    rng = np.random.default_rng(stages)
    other = PlanarUAVParams(m=1.1, J=0.012, u1_max=14.0, u2_max=0.6)
    ctl, twin = _pair(REFERENCES["figure_eight, order 6"],
                      hold=HoldConfig("predictive", stages=stages))
    seen = set()
    for i in range(300):
        model = PlanarUAV(other, limits=bool(i % 3)) if i % 2 else PlanarUAV(P)
        for c in (ctl, twin):
            c.hold_predictor.model = model
        t = float(rng.uniform(0.0, 30.0))
        x = rng.normal(size=6) * (1.0, 1.0, 1.5, 1.0, 1.0, 2.0) + (0.0, 1.5, 0, 0, 0, 0)
        xi = np.array([rng.uniform(-1.0, 25.0), rng.normal() * 5.0])
        d = rng.normal(size=6) * 0.1 if rng.random() < 0.7 else None
        h = float(rng.uniform(1e-4, 5e-3))
        seen |= assert_held_twins((ctl, twin), t, x, xi, h, d, shape=(7, 2))
    assert {"thrust_guard", "thrust_saturated", "torque_saturated", "inverted"} <= seen


def test_the_kernel_follows_the_controllers_setters():
    """New gains and references (circle, then figure-eight, then hover): the kernel's law stays
    the float law's."""
    ctl, twin = _pair(REFERENCES["circle, clockwise"])
    x, xi = np.array([0.2, 1.4, 0.1, 0.3, -0.2, 0.5]), np.array([9.5, 0.4])

    def same(t):
        a, b = ctl.evaluate(t, x, xi), twin.evaluate(t, x, xi)
        assert np.array_equal(a.u, b.u) and np.array_equal(a.error, b.error)
        assert np.array_equal(a.reference, b.reference) and a.status == b.status
        return a

    before = same(1.3)
    new = planar_uav_gains(poles=[-1.0, -1.5, -2.0, -2.5])
    for c in (ctl, twin):
        c.set_gains(new)
    assert not np.array_equal(same(1.3).u, before.u)
    for ref in (REFERENCES["figure_eight"], REFERENCES["hover"]):
        for c in (ctl, twin):
            c.set_reference(ref)
        same(1.3)
        assert ctl._compiled


def test_minimum_snap_runs_the_float_law():
    """A minimum-snap reference (the kernel does not evaluate it): the float law runs with the
    kernel kept; a circle set afterwards runs the kernel again."""
    ms = MinimumSnap(np.array([[0.0, 1.0], [1.0, 1.5], [2.0, 1.0]]), np.array([0.0, 2.0, 4.0]))
    ctl = PlanarUAVController(P, GAINS, ms)
    twin = PlanarUAVController(P, GAINS, ms, compiled=False)
    assert ctl._kernel is not None and not ctl._compiled
    runs = [simulate(plant=PlanarUAV(P), controller=c, x0=c.feedforward(0.0).x + OFFSET,
                     t_final=0.5, dt=1e-3, mode="sampled", control_period=1e-3)
            for c in (ctl, twin)]
    assert np.array_equal(runs[0].u, runs[1].u)
    ctl.set_reference(REFERENCES["figure_eight"])
    assert ctl._compiled


def test_a_compiled_controller_copies_and_pickles():
    ctl = PlanarUAVController(P, GAINS, REFERENCES["figure_eight"], hold="predictive")
    x = ctl.feedforward(0.0).x + OFFSET
    ctl.reset(0.0, x)
    plant = PlanarUAV(P)
    assert_copies_follow(ctl, x, lambda x, u: x + 1e-3 * plant.dynamics(0.0, x, u))


def test_the_compiled_law_parameter_reaches_the_controller():
    from fblin_ros.params.planar_uav import PLANAR_UAV_CONTROLLER_PARAMS, planar_uav_from_params
    from fblin_ros.params.spec import resolve

    assert planar_uav_from_params({}).compiled_reason == "compiled kernel"
    off = resolve(PLANAR_UAV_CONTROLLER_PARAMS, {"compiled_law": False})
    assert planar_uav_from_params(off).compiled_reason == "float law: compiled=False"


def test_bad_input_is_a_clear_error():
    from fblin_ros.laws._kernels import PlanarUAVKernel

    kernel = PlanarUAVKernel(GAINS.k.reshape(-1), P.m, P.J, P.g, 0.5, P.u1_max, P.u2_max)
    x, xi = np.zeros(6), np.array([9.8, 0.0])
    with pytest.raises(RuntimeError, match="no reference"):
        kernel.law(0.0, x, xi)
    with pytest.raises(ValueError, match="kind 5"):
        kernel.set_reference(5, (), 4)
    with pytest.raises(ValueError, match="order 3"):
        kernel.set_reference(1, (0.0, 1.5, 1.0, 0.5, 0.0), 3)
    with pytest.raises(ValueError, match="reference figures"):
        kernel.set_reference(1, (0.0, 1.5), 4)
    kernel.set_reference(3, (0.0, 1.5, 0.0, 0.0), 4)
    with pytest.raises(ValueError, match="6 states"):
        kernel.law(0.0, np.zeros(5), xi)
    with pytest.raises(ValueError, match="xi"):
        kernel.law(0.0, x, [1.0])
    with pytest.raises(TypeError, match="law"):
        kernel.law(0.0, x)
    with pytest.raises(ValueError, match="stages"):
        kernel.held(0.0, x, xi, 1e-3, 3, None, xi, xi)
    with pytest.raises(ValueError, match="model correction"):
        kernel.held(0.0, x, xi, 1e-3, 2, np.zeros(3), xi, xi)
    with pytest.raises(ValueError, match="gains"):
        kernel.set_gains([1.0, 2.0])
    with pytest.raises(TypeError, match="set_model"):
        kernel.set_model(1.0, 0.01, 9.81)
    u, *_ = kernel.law(0.0, np.full(6, np.nan), xi)  # the node rejects it first; no crash here
    assert np.isnan(u).any()
