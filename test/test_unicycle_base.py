"""The unicycle behind a lagged base: plant, the relative-degree-3 law, its gains, limits, noise.

Every closed loop here is sim.py's sampled loop at the shipped control period (odometry at
100 Hz) and is scored on the *true* position error (the plant's state, not the noisy
measurement) over the second half of the run.
"""
from __future__ import annotations

import math

import numpy as np
import pytest

from fblin_ros.laws.gains import ChainGains, GainError
from fblin_ros.laws.hold import HoldConfig
from fblin_ros.laws.sampled_loop import check_sampled_loop, sampled_loop_of
from fblin_ros.laws.unicycle_base import (InfeasibleReference, LaggedUnicycleController,
                                          check_reference, observer_error_matrix,
                                          observer_gains, reference_demand,
                                          sampled_observer_radius)
from fblin_ros.plants.unicycle_base import BaseResponse, LaggedUnicycle
from fblin_ros.references.planar import Circle, FigureEight
from fblin_ros.sim import linear_error_prediction, simulate

PERIOD = 0.01  # the shipped odometry period (config/unicycle.yaml publish_period)
X0 = np.array([0.0, 0.5, 0.8, 0.0, 0.0])  # the shipped initial pose, the base at rest
TAU = 0.1
LIMITED = dict(max_speed=1.0, max_turn_rate=3.0, max_accel=1.0, max_angular_accel=3.0)


def references():
    # the shipped figure-eight (a = b = 2 m, ω = 0.3 rad/s) and the default circle (1 m, 0.5 m/s)
    return {"figure_eight": FigureEight(order=3), "circle": Circle(order=3)}


def run_loop(reference, plant_base, controller_base, *, noise=0.0, t_final=None, x0=X0,
             seed=1, **kwargs):
    """``(run, controller, true error (n, 2))`` of the sampled loop; ``noise`` [m] is the
    standard deviation of the measured position (the odometry's pose)."""
    hold = HoldConfig("predictive", correction=0.0 if noise else 0.2)
    ctrl = LaggedUnicycleController(reference, base=controller_base, hold=hold, **kwargs)
    rng = np.random.default_rng(seed)

    def measure(t, x):
        y = x.copy()
        y[:2] += rng.normal(0.0, noise, 2)
        return y

    if t_final is None:
        t_final = 21.0  # one period of the shipped figure-eight, 1.7 of the circle
    run = simulate(plant=LaggedUnicycle(plant_base), controller=ctrl, x0=x0, t_final=t_final,
                   dt=0.005, mode="sampled", control_period=PERIOD,
                   measure=measure if noise else None)
    assert run.ok, run.message
    yd = np.array([reference.derivatives(t)[0] for t in run.t])
    return run, ctrl, run.x[:, :2] - yd


def late_rms(run, err) -> float:
    late = run.t >= 0.5 * run.t[-1]
    return float(np.sqrt(np.mean(np.sum(err[late] ** 2, axis=1))))


# -- the plant ----------------------------------------------------------------------------------
def test_base_answers_a_step_first_order_and_within_its_limits():
    base = BaseResponse(tau_v=0.1, tau_w=0.2)
    plant = LaggedUnicycle(base)
    x = np.zeros(5)
    from fblin_ros.integrate import held_input_stepper

    step = held_input_stepper(plant)
    for _ in range(300):
        x = step(0.0, x, np.array([1.0, 2.0]), 1e-3)
    assert x[3] == pytest.approx(1.0 - math.exp(-0.3 / 0.1), abs=1e-9)
    assert x[4] == pytest.approx(2.0 * (1.0 - math.exp(-0.3 / 0.2)), abs=1e-9)
    # the acceleration limit makes it a ramp; the speed scale (wheel radius) the steady speed
    limited = LaggedUnicycle(BaseResponse(tau_v=0.1, max_accel=1.0, speed_scale=1.05))
    assert limited.dynamics(0.0, np.zeros(5), np.array([1.0, 0.0]))[3] == 1.0
    steady = np.array([0.0, 0.0, 0.0, 1.05, 0.0])
    assert limited.dynamics(0.0, steady, np.array([1.0, 0.0]))[3] == pytest.approx(0.0)
    with pytest.raises(ValueError, match="tau_v must be a finite number > 0"):
        BaseResponse(tau_v=0.0)


