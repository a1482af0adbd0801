"""The sampled-loop gain check (fblin_ros.laws.sampled_loop.check_sampled_loop), ROS-free: the
spectral radius against the textbook zero-order-hold figure, the frequency scaling, and the
largest gains it reports as holding do hold while a little more does not."""
from __future__ import annotations

import numpy as np
import pytest

from fblin_ros.laws.computed_torque import joint_gains, sampled_spectral_radius
from fblin_ros.laws.hold import HoldConfig
from fblin_ros.laws.sampled_loop import (SampledLoop, check_sampled_loop, frequency_scaled,
                                         spectral_radius)


def loop(w, zeta=1.0, mode="predictive", exact=True, n=2):
    g = joint_gains(n=n, natural_frequency=[w], damping=[zeta],
                    names=tuple(f"j{i}" for i in range(n)))
    return SampledLoop(g.closed_loop_matrix(), HoldConfig(mode), exact_flow=exact), g


@pytest.mark.parametrize("w", [100.0, 800.0, 2000.0])
def test_the_zoh_radius_is_the_textbook_held_pd_one(w):
    lp, g = loop(w, mode="zoh", exact=False)
    rho, hold = spectral_radius(lp, 1e-3)
    assert hold == "zoh"
    assert rho == pytest.approx(sampled_spectral_radius(g.kp[0], g.kd[0], 1e-3), rel=1e-9)


def test_frequency_scaling_multiplies_every_eigenvalue():
    lp, _ = loop(40.0, zeta=0.6, n=3)
    for s in (0.3, 2.5):
        got = np.sort_complex(np.linalg.eigvals(frequency_scaled(lp.A, s)))
        want = np.sort_complex(s * np.linalg.eigvals(lp.A))
        np.testing.assert_allclose(got, want, rtol=1e-9)


def test_fine_gains_hold():
    lp, _ = loop(20.0)
    check = check_sampled_loop(lp, [1e-3, 2e-3])
    assert check.holds and check.scale == 1.0 and check.radius < 1.0


@pytest.mark.parametrize("mode, exact", [("zoh", False), ("predictive", True),
                                         ("midpoint", False)])
def test_the_largest_scale_holds_and_a_little_more_does_not(mode, exact):
    lp, _ = loop(3000.0, mode=mode, exact=exact)
    check = check_sampled_loop(lp, [1e-3])
    assert not check.holds and "≥ 1" in check.describe()
    assert 0.0 < check.scale < 1.0
    below = SampledLoop(frequency_scaled(lp.A, check.scale), lp.hold, exact_flow=exact)
    above = SampledLoop(frequency_scaled(lp.A, check.scale * 1.01), lp.hold, exact_flow=exact)
    assert check_sampled_loop(below, [1e-3]).holds
    assert not check_sampled_loop(above, [1e-3]).holds


def test_the_predictive_hold_is_checked_with_its_prediction_while_saturated_too():
    # in closed form the predictive loop holds 3000 rad/s at 1 kHz (radius 0.50); the RK2
    # prediction the controller falls back to while its command saturates does not (9.69)
    lp, _ = loop(3000.0)
    staged = SampledLoop(lp.A, lp.hold, exact_flow=False)
    assert abs(np.linalg.eigvals(lp.transition(1e-3, 1e-3))).max() < 1.0
    check = check_sampled_loop(lp, [1e-3])
    assert check.hold.startswith("predictive, RK2")
    assert "with the predictive hold's RK2 prediction" in check.describe()
    assert check.radius == pytest.approx(spectral_radius(staged, 1e-3)[0])


def test_a_slower_measured_period_is_checked_too():
    lp, _ = loop(1200.0)
    assert check_sampled_loop(lp, [1e-3]).holds
    check = check_sampled_loop(lp, [1e-3, 2e-3])
    assert not check.holds and check.period == 2e-3
