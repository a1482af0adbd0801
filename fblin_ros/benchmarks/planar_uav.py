"""Planar-UAV figures for ``make bench``: the law (56)–(57) per call, and the headless loops.

Target from issue 4: the law in ≤ 9 µs (a twentieth of the ~180 µs rotorpy's SE3 controller was
measured to take per call on this machine). Both implementations are timed in the same run — the
``math``-module scalar hot path the controller uses and the numpy matrix form of (56) — so the
figure shows what numpy's small-array overhead costs here.
"""
from __future__ import annotations

import numpy as np

from fblin_ros.benchmarks import Row, time_call


def run() -> list[Row]:
    from fblin_ros.laws.flatness import flat_state
    from fblin_ros.laws.planar_uav import (PlanarUAVController, planar_uav_dfl,
                                           planar_uav_dfl_scalar, planar_uav_gains)
    from fblin_ros.plants.planar_uav import PlanarUAV, PlanarUAVParams
    from fblin_ros.references.minsnap import MinimumSnap
    from fblin_ros.references.planar_uav_refs import figure_eight
    from fblin_ros.sim import simulate

    p = PlanarUAVParams()
    gains = planar_uav_gains()
    ref = figure_eight()
    ctl = PlanarUAVController(p, gains, ref)
    fs = ctl.feedforward(1.0)
    x = fs.x + np.array([0.1, -0.05, 0.02, 0.0, 0.1, -0.1])
    xi = fs.xi + np.array([0.3, 0.1])
    yd = ref.derivatives(1.0)
    xl, xil, ydl, kl = x.tolist(), xi.tolist(), yd.ravel().tolist(), tuple(gains.k.ravel().tolist())
    m, J, g, tmin = p.m, p.J, p.g, ctl.thrust_min

    t_scalar = time_call(lambda: planar_uav_dfl_scalar(xl, xil, ydl, kl, m, J, g, tmin))
    t_scalar_conv = time_call(lambda: planar_uav_dfl_scalar(x.tolist(), xi.tolist(),
                                                            yd.ravel().tolist(), kl, m, J, g, tmin))
    t_numpy = time_call(lambda: planar_uav_dfl(x, xi, yd, gains, p))
    t_eval = time_call(lambda: ctl.evaluate(1.0, x, xi))
    t_ref = time_call(lambda: ref.derivatives(1.0))
    ms = MinimumSnap([[0, 1], [1.5, 2.5], [3, 1.5], [4, 3], [5.5, 1]], average_speed=1.0)
    t_ms = time_call(lambda: ms.derivatives(3.3))
    t_flat = time_call(lambda: flat_state(yd, p))
    t_build = time_call(lambda: MinimumSnap([[0, 1], [1.5, 2.5], [3, 1.5], [4, 3], [5.5, 1]],
                                            average_speed=1.0), repeat=3)

    plant = PlanarUAV(p)
    rows = [
        Row("planar UAV law (56)-(57), math scalars", t_scalar * 1e6, "µs", 9.0),
        Row("planar UAV law, scalars incl. ndarray->list", t_scalar_conv * 1e6, "µs", 9.0),
        Row("planar UAV law, numpy matrix form (baseline)", t_numpy * 1e6, "µs", None,
            note="same law, small-array numpy"),
        Row("planar UAV controller.evaluate (law + figure-eight + Evaluation)", t_eval * 1e6, "µs",
            note="what a control cycle costs"),
        Row("figure-eight derivatives up to snap", t_ref * 1e6, "µs"),
        Row("minimum-snap derivatives up to snap (4 segments)", t_ms * 1e6, "µs"),
        Row("minimum-snap solve, 5 waypoints (KKT)", t_build * 1e3, "ms"),
        Row("flatness map y_d^(0..4) -> x, u, xi", t_flat * 1e6, "µs"),
    ]
    for mode in ("continuous", "sampled"):
        import time
        t_final, dt = 5.0, 1e-3
        t0 = time.perf_counter()
        out = simulate(plant=plant, controller=ctl, x0=fs.x, t_final=t_final, dt=dt, mode=mode,
                       t0=1.0)
        wall = time.perf_counter() - t0
        rows.append(Row(f"headless {mode} loop, 1 kHz RK4, figure-eight", t_final / wall, "× real time",
                        None, better="higher", note=f"{int(t_final / dt)} steps, {out.status.name}"))
    return rows
