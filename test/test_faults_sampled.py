"""The must-show comparisons of the real-links work without the realtime noise: the two-link computed-torque
loop sampled at 1 kHz, each state passed through the link_faults fault model
(:class:`fblin_ros.faults.LinkFaults`) and acted on when it arrives, ROS-free and deterministic
(seeded): what the controller node does (drop duplicates and out-of-order stamps, predict by the
age with :class:`fblin_ros.laws.delay.DelayCompensator`), in a discrete-event loop whose plant is
integrated on a 0.1 ms grid (a command acts from the grid point after it is computed).

Measured (1 kHz, the demo's gains and sinusoid, the plant started on the reference under the
law's command): clean RMS 1.0e-4 rad with the plain law (zoh), 5.2e-8 with the predictive hold;
10 % drops x1.21 (zoh) and 2.1e-5 rad (predictive: still 5x below the plain law's clean floor); a
2 ms delay 4.0e-4 rad, 4.2e-7 with delay_compensation predict (~950x less); ±1 ms reordering
jitter 2.1e-4 rad with ~170 out-of-order states dropped."""
from __future__ import annotations

import heapq

import numpy as np
import yaml

from conftest import CONFIG
from fblin_ros.faults import FaultConfig, LinkFaults
from fblin_ros.laws.delay import NEW, RESET, DelayCompensator, StampMonitor

DT = 1e-3  # the state period
SUB = 10  # plant steps per period (a command acts from the next 0.1 ms grid point)
T_FINAL = 1.5
WINDOW = (0.5, 1.5)


def controller(hold: str):
    from fblin_ros.params.manipulator import computed_torque_from_params

    doc = yaml.safe_load((CONFIG / "two_link_computed_torque.yaml").read_text())
    return computed_torque_from_params({**doc["computed_torque"]["ros__parameters"],
                                        "hold": hold})


def faulty_loop(faults: FaultConfig | None, hold="predictive", compensate=False, fill_in=0):
    """RMS tracking error [rad] over ``WINDOW`` and the stamp counters (with ``fill_in``: also
    ``fill_ins``, the commands :class:`fblin_ros.laws.fill_in.FillIn` dead-reckoned for states
    that did not come, at their due time + half a period)."""
    from fblin_ros.laws.fill_in import FillIn
    from fblin_ros.integrate import held_input_stepper

    ctl = controller(hold)
    fill = FillIn(ctl, fill_in) if fill_in else None
    last_arrival = None  # substep of the last state (or fill-in) acted on
    plant = ctl.prediction_model()  # the robot = the model
    step = held_input_stepper(plant)
    ref = ctl.reference
    r0 = ref.derivatives(0.0)
    x = np.concatenate([r0[0], r0[1]])  # on the reference: no transient
    link = LinkFaults(faults) if faults is not None else None
    monitor = StampMonitor()
    comp = DelayCompensator(plant, max_age=0.1) if compensate else None
    h = DT / SUB
    n = int(round(T_FINAL / h))
    pending: list = []  # (delivery substep, seq, stamp, state)
    seq = 0
    u = ctl.evaluate(0.0, x, ctl.xi).u  # as if it had been running: no start-up transient
    started = False
    errs = []
    for i in range(n + 1):
        t = i * h
        if i % SUB == 0:  # the robot publishes its state
            e = x[:2] - ref.derivatives(t)[0]
            if WINDOW[0] <= t <= WINDOW[1]:
                errs.append(e)
            d = link.decide(t) if link is not None else None
            if d is None or d.fate == "forward":
                release = t if d is None else d.release
                copies = 1 if d is None else d.copies
                for _ in range(copies):
                    heapq.heappush(pending, (int(np.ceil(release / h - 1e-9)), seq, t,
                                             x.copy()))
                    seq += 1
        while pending and pending[0][0] <= i:  # the controller acts on what arrives now
            _, _, stamp, xs = heapq.heappop(pending)
            kind = monitor.classify(stamp)
            if kind not in (NEW, RESET):
                continue
            age = t - stamp
            monitor.accept(stamp, age)
            if not started:
                ctl.reset(stamp, xs)
                started = True
            tc, xc = stamp, xs
            if comp is not None and comp.horizon(age):
                xc = comp.predict(stamp, xs, ctl.xi, age)
                tc = stamp + age
            ev = ctl.update(tc, xc)
            u = ev.u
            if fill is not None:
                fill.observe(tc, xc, ctl.xi, ev)
                last_arrival = i
            if comp is not None:
                comp.record(t, u)
        if fill is not None and last_arrival is not None:
            wait = fill.delay()
            if wait is not None and i >= last_arrival + int(round(wait / h)):
                u = fill.step(ctl).u  # no state came: the law on the predicted one
                last_arrival = i
        if i < n:
            x = step(t, x, u, h)
    e = np.array(errs)
    counts = dict(monitor.counts)
    if fill is not None:
        counts["fill_ins"] = fill.total
    return float(np.sqrt(np.mean(e ** 2))), counts


