"""Planar-UAV figures for ``make bench``: the law (56)–(57) per call, and the headless loops.

Target: the law in ≤ 9 µs (a twentieth of the ~180 µs rotorpy's SE3 controller was
measured to take per call on this machine). Both implementations are timed in the same run — the
``math``-module scalar hot path the controller uses and the numpy matrix form of (56) — so the
figure shows what numpy's small-array overhead costs here.
"""
from __future__ import annotations

import numpy as np

from benchmarks import Row, headless_rows, hold_rows, rotorpy_se3, time_call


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
    se3 = rotorpy_se3()
    t_rotorpy = float("nan") if se3 is None else time_call(se3)
    rows = [
        Row("planar UAV law (56)-(57), math scalars", t_scalar * 1e6, "µs", 9.0),
        Row("planar UAV law, scalars incl. ndarray->list", t_scalar_conv * 1e6, "µs", 9.0),
        Row("planar UAV law, numpy matrix form (baseline)", t_numpy * 1e6, "µs", None,
            note="same law, small-array numpy"),
        Row("rotorpy SE3Control.update, Crazyflie (baseline)", t_rotorpy * 1e6, "µs", None,
            note="pip install rotorpy to measure" if t_rotorpy != t_rotorpy else
            f"{t_rotorpy / t_scalar:.0f}x the scalar law"),
        Row("planar UAV controller.evaluate (law + figure-eight + Evaluation)", t_eval * 1e6, "µs",
            note="what a control cycle costs"),
        Row("figure-eight derivatives up to snap", t_ref * 1e6, "µs"),
        Row("minimum-snap derivatives up to snap (4 segments)", t_ms * 1e6, "µs"),
        Row("minimum-snap solve, 5 waypoints (KKT)", t_build * 1e3, "ms"),
        Row("flatness map y_d^(0..4) -> x, u, xi", t_flat * 1e6, "µs"),
    ]
    rows += headless_rows("headless {mode} loop, 1 kHz RK4, figure-eight", plant, ctl, fs.x,
                          t_final=5.0)
    # the control cycle at the demo's 500 Hz: a tenth of the period is 200 µs
    run = simulate(plant=plant, controller=PlanarUAVController(p, gains, ref), x0=fs.x,
                   t_final=2.0, dt=1e-3, mode="sampled", control_period=2e-3, t0=1.0,
                   record_every=2)
    rows += hold_rows("planar UAV, figure-eight at 500 Hz",
                      lambda hold: PlanarUAVController(p, gains, ref, hold=hold), run.t, run.x,
                      budget=200.0)
    return rows + _ros_rows()


# -- the ROS loop: sim and controller as two processes in lockstep at 1 kHz ------------------------
def _ros_rows() -> list[Row]:
    try:
        import rclpy  # noqa: F401
    except ImportError:
        return []
    from benchmarks._lockstep import lockstep_rows

    return lockstep_rows("planar_uav", "planar UAV", ["-p", "reference.type:=hover"])
