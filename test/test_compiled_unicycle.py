"""The compiled unicycle law (fblin_ros.laws.compiled.unicycle_kernel) against its
readable twin, the float code of UnicycleController: bit for bit on sampled runs (every hold,
every Runge–Kutta stage count, forward and reverse, limits active, standstill), on the hold's
prediction with a model correction, after the controller's setters, across a copy; the
references it does not evaluate run the twin; bad input is a clear error."""
from __future__ import annotations

import numpy as np
import pytest

from conftest import assert_copies_follow, assert_held_twins
from fblin_ros.laws.compiled import UNAVAILABLE, unicycle_kernel
from fblin_ros.laws.hold import HoldConfig
from fblin_ros.laws.unicycle import (DEFAULT_POLES, UnicycleController, UnicycleGains,
                                     UnicycleLimitsConfig)
from fblin_ros.plants.unicycle import Unicycle
from fblin_ros.references.planar import (Circle, FigureEight, PathSpline, StopAndRestart,
                                         StraightLine)
from fblin_ros.sim import simulate

pytestmark = pytest.mark.skipif(bool(UNAVAILABLE), reason=UNAVAILABLE or "built")
GAINS = UnicycleGains.from_poles(DEFAULT_POLES)
X0 = np.array([0.3, -0.2, 0.7])
REFERENCES = {
    "figure_eight": FigureEight(center=(0.2, -0.1), a=1.5, b=1.0, omega=0.4, phase=0.2),
    "circle": Circle(center=(0.1, 0.3), radius=1.2, omega=-0.5, phase=0.4),
    "line": StraightLine((0.0, 0.0), (0.3, 0.1)),
    "at rest (standstill)": StraightLine((0.35, -0.15), (0.0, 0.0)),
}
LIMITS = {
    "default": UnicycleLimitsConfig(),
    "reverse, limits active": UnicycleLimitsConfig(max_speed=0.45, max_turn_rate=0.6,
                                                   reverse=True),
}


def _pair(reference, **kw) -> tuple[UnicycleController, UnicycleController]:
    ctl = UnicycleController(reference, GAINS, **kw)
    twin = UnicycleController(reference, GAINS, compiled=False, **kw)
    assert ctl._compiled and ctl.compiled_reason == "compiled kernel"
    assert not twin._compiled and twin.compiled_reason == "float law: compiled=False"
    return ctl, twin


@pytest.mark.parametrize("limits", LIMITS, ids=str)
@pytest.mark.parametrize("reference", REFERENCES, ids=str)
@pytest.mark.parametrize("hold", ["zoh", "midpoint", "predictive-1", "predictive-2",
                                  "predictive-4"])
def test_a_sampled_run_is_the_float_laws_bit_for_bit(hold, reference, limits):
    """2 s at 1 kHz from an offset pose: every state, command and status of the kernel equal
    to the float law's (the same operations in the same order), whichever rule is active."""
    mode, _, stages = hold.partition("-")
    config = HoldConfig(mode, stages=int(stages or 2))
    runs = []
    for ctl in _pair(REFERENCES[reference], limits=LIMITS[limits], hold=config):
        runs.append(simulate(plant=Unicycle(), controller=ctl, x0=X0, t_final=2.0, dt=1e-3,
                             mode="sampled", control_period=1e-3))
    a, b = runs
    assert a.ok and b.ok
    assert np.array_equal(a.x, b.x) and np.array_equal(a.u, b.u)
    assert np.array_equal(a.error, b.error) and np.array_equal(a.xi, b.xi)
    assert a.flags == b.flags


def test_the_flags_are_exercised():
    """The runs above go through the rules the kernel reimplements: the bound on ξ, the speed
    limit, the turn-rate saturation and standstill each happen in some run (else the equality
    proves nothing about them)."""
    seen = set()
    for ref in REFERENCES.values():
        for limits in LIMITS.values():
            ctl = UnicycleController(ref, GAINS, limits=limits)
            ctl.reset(0.0, X0)
            x = X0.copy()
            for k in range(2000):
                ev = ctl.update(k * 1e-3, x)
                seen |= {name for name, on in ev.status.items() if on}
                x = Unicycle.exact_step(x, ev.u, 1e-3)
    assert {"xi_at_bound", "speed_limited", "saturated", "standstill",
            "reference_stopped"} <= seen


@pytest.mark.parametrize("limits", LIMITS, ids=str)
@pytest.mark.parametrize("stages", [1, 2, 4])
def test_the_held_prediction_is_the_float_twins_with_a_correction(stages, limits):
    """closed_loop_held on random states, compensators (inside and outside the bounds on ξ,
    either sign), horizons and model corrections d̂: the kernel's (x_h, command, ξ̇, error,
    reference, status) equal to the float code's."""
    rng = np.random.default_rng(stages)
    ctl, twin = _pair(REFERENCES["figure_eight"], limits=LIMITS[limits],
                      hold=HoldConfig("predictive", stages=stages))
    seen = set()
    for _ in range(300):
        t = float(rng.uniform(0.0, 30.0))
        x = rng.normal(size=3) * (1.0, 1.0, 3.0)
        xi = np.array([rng.uniform(-0.8, 0.8)])
        d = rng.normal(size=3) * 0.1 if rng.random() < 0.7 else None
        h = float(rng.uniform(1e-4, 5e-3))
        seen |= assert_held_twins((ctl, twin), t, x, xi, h, d, shape=(3, 2))
    assert "xi_at_bound" in seen
    if limits != "default":
        assert {"speed_limited", "saturated"} <= seen


