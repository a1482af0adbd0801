"""The planar UAV in the air: rotor drag in its plant, flat map and law (the quadrotor's
(Q51d)–(Q53d) in the plane), the motor lag led (QL), in the project's own sim."""
from __future__ import annotations

import numpy as np
import pytest

from fblin_ros.laws.flatness import flat_state
from fblin_ros.laws.planar_uav import PlanarUAVController, planar_uav_gains
from fblin_ros.plants.planar_uav import PlanarUAV, PlanarUAVParams
from fblin_ros.references.planar import FigureEight
from fblin_ros.sim import linear_error_prediction, simulate

DRAG = (0.3, 0.2)                 # [N·s/m], body y and z, on the 1 kg default
LAG = 0.05                        # [s]
REF = FigureEight(center=(0.0, 1.5), a=1.5, b=1.0, omega=1.0, order=4)
GAINS = planar_uav_gains(poles=[-4, -5, -6, -7])


def test_flat_map_with_drag_is_the_plant_with_drag():
    P = PlanarUAVParams(drag=DRAG)
    plant = PlanarUAV(P, limits=False)
    for t in (0.3, 1.1, 2.7):
        h = 1e-5
        fs = flat_state(REF.derivatives(t), P)
        fp, fm = flat_state(REF.derivatives(t + h), P), flat_state(REF.derivatives(t - h), P)
        np.testing.assert_allclose((fp.x - fm.x) / (2 * h), plant.dynamics(t, fs.x, fs.u),
                                   atol=2e-8)
        np.testing.assert_allclose((fp.xi - fm.xi) / (2 * h), fs.xi_dot, atol=2e-8)


def test_drag_in_the_law_gives_back_the_designed_chain():
    P = PlanarUAVParams(drag=DRAG)
    ctl = PlanarUAVController(P, GAINS, REF)
    x0 = ctl.feedforward(0.0).x + np.array([0.5, -0.3, 0, 0, 0, 0])
    run = simulate(plant=PlanarUAV(P), controller=ctl, x0=x0, t_final=4.0, dt=1e-3,
                   record_every=10)
    assert run.ok, run.message
    dev = np.abs(run.error - linear_error_prediction(ctl.closed_loop_matrix, run.error[0],
                                                     run.t)).max()
    print(f"planar UAV, drag in the law: max |z − expm(A t) z0| = {dev:.2e}")
    assert dev <= 1e-6


def _fly(model: PlanarUAVParams, period: float) -> float:
    plant = PlanarUAV(PlanarUAVParams(drag=DRAG, motor_time_constant=LAG))
    ctl = PlanarUAVController(model, GAINS, REF)
    truth = flat_state(REF.derivatives(0.0), PlanarUAVParams(drag=DRAG))
    x0 = np.concatenate([truth.x, truth.u])
    run = simulate(plant=plant, controller=ctl, x0=x0, t_final=5.0, dt=period / 5,
                   mode="sampled", control_period=period, record_every=5,
                   measure=lambda t, x: x[:6])            # odometry: the actuators unseen
    assert run.ok, run.message
    e = np.linalg.norm(run.error[run.t >= 1.0][:, :2], axis=1)
    return float(np.sqrt(np.mean(e ** 2)))


@pytest.mark.parametrize("period", [0.01, 0.002], ids=["100Hz", "500Hz"])
def test_drag_and_lag_table_in_the_projects_sim(period):
    """RMS after 1 s on the figure-eight, plant with drag and a 50 ms lag: the rigid-body law,
    the law with the drag, and with the drag and the lead. Each effect modelled helps; with
    both the error is ≤ 1/100 of the rigid-body law's."""
    rigid = _fly(PlanarUAVParams(), period)
    drag = _fly(PlanarUAVParams(drag=DRAG), period)
    both = _fly(PlanarUAVParams(drag=DRAG, motor_time_constant=LAG), period)
    print(f"planar UAV, drag + 50 ms lag, {1 / period:.0f} Hz: RMS after 1 s rigid-body law "
          f"{rigid * 1e3:.3f} mm, + drag {drag * 1e3:.3f} mm, + drag + lead {both * 1e3:.4f} mm")
    assert drag < rigid
    assert both * 100 <= rigid
