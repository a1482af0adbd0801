"""Generated laws (``fblin_ros.symbolic``, cse + lambdify to ``math`` floats) against the package's
hand-written laws, measured in the same run. The target is ≤ 1.3× the hand-written time.

* Example 3: the generated tracking cycle (outputs, ``v``, law in one function) against the same
  law written by hand on floats (errata 4).
* Unicycle with ``ξ = u1`` as a state: generated tracking against ``laws.unicycle._dfl``, the
  hand-written float core of (45)–(47).
* Planar UAV with ``ξ = (u1, u̇1)`` as states: generated tracking against
  ``planar_uav_dfl_scalar`` (56)–(57).
* Two-link: the generated law ``u(x, v)`` against ``TwoLinkModel.inverse_dynamics`` (numpy, what
  ``computed_torque`` calls) — computed torque (7).
* Example 4: the generated normal-form map ``Φ(x)`` against the same map by hand; the MIMO
  example's generated ``Φ⁻¹``.
* Per-call cost of ``SymbolicController.evaluate``; ``model_controller`` start-up deriving the law
  against loading a saved derivation.
* ``fblin derive`` per shipped model file (derivation and Markdown report, median of 3 in this
  process; target ≤ 3 s, the quadrotor ≤ 10 s), each beside the same algebra in plain sympy in
  the same run (the Lie chain to the relative degree and ``G``, no simplification: the floor), and
  the family of planar n-link chains (n = 2…4, all joints actuated) to show how the cost grows.

Generated callables are bound to a local name before timing, as the controller binds them once
(``self._track = compiled.tracking.fn``): an attribute chain per call would be timed otherwise.
"""
from __future__ import annotations

import math
import time
from dataclasses import asdict
from pathlib import Path

import numpy as np

from benchmarks import Row, hold_rows, time_call
from fblin_ros.paths import config_path

MODELS = config_path("models")
TARGET_RATIO = 1.3


def _example3_hand(w: float, mu: float):
    def track(x, r, k):
        x1, x2 = x
        e0 = x1 - r[0]
        e1 = x2 - r[1]
        v = r[2] - k[0] * e0 - k[1] * e1
        return (-2.0 * w * (1.0 - mu * x1 * x1) * x2 + w * w * x1 + v, e0, e1)   # errata 4
    return track


def paired_times(gen, hand, *, repeat: int = 21, batch_s: float = 0.01) -> tuple[float, float]:
    """Per-call times [s] of ``gen()`` and ``hand()``: batches of the two interleaved, the minimum
    batch of each — on a shared machine other processes only ever add time, so the minimum of
    interleaved batches compares like with like."""
    number = 1
    while True:
        t0 = time.perf_counter()
        for _ in range(number):
            gen()
        if time.perf_counter() - t0 >= batch_s:
            break
        number *= 2
    best = [math.inf, math.inf]
    for _ in range(repeat):
        for i, fn in enumerate((gen, hand)):
            t0 = time.perf_counter()
            for _ in range(number):
                fn()
            best[i] = min(best[i], (time.perf_counter() - t0) / number)
    return best[0], best[1]


def _ratio_row(name: str, gen, hand, what: str) -> list[Row]:
    t_gen, t_hand = paired_times(gen, hand)
    return [Row(f"{name}: generated / hand-written", t_gen / t_hand, "x", TARGET_RATIO,
                note=f"generated {t_gen * 1e6:.2f} µs, {what} {t_hand * 1e6:.2f} µs, "
                "min of interleaved batches")]


