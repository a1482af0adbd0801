"""ROS-free: the stamp monitor, delay compensation by prediction, the delay margin of the sampled
loop, and the computed-torque ``hold`` safe command (gravity plus damping toward rest)."""
from __future__ import annotations

import math

import numpy as np
import pytest
import yaml

from conftest import CONFIG
from fblin_ros.laws.delay import (DUPLICATE, NEW, OUT_OF_ORDER, RESET, DelayCompensator,
                                  StampMonitor, continuous_delay_margin, delay_margin,
                                  delayed_spectral_radius, delayed_transition)
from fblin_ros.laws.sampled_loop import sampled_transition


def two_link_controller(**ct):
    from fblin_ros.params.manipulator import computed_torque_from_params

    doc = yaml.safe_load((CONFIG / "two_link_computed_torque.yaml").read_text())
    return computed_torque_from_params({**doc["computed_torque"]["ros__parameters"], **ct})


# -- stamps -----------------------------------------------------------------------------------
def test_the_stamp_monitor_sorts_duplicates_out_of_order_and_resets():
    m = StampMonitor(reset_jump=0.5)
    kinds = []
    for t in (0.0, 0.001, 0.001, 0.003, 0.002, 0.004, 3.0, 0.1, 0.101, 0.1):
        k = m.classify(t)
        kinds.append(k)
        if k in (NEW, RESET):
            m.accept(t, 0.002)
    assert kinds == [NEW, NEW, DUPLICATE, NEW, OUT_OF_ORDER, NEW, NEW, RESET, NEW, OUT_OF_ORDER]
    v = m.values()
    assert (v["duplicate_states"], v["out_of_order_states"], v["stamp_resets"]) == (1, 2, 1)
    assert v["stamp_gap_max"] == pytest.approx(2.996) and v["state_age_max"] == 0.002
    assert m.values()["stamp_gap_max"] == 0.0  # a new window
    with pytest.raises(ValueError, match="stamp_reset"):
        StampMonitor(0.0)


# -- delay compensation -----------------------------------------------------------------------
def test_prediction_by_the_age_recovers_the_state_now_under_the_commands_sent():
    """The plant (the controller's own model) runs under piecewise-constant commands; a state
    2.5 ms old predicted by its age under the commands sent equals the state now to the
    Runge–Kutta error, 1e3x closer than the stale state."""
    from fblin_ros.integrate import held_input_stepper

    ctl = two_link_controller()
    model = ctl.prediction_model()
    step = held_input_stepper(model)
    comp = DelayCompensator(model, max_age=0.1)
    x = np.array([0.5, 0.6, 1.0, -0.5])
    u_seq = [np.array([12.0, 3.0]), np.array([10.0, 4.0]), np.array([8.0, 5.0])]
    h = 1e-5
    t = 0.0
    states = {}
    for k, u in enumerate(u_seq):  # command k acts from k ms on
        comp.record(k * 1e-3, u)
        for _ in range(100):
            states[round(t / h)] = x
            x = step(t, x, u, h)
            t += h
    states[round(t / h)] = x
    x_then = states[round(0.5e-3 / h)]
    x_now = states[round(3.0e-3 / h)]
    pred = comp.predict(0.5e-3, x_then, np.zeros(0), 2.5e-3)
    err_pred = np.abs(pred - x_now).max()
    err_stale = np.abs(x_then - x_now).max()
    assert err_pred < 1e-3 * err_stale, (err_pred, err_stale)
    assert comp.horizon(0.2) is None and comp.horizon(-1e-4) == 0.0
    comp.reset()
    np.testing.assert_array_equal(comp.predict(0.0, x_then, np.zeros(0), 1e-3), x_then)


def test_the_horizon_is_the_age_in_whole_periods_of_the_plants_grid():
    """A sampled plant takes a command on its own grid: ``sample`` rounds the age down (the
    period the command arrives in is integrated with it: fblin_ros's sims), ``next_sample`` up (a
    driver latching it at its next cycle), ``none`` keeps it; round-off of a whole-period age
    does not move it; without a period known the age is kept."""
    model = two_link_controller().prediction_model()
    T = 1e-3
    cases = {"sample": [(2.3e-3, 2e-3), (0.3e-3, 0.0), (0.002, 0.002), (2.999e-3, 2e-3)],
             "next_sample": [(2.3e-3, 3e-3), (0.3e-3, 1e-3), (0.002, 0.002), (0.0, 0.0)],
             "none": [(2.3e-3, 2.3e-3), (0.3e-3, 0.3e-3)]}
    for grid, pairs in cases.items():
        for age, h in pairs:
            comp = DelayCompensator(model, max_age=0.1, grid=grid)
            assert comp.horizon(age, T) == pytest.approx(h, abs=1e-15), (grid, age)
        assert comp.horizon(2.3e-3) == 2.3e-3  # no period yet: the age
        assert comp.horizon(0.2, T) is None
    # the slot follows the median age: one age across a period boundary does not move it
    comp = DelayCompensator(model, max_age=0.1, grid="sample")
    hs = [comp.horizon(a, T) for a in (2.4e-3, 2.5e-3, 2.6e-3, 3.1e-3, 2.5e-3, 1.9e-3, 2.6e-3)]
    assert hs == pytest.approx([2e-3] * 7, abs=1e-15)
    # 0.1 + 0.2 style round-off: an age of exactly two periods as float sums give it
    comp = DelayCompensator(model, max_age=0.1, grid="sample")
    assert comp.horizon(0.003 - 0.001, 0.001) == pytest.approx(0.002)
    with pytest.raises(ValueError, match="grid"):
        DelayCompensator(model, grid="continuous")