# -- the law is the designed chain ----------------------------------------------------------------
def test_continuous_loop_error_is_the_third_order_chain():
    """On its own model, from an offset on the trajectory, the error ``(e, ė, ë)`` is
    ``expm(A t) z0`` to integrator precision (the observer's error stays zero)."""
    ref = FigureEight(order=3)
    base = BaseResponse(TAU, TAU)
    ctrl = LaggedUnicycleController(ref, base=base, hold="zoh")
    d = ref.derivatives(0.0)
    vx, vy, ax, ay = d[1, 0], d[1, 1], d[2, 0], d[2, 1]
    sp = math.hypot(vx, vy)
    x0 = np.array([0.05, -0.03, math.atan2(vy, vx) + 0.05, sp + 0.02, (vx * ay - ax * vy) / sp**2])
    run = simulate(plant=LaggedUnicycle(base), controller=ctrl, x0=x0, t_final=3.0, dt=1e-3)
    assert run.ok
    predicted = linear_error_prediction(ctrl.closed_loop_matrix, run.error[0], run.t)
    assert np.abs(run.error - predicted).max() < 1e-8
    assert np.abs(run.error[0]).max() > 1e-2  # a real transient, not a zero error


@pytest.mark.parametrize("name", ["figure_eight", "circle"])
def test_tau_known_tracks_to_1e_4(name):
    ref = references()[name]
    base = BaseResponse(TAU, TAU)
    run, _, err = run_loop(ref, base, base)
    assert late_rms(run, err) <= 1e-4


def test_the_kinematic_law_through_the_lag_misses_by_far():
    """The bound is not trivial: the kinematic law (45)–(47) driving the same lagged base (its
    pose alone fed back) misses by more than 1e-3 m."""
    from fblin_ros.laws.unicycle import UnicycleController

    ref = FigureEight()

    class PoseOnly(UnicycleController):  # the kinematic law sees the pose of the 5-state
        def update(self, t, x):
            return super().update(t, x[:3])

        def reset(self, t0, x0):
            super().reset(t0, x0[:3])

    run = simulate(plant=LaggedUnicycle(BaseResponse(TAU, TAU)), controller=PoseOnly(ref),
                   x0=X0, t_final=21.0, dt=0.005, mode="sampled", control_period=PERIOD)
    yd = np.array([ref.derivatives(t)[0] for t in run.t])
    assert run.ok and late_rms(run, run.x[:, :2] - yd) > 1e-3


# -- gains: Hurwitz, continuous and sampled -----------------------------------------------------
def test_gains_are_checked_continuous_and_sampled():
    ctrl = LaggedUnicycleController(FigureEight(order=3))
    check = check_sampled_loop(sampled_loop_of(ctrl), [PERIOD])
    assert check.holds, check.describe()
    assert np.all(np.linalg.eigvals(ctrl.closed_loop_matrix).real < 0)
    with pytest.raises(GainError, match="not Hurwitz"):
        ChainGains(np.array([[1.0, -1.0, 3.0], [1.0, 1.0, 3.0]]))
    with pytest.raises(GainError, match="third-order chains"):
        LaggedUnicycleController(FigureEight(order=3), ChainGains.from_poles([-1, -1], 2))
    # a chain too fast for 100 Hz is found by the sampled check
    fast = LaggedUnicycleController(FigureEight(order=3),
                                    ChainGains.from_poles([-150.0] * 3, 2), hold="zoh")
    assert not check_sampled_loop(sampled_loop_of(fast), [PERIOD]).holds
    # the observer: s^3 + l0 s^2 + l1 s + l2 with the poles asked for, and its Euler map
    L = observer_gains((-20.0, -20.0, -20.0))
    assert L == pytest.approx((60.0, 1200.0, 8000.0))
    assert np.sort(np.linalg.eigvals(observer_error_matrix(L)).real) == pytest.approx(
        [-20.0] * 3, abs=1e-3)
    assert sampled_observer_radius(L, PERIOD) < 1.0
    assert sampled_observer_radius(observer_gains((-250.0,) * 3), PERIOD) > 1.0
    with pytest.raises(GainError, match="not Hurwitz"):
        observer_gains((-20.0, 5.0))