def run() -> list[Row]:
    from fblin_ros.laws.planar_uav import planar_uav_dfl_scalar, planar_uav_gains
    from fblin_ros.laws.symbolic_law import SymbolicController
    from fblin_ros.laws.unicycle import DEFAULT_POLES, UnicycleGains, _dfl
    from fblin_ros.plants.planar_uav import PlanarUAVParams
    from fblin_ros.plants.two_link import TwoLinkModel, TwoLinkParams
    from fblin_ros.references.joint import JointSinusoid
    from fblin_ros.symbolic import derive, load_model

    rows: list[Row] = []
    derive_times: dict[str, float] = {}

    def derived(name, params=None):
        m = load_model(MODELS / f"{name}.yaml")
        if params:
            m = m.with_parameters(params)
        t0 = time.perf_counter()
        d = derive(m)
        c = d.compile()
        derive_times[name] = time.perf_counter() - t0
        return d, c

    # -- Example 3 --------------------------------------------------------------------------
    d3, c3 = derived("example3")
    pv = {p.name: v for p, v in d3.model.parameters.items()}
    hand3 = _example3_hand(pv["w"], pv["mu"])
    x, r, k = [0.3, -0.2], [0.1, 0.05, -0.02], [4.0, 4.0]
    gen = c3.tracking.fn(x, r, k)
    ref = hand3(x, r, k)
    assert all(math.isclose(a, b, rel_tol=1e-12, abs_tol=1e-14) for a, b in zip(gen, ref))
    track3 = c3.tracking.fn          # bound once, as the controller does (no attribute chain)
    rows += _ratio_row("Example 3 tracking law", lambda: track3(x, r, k),
                       lambda: hand3(x, r, k), "hand-written floats")

    # -- unicycle, ξ as a state ----------------------------------------------------------------
    du, cu = derived("unicycle_compensator")
    ug = UnicycleGains.from_poles(DEFAULT_POLES)
    kflat = ug.flat
    xs, xi = [0.3, -0.2, 0.7], 0.6
    r6 = (0.1, 0.2, 0.5, 0.3, -0.1, 0.05)
    r_rows = [r6[0], r6[1], r6[2], r6[3], r6[4], r6[5]]   # (y_d, ẏ_d, ÿ_d) row-major, p = 2
    k_sym = [kflat[0], kflat[4], kflat[3], kflat[7]]       # (kp_x, kd_x, kp_y, kd_y)
    out = cu.tracking.fn([*xs, xi], r_rows, k_sym)
    u2, xi_dot = _dfl(*xs, xi, r6, kflat)[:2]
    assert math.isclose(out[0], xi_dot, rel_tol=1e-12) and math.isclose(out[1], u2, rel_tol=1e-12)
    xfull = [*xs, xi]
    tracku = cu.tracking.fn
    rows += _ratio_row("unicycle (45)-(47), xi as a state",
                       lambda: tracku(xfull, r_rows, k_sym),
                       lambda: _dfl(0.3, -0.2, 0.7, 0.6, r6, kflat),
                       "laws.unicycle._dfl")

    # -- planar UAV, ξ = (u1, u̇1) as states ----------------------------------------------------
    pp = PlanarUAVParams()
    dp, cp = derived("planar_uav_compensator", {"m": pp.m, "J": pp.J, "g0": pp.g})
    gains = planar_uav_gains()
    xu = [0.1, -0.2, 0.05, 0.3, -0.1, 0.2]
    xiu = [9.0, 0.4]
    yd = np.random.default_rng(0).uniform(-1, 1, (5, 2))
    yd_flat = yd.ravel().tolist()
    kk = gains.k.ravel().tolist()
    hand = planar_uav_dfl_scalar(xu, xiu, yd_flat, kk, pp.m, pp.J, pp.g, 0.1)
    xfu = xu + xiu
    gen = cp.tracking.fn(xfu, yd_flat, kk)
    assert math.isclose(gen[0], hand[3], rel_tol=1e-11) and math.isclose(gen[1], hand[1],
                                                                          rel_tol=1e-11)
    trackp = cp.tracking.fn
    rows += _ratio_row("planar UAV (56)-(57), xi as states",
                       lambda: trackp(xfu, yd_flat, kk),
                       lambda: planar_uav_dfl_scalar(xu, xiu, yd_flat, kk, pp.m, pp.J, pp.g, 0.1),
                       "planar_uav_dfl_scalar")

    # -- two-link computed torque ----------------------------------------------------------------
    tl = TwoLinkParams()
    d2, c2 = derived("two_link", asdict(tl))
    model = TwoLinkModel(tl)
    q, dq, v = np.array([0.3, -0.5]), np.array([0.2, 0.1]), np.array([1.0, -2.0])
    xl, vl = [*q.tolist(), *dq.tolist()], v.tolist()
    assert np.allclose(c2.law.fn(xl, vl), model.inverse_dynamics(q, dq, v), rtol=1e-11)
    law2 = c2.law.fn
    rows += _ratio_row("two-link computed torque (7)", lambda: law2(xl, vl),
                       lambda: model.inverse_dynamics(q, dq, v),
                       "TwoLinkModel.inverse_dynamics (numpy)")

    # -- the normal-form map Φ (Example 4) and an inverse Φ⁻¹ (MIMO) --------------------------------
    d4, c4 = derived("example4")

    def phi4(x):                                   # (x1, x3 − x2³, x2 + x3), 3.3
        x1, x2, x3 = x
        return (x1, x3 - x2 * x2 * x2, x2 + x3)

    x4 = [0.3, -0.2, 0.5]
    assert np.allclose(c4.phi.fn(x4), phi4(x4), rtol=1e-14)
    phi4_gen = c4.phi.fn
    rows += _ratio_row("Example 4 normal form Phi(x)", lambda: phi4_gen(x4),
                       lambda: phi4(x4), "hand-written floats")
    inv4 = c4.phi_inverse.fn
    zeta4 = list(phi4(x4))
    assert np.allclose(inv4(zeta4), x4, atol=1e-12)
    rows.append(Row("Example 4 Phi^-1 (generated, the real root of the cubic)",
                    time_call(lambda: inv4(zeta4)) * 1e6, "µs", note="elimination + Cardano"))
    dm, cm = derived("mimo")
    zeta = list(cm.phi.fn([0.1, 0.2, 0.3, 0.4]))
    assert np.allclose(cm.phi_inverse.fn(zeta), [0.1, 0.2, 0.3, 0.4])
    rows.append(Row("MIMO Phi^-1 (generated)", time_call(lambda: cm.phi_inverse.fn(zeta)) * 1e6,
                    "µs", note="found by elimination"))

    # -- controller and derivation costs ------------------------------------------------------
    for name, d, c, refspec in (
            ("example3", d3, c3, dict(offset=[0.0], amplitude=[0.5], frequency=[0.2])),
            ("two_link", d2, c2, dict(offset=[0.0, 0.0], amplitude=[0.5, 0.4],
                                      frequency=[0.3, 0.5]))):
        ctl = SymbolicController(d, JointSinusoid(order=max(d.gamma), **refspec), compiled=c)
        xx = np.zeros(d.model.n) + 0.1
        e0 = np.zeros(0)
        xs, rows_ = xx.tolist(), ctl._rows

        def generated():  # what the cycle cannot do without: the reference and the generated law
            r = ctl.reference.derivatives(0.5)
            return ctl._track(xs, r[:rows_].ravel().tolist(), ctl._k_flat)

        best = {"cycle": np.inf, "generated": np.inf}
        for _ in range(15):  # interleaved; the least disturbed batch of each
            for key, fn in (("cycle", lambda: ctl.evaluate(0.5, xx, e0)),
                            ("generated", generated)):
                t0 = time.perf_counter()
                for _ in range(1000):
                    fn()
                best[key] = min(best[key], (time.perf_counter() - t0) / 1000)
        rows.append(Row(f"SymbolicController.evaluate, {name}", best["cycle"] * 1e6, "µs",
                        note="reference + generated cycle + Evaluation arrays"))
        rows.append(Row(f"SymbolicController.evaluate / (generated law + reference), {name}",
                        best["cycle"] / best["generated"], "×", target=3.0,
                        note=f"generated law + reference {best['generated'] * 1e6:.2f} µs"))
    # the control cycle of Example 3 at the demo's 500 Hz: a tenth of the period is 200 µs
    from fblin_ros.sim import simulate
    from fblin_ros.symbolic.plant import ModelPlant

    ref3 = JointSinusoid(order=2, offset=[0.0], amplitude=[0.8], frequency=[0.3])
    run = simulate(plant=ModelPlant(d3.original), controller=SymbolicController(
        d3, ref3, compiled=c3), x0=np.array([0.5, 0.0]), t_final=2.0, dt=1e-3, mode="sampled",
        control_period=2e-3, record_every=2)
    rows += hold_rows("Example 3 at 500 Hz", lambda hold: SymbolicController(
        d3, ref3, compiled=c3, hold=hold), run.t, run.x, budget=200.0)
    rows += startup_rows()
    rows += derive_rows()
    return rows