def test_commands_recorded_out_of_time_order_are_predicted_in_time_order():
    """On a sample grid a newer command can be recorded a whole period earlier than the one
    before it (the age crossed a tick): the prediction takes the commands in time order, and
    equals the one of the same commands recorded in order (a node crashed on this over DDS)."""
    model = two_link_controller().prediction_model()
    x = np.array([0.5, 0.6, 1.0, -0.5])
    a, b = DelayCompensator(model, max_age=0.1), DelayCompensator(model, max_age=0.1)
    cmds = [(1e-3, [12.0, 3.0]), (3e-3, [10.0, 4.0]), (2e-3, [8.0, 5.0]), (4e-3, [9.0, 4.5])]
    for ts, u in cmds:
        a.record(ts, np.array(u))
    for ts, u in sorted(cmds):
        b.record(ts, np.array(u))
    for t0, h in ((0.5e-3, 4e-3), (2.5e-3, 2e-3), (3.0e-3, 1.5e-3)):
        pa = a.predict(t0, x, np.zeros(0), h)
        np.testing.assert_array_equal(pa, b.predict(t0, x, np.zeros(0), h))
        assert np.isfinite(pa).all()


# -- the delay margin ---------------------------------------------------------------------------
def test_without_delay_the_delayed_loop_is_the_zero_order_hold():
    A = two_link_controller().closed_loop_matrix
    Phi = delayed_transition(A, 1e-3, 0.0)
    zoh = sampled_transition(A, 1e-3, "zoh")
    mu = np.sort_complex(np.linalg.eigvals(Phi))
    mu0 = np.sort_complex(np.concatenate([np.linalg.eigvals(zoh), np.zeros(2)]))
    np.testing.assert_allclose(mu, mu0, atol=1e-9)


def simulated_growth(kp, kd, T, delay, t_final=8.0, sub=10):
    """Independent check: one joint's error chain ``ë = v`` integrated exactly on a grid of
    ``T/sub``, ``v_k = −k_p e(kT) − k_d ė(kT)`` applied from ``kT + delay``; the ratio of the
    largest |e| in the last second to the first second's."""
    h = T / sub
    lag = int(round(delay / h))
    n = int(round(t_final / h))
    e, de = 0.01, 0.0
    pending = []  # (substep it applies from, v)
    v = 0.0
    out = np.empty(n)
    for i in range(n):
        if i % sub == 0:
            pending.append((i + lag, -kp * e - kd * de))
        while pending and pending[0][0] <= i:
            v = pending.pop(0)[1]
        e += de * h + 0.5 * v * h * h
        de += v * h
        out[i] = e
    per_s = int(round(1.0 / h))
    return np.abs(out[-per_s:]).max() / np.abs(out[:per_s]).max()


def test_the_delay_margin_of_the_default_gains_matches_a_simulated_delayed_loop():
    """The two-link demo's gains (ω_n = 8 rad/s, ζ = 1: k_p = 64, k_d = 16) at 1 kHz: a margin of
    80.4 ms (the continuous loop's 80.9 ms less about half a period of hold); a loop simulated
    independently decays 5 % inside the margin and grows 5 % beyond it."""
    ctl = two_link_controller()
    A = ctl.closed_loop_matrix
    T = 1e-3
    tau = delay_margin(A, T)
    tau_c, wc = continuous_delay_margin(64.0, 16.0)
    assert tau_c == pytest.approx(0.0809, abs=1e-4) and wc == pytest.approx(16.465, abs=1e-3)
    assert tau == pytest.approx(tau_c - T / 2, abs=2e-4), (tau, tau_c)
    assert delayed_spectral_radius(A, T, 0.002) < 1.0  # the must-show 2 ms: far inside
    assert delayed_spectral_radius(A, T, tau * 0.99) < 1.0 < delayed_spectral_radius(
        A, T, tau * 1.01)
    assert simulated_growth(64.0, 16.0, T, 0.95 * tau) < 0.5
    assert simulated_growth(64.0, 16.0, T, 1.05 * tau) > 1.0
    # a slower sampling loses a little more
    assert delay_margin(A, 5e-3) < tau


def test_delay_margin_refuses_an_unstable_sampled_loop():
    from fblin_ros.laws.gains import ChainGains

    A = ChainGains(np.array([[4e6, 3e3]])).closed_loop_matrix()  # k_d T = 3 > 2 at 1 kHz
    with pytest.raises(ValueError, match="unstable without delay"):
        delay_margin(A, 1e-3)
    with pytest.raises(ValueError, match="delay"):
        delayed_transition(A, 1e-3, -1.0)