def test_reference_needs_order_3():
    with pytest.raises(ValueError, match="order 3"):
        LaggedUnicycleController(FigureEight())


# -- mis-set lag, limits, noise ---------------------------------------------------------------
@pytest.mark.parametrize("tau_set", [0.07, 0.13])
@pytest.mark.parametrize("name", ["figure_eight", "circle"])
def test_misset_tau_limits_and_noise_track_to_1e_3(name, tau_set):
    ref = references()[name]
    plant = BaseResponse(TAU, TAU, **LIMITED)
    model = BaseResponse(tau_set, tau_set, **LIMITED)
    run, ctrl, err = run_loop(ref, plant, model, noise=0.002)
    assert late_rms(run, err) <= 1e-3
    late = run.t >= 0.5 * run.t[-1]
    # the start saturates (at rest, 0.5 m off), the late half never does: no wind-up
    assert any(f.get("saturated") for f in run.flags[:100])
    assert not any(f.get("saturated") or f.get("accel_limited")
                   for f, keep in zip(run.flags, late) if keep)
    assert np.abs(run.xi[:, 0]).max() <= plant.max_accel + 1e-12
    assert np.abs(run.x[:, 3]).max() <= plant.max_speed


@pytest.mark.parametrize("x0", [(1.5, -1.0, math.pi), (0.0, 0.0, math.pi), (-1.0, 1.0, -2.0)],
                         ids=["2m-off-backwards", "facing-away", "off-and-turned"])
def test_no_wind_up_after_a_long_saturated_start(x0):
    """From rest far off or facing away, with τ 30 % short, the limits and the noise: the
    command saturates for seconds, then never again, and the loop settles as from a near start.
    The observer is told what the base could give for the command sent, so it takes no
    saturation for a disturbance (without that its estimates reached 1e3 and the loop was lost)."""
    plant = BaseResponse(TAU, TAU, **LIMITED)
    model = BaseResponse(0.07, 0.07, **LIMITED)
    run, ctrl, err = run_loop(FigureEight(order=3), plant, model, noise=0.002,
                              x0=np.array([*x0, 0.0, 0.0]))
    sat = np.array([bool(f.get("saturated") or f.get("accel_limited")) for f in run.flags])
    assert sat[:100].any()  # a saturated start
    assert run.t[sat].max() < 8.0  # ... that ends
    assert late_rms(run, err) <= 1e-3
    assert np.abs(run.xi[:, 1:]).max() < 10.0  # v̂, d̂, ŵ: no wind-up


def test_observer_is_what_rejects_the_misset_lag():
    """Without the disturbance estimate the same case misses the bound by far."""
    ref = FigureEight(order=3)
    plant = BaseResponse(TAU, TAU, **LIMITED)
    model = BaseResponse(0.07, 0.07, **LIMITED)
    run, _, err = run_loop(ref, plant, model, noise=0.002, observer_poles=None)
    assert late_rms(run, err) > 3e-3


def test_wheel_radius_error_is_rejected():
    """A 5 % wheel-radius error: the base gives 1.05 of the speed asked for."""
    ref = FigureEight(order=3)
    plant = BaseResponse(TAU, TAU, speed_scale=1.05, turn_scale=0.97, **LIMITED)
    model = BaseResponse(TAU, TAU, **LIMITED)
    run, ctrl, err = run_loop(ref, plant, model)
    assert late_rms(run, err) <= 1e-3
    run0, _, err0 = run_loop(ref, plant, model, observer_poles=None)
    assert late_rms(run0, err0) > 10 * late_rms(run, err)