#: ``fblin derive`` targets [s] (derivation + report, end to end but the interpreter's start)
DERIVE_TARGET_S = 3.0
DERIVE_TARGET_S_LARGE = {"quadrotor": 10.0}


def plain_sympy_chain(model, gamma) -> float:
    """Seconds plain sympy takes for ``L_f^k h_i`` (k ≤ γ_i) and ``G`` (rows
    ``L_g L_f^{γ_i − 1} h_i``) of ``model``: ``diff`` and products, nothing simplified."""
    import sympy

    t0 = time.perf_counter()
    xs = model.states
    G = []
    for h, g in zip(model.h, gamma):
        e = h
        for _ in range(g - 1):
            e = sum(sympy.diff(e, x) * fx for x, fx in zip(xs, model.f))
        G.append([sum(sympy.diff(e, x) * model.g[i, j] for i, x in enumerate(xs))
                  for j in range(model.m)])
        sum(sympy.diff(e, x) * fx for x, fx in zip(xs, model.f))   # L_f^γ h
    sympy.Matrix(G)
    return time.perf_counter() - t0


def n_link_chain(n: int):
    """A planar chain of ``n`` links (unit lengths and end masses, relative angles ``q_i`` from
    the horizontal, gravity ``g0``), every joint actuated: ``ẋ = (q̇, M⁻¹(u − c(q, q̇) − φ(q)))``,
    outputs the joint angles (``γ = (2, …, 2)``, ``G = M⁻¹``)."""
    import sympy

    from fblin_ros.symbolic.model import Model

    q = sympy.symbols(f"q1:{n + 1}", real=True)
    dq = sympy.symbols(f"dq1:{n + 1}", real=True)
    u = sympy.symbols(f"u1:{n + 1}", real=True)
    g0 = sympy.Symbol("g0", real=True)
    theta = [sum(q[: j + 1]) for j in range(n)]
    pos = [(sum(sympy.cos(t) for t in theta[: k + 1]), sum(sympy.sin(t) for t in theta[: k + 1]))
           for k in range(n)]
    M = sympy.zeros(n, n)
    V = 0
    for px, py in pos:
        J = sympy.Matrix([[sympy.diff(px, qi) for qi in q], [sympy.diff(py, qi) for qi in q]])
        M += J.T * J
        V += g0 * py
    c = [sum((sympy.diff(M[i, j], q[k]) - sympy.diff(M[j, k], q[i]) / 2) * dq[j] * dq[k]
             for j in range(n) for k in range(n)) for i in range(n)]
    phi = [sympy.diff(V, qi) for qi in q]
    from sympy.matrices.utilities import dotprodsimp

    with dotprodsimp(False):  # M⁻¹ = adj M / det M as computed: the model as a user would write it
        Minv = M.adjugate(method="berkowitz") / M.det(method="berkowitz")
    acc = -Minv * sympy.Matrix([ci + pi for ci, pi in zip(c, phi)])
    f = sympy.ImmutableMatrix(list(dq) + list(acc))
    g = sympy.ImmutableMatrix(sympy.zeros(n, n).col_join(Minv))
    return Model(states=tuple(q) + tuple(dq), inputs=tuple(u), f=f, g=g,
                 h=sympy.ImmutableMatrix(q), parameters={g0: 9.81}, name=f"{n}-link chain",
                 output_names=tuple(f"q{i + 1}" for i in range(n)),
                 equilibrium=tuple([0.3] * n + [0.0] * n))