# -- the hold safe command ------------------------------------------------------------------------
def test_the_hold_safe_command_brakes_the_arm_where_gravity_lets_it_coast():
    """From a moving state: the robot holds the last command for 0.1 s (until the watchdog),
    then the hold command, refreshed every 2 ms (``safe_period: 0.002``; each held that long,
    open loop), brings the arm (= the model, stepped every 1 ms) nearly to rest near where the closed
    form stops it, while gravity compensation at the last q lets it coast and fall (2.5 rad).
    Open loop on an arm that gravity destabilizes, it is not exact: 0.03 rad off the closed form,
    0.16 rad/s left after 0.8 s (the measured figures; the bounds are 3x)."""
    from fblin_ros.integrate import held_input_stepper

    rate, start, tick = 10.0, 0.1, 0.002
    ctl = two_link_controller(safe_damping=rate)
    n = 2
    x0 = np.array([0.3, 0.4, 0.6, -0.8])
    ctl.reset(0.0, x0)
    u_last = ctl.update(0.0, x0).u
    plant = ctl.prediction_model()
    step = held_input_stepper(plant)
    out = {}
    for mode in ("hold", "gravity"):
        x, t, h = x0.copy(), 0.0, 1e-3
        for k in range(900):  # the last command until `start`, then an outage of 0.8 s
            if k * h < start - 1e-9:
                u = u_last
                x_start = x
            elif k % 2 == 0:
                u = ctl.safe_command(mode, elapsed=t, start=start, period=tick)
            x = step(t, x, u, h)
            t += h
        out[mode] = x
    x_start = step(start - h, x_start, u_last, h)
    np.testing.assert_allclose(ctl._coast(start), x_start, atol=1e-6)  # the coast predicted
    stop = x_start[:n] + x_start[n:] * (1 - math.exp(-rate * 0.8)) / rate
    assert np.abs(out["hold"][:n] - stop).max() < 0.1
    assert np.abs(out["hold"][n:]).max() < 0.5
    assert np.abs(out["gravity"][:n] - stop).max() > 1.0
    assert np.abs(out["gravity"][n:]).max() > 5.0
    # at rest it is gravity compensation where the model stops; before any state, zero
    np.testing.assert_allclose(ctl.safe_command("hold", elapsed=100.0, start=start),
                               ctl.model.gravity(x_start[:n] + x_start[n:] / rate), atol=1e-6)
    fresh = two_link_controller()
    np.testing.assert_array_equal(fresh.safe_command("hold"), np.zeros(n))
    with pytest.raises(ValueError, match="safe mode"):
        ctl.safe_command("coast")
    with pytest.raises(ValueError, match="safe_damping"):
        two_link_controller(safe_damping=0.0)


# -- the resume blend ------------------------------------------------------------------------------
def test_a_resume_blend_starts_at_the_measured_state_and_joins_the_trajectory_c2():
    """A controller (re)starting 0.7 rad and 2 rad/s off its sinusoid: the blend's first point is
    the measured state with zero desired acceleration, so the first computed-torque command is
    C q̇ + N (+ D q̇) — 11 N·m here, where the plain law asks 189 N·m; after `duration` it
    is the trajectory itself (C² at the join), and the continuous loop tracks it to 1e-9."""
    from fblin_ros.references.joint import ResumeBlend
    from fblin_ros.sim import simulate

    ctl = two_link_controller(hold="zoh")
    base = ctl.reference
    x0 = np.array([1.0, -0.3, 2.0, -1.0])
    t0 = 3.0
    plain = ctl.evaluate(t0, x0, ctl.xi).u
    blend = ResumeBlend(base, t0, x0[:2], x0[2:], 1.0)
    d = blend.derivatives(t0)
    np.testing.assert_allclose(d[:3], [x0[:2], x0[2:], [0.0, 0.0]], atol=1e-12)
    end = t0 + 1.0
    for k in range(3):  # C² at the join
        np.testing.assert_allclose(blend.derivatives(end - 1e-9)[k], base.derivatives(end)[k],
                                   atol=1e-6)
    np.testing.assert_array_equal(blend.derivatives(end + 0.5), base.derivatives(end + 0.5))
    ctl.set_reference(blend)
    first = ctl.evaluate(t0, x0, ctl.xi).u
    np.testing.assert_allclose(first, ctl.model.inverse_dynamics(x0[:2], x0[2:], np.zeros(2)),
                               atol=1e-9)
    assert np.abs(first).max() < 15.0 and np.abs(plain).max() > 150.0, (first, plain)
    # the continuous loop from there: zero error all along, on the trajectory after the blend
    run = simulate(plant=ctl.prediction_model(), controller=ctl, x0=x0, t_final=1.5, dt=1e-3,
                   mode="continuous", t0=t0)
    assert np.abs(run.error).max() < 1e-9
    again = ResumeBlend(blend, 5.0, x0[:2], x0[2:], 0.5)  # a restart blends onto the base
    assert again.base is base
    with pytest.raises(ValueError, match="resume_blend"):
        ResumeBlend(base, 0.0, x0[:2], x0[2:], 0.0)
