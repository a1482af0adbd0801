"""Unicycle DFL (lecture (45)–(47)): law evaluation time and loop figures.

* The law on floats (``unicycle_dfl``, ``math`` scalars) against the same law written with numpy
  small arrays (the baseline, measured in the same run): the target is ≤ 5 µs.
* One ``UnicycleController.update`` (reference + law + Evaluation arrays), what a node pays per
  odometry message before the conversion to a Twist.
* Headless ``sim.py`` closed loops (figure-eight, 1 kHz RK4) in simulated seconds per wall second.
* With rclpy available: the ROS lockstep loop, unicycle_sim ↔ unicycle_controller in two processes
  over DDS, in control steps per second.
"""
from __future__ import annotations

import math
import time

import numpy as np

from benchmarks import Row, hold_rows, time_call
from fblin_ros.laws.unicycle import (DEFAULT_POLES, UnicycleController, UnicycleGains,
                                     unicycle_dfl)
from fblin_ros.plants.unicycle import Unicycle
from fblin_ros.references.planar import FigureEight
from fblin_ros.sim import simulate


def dfl_numpy(x: np.ndarray, xi: float, ref: np.ndarray, kp: np.ndarray, kd: np.ndarray):
    """The baseline: (45)–(47) written the textbook way with numpy arrays (same results)."""
    c, s = np.cos(x[2]), np.sin(x[2])
    e = x[:2] - ref[0]
    ed = xi * np.array([c, s]) - ref[1]
    v = ref[2] - kp @ e - kd @ ed
    return np.array([xi, (v[1] * c - v[0] * s) / xi]), v[0] * c + v[1] * s


def run() -> list[Row]:
    gains = UnicycleGains.from_poles(DEFAULT_POLES)
    ref = FigureEight()
    x = np.array([0.3, -0.2, 0.7])
    xl = x.tolist()
    r_arr = ref.derivatives(1.0)
    r_flat = ref.flat(1.0)
    (u1, u2), xd = unicycle_dfl(xl, 0.6, r_flat, gains)
    un, xdn = dfl_numpy(x, 0.6, r_arr, gains.kp, gains.kd)
    assert math.isclose(u2, float(un[1]), rel_tol=1e-12) and math.isclose(xd, float(xdn),
                                                                          rel_tol=1e-12)

    t_float = time_call(lambda: unicycle_dfl(xl, 0.6, r_flat, gains))
    t_numpy = time_call(lambda: dfl_numpy(x, 0.6, r_arr, gains.kp, gains.kd))
    rows = [
        Row("unicycle DFL law (45)-(47), floats", t_float * 1e6, "µs", 5.0,
            note=f"numpy small arrays: {t_numpy * 1e6:.2f} µs, {t_numpy / t_float:.1f}x slower"),
        Row("unicycle DFL law, numpy baseline", t_numpy * 1e6, "µs"),
    ]
    plant = Unicycle()
    # the control cycle at the demo's 100 Hz: a tenth of the period is 1 ms
    run = simulate(plant=plant, controller=UnicycleController(ref, gains), x0=x, t_final=5.0,
                   dt=1e-3, mode="sampled", control_period=1e-2, record_every=10)
    rows += hold_rows("unicycle, figure-eight at 100 Hz",
                      lambda hold: UnicycleController(ref, gains, hold=hold), run.t, run.x,
                      budget=1000.0)
    for mode in ("continuous", "sampled"):
        ctl = UnicycleController(ref, gains)
        x0 = np.array([0.0, 0.5, 0.8])
        t0 = time.perf_counter()
        out = simulate(plant=plant, controller=ctl, x0=x0, t_final=20.0, dt=1e-3, mode=mode,
                       control_period=1e-2)
        wall = time.perf_counter() - t0
        assert out.ok
        rows.append(Row(f"headless unicycle sim, {mode} loop, 1 kHz RK4", 20.0 / wall,
                        "x real time", better="higher",
                        note=f"{20000 / wall:.0f} steps/s" + (", 100 Hz control" if mode ==
                                                              "sampled" else "")))
    rows.extend(_ros_rows())
    return rows


# -- the ROS loop ------------------------------------------------------------------------------
def _ros_rows() -> list[Row]:
    try:
        import rclpy  # noqa: F401
    except ImportError:
        return []
    from benchmarks._lockstep import lockstep_rows

    return lockstep_rows("unicycle", "unicycle", ["-p", "diagnostics_period:=0.2"])