def _derive_and_report(model) -> tuple[float, object]:
    from fblin_ros.symbolic import derive
    from fblin_ros.symbolic.report import render

    t0 = time.perf_counter()
    d = derive(model)
    render(d)
    return time.perf_counter() - t0, d


def derive_one(spec: str) -> dict:
    """One ``derive`` + ``render`` of ``spec`` (a model file, or ``chain:N``) in this process:
    wall and CPU seconds, and the plain-sympy baseline of the same model."""
    from fblin_ros.symbolic import load_model

    model = n_link_chain(int(spec.split(":")[1])) if spec.startswith("chain:") else load_model(spec)
    c0 = time.process_time()
    try:
        wall, d = _derive_and_report(model)
    except Exception as exc:  # a model the derivation refuses still has a row
        return {"error": str(exc)}
    cpu = time.process_time() - c0
    return {"wall": wall, "cpu": cpu, "plain": plain_sympy_chain(d.model, d.gamma),
            "gamma": list(d.gamma), "n": d.model.n}


def _run_one(spec: str) -> dict:
    """:func:`derive_one` in a fresh interpreter, as ``fblin derive`` runs: a derivation's
    abandoned ``det G = 0`` solve (a daemon thread, :data:`derive.SOLVE_TIMEOUT`) ends with its
    process instead of slowing the next model's timing."""
    import json
    import subprocess
    import sys

    out = subprocess.run([sys.executable, "-m", "benchmarks.symbolic", "--derive-one", spec],
                         capture_output=True, text=True, check=True,
                         cwd=Path(__file__).resolve().parents[1])
    return json.loads(out.stdout.strip().splitlines()[-1])


