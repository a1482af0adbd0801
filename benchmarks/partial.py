"""Partial feedback linearization: law cost, closed-loop exactness, zero dynamics, swing-up.

Baseline measured in the same run: the model terms and reference every PFL evaluate needs
(``M(q)``, ``h + φ``, ``y_d^(k)``); the law's own cost (block elimination (15)–(17) or the
pseudo-inverse (26)–(28), gains, saturation, status) is the difference, target ≤ 20 µs. Also: the
continuous loop's error within 1e-6·|z0| of ``expm(A t) z0``; the swing-up caught within 5 s.
"""
from __future__ import annotations

import time

import numpy as np

from benchmarks import Row, hold_rows, interleaved, time_call


def law_rows() -> list[Row]:
    from fblin_ros.laws.computed_torque import ComputedTorqueController, joint_gains
    from fblin_ros.reports.zero_dynamics import DEMOS, load_demo
    from fblin_ros.references.joint import JointSinusoid

    acro = load_demo("acrobot_collocated")
    x = acro.x0 + 0.01
    ct = ComputedTorqueController(acro.controller.model, JointSinusoid([0.0, 0.0], [0.3], [0.4]),
                                  joint_gains(n=2, kp=25.0, kd=10.0))
    rows = [Row("2-link computed torque evaluate (context)",
                time_call(lambda: ct.evaluate(0.3, x, np.zeros(0))) * 1e6, "µs")]
    for name in DEMOS:
        demo = load_demo(name)
        c = demo.controller
        xs = demo.x0 + 0.01
        q, v = xs[:c.n], xs[c.n:]
        model, ref = c.model, c.reference

        def inputs():  # what any PFL evaluate must compute: M(q), h + φ, y_d^(k)
            model.mass_matrix(q)
            model.bias(q, v)
            ref.derivatives(0.3)

        e0 = np.zeros(0)
        med = interleaved({"base": inputs, "law": lambda: c.evaluate(0.3, xs, e0),
                            "arrays": lambda: c.evaluate_arrays(0.3, xs, e0)})
        base, t, t_arrays = med["base"], med["law"], med["arrays"]
        rows.append(Row(f"{name}: M, h + φ, reference (baseline)", base * 1e6, "µs"))
        rows.append(Row(f"{name}: PFL evaluate ({c.mode})", t * 1e6, "µs"))
        rows.append(Row(f"{name}: the law's own cost (evaluate − baseline)", (t - base) * 1e6,
                        "µs", target=20.0, note=f"on arrays (its twin, the law before issue "
                        f"12's float path): {(t_arrays - base) * 1e6:.1f} µs"))
    return rows


def cycle_rows() -> list[Row]:
    """The control cycle of the acrobot and the non-collocated cart-pole with each hold (1 kHz:
    a tenth of the period is 100 µs)."""
    from fblin_ros.reports.zero_dynamics import load_demo
    from fblin_ros.sim import simulate

    def make(name, hold):
        ctl = load_demo(name).controller
        ctl.configure_hold(hold)
        return ctl

    rows = []
    for name in ("acrobot_collocated", "cart_pole_noncollocated"):
        demo = load_demo(name)
        run = simulate(plant=demo.plant, controller=demo.controller, x0=demo.x0, t_final=1.0,
                       dt=demo.dt, mode="sampled")
        rows += hold_rows(name, lambda hold, name=name: make(name, hold), run.t, run.x,
                          budget=100.0)
    return rows


def loop_rows() -> list[Row]:
    from fblin_ros.reports.zero_dynamics import DEMOS, load_demo
    from fblin_ros.sim import linear_error_prediction, simulate

    rows = []
    for name in DEMOS:
        demo = load_demo(name)
        t0 = time.perf_counter()
        run = simulate(plant=demo.plant, controller=demo.controller, x0=demo.x0,
                       t_final=demo.duration, dt=demo.dt)
        wall = time.perf_counter() - t0
        z0 = run.error[0]
        pred = linear_error_prediction(demo.controller.closed_loop_matrix, z0, run.t)
        dev = np.max(np.linalg.norm(run.error - pred, axis=1)) / np.linalg.norm(z0)
        rows.append(Row(f"{name}: max |z − expm(A t) z0| / |z0| (continuous)", dev, "",
                        target=1e-6))
        rows.append(Row(f"{name}: continuous closed loop, RK4 at 1 kHz", demo.duration / wall,
                        "× real time", better="higher"))
    return rows


def zero_dynamics_rows() -> list[Row]:
    from fblin_ros.reports.zero_dynamics import DEMOS, load_demo

    rows = []
    for name in DEMOS:
        demo = load_demo(name)
        t = time_call(demo.analyze, repeat=3, min_time=0.02)
        _, a = demo.analyze()
        rows.append(Row(f"{name}: zero-dynamics analysis ({a.verdict.value})", t * 1e3, "ms"))
    return rows


def swingup_rows() -> list[Row]:
    from fblin_ros.reports.swingup import swing_up

    t0 = time.perf_counter()
    res = swing_up(t_final=12.0, dt=1e-3)
    wall = time.perf_counter() - t0
    return [
        Row("acrobot swing-up: LQR balance from (hanging at rest)",
            res.caught if res.caught is not None else float("inf"), "s", target=5.0),
        Row("acrobot swing-up: |x̃| < 0.01 from", res.upright if res.upright is not None
            else float("inf"), "s", note=f"held {res.held_for():.1f} s"),
        Row("acrobot swing-up: max |u| / torque limit", res.max_effort / res.torque_limit, "",
            target=1.0),
        Row("acrobot swing-up: simulation speed", 12.0 / wall, "× real time", better="higher"),
    ]


def run() -> list[Row]:
    return law_rows() + cycle_rows() + loop_rows() + zero_dynamics_rows() + swingup_rows()
