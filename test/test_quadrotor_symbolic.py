"""The symbolic cross-check of the quadrotor: ``fblin derive config/models/quadrotor.yaml
--extend u1=2`` (the general case of lecture section 3 on a 3-D quadrotor with a unit-quaternion
attitude) reproduces the hand-written law (Q51)–(Q57) numerically at random states — relative
degrees (4, 4, 4, 2), the output derivatives (the error ``z``) and the inputs ``(τ, ü1)``.

One derivation for the module; and the time of ``fblin derive`` on this model (≤ 10 s)."""
from __future__ import annotations

import os
from pathlib import Path

import numpy as np
import pytest
from scipy.spatial.transform import Rotation

from fblin_ros.laws.quadrotor import Z_INDEX, quadrotor_dfl, quadrotor_gains
from fblin_ros.laws.symbolic_law import SymbolicController, output_gains
from fblin_ros.plants.quadrotor import QuadrotorParams
from fblin_ros.references.quadrotor_refs import figure_eight
from fblin_ros.symbolic import load_model

# seconds of sympy, and a timing: make test-long
pytestmark = pytest.mark.long

MODEL = Path(__file__).resolve().parents[1] / "config" / "models" / "quadrotor.yaml"


@pytest.fixture(scope="module")
def derivation():
    """``fblin derive config/models/quadrotor.yaml --extend u1=2`` (the CLI's own code path), its
    Derivation kept: one derivation for the module."""
    import argparse

    from fblin_ros.symbolic import report

    seen = []
    real = report.derive

    def spy(*args, **kwargs):
        seen.append(real(*args, **kwargs))
        return seen[-1]

    parser = argparse.ArgumentParser()
    report.add_arguments(parser)
    report.derive = spy
    try:
        status = report.main(parser.parse_args([str(MODEL), "--extend", "u1=2", "-o",
                                                os.devnull]))
    finally:
        report.derive = real
    assert status == 0 and len(seen) == 1
    return load_model(MODEL), seen[0]


@pytest.mark.slow
def test_fblin_derive_with_extend_u1_2_reproduces_the_hand_written_law(derivation):
    model, d = derivation
    assert d.gamma == (4, 4, 4, 2) and d.original_singular and dict(d.extension) == {"u1": 2}
    values = {s.name: v for s, v in model.parameters.items()}
    params = QuadrotorParams(m=values["m"], J=(values["Jx"], values["Jy"], values["Jz"]),
                             g=values["g0"])
    gains = quadrotor_gains(k=[[24, 50, 35, 10], [120, 154, 71, 14], [10, 30, 30, 8]],
                            k_yaw=[9, 5])
    ref = figure_eight(yaw_mode="rate", yaw_rate=0.4)
    ctl = SymbolicController(d, ref, output_gains(d.gamma, k=[list(r) for r in gains.rows()]))
    rng = np.random.default_rng(1515)
    checked = 0
    while checked < 30:
        t = rng.uniform(0, 5)
        # heading within 1 rad of ψ_d (the symbolic error e_ψ is not wrapped), tilt up to ~70°
        yaw = ref.derivatives(t)[0, 3] + rng.uniform(-1, 1)
        q = Rotation.from_euler("ZYX", [yaw, *rng.uniform(-0.9, 0.9, 2)]).as_quat()
        x = np.concatenate([rng.uniform(-2, 2, 3), rng.uniform(-1, 1, 3), q,
                            rng.uniform(-1, 1, 3)])
        xi = np.array([rng.uniform(2.0, 25.0), rng.uniform(-5, 5)])
        u, xi_dot, z = quadrotor_dfl(x, xi, ref.derivatives(t), gains, params)
        ev = ctl.evaluate(t, x, xi)
        # the symbolic error is output-major (e_x, ė_x, ë_x, e⃛_x, e_y, …, e_ψ, ė_ψ)
        order = [Z_INDEX[(i, j)] for i, g in enumerate(d.gamma) for j in range(g)]
        np.testing.assert_allclose(ev.error, z[order], atol=1e-9)
        np.testing.assert_allclose(ev.u, u, rtol=1e-9, atol=1e-9)
        np.testing.assert_allclose(ev.xi_dot, xi_dot, rtol=1e-9, atol=1e-9)
        checked += 1


def test_fblin_derive_on_the_quadrotor_takes_seconds():
    """``derive`` + the Markdown report (what ``fblin derive`` does after reading the file), three
    rounds: the median CPU time ≤ 10 s (the issue's bound; a quiet machine takes about 4 s), and the
    median wall time within a generous 3× of it for a shared machine."""
    import statistics
    import time

    from fblin_ros.symbolic import derive
    from fblin_ros.symbolic.report import render

    cpu, wall = [], []
    for _ in range(3):
        c0, w0 = time.process_time(), time.perf_counter()
        d = derive(load_model(MODEL))
        text = render(d)
        cpu.append(time.process_time() - c0)
        wall.append(time.perf_counter() - w0)
        assert "verdict: not minimum phase, but stable" in text
    assert statistics.median(cpu) <= 10.0, cpu
    assert statistics.median(wall) <= 30.0, wall
