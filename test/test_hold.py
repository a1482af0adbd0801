"""The held command of a sampled loop (fblin_ros.laws.hold), ROS-free: the predictor against
exact solutions, the period measured from the stamps, the gap fallback, and the acceptance
figures of the held command in sim.py's sampled loop — the predictive hold against the zero-order hold on
the demos, at a finer sim step than the predictor's and with a model mismatch.

"Steady error" is the largest output error over the last second of a run, once the designed
transient has decayed (or, where it decays slowly, the largest deviation from ``expm(A t) z0``
over that second: the transient is then subtracted exactly). Run with ``-s`` for the figures.
"""
from __future__ import annotations

import math

import numpy as np
import pytest
import scipy.linalg
import yaml

from fblin_ros.laws.controller import Controller, Evaluation
from fblin_ros.laws.hold import (HOLD_MODES, Hold, HoldConfig, PeriodEstimator, chain_split,
                                 hold_instant)
from fblin_ros.laws.predictor import Predictor
from fblin_ros.laws.sampled_loop import SampledLoop, sampled_transition
from fblin_ros.laws.gains import ChainGains
from fblin_ros.params import (controller_from_params, hold_from_params,
                              sampled_loop_from_params)
from fblin_ros.params.common import HOLD_PARAMS
from fblin_ros.params.manipulator import (computed_torque_from_params, manipulator_initial_state,
                                          manipulator_plant_from_params)
from fblin_ros.params.planar_uav import planar_uav_initial_state, planar_uav_plant_from_params
from fblin_ros.params.quadrotor import quadrotor_initial_state, quadrotor_plant_from_params
from fblin_ros.params.spec import resolve
from fblin_ros.integrate import held_input_stepper
from fblin_ros.sim import linear_error_prediction, simulate

from conftest import CONFIG


# -- helpers ----------------------------------------------------------------------------------
def demo(name: str):
    """``(controller node, controller section, sim node, sim section)`` of a demo params file."""
    doc = yaml.safe_load((CONFIG / f"{name}.yaml").read_text())
    node = next(k for k in doc if k in ("computed_torque", "pfl_controller",
                                        "planar_uav_controller", "quadrotor_controller",
                                        "model_controller"))
    sim = next(k for k in doc if k.endswith("_sim"))
    return node, doc[node]["ros__parameters"], sim, doc[sim]["ros__parameters"]


def plant_and_x0(sim: str, section: dict, mass: float = 1.0):
    """The demo's simulated plant (``mass`` scales the simulated robot or vehicle, not the
    controller's model) and initial state."""
    if sim == "manipulator_sim":
        section = {**section, "mass_scale": [mass]}
        plant = manipulator_plant_from_params(section)
        return plant, manipulator_initial_state(section, plant)
    if sim == "quadrotor_sim":
        x0 = quadrotor_initial_state(section)
        section = {**section, "mass": section.get("mass", 1.0) * mass}
        return quadrotor_plant_from_params(section), x0
    x0 = planar_uav_initial_state(section)
    section = {**section, "mass": section.get("mass", 1.0) * mass}
    return planar_uav_plant_from_params(section), x0


