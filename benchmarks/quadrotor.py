"""Quadrotor figures for ``make bench``: the law (Q51)–(Q57) per call against rotorpy's
SE3Control measured in the same run, and the headless loops.

Target: the law per call ≤ 0.05× rotorpy's ``SE3Control.update`` measured here (when
rotorpy is installed; it is a test dependency), else ≤ 10 µs. The two calls are timed
interleaved (law, SE3, law, SE3, …; best of the rounds) so a loaded machine slows both alike.
"""
from __future__ import annotations

import math

import numpy as np

from benchmarks import Row, headless_rows, rotorpy_se3, time_call


def run() -> list[Row]:
    from fblin_ros.laws.quadrotor import (QuadrotorController, observer_gains, quadrotor_dfl,
                                          quadrotor_dfl_scalar, quadrotor_gains)
    from fblin_ros.laws.quadrotor_flatness import flat_state
    from fblin_ros.plants.quadrotor import Quadrotor, QuadrotorParams
    from fblin_ros.references.quadrotor_refs import figure_eight

    p = QuadrotorParams()
    gains = quadrotor_gains()
    ref = figure_eight(yaw_mode="rate", yaw_rate=0.2)
    ctl = QuadrotorController(p, gains, ref)
    fs = ctl.feedforward(1.0)
    x = fs.x + np.array([0.1, -0.05, 0.02, 0.0, 0.1, -0.1, 0.01, -0.02, 0.03, 0.0,
                         0.1, -0.1, 0.05])
    xi = fs.xi + np.array([0.3, 0.1])
    yd = ref.derivatives(1.0)
    xl, xil, ydl = x.tolist(), xi.tolist(), yd.ravel().tolist()
    kl = ctl._k
    J, Ji, m, g, tmin, r33 = ctl._J, ctl._Ji, p.m, p.g, ctl.thrust_min, ctl._r33_min

    def law():
        return quadrotor_dfl_scalar(xl, xil, ydl, kl, m, J, Ji, g, tmin, r33)

    se3 = rotorpy_se3()
    t_law, t_se3 = math.inf, math.inf
    for _ in range(5):                          # interleaved rounds, best of each
        t_law = min(t_law, time_call(law))
        if se3 is not None:
            t_se3 = min(t_se3, time_call(se3))
    t_numpy = time_call(lambda: quadrotor_dfl(x, xi, yd, gains, p))
    # the law in the real air: rotor drag (Q51d)-(Q53d) and the ramp disturbance observer (QD)
    from dataclasses import replace

    p_air = replace(p, drag=(0.25, 0.25, 0.18))
    ctl_air = QuadrotorController(p_air, gains, ref, observer=observer_gains((-12, -15, -18)))
    xi_air = np.concatenate([xi, x[3:6], np.zeros(6)])
    t_air = time_call(lambda: ctl_air.evaluate(1.0, x, xi_air))
    t_eval = time_call(lambda: ctl.evaluate(1.0, x, xi))
    t_ref = time_call(lambda: ref.derivatives(1.0))
    t_flat = time_call(lambda: flat_state(yd, p))
    rows = []
    if se3 is not None:
        rows.append(Row("quadrotor law (Q51)-(Q57), math scalars / SE3Control", t_law / t_se3,
                        "x", 0.05, note=f"law {t_law * 1e6:.2f} µs, rotorpy SE3Control.update "
                        f"{t_se3 * 1e6:.0f} µs in the same run"))
    rows += [
        Row("quadrotor law (Q51)-(Q57), math scalars", t_law * 1e6, "µs",
            None if se3 is not None else 10.0,
            note="" if se3 is not None else "rotorpy not installed: the absolute target"),
        Row("rotorpy SE3Control.update, Crazyflie (baseline)", t_se3 * 1e6, "µs", None,
            note="pip install rotorpy to measure" if se3 is None else "the yardstick"),
        Row("quadrotor law, numpy matrix form (baseline)", t_numpy * 1e6, "µs",
            note="same law, small-array numpy"),
        Row("quadrotor controller.evaluate (law + figure-eight + Evaluation)", t_eval * 1e6,
            "µs", note="what a control cycle costs"),
        Row("quadrotor controller.evaluate with rotor drag and the ramp observer", t_air * 1e6,
            "µs", note=(f"{t_air / t_se3:.2f}x SE3Control.update" if se3 is not None else
                        "the real-air law (numpy matrix form)")),
        Row("quadrotor figure-eight with yaw, derivatives up to snap", t_ref * 1e6, "µs"),
        Row("quadrotor flatness map y_d^(0..4) -> x, u, xi", t_flat * 1e6, "µs"),
    ]
    return rows + headless_rows("quadrotor headless {mode} loop, 1 kHz RK4, figure-eight",
                                Quadrotor(p), ctl, fs.x, t_final=3.0)