@pytest.mark.xfail(strict=True, reason="a base that gives 10 % less speed than asked "
                   "(speed_scale 0.9) leaves 4.4e-3 m on the figure-eight with the 1 m/s, "
                   "3 rad/s, 1 m/s², 3 rad/s² limits (7e-4 m without them, the continuous loop "
                   "alike); faster or higher-order observer poles change nothing; not yet "
                   "understood (1.05 leaves 3.1e-4 m)")
def test_a_base_slower_than_asked_by_10_percent():
    plant = BaseResponse(TAU, TAU, speed_scale=0.9, **LIMITED)
    run, _, err = run_loop(FigureEight(order=3), plant, BaseResponse(TAU, TAU, **LIMITED))
    assert late_rms(run, err) <= 1e-3


def test_without_measured_twist_the_law_integrates_its_model():
    """A base reporting no twist (zeros): the law uses its own ``v̂, ŵ``."""
    ref = FigureEight(order=3)
    base = BaseResponse(TAU, TAU)
    ctrl = LaggedUnicycleController(ref, base=base, measured_twist=False)
    assert ctrl.n_xi == 3 and ctrl.observer is None
    run = simulate(plant=LaggedUnicycle(base), controller=ctrl, x0=X0, t_final=21.0, dt=0.005,
                   mode="sampled", control_period=PERIOD,
                   measure=lambda t, x: np.concatenate([x[:3], [0.0, 0.0]]))
    assert run.ok
    yd = np.array([ref.derivatives(t)[0] for t in run.t])
    assert late_rms(run, run.x[:, :2] - yd) <= 1e-4


def test_noise_gains_are_the_law_s_own_and_do_not_differentiate_the_pose():
    """On the circle (``a = 0``), on the trajectory: ``∂v_cmd/∂v = 1``, ``∂w_cmd/∂w =
    1 − τ_w k2``, ``∂w_cmd/∂(n·y) = −τ_w k0/v``, and ``v_cmd`` does not see the pose at all."""
    ref = Circle(order=3)
    ctrl = LaggedUnicycleController(ref, base=BaseResponse(TAU, TAU), hold="zoh")
    d = ref.derivatives(0.0)
    v = math.hypot(*d[1])
    th = math.atan2(d[1, 1], d[1, 0])
    x = np.array([d[0, 0], d[0, 1], th, v, ref.omega])
    ctrl.reset(0.0, x)
    J = ctrl.noise_gains(0.0, x)
    k0, k1, k2 = ctrl.gains.k[0]
    assert J[0, 3] == pytest.approx(1.0, abs=1e-6)
    assert np.abs(J[0, :3]).max() < 1e-6  # the pose reaches v_cmd only through ξ
    assert J[1, 4] == pytest.approx(1.0 - TAU * k2, abs=1e-6)
    normal = np.array([-math.sin(th), math.cos(th)])
    assert J[1, :2] @ normal == pytest.approx(-TAU * k0 / v, rel=1e-5)
    # the yaw: −τ_w (k1 + the rotation of ν and ë by the heading) — k1 dominates
    assert J[1, 2] == pytest.approx(-TAU * k1, rel=0.5)