def derive_rows(repeat: int = 3, *, models=None, chains=(2, 3, 4)) -> list[Row]:
    """One row per model file (default every shipped one) and per n-link chain: the median wall
    time of ``repeat`` runs of ``derive`` + ``render`` (the work of ``fblin derive MODEL`` after
    its imports; each run in a fresh interpreter), its target, and beside it the median CPU time
    and the plain-sympy baseline of the same model measured in the same runs."""
    import statistics

    rows = []
    paths = sorted(MODELS.glob("*.yaml")) if models is None else list(models)
    specs = [(Path(p).stem, str(p)) for p in paths] + [(f"{n}-link chain", f"chain:{n}")
                                                        for n in chains]
    for name, spec in specs:
        runs = [_run_one(spec) for _ in range(repeat)]
        label = f"fblin derive {name}" + ("" if spec.startswith("chain:") else ".yaml")
        if "error" in runs[0]:
            rows.append(Row(label, math.nan, "s", note=f"refused: {runs[0]['error']}"))
            continue
        target = None if spec.startswith("chain:") else DERIVE_TARGET_S_LARGE.get(name,
                                                                                  DERIVE_TARGET_S)
        med = {k: statistics.median(r[k] for r in runs) for k in ("wall", "cpu", "plain")}
        rows.append(Row(label, med["wall"], "s", target=target,
                        note=f"CPU {med['cpu']:.2f} s; plain sympy (Lie chain + G, unsimplified) "
                        f"{med['plain']:.3f} s; γ = {tuple(runs[0]['gamma'])}, n = "
                        f"{runs[0]['n']}; median of {repeat}, each in a fresh interpreter"))
    return rows


if __name__ == "__main__":  # python -m benchmarks.symbolic --derive-one MODEL|chain:N
    import json
    import sys

    if len(sys.argv) == 3 and sys.argv[1] == "--derive-one":
        print(json.dumps(derive_one(sys.argv[2])))
    else:
        sys.exit("usage: python -m benchmarks.symbolic --derive-one MODEL.yaml|chain:N")


def startup_rows() -> list[Row]:
    """``model_controller`` start-up: deriving the law (``derive(..., zero_dynamics=False)``) or
    loading a saved derivation (``fblin derive --json``), with the generated code compiled in
    both; interleaved, the minimum of 3 each."""
    import tempfile

    from fblin_ros.params.model import model_controller_from_params
    from fblin_ros.symbolic import derive, load_model
    from fblin_ros.symbolic.serialize import save_derivation

    rows = []
    cases = {"planar_uav": {"xi0": [9.81, 0.0], "reference.amplitude": [0.5, 0.3],
                            "reference.frequency": [0.1, 0.1]},
             "two_link": {"reference.amplitude": [0.5, 0.4], "reference.frequency": [0.3, 0.5]}}
    with tempfile.TemporaryDirectory() as tmp:
        for name, extra in cases.items():
            path = MODELS / f"{name}.yaml"
            saved = Path(tmp) / f"{name}.json"
            save_derivation(derive(load_model(path)), saved, source=path)
            section = {"model": str(path), **extra}
            best = [math.inf, math.inf]
            for _ in range(3):
                for i, sec in enumerate((section, {**section, "derivation": str(saved)})):
                    t0 = time.perf_counter()
                    model_controller_from_params(sec)
                    best[i] = min(best[i], time.perf_counter() - t0)
            rows.append(Row(f"model_controller start-up, {name}: derive / load saved", best[0],
                            "s", note=f"load {best[1]:.3f} s ({best[0] / best[1]:.1f}× faster)"))
    return rows