def test_ten_percent_drops(capsys):
    """With the plain law (zoh, the O(T) floor) drops cost what the longer mean interval costs,
    RMS x1.2; the predictive hold cannot know a state will be lost (the robot holds its command
    twice as long), so its 1e-8 floor rises to ~1e-5 — still below the plain law's clean one."""
    zoh, _ = faulty_loop(None, "zoh")
    zoh_drops, _ = faulty_loop(FaultConfig(drop=0.1, seed=1), "zoh")
    pred, _ = faulty_loop(None)
    pred_drops, _ = faulty_loop(FaultConfig(drop=0.1, seed=1))
    with capsys.disabled():
        print(f"\nzoh: clean RMS {zoh:.3g} rad, 10 % drops {zoh_drops:.3g} rad "
              f"(x{zoh_drops / zoh:.2f}); predictive: clean {pred:.3g}, drops {pred_drops:.3g}")
    assert 1.05 * zoh < zoh_drops < 1.35 * zoh
    assert pred_drops < zoh


def test_a_two_ms_delay_is_stable_and_predicting_it_away_restores_the_tracking(capsys):
    clean, _ = faulty_loop(None)
    late, _ = faulty_loop(FaultConfig(delay=0.002))
    pred, _ = faulty_loop(FaultConfig(delay=0.002), compensate=True)
    with capsys.disabled():
        print(f"\nclean RMS {clean:.3g} rad, 2 ms delay {late:.3g} rad, with predict "
              f"{pred:.3g} rad")
    assert late < 1e-3  # stable, 2e-4 rad
    # the prediction takes 99 % of the delay's error away; what is left (1e-6) is the
    # prediction's own (the command grid, RK2 steps), far below a realtime run's noise
    assert pred < 0.02 * late


def test_a_reordering_jitter_is_stable_and_out_of_order_states_are_dropped(capsys):
    clean, _ = faulty_loop(None)
    jit, counts = faulty_loop(FaultConfig(delay=0.001, jitter=0.001, jitter_reorders=True,
                                          seed=2))
    with capsys.disabled():
        print(f"\nclean RMS {clean:.3g} rad, jitter ±1 ms {jit:.3g} rad, "
              f"{counts['out_of_order']} out-of-order states dropped")
    assert jit < 1e-3 and counts["out_of_order"] > 100


def test_dead_reckoned_commands_make_lost_states_nearly_free(capsys):
    """fill_in (fblin_ros.laws.fill_in): a state not come 1.1 periods after the last one is
    answered with the law on the model's prediction of it (the robot = the model here: the
    prediction is the true state). 10 % drops with the plain law (zoh): x1.21 -> within 1.2x of
    the clean run (measured x1.02). With the predictive hold the loss shrinks 11x (2.1e-5
    -> 1.9e-6 rad) but stays far above its 5e-8 floor: in this loop a command acts from when it
    is computed, so for the first tenth of the lost period (until the fill-in, 1.1 periods after
    the last state) the old command still acts — a realtime sim, which applies the newest
    command at its tick to the whole period, takes the fill-in for all of it."""
    clean, c0 = faulty_loop(None)
    drops, _ = faulty_loop(FaultConfig(drop=0.1, seed=1))
    filled, counts = faulty_loop(FaultConfig(drop=0.1, seed=1), fill_in=3)
    zoh, _ = faulty_loop(None, "zoh")
    zoh_filled, _ = faulty_loop(FaultConfig(drop=0.1, seed=1), "zoh", fill_in=3)
    clean_filled, c1 = faulty_loop(None, fill_in=3)
    with capsys.disabled():
        print(f"\nfill-in, 10 % drops: predictive {drops:.3g} -> {filled:.3g} rad (clean "
              f"{clean:.3g}, x{filled / clean:.2f}), {counts['fill_ins']} fill-ins; zoh clean "
              f"{zoh:.3g}, drops filled {zoh_filled:.3g} (x{zoh_filled / zoh:.2f})")
    assert c1["fill_ins"] == 0 and clean_filled == clean  # a clean link is never filled
    assert 50 < counts["fill_ins"] < 250  # ~10 % of 1500 states
    assert zoh_filled <= 1.2 * zoh
    assert filled <= 0.5 * drops