# -- the reference checked at start-up ---------------------------------------------------------
def test_reference_the_base_cannot_follow_is_refused_naming_the_limit():
    base = BaseResponse(TAU, TAU, **LIMITED)
    demand = check_reference(FigureEight(order=3), base, 0.0, 21.0)
    assert demand.speed[0] == pytest.approx(0.3 * math.hypot(2.0, 2.0), rel=1e-3)
    fast = FigureEight(omega=0.9, order=3)  # accel 9 × the shipped one: 2.1 m/s²
    with pytest.raises(InfeasibleReference, match=r"max_accel = 1 m/s² \(linear.x.max_"
                                                  r"acceleration\)") as info:
        check_reference(fast, BaseResponse(TAU, TAU, max_speed=5.0, max_turn_rate=30.0,
                                           max_accel=1.0, max_angular_accel=30.0), 0.0, 10.0)
    assert info.value.limit == "max_accel" and info.value.value > 1.0
    with pytest.raises(InfeasibleReference, match="max_speed"):
        check_reference(Circle(radius=2.0, omega=0.6, order=3), base, 0.0, 10.0)
    with pytest.raises(InfeasibleReference, match="max_angular_accel"):
        check_reference(FigureEight(omega=0.9, order=3),
                        BaseResponse(TAU, TAU, max_speed=5.0, max_turn_rate=30.0,
                                     max_accel=10.0, max_angular_accel=3.0), 0.0, 10.0)
    low = reference_demand(FigureEight(order=3), 0.0, 21.0).min_speed[0]
    with pytest.raises(InfeasibleReference, match="v_min"):
        check_reference(FigureEight(order=3), base, 0.0, 21.0, v_min=low + 0.01)


# -- τ identified from a recorded bag ----------------------------------------------------------
def _record_run(path, plant_base, run_seconds=21.0, noise=0.0, seed=3):
    """A tracking run from rest (the law with a wrong τ guess) written as MCAP: /odom with the
    twist as the base reports it (plus ``noise`` on the twist), /cmd_vel as commanded."""
    from nav_msgs.msg import Odometry
    from geometry_msgs.msg import Twist

    from fblin_ros.bag.writer import BagWriter
    from fblin_ros.ros.bag_io import serialize

    ref = FigureEight(order=3)
    run, _, _ = run_loop(ref, plant_base, BaseResponse(0.05, 0.05, **LIMITED),
                         t_final=run_seconds)
    rng = np.random.default_rng(seed)
    every = int(round(PERIOD / (run.t[1] - run.t[0])))
    with BagWriter(path) as w:
        w.add_topic("/odom", "nav_msgs/msg/Odometry")
        w.add_topic("/cmd_vel", "geometry_msgs/msg/Twist")
        for k in range(0, run.t.size, every):
            ns = int(round(run.t[k] * 1e9))
            odom = Odometry()
            odom.header.stamp.sec, odom.header.stamp.nanosec = divmod(ns, 10**9)
            odom.pose.pose.position.x, odom.pose.pose.position.y = run.x[k, :2]
            odom.twist.twist.linear.x = run.x[k, 3] + rng.normal(0.0, noise)
            odom.twist.twist.angular.z = run.x[k, 4] + rng.normal(0.0, noise)
            w.write("/odom", serialize(odom), ns)
            cmd = Twist()
            cmd.linear.x, cmd.angular.z = (float(q) for q in run.u[k])
            w.write("/cmd_vel", serialize(cmd), ns + 200_000)  # the answer, 0.2 ms later
    return run


@pytest.mark.parametrize("tau_v, tau_w, noise", [(0.1, 0.1, 0.0), (0.18, 0.06, 1e-3)])
def test_base_time_constants_identified_from_a_bag(tmp_path, tau_v, tau_w, noise):
    from fblin_ros.bag.base_identify import fit_base_time_constants

    plant = BaseResponse(tau_v, tau_w, max_accel=1.0, max_angular_accel=3.0, speed_scale=1.03,
                         max_speed=1.0, max_turn_rate=3.0)
    _record_run(tmp_path / "run", plant, noise=noise)
    fit = fit_base_time_constants(tmp_path / "run", max_accel=1.0, max_angular_accel=3.0)
    assert fit.linear.tau == pytest.approx(tau_v, rel=0.05), fit.describe()
    assert fit.angular.tau == pytest.approx(tau_w, rel=0.05), fit.describe()
    assert fit.linear.scale == pytest.approx(1.03, rel=0.01)
    assert fit.period == pytest.approx(PERIOD)