def run_demo(name: str, hold: str = "predictive", *, period: float | None = None,
             substeps: int = 1, mass: float = 1.0, t_final: float = 4.0,
             mode: str = "sampled", **controller):
    """sim.py's loop of a demo: its controller (the builder, with ``hold`` and ``controller``
    overrides), its plant; ``period`` defaults to the demo's ``publish_period``, the sim steps
    ``period / substeps``. Returns ``(run, number of outputs, controller)``."""
    node, cp, sim, sp = demo(name)
    plant, x0 = plant_and_x0(sim, sp, mass)
    T = period or sp.get("publish_period", 1e-3)
    ctl = controller_from_params(node, {**cp, "hold": hold, **controller})
    dt = T / substeps if mode == "sampled" else min(T, 1e-3)
    run = simulate(plant=plant, controller=ctl, x0=x0, t_final=t_final, dt=dt, mode=mode,
                   control_period=T if mode == "sampled" else None,
                   record_every=substeps if mode == "sampled" else max(1, round(T / dt)))
    assert run.ok, run.message
    p = {"planar_uav_controller": 2, "quadrotor_controller": 4}.get(node,
                                                                    run.error.shape[1] // 2)
    return run, p, ctl


def steady(run, p: int, seconds: float = 1.0, subtract=None) -> float:
    """The largest output error over the last ``seconds`` of ``run`` (minus ``subtract``, a
    same-shaped error series, where given)."""
    m = run.t >= run.t[-1] - seconds - 1e-9
    e = run.error[m, :p]
    if subtract is not None:
        e = e - subtract[m, :p]
    return float(np.abs(e).max())


def transient_free(run, p: int, ctl, seconds: float = 1.0) -> float:
    """:func:`steady` of the deviation from the designed transient ``expm(A t) z0``."""
    return steady(run, p, seconds, linear_error_prediction(ctl.closed_loop_matrix,
                                                           run.error[0], run.t))


class DoubleIntegrator:
    """``q̈ = u`` per axis, ``x = (q, q̇)``: a model whose closed loop is known exactly."""

    def __init__(self, n: int = 1) -> None:
        self.n_x, self.n_u = 2 * n, n

    def dynamics(self, t, x, u):
        n = self.n_u
        return np.concatenate([x[n:], u])


class LinearLaw(Controller):
    """``u = −k_p q − k_d q̇`` on the double integrator: ``ż = A z`` exactly, ``z = x``."""

    def __init__(self, gains: ChainGains, hold="predictive") -> None:
        super().__init__()
        self.gains = gains
        self.n = gains.n_outputs
        self.configure_hold(hold)

    @property
    def closed_loop_matrix(self):
        return self.gains.closed_loop_matrix()

    def prediction_model(self):
        return DoubleIntegrator(self.n)

    def evaluate(self, t, x, xi):
        n = self.n
        u = -self.gains.kp * x[:n] - self.gains.kd * x[n:]
        return Evaluation(u=u, xi_dot=np.zeros(0), error=np.array(x, float),
                          reference=np.zeros((3, n)), status={})


GAINS = ChainGains(np.array([[64.0, 16.0], [25.0, 6.0]]))


# -- the predictor ------------------------------------------------------------------------------
@pytest.mark.parametrize("stages", [1, 2, 4])
def test_the_closed_loop_prediction_is_expm_to_the_order_of_its_stages(stages):
    law = LinearLaw(GAINS)
    pred = Predictor(DoubleIntegrator(2), stages=stages)
    x = np.array([0.3, -0.2, 0.1, 0.5])
    A = GAINS.closed_loop_matrix()
    errs = []
    for h in (4e-3, 2e-3):
        x_h, xi_h = pred.predict(0.0, x, np.zeros(0), law.evaluate, h)
        errs.append(np.abs(x_h - scipy.linalg.expm(A * h) @ x).max())
        assert xi_h.size == 0
    order = math.log2(errs[0] / errs[1])
    print(f"{stages} stage(s): local error {errs[0]:.2e} at 4 ms, order {order:.2f}")
    assert stages + 0.8 < order < stages + 1.2  # local error O(h^{stages+1})


def test_a_held_input_is_followed_exactly_and_the_horizon_is_bounded():
    pred = Predictor(DoubleIntegrator(1), stages=2, max_horizon=0.05)
    x, u, h = np.array([0.2, -1.0]), np.array([3.0]), 0.04
    x_h, _ = pred.predict(0.0, x, np.zeros(0), u, h)
    np.testing.assert_allclose(x_h, [0.2 - h + 1.5 * h * h, -1.0 + 3.0 * h], atol=1e-15)
    # a model correction d adds to ẋ; the compensator follows a held rate if one is given
    x_d, xi_h = pred.predict(0.0, x, np.array([1.0]), u, h, disturbance=np.array([0.0, 1.0]),
                             xi_dot=np.array([2.0]))
    np.testing.assert_allclose(x_d - x_h, [0.5 * h * h, h], atol=1e-15)
    np.testing.assert_allclose(xi_h, [1.0 + 2.0 * h])
    for bad in (-1e-3, 0.051):
        with pytest.raises(ValueError, match="prediction horizon"):
            pred.predict(0.0, x, np.zeros(0), u, bad)


def test_the_unicycle_predicts_a_held_command_on_its_exact_arc():
    from fblin_ros.plants.unicycle import Unicycle, arc_step

    pred = Predictor(Unicycle(), stages=1)  # Euler would be far off: the arc is exact
    x_h, _ = pred.predict(0.0, np.array([1.0, 2.0, 0.3]), np.zeros(0), np.array([0.8, 1.5]),
                          0.2)
    np.testing.assert_allclose(x_h, arc_step(1.0, 2.0, 0.3, 0.8, 1.5, 0.2), atol=1e-15)


# -- configuration and bad input ------------------------------------------------------------------
@pytest.mark.parametrize("kwargs, match", [
    ({"mode": "foh"}, "hold must be one of"), ({"max_gap": 0.0}, "max_gap"),
    ({"max_gap": math.inf}, "max_gap"), ({"stages": 3}, "stages must be one of"),
    ({"correction": 1.5}, "correction must be"), ({"refine": "yes"}, "refine must be"),
    ({"cancel": 1}, "cancel must be true or false"),
    ({"cancel": True, "mode": "midpoint"}, "cancel needs the predictive hold"),
    ({"cancel": True, "correction": 0.0}, "cancel needs correction > 0"),
])
def test_a_bad_hold_is_refused_with_the_reason(kwargs, match):
    with pytest.raises(ValueError, match=match):
        HoldConfig(**kwargs)


def test_the_hold_parameters_are_checked_and_reach_the_controller():
    with pytest.raises(ValueError, match="parameter 'hold': must be one of"):
        resolve(HOLD_PARAMS, {"hold": "first_order"})
    with pytest.raises(ValueError, match="parameter 'hold_stages'"):
        resolve(HOLD_PARAMS, {"hold_stages": 3})
    node, cp, _, _ = demo("two_link_computed_torque")
    ctl = computed_torque_from_params({**cp, "hold": "midpoint", "max_gap": 0.1,
                                       "hold_stages": 4, "hold_correction": 0.0})
    assert ctl.hold_config == HoldConfig("midpoint", 0.1, 4, 0.0)
    assert hold_from_params(node, {**cp, "hold": "zoh"}).mode == "zoh"
    assert HoldConfig() == hold_from_params(node, {})  # one default: the law's


def test_a_controller_without_a_model_can_only_hold_the_plain_law():
    from fblin_ros.laws.unicycle import UnicycleFeedforward
    from fblin_ros.references.planar import Circle

    ctl = UnicycleFeedforward(Circle())
    assert ctl.hold == "zoh"
    with pytest.raises(ValueError, match="no model to predict with"):
        ctl.configure_hold("predictive")


# -- the period, the gap, zoh unchanged ----------------------------------------------------------
def test_the_period_is_the_median_of_the_stamp_intervals_despite_jitter_and_drops():
    """Stamps jittered by ±20 % of T and 10 % of the states lost: the median stays within 3 %
    of T on average (measured 2.5 %: the lost states' double intervals lift it a little), where
    the mean interval is 10 % long; one estimate, a median of 15 intervals that each jitter by up
    to ±40 % (two stamps' ±20 %), is at worst 0.24 T off (measured); a handful of regular
    intervals give it exactly."""
    rng = np.random.default_rng(3)
    T = 2e-3
    est = PeriodEstimator()
    t_prev, values, intervals = 0.0, [], []
    for k in range(1, 2000):
        if rng.random() < 0.1:
            continue  # a dropped state: the next interval is two periods long
        t = k * T + rng.uniform(-0.2, 0.2) * T
        est.add(t - t_prev)
        intervals.append(t - t_prev)
        t_prev = t
        if k > 20:
            values.append(est.value)
    values = np.array(values)
    print(f"median estimate: mean {values.mean() / T:.4f} T, worst {np.abs(values - T).max() / T:.3f}"
          f" T; mean interval {np.mean(intervals) / T:.3f} T")
    assert abs(values.mean() - T) < 0.03 * T and np.abs(values - T).max() < 0.3 * T
    assert np.mean(intervals) > 1.08 * T
    ctl = LinearLaw(GAINS)
    ctl.reset(0.0, np.zeros(4))
    assert ctl.hold_period is None
    for t in (0.0, 0.01, 0.021, 0.029, 0.05, 0.06):  # 10, 11, 8, 21 (a drop), 10 ms
        ctl.update(t, np.zeros(4))
    assert ctl.hold_period == pytest.approx(0.010)  # the median of 8, 10, 10, 11, 21 ms
    ctl.update(1.0, np.zeros(4))  # a gap beyond max_gap never enters the estimate
    assert ctl.hold_period == pytest.approx(0.010)


def _jittered_loop(ctl, plant, x0, *, period, t_final, jitter, drop, seed, grid=1e-4):
    """A loop whose states arrive at ``k T`` ± ``jitter`` T (on a ``grid`` of sim steps), a
    ``drop`` fraction of them lost (the command is then held on); the sim integrates every
    ``grid`` seconds. Returns the times and output errors of the states the controller got."""
    rng = np.random.default_rng(seed)
    step = held_input_stepper(plant)
    ctl.reset(0.0, x0)
    x, t_sim, u = np.array(x0, float), 0.0, None
    ts, errs = [], []
    for k in range(int(round(t_final / period)) + 1):
        stamp = round((k * period + (rng.uniform(-jitter, jitter) * period if k else 0.0))
                      / grid) * grid
        while t_sim < stamp - 0.5 * grid:
            x = step(t_sim, x, u, grid)
            t_sim += grid
        if k and rng.random() < drop:
            continue
        ev = ctl.update(stamp, x)
        u = plant.clip_input(ev.u)
        ts.append(stamp)
        errs.append(ev.error)
    return np.array(ts), np.array(errs)


@pytest.mark.slow
def test_jittered_and_dropped_states_keep_most_of_the_improvement():
    """100 Hz (two-link demo), state stamps jittered by ±10 % of T and 2 % of the states lost:
    the measured period stays the nominal one and the predictive hold stays ≥ 10× below the
    zero-order hold (measured 14×; without jitter or drops 310×, jitter alone 72×, drops alone
    16×: the next state's time is not known in advance, and a lost state holds the command
    twice as long)."""
    node, cp, sim, sp = demo("two_link_computed_torque")
    out = {}
    for hold in ("zoh", "predictive"):
        ctl = computed_torque_from_params({**cp, "hold": hold})
        plant, x0 = plant_and_x0(sim, sp)
        t, e = _jittered_loop(ctl, plant, x0, period=1e-2, t_final=4.0, jitter=0.1, drop=0.02,
                              seed=7)
        out[hold] = np.abs(e[t >= 3.0, :2]).max()
        if hold == "predictive":
            assert ctl.hold_period == pytest.approx(1e-2, rel=0.05)
    print(f"100 Hz, jitter ±10 %, 2 % dropped: steady error zoh {out['zoh']:.2e} rad, "
          f"predictive {out['predictive']:.2e} rad ({out['zoh'] / out['predictive']:.0f}×)")
    assert out["zoh"] >= 10 * out["predictive"]


def test_a_gap_holds_the_plain_law_and_says_so():
    node, cp, sim, sp = demo("two_link_computed_torque")
    ctl = computed_torque_from_params({**cp, "max_gap": 0.1})
    plant, x = plant_and_x0(sim, sp)
    step = held_input_stepper(plant)
    ctl.reset(0.0, x)
    for k in range(20):
        ev = ctl.update(k * 1e-3, x)
        assert not ev.status["hold_fallback"]
        x = step(k * 1e-3, x, ev.u, 1e-3)
    plain = ctl.evaluate(0.5, x, ctl.xi).u
    assert not np.allclose(ev.u, ctl.evaluate(0.019, ctl.x_last, ctl.xi).u)  # predicted
    ev = ctl.update(0.5, x)  # 0.481 s after the last state: a gap
    assert ev.status["hold_fallback"] and ctl._hold.n_fallbacks == 1
    np.testing.assert_array_equal(ev.u, plain)
    ev = ctl.update(0.501, x)  # one period later: predictive again, the period unchanged
    assert not ev.status["hold_fallback"] and ctl.hold_period == pytest.approx(1e-3)
    assert not np.allclose(ev.u, ctl.evaluate(0.501, x, ctl.xi).u)


def test_zoh_holds_the_plain_law_unchanged():
    """hold: zoh — the command at every tick is the law at that tick's state, nothing added."""
    run, p, ctl = run_demo("two_link_computed_torque", "zoh", t_final=0.3)
    for k in range(0, len(run.t), 7):
        np.testing.assert_array_equal(run.u[k], ctl.evaluate(run.t[k], run.x[k], ctl.xi).u)
    assert all("hold_fallback" not in f for f in run.flags)


# -- the acceptance figures: computed torque -----------------------------------------------------
@pytest.mark.slow
@pytest.mark.parametrize("arm", ["two_link_computed_torque", "panda_computed_torque"])
def test_computed_torque_steady_error_with_the_predictive_hold(arm):
    """1 kHz: ≤ 1e-6 rad with predictive (measured 2.1e-8 two-link, 4.2e-7 7-DOF; zoh 9.1e-5,
    9.6e-4); 100 Hz: ≤ 1e-4 rad (2.9e-6, 4.8e-5); halving T (100 → 200 Hz) divides the steady
    error by ≥ 3.5 (4.8, 4.9: second order)."""
    e = {}
    for hold, period in (("zoh", 1e-3), ("predictive", 1e-3), ("predictive", 1e-2),
                         ("predictive", 5e-3)):
        run, p, _ = run_demo(arm, hold, period=period)
        e[hold, period] = steady(run, p)
    order = e["predictive", 1e-2] / e["predictive", 5e-3]
    print(f"{arm}: steady error at 1 kHz zoh {e['zoh', 1e-3]:.2e}, predictive "
          f"{e['predictive', 1e-3]:.2e} rad; predictive at 100 Hz {e['predictive', 1e-2]:.2e},"
          f" 200 Hz {e['predictive', 5e-3]:.2e} rad (ratio {order:.2f})")
    assert e["predictive", 1e-3] <= 1e-6
    assert e["zoh", 1e-3] >= 200 * e["predictive", 1e-3]
    assert e["predictive", 1e-2] <= 1e-4
    assert order >= 3.5


@pytest.mark.slow
def test_the_predictive_hold_is_second_order_at_1khz():
    """The demo arm: 1 kHz → 2 kHz divides the steady error by ≥ 3.5; the midpoint of the
    prediction alone (no steady-error instant) is second order too, with a larger constant."""
    e = {}
    for refine in (True, False):
        for period in (1e-3, 5e-4):
            run, p, _ = run_demo("two_link_computed_torque", period=period, hold_refine=refine)
            e[refine, period] = steady(run, p)
    print("two-link, steady error 1 kHz / 2 kHz: refined {:.2e} / {:.2e}, midpoint {:.2e} / "
          "{:.2e} rad".format(e[True, 1e-3], e[True, 5e-4], e[False, 1e-3], e[False, 5e-4]))
    assert e[True, 1e-3] / e[True, 5e-4] >= 3.5 and e[False, 1e-3] / e[False, 5e-4] >= 3.5
    assert e[True, 1e-3] * 5 < e[False, 1e-3] <= 1e-6  # the higher-order choice helps


def test_the_steady_error_instant_is_the_closed_form_for_a_second_order_chain():
    for kd, T in ((16.0, 1e-3), (20.0, 1e-2), (3.0, 0.1)):
        A = ChainGains(np.array([[kd * kd / 4, kd]])).closed_loop_matrix()
        assert hold_instant(A, T) == pytest.approx((0.5 + kd * T / 6) / (1 + kd * T / 2),
                                                   rel=1e-12)
    A4 = ChainGains.from_poles([-2, -2.5, -3, -3.5], 2).closed_loop_matrix()
    assert 0.49 < hold_instant(A4, 2e-3) < 0.5
    A0, B0, K = chain_split(A4)
    np.testing.assert_array_equal(A0 - B0 @ K, A4)
    assert B0.shape == (8, 2) and not (A0 @ A0 @ A0 @ A0).any()  # chains of order 4


# -- the acceptance figures: PFL and the planar UAV -------------------------------------------
PFL_DEMOS = ["acrobot_collocated", "pendubot_collocated", "cart_pole_collocated",
             "cart_pole_noncollocated"]


@pytest.mark.slow
@pytest.mark.parametrize("name", PFL_DEMOS + ["planar_uav", "quadrotor"])
def test_the_predictive_hold_cuts_the_steady_error_50_times_at_the_default_rate(name):
    """PFL demos (1 kHz, output error), the planar UAV and the quadrotor (500 Hz; x, y, z, ψ):
    the steady error with predictive is at least 50× below zoh's (the designed transient
    subtracted: its slow decay is not the hold's; quadrotor measured 126×)."""
    t_final = 4.0 if name in PFL_DEMOS else 6.0
    e = {}
    for hold in ("zoh", "predictive"):
        run, p, ctl = run_demo(name, hold, t_final=t_final)
        e[hold] = transient_free(run, p, ctl)
    print(f"{name}: steady output error zoh {e['zoh']:.2e}, predictive {e['predictive']:.2e} "
          f"({e['zoh'] / e['predictive']:.0f}×)")
    assert e["zoh"] >= 50 * e["predictive"]


# -- not an artefact of a shared integrator and model --------------------------------------------
@pytest.mark.slow
@pytest.mark.parametrize("name, t_final", [
    ("two_link_computed_torque", 3.0),
    pytest.param("acrobot_collocated", 3.0, marks=pytest.mark.long),
    pytest.param("planar_uav", 6.0, marks=pytest.mark.long)])
def test_the_improvement_holds_with_a_finer_sim_step_and_a_mass_mismatch(name, t_final):
    """The sim integrates 10 steps per period and its robot (vehicle) is 5 % heavier than the
    controller's model. The mismatch leaves an error of its own (the continuous loop's, no
    hold); what the hold adds — the sampled loop's deviation from that continuous loop — stays
    ≥ 50× below zoh's with the model correction, and is not (≤ 10×) with the model alone."""
    cont, p, _ = run_demo(name, mode="continuous", mass=1.05, t_final=t_final)
    dev = {}
    for label, hold, kw in (("zoh", "zoh", {}), ("model alone", "predictive",
                                                 {"hold_correction": 0.0}),
                            ("corrected", "predictive", {})):
        run, _, _ = run_demo(name, hold, substeps=10, mass=1.05, t_final=t_final, **kw)
        np.testing.assert_allclose(run.t, cont.t, atol=1e-9)
        dev[label] = steady(run, p, subtract=cont.error)
    print(f"{name}, 10 sub-steps, 5 % heavier: the mismatch's own error "
          f"{steady(cont, p):.2e}; the hold's: zoh {dev['zoh']:.2e}, predictive with the model "
          f"alone {dev['model alone']:.2e}, corrected {dev['corrected']:.2e} "
          f"({dev['zoh'] / dev['corrected']:.0f}×)")
    assert dev["zoh"] >= 50 * dev["corrected"]
    assert dev["zoh"] <= 10 * dev["model alone"]


# -- model-error cancellation ------------------------------------------------------------------
CANCEL = {"hold_cancel": True, "hold_correction": 1.0}


def test_cancel_is_for_a_law_that_can_and_reaches_the_controller_from_params():
    with pytest.raises(ValueError, match="LinearLaw cannot cancel its model's error"):
        LinearLaw(GAINS, HoldConfig(cancel=True, correction=1.0))
    _, cp, _, _ = demo("two_link_computed_torque")
    assert computed_torque_from_params({**cp, **CANCEL}).hold_config == HoldConfig(
        correction=1.0, cancel=True)
    assert not computed_torque_from_params(cp).hold_config.cancel  # off by default
    with pytest.raises(ValueError, match="cancel needs the predictive hold"):
        computed_torque_from_params({**cp, **CANCEL, "hold": "zoh"})


@pytest.mark.parametrize("name", ["two_link_computed_torque", "panda_computed_torque"])
def test_cancel_leaves_the_exact_model_loop_and_removes_a_wrong_models_error(name):
    """1 kHz, the demo's gains. On the exact model the cancellation has nothing to remove: the
    steady error stays the predictive hold's (2.0e-8 two-link, 4.2e-7 7-DOF) within 2 %. With
    the robot 5 % and 30 % heavier than the model (mass and inertia) the predictive hold alone
    leaves the mismatch's error (1.3e-2, 7.4e-2 rad two-link; 2.5e-2, 0.17 on the Panda) and
    the cancellation removes all but 6e-6-1e-4 rad of it: ≥ 1000x (measured 1700-2100x). The
    prediction's model stays the controller's: no other change."""
    exact, p, _ = run_demo(name)
    cancelled, _, ctl = run_demo(name, **CANCEL)
    assert steady(cancelled, p) == pytest.approx(steady(exact, p), rel=0.02)
    assert steady(exact, p) < 1e-6
    for mass in (1.05, 1.3):
        plain, _, _ = run_demo(name, mass=mass)
        cancelled, _, ctl = run_demo(name, mass=mass, **CANCEL)
        print(f"{name}, robot {mass:g}x the model: predictive {steady(plain, p):.2e}, "
              f"cancelled {steady(cancelled, p):.2e} rad")
        assert steady(plain, p) > 1e-2
        assert steady(cancelled, p) <= 1e-3 * steady(plain, p)
        # what it measured: the heavier robot accelerates less than the model under one torque
        assert ctl.model_correction is not None and np.all(np.isfinite(ctl.model_correction))


def test_cancel_removes_a_friction_the_model_does_not_have(tmp_path):
    """The two-link robot with Coulomb friction of 0.5 N·m on both joints (URDF ``friction``,
    smoothed ``tanh(q̇/w)``), its model without: the predictive hold alone leaves 0.10 rad (the
    friction flips with every reversal of the sinusoid), the cancellation 4.4e-4 rad (240x; the
    residual is one period old, and the friction's flip at a reversal is faster than that)."""
    from fblin_ros.plants.manipulator import ManipulatorModel, ManipulatorPlant

    node, cp, sim, sp = demo("two_link_computed_torque")
    urdf = tmp_path / "two_link_friction.urdf"
    urdf.write_text((CONFIG / "robots/two_link.urdf").read_text().replace(
        "</joint>", '  <dynamics damping="0.0" friction="0.5"/>\n  </joint>'))
    plant = ManipulatorPlant(ManipulatorModel.from_urdf(urdf, friction="coulomb"))
    _, x0 = plant_and_x0(sim, sp)
    found = {}
    for label, kw in (("predictive", {}), ("cancelled", CANCEL)):
        ctl = controller_from_params(node, {**cp, **kw})
        run = simulate(plant=plant, controller=ctl, x0=x0, t_final=4.0, dt=1e-3, mode="sampled",
                       control_period=1e-3)
        assert run.ok, run.message
        found[label] = steady(run, 2)
    print(f"unmodelled Coulomb friction 0.5 N·m: {found}")
    assert found["predictive"] > 0.05
    assert found["cancelled"] <= 1e-2 * found["predictive"]


@pytest.mark.parametrize("name", ["two_link_computed_torque", "panda_computed_torque"])
def test_cancel_holds_while_the_model_is_under_twice_the_robot(name):
    """The observer iterates ``δd̂ ← (1 − c M⁻¹M̂) δd̂``: stable while ``c M⁻¹M̂ < 2``. With
    ``c = 1`` a robot 0.55x the model (its links lighter than the URDF's) tracks to 6e-5 (two-link)
    and 1.5e-4 rad (Panda) where the predictive hold alone leaves 0.12-0.16. At 0.45x
    (``M⁻¹M̂ = 2.2``) the observer's mode grows, alternating in sign (it went to the effort
    limits, 2.3 and 20 rad off): the hold sees that within 65-103 ms, stops cancelling, flags
    ``cancel_stopped`` and tracks as the plain predictive hold does. ``c = 0.5`` (the bound 4)
    holds it without stopping."""
    plain, p, _ = run_demo(name, mass=0.55)
    held, _, ctl = run_demo(name, mass=0.55, **CANCEL)
    assert steady(held, p) <= 2e-3 * steady(plain, p) and not ctl._hold.cancel_stopped
    plain, _, _ = run_demo(name, mass=0.45)
    beyond, _, ctl = run_demo(name, mass=0.45, **CANCEL)
    stopped = [k for k, f in enumerate(beyond.flags) if f.get("cancel_stopped")]
    assert ctl._hold.cancel_stopped and stopped and beyond.t[stopped[0]] < 0.2
    assert all(f.get("cancel_stopped") for f in beyond.flags[stopped[0]:])  # flagged from then on
    assert np.abs(beyond.error[:, :p]).max() < 0.3  # not thrown off
    assert steady(beyond, p) == pytest.approx(steady(plain, p), rel=0.02)
    halved, _, ctl = run_demo(name, mass=0.45, hold_cancel=True, hold_correction=0.5)
    assert steady(halved, p) <= 2e-3 * steady(plain, p) and not ctl._hold.cancel_stopped


def test_cancel_on_noisy_states_is_not_taken_for_a_diverging_observer():
    """Joint-state noise (1e-5 rad, 1e-3 rad/s) makes ``d̂`` change sign every state two times in
    three: 20 s of the Panda 30 % heavier than its model at 1 kHz, ``c`` 1 and 0.2, never stop
    the cancellation (1.3e-4 and 4.4e-4 rad; 0.17 without it)."""
    node, cp, sim, sp = demo("panda_computed_torque")
    for c in (1.0, 0.2):
        plant, x0 = plant_and_x0(sim, sp, 1.3)
        ctl = controller_from_params(node, {**cp, "hold_cancel": True, "hold_correction": c})
        rng = np.random.default_rng(0)
        n = plant.n_x // 2
        run = simulate(plant=plant, controller=ctl, x0=x0, t_final=20.0, dt=1e-3,
                       mode="sampled", control_period=1e-3,
                       measure=lambda t, x: x + np.concatenate([rng.normal(0, 1e-5, n),
                                                                rng.normal(0, 1e-3, n)]))
        assert run.ok and not ctl._hold.cancel_stopped
        assert steady(run, n) < 1e-3


def test_cancel_is_the_same_with_or_without_finish_and_restarts_after_a_gap():
    """``finish()`` (a node's call after publishing) only moves the one-period prediction off
    the round trip: the commands are identical without it. A gap forgets the observer: the
    command after it is the plain law, the one after that the predictive hold's without
    cancellation (no residual yet), then the cancellation again."""
    node, cp, sim, sp = demo("two_link_computed_torque")
    plant, x0 = plant_and_x0(sim, sp, 1.3)
    step = held_input_stepper(plant)
    commands = []
    for call_finish in (True, False):
        ctl = computed_torque_from_params({**cp, **CANCEL, "max_gap": 0.1})
        x, us = x0.copy(), []
        ctl.reset(0.0, x)
        for k in range(50):
            ev = ctl.update(k * 1e-3, x)
            if call_finish:
                ctl.finish()
            us.append(ev.u)
            x = step(k * 1e-3, x, ev.u, 1e-3)
        commands.append(np.array(us))
    np.testing.assert_array_equal(commands[0], commands[1])
    assert ctl.model_correction is not None
    ev = ctl.update(0.5, x)  # a gap
    assert ev.status["hold_fallback"] and ctl.model_correction is None
    np.testing.assert_array_equal(ev.u, ctl.evaluate(0.5, x, ctl.xi).u)
    plain = computed_torque_from_params({**cp, "hold_correction": 1.0, "max_gap": 0.1})
    plain.reset(0.0, x)
    plain.update(0.5, x)
    x = step(0.5, x, ev.u, 1e-3)
    np.testing.assert_allclose(ctl.update(0.501, x).u, plain.update(0.501, x).u, atol=1e-12)
    x = step(0.501, x, ctl.last.u, 1e-3)
    ctl.update(0.502, x)
    assert ctl.model_correction is not None  # measuring again


# -- the general case and the sampled loop's linear model -----------------------------------------
CIRCLE = {"type": "sinusoid", "offset": [0.0, 0.0], "amplitude": [1.0, 1.0],
          "frequency": [0.1, 0.1], "phase": [math.pi / 2, 0.0]}  # the unit circle at 0.63 m/s


@pytest.mark.slow
@pytest.mark.parametrize("model, reference, x0", [
    ("example3", {"type": "sinusoid", "amplitude": [0.8], "frequency": [0.3]}, [0.5, 0.0]),
    # ξ = u1 as a state of the model: a static law
    ("unicycle_compensator", CIRCLE, [1.05, 0.0, math.pi / 2, 0.63]),
    # the same robot extended by the derivation: the controller's ξ is predicted with x
    ("unicycle_singular", CIRCLE, [1.05, 0.0, math.pi / 2])])
def test_the_symbolic_law_holds_predictively(model, reference, x0):
    """The law derived from a model file predicts with the model's f + g u (and its ξ when the
    derivation extended it): at 500 Hz the steady error drops well below zoh's."""
    from fblin_ros.params.model import model_controller_from_params, model_plant_from_params

    section = {"model": f"models/{model}.yaml", "reference": reference}
    e = {}
    for hold in ("zoh", "predictive"):
        ctl = model_controller_from_params({**section, "hold": hold})
        plant = model_plant_from_params({"model": section["model"]})
        run = simulate(plant=plant, controller=ctl, x0=np.array(x0), t_final=6.0, dt=1e-3,
                       mode="sampled", control_period=2e-3, record_every=2)
        assert run.ok, run.message
        z = run.error - linear_error_prediction(ctl.closed_loop_matrix, run.error[0], run.t)
        e[hold] = float(np.abs(z[run.t >= 5.0][:, [sum(ctl.gamma[:i]) for i in
                                                  range(len(ctl.gamma))]]).max())
    print(f"{model}: steady error zoh {e['zoh']:.2e}, predictive {e['predictive']:.2e} "
          f"({e['zoh'] / e['predictive']:.0f}×)")
    assert e["zoh"] >= 20 * e["predictive"]


def test_the_sampled_transition_tends_to_expm_at_the_order_of_its_hold():
    A = GAINS.closed_loop_matrix()
    for mode, order in (("zoh", 2), ("midpoint", 3), ("predictive", 3)):
        d = [np.abs(sampled_transition(A, dt, mode) - scipy.linalg.expm(A * dt)).max()
             for dt in (4e-3, 2e-3)]
        assert order - 0.2 < math.log2(d[0] / d[1]) < order + 0.2, (mode, d)
    # numpy's own expm (no scipy at a node's start-up) against scipy's, to rounding
    np.testing.assert_allclose(sampled_transition(A, 1e-3, "continuous"),
                               scipy.linalg.expm(A * 1e-3), rtol=1e-14, atol=1e-16)
    with pytest.raises(ValueError, match="hold must be one of"):
        sampled_transition(A, 1e-3, "foh")


@pytest.mark.parametrize("hold", HOLD_MODES)
def test_the_sampled_transition_is_the_linear_loop_with_that_hold(hold):
    """On a linear plant the controller's sampled loop is exactly Φ_hold: the first step holds
    the plain law, then Φ_hold(T) with the measured period."""
    law = LinearLaw(GAINS, hold=HoldConfig(hold, correction=0.0))
    x0 = np.array([0.3, -0.2, 0.1, 0.5])
    run = simulate(plant=DoubleIntegrator(2), controller=law, x0=x0, t_final=0.2, dt=1e-3,
                   mode="sampled", control_period=1e-2, record_every=10)
    loop = SampledLoop(GAINS.closed_loop_matrix(), HoldConfig(hold))
    z = [x0]
    for k in range(len(run.t) - 1):
        z.append(loop.transition(1e-2, 1e-2, first=k == 0) @ z[-1])
    np.testing.assert_allclose(run.error, np.array(z), atol=1e-12)


def test_a_controller_section_gives_its_sampled_loop():
    node, cp, _, _ = demo("two_link_computed_torque")
    loop = sampled_loop_from_params(node, {**cp, "hold": "zoh", "telemetry_every": 5}, 2)
    assert loop.hold.mode == "zoh" and loop.telemetry_every == 5
    ctl = computed_torque_from_params(cp)
    np.testing.assert_array_equal(loop.A, ctl.closed_loop_matrix)
    # decimated telemetry: one sample every 5 states is 5 steps of the loop
    np.testing.assert_allclose(loop.transition(5e-3, 1e-3),
                               np.linalg.matrix_power(loop.transition(1e-3, 1e-3), 5))


def test_hold_is_stateful_only_in_the_hold_object():
    """reset() forgets the period and the correction: a second run equals the first."""
    run1, _, ctl = run_demo("two_link_computed_torque", t_final=0.2)
    assert isinstance(ctl._hold, Hold) and ctl.hold_period is not None
    node, cp, sim, sp = demo("two_link_computed_torque")
    plant, x0 = plant_and_x0(sim, sp)
    run2 = simulate(plant=plant, controller=ctl, x0=x0, t_final=0.2, dt=1e-3, mode="sampled")
    np.testing.assert_array_equal(run1.u, run2.u)