def test_the_kernel_follows_the_controllers_setters():
    """New gains, a new reference (and back to one the kernel evaluates), a reset moving the
    reference clock, absolute time: the kernel's law stays the float law's."""
    ctl, twin = _pair(REFERENCES["circle"])
    x, xi = np.array([0.5, 0.2, -0.4]), np.array([0.6])

    def same(t):
        a, b = ctl.evaluate(t, x, xi), twin.evaluate(t, x, xi)
        assert np.array_equal(a.u, b.u) and np.array_equal(a.error, b.error)
        assert np.array_equal(a.reference, b.reference)
        return a

    before = same(1.3)
    new = UnicycleGains.from_poles([-2.0, -3.0])
    for c in (ctl, twin):
        c.set_gains(new)
    assert not np.array_equal(same(1.3).u, before.u)
    for c in (ctl, twin):
        c.reset(0.7, x)  # the reference's time is now t - 0.7
    same(1.3)
    for c in (ctl, twin):
        c.set_reference(REFERENCES["figure_eight"], absolute_time=True)
    same(1.3)
    assert ctl._compiled


def test_a_reference_the_kernel_does_not_evaluate_runs_the_float_law():
    """A path spline or stop-and-restart: the float law runs (``_compiled`` false) with the
    kernel kept; a figure-eight set afterwards runs the kernel again."""
    spline = PathSpline(np.array([0.0, 5.0, 10.0]), np.array([0.0, 1.0, 2.0]),
                        np.array([0.0, 0.5, 0.0]))
    for ref in (spline, StopAndRestart()):
        ctl = UnicycleController(ref, GAINS)
        twin = UnicycleController(ref, GAINS, compiled=False)
        assert ctl._kernel is not None and not ctl._compiled
        a = simulate(plant=Unicycle(), controller=ctl, x0=X0, t_final=0.5, dt=1e-3,
                     mode="sampled", control_period=1e-3)
        b = simulate(plant=Unicycle(), controller=twin, x0=X0, t_final=0.5, dt=1e-3,
                     mode="sampled", control_period=1e-3)
        assert np.array_equal(a.u, b.u)
        ctl.set_reference(REFERENCES["figure_eight"])
        assert ctl._compiled


def test_a_compiled_controller_copies_and_pickles():
    """deepcopy and pickle mid-run: each copy runs its own kernel and gives the original's
    commands from there on."""
    ctl = UnicycleController(REFERENCES["figure_eight"], GAINS, hold="predictive")
    ctl.reset(0.0, X0)
    assert_copies_follow(ctl, X0.copy(), lambda x, u: Unicycle.exact_step(x, u, 1e-3))


def test_the_compiled_law_parameter_reaches_the_controller():
    from fblin_ros.params.spec import resolve
    from fblin_ros.params.unicycle import UNICYCLE_CONTROLLER_PARAMS, unicycle_from_params

    assert unicycle_from_params({}).compiled_reason == "compiled kernel"
    off = resolve(UNICYCLE_CONTROLLER_PARAMS, {"compiled_law": False})
    assert unicycle_from_params(off).compiled_reason == "float law: compiled=False"


def test_bad_input_is_a_clear_error():
    kernel, why = unicycle_kernel(GAINS, 2.0, UnicycleLimitsConfig())
    assert kernel is not None, why
    with pytest.raises(RuntimeError, match="no reference"):
        kernel.law(0.0, 0.0, 0.0, 0.0, 0.5)
    with pytest.raises(ValueError, match="kind 7"):
        kernel.set_reference(7, (), 0.0)
    with pytest.raises(ValueError, match="reference figures"):
        kernel.set_reference(2, (1.0, 2.0), 0.0)
    kernel.set_reference(3, (0.0, 0.0, 0.3, 0.0), 0.0)
    with pytest.raises(TypeError, match="law"):
        kernel.law(0.0, 0.0, 0.0)
    with pytest.raises(TypeError):
        kernel.law(0.0, "x", 0.0, 0.0, 0.5)
    with pytest.raises(ValueError, match="stages"):
        kernel.held(0.0, 0.0, 0.0, 0.0, 0.5, 1e-3, 3, None, 0.5, 0.0, 0.0)
    with pytest.raises(ValueError, match="model correction"):
        kernel.held(0.0, 0.0, 0.0, 0.0, 0.5, 1e-3, 2, [0.0, 0.0], 0.5, 0.0, 0.0)
    with pytest.raises(ValueError, match="gains"):
        kernel.set_gains([1.0, 2.0], 1.0)
    with pytest.raises(ValueError, match="gains"):
        unicycle_kernel(type("G", (), {"flat": (1.0,)})(), 1.0, UnicycleLimitsConfig())
    # a state that is not finite reaches the law as it does the float law: the node rejects
    # it before (test_unicycle_ros); here the kernel answers NaN without crashing
    u, *_ = kernel.law(0.0, float("nan"), 0.0, 0.0, 0.5)
    assert np.isnan(u).any()