def test_identification_command_line_writes_the_base_parameters(tmp_path):
    import subprocess
    import sys

    import yaml

    _record_run(tmp_path / "run", BaseResponse(0.12, 0.08, **LIMITED), run_seconds=8.0)
    out = tmp_path / "base.yaml"
    proc = subprocess.run([sys.executable, "-m", "fblin_ros.bag.base_identify",
                           str(tmp_path / "run"), "--max-accel", "1", "--max-angular-accel",
                           "3", "-o", str(out)], capture_output=True, text=True, timeout=120)
    assert proc.returncode == 0, proc.stdout + proc.stderr
    base = yaml.safe_load(out.read_text())["unicycle_controller"]["ros__parameters"]["base"]
    assert base["tau_v"] == pytest.approx(0.12, rel=0.05)
    assert base["tau_w"] == pytest.approx(0.08, rel=0.05)
    # the same through `fblin identify BAG --base`
    from fblin_ros import cli

    out2 = tmp_path / "base2.yaml"
    assert cli.main(["identify", str(tmp_path / "run"), "--base", "--max-accel", "1",
                     "--max-angular-accel", "3", "-o", str(out2)]) == 0
    assert yaml.safe_load(out2.read_text()) == yaml.safe_load(out.read_text())
    bad = subprocess.run([sys.executable, "-m", "fblin_ros.bag.base_identify",
                          str(tmp_path / "nowhere")], capture_output=True, text=True, timeout=120)
    assert bad.returncode == 2 and "cannot read the bag" in bad.stdout


def test_identification_refuses_a_bag_without_what_it_needs(tmp_path):
    from fblin_ros.bag.base_identify import BaseIdentificationError, fit_base_time_constants
    from fblin_ros.bag.writer import BagWriter

    with BagWriter(tmp_path / "bare") as w:
        w.add_topic("/odom", "nav_msgs/msg/Odometry")
    with pytest.raises(BaseIdentificationError, match="no topic /cmd_vel"):
        fit_base_time_constants(tmp_path / "bare")


# -- the params builders ------------------------------------------------------------------------
def test_builders_pick_the_lagged_base_and_refuse_what_it_cannot_run():
    from fblin_ros.params.unicycle import (unicycle_from_params, unicycle_initial_state,
                                           unicycle_plant_from_params)

    ctrl = unicycle_from_params({"base": {"tau_v": 0.1, "tau_w": 0.15, "max_accel": 1.0},
                                 "control_period": 0.01})
    assert isinstance(ctrl, LaggedUnicycleController)
    assert (ctrl.base.tau_v, ctrl.base.tau_w, ctrl.base.max_accel) == (0.1, 0.15, 1.0)
    assert ctrl.compensator_names == ("a", "v_hat", "d0_v", "d1_v", "w_hat", "d0_w", "d1_w")
    assert not isinstance(unicycle_from_params({}), LaggedUnicycleController)
    with pytest.raises(ValueError, match="singular"):
        unicycle_from_params({"base": {"tau_v": 0.1}, "reference": {"type": "stop_and_restart"}})
    with pytest.raises(GainError, match=r"observer_poles refused.*200 1/s"):
        unicycle_from_params({"base": {"tau_v": 0.1, "observer_poles": [-250.0] * 3},
                              "control_period": 0.01})
    with pytest.raises(InfeasibleReference, match="max_angular_accel"):
        unicycle_from_params({"base": {"tau_v": 0.1, "max_angular_accel": 0.5},
                              "max_turn_rate": 3.0})
    plant = unicycle_plant_from_params({"base": {"tau_v": 0.2, "speed_scale": 1.05},
                                        "max_accel": 1.0})
    assert isinstance(plant, LaggedUnicycle)
    assert (plant.response.tau_v, plant.response.tau_w) == (0.2, 0.2)
    assert plant.response.speed_scale == 1.05 and plant.response.max_accel == 1.0
    x0 = unicycle_initial_state({"initial_pose": [1.0, 2.0, 0.5], "base": {"tau_v": 0.2}})
    assert x0.tolist() == [1.0, 2.0, 0.5, 0.0, 0.0]
