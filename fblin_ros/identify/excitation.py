"""Choosing an exciting trajectory (Swevers, Ganseman, Tükel, De Schutter, Van Brussel 1997):
a Fourier-series excitation (:class:`~fblin_ros.references.joint.Excitation`) whose base
regressor over a period is well conditioned, within the position, velocity and effort limits.

Two ways, one criterion (the condition number of the base regressor with unit columns):

- **seed search** (the default): the best of :meth:`Excitation.random`'s scaled random series,
  one per seed; the result is one integer (``reference.seed``), found in about a second;
- **optimization** (``optimize=True``, Swevers' own method): the coefficients ``a, b``
  themselves, by SLSQP from the best seed, with the position range and the peak velocity as
  linear constraints and the peak torque as a non-linear one, on a grid over the period. The
  result is ``2 n L`` numbers (``reference.a``, ``reference.b``:
  :func:`fblin_ros.params.manipulator.excitation_parameters`). Over 70 % of each joint's range
  at 0.1 Hz, 60 iterations: the UR5 from condition 11.2 (the best of 20 seeds) to 5.0 in about
  20 s, the Panda with its fingers from 589 to 48 in about a minute.
"""
from __future__ import annotations

from collections.abc import Iterable
from dataclasses import dataclass

import numpy as np
from scipy import optimize as scipy_optimize

from fblin_ros.identify.core import base_parameters
from fblin_ros.plants.inertial import TorqueRegressor
from fblin_ros.plants.manipulator import ManipulatorModel
from fblin_ros.references.joint import Excitation


@dataclass(frozen=True)
class ExcitationDesign:
    """The ``reference`` chosen, the ``seed`` it is (or, optimized, started from), the
    ``condition`` number of its base regressor (unit columns) and ``seed_condition`` that of
    the seed's own series (the same when not optimized), its peak velocity and effort (on the
    design's model) as fractions of the limits, and the optimizer's ``iterations`` (0: seed
    search only)."""

    seed: int
    reference: Excitation
    condition: float
    velocity_fraction: float
    effort_fraction: float
    seed_condition: float
    iterations: int = 0


class _Criterion:
    """The base regressor with unit columns and the torque along an excitation's series
    ``(a, b)`` sampled at ``t``: one regressor call per sample gives both (``τ = Y π`` plus the
    model's dissipation the regressor's friction columns leave out, so ``τ`` is the model's
    inverse dynamics). :meth:`slopes` gives their gradients in ``x = (a, b)`` by the chain rule
    through the sampled states (linear in ``x``): ``3 n`` more regressor calls per sample,
    whatever the number ``2 n L`` of coefficients."""

    def __init__(self, model: ManipulatorModel, friction: str, reference: Excitation,
                 t: np.ndarray) -> None:
        self.model = model
        self.t = t
        self.reg = TorqueRegressor(model, friction=friction)
        self.columns = base_parameters(self.reg).independent
        self.pi = self.reg.parameters()
        self.n, self.L = reference.a.shape
        w = 2.0 * np.pi * reference.base_frequency * np.arange(1, self.L + 1)  # l ω_f
        self.w = w
        self.S, self.C = np.sin(np.outer(t, w)), np.cos(np.outer(t, w))  # (K, L)
        # the model's D q̇ + F tanh(q̇ / w) less the regressor's friction columns' share
        self.viscous = (np.asarray(model.damping, dtype=float) if friction == "none"
                        else np.zeros(self.n))
        model_f = np.asarray(model.coulomb, dtype=float) if model.friction == "coulomb" else 0.0
        reg_f = np.asarray(model.coulomb, dtype=float) if friction == "coulomb" else 0.0
        self.coulomb = np.zeros(self.n) + model_f - reg_f
        self.width = float(model.friction_width)

    def states(self, offset: np.ndarray, a: np.ndarray, b: np.ndarray):
        """``q_d, q̇_d, q̈_d`` at the samples, each (K, n): ``q = q0 + S (a/lω)ᵀ − C (b/lω)ᵀ``,
        ``q̇ = C aᵀ + S bᵀ``, ``q̈ = −S (a lω)ᵀ + C (b lω)ᵀ``."""
        S, C, w = self.S, self.C, self.w
        return (offset + S @ (a / w).T - C @ (b / w).T, C @ a.T + S @ b.T,
                -S @ (a * w).T + C @ (b * w).T)

    def _stack(self, q, v, acc):
        K, n = q.shape
        Y = np.empty((K, n, self.pi.size))
        for k in range(K):
            Y[k] = self.reg(q[k], v[k], acc[k])
        tau = Y @ self.pi + self.viscous * v + self.coulomb * np.tanh(v / self.width)
        W = Y[:, :, self.columns].reshape(K * n, self.columns.size)
        norms = np.maximum(np.linalg.norm(W, axis=0), 1e-300)
        return Y, tau, W / norms, norms

    def __call__(self, offset: np.ndarray, a: np.ndarray,
                 b: np.ndarray) -> tuple[float, np.ndarray]:
        """``(condition number, τ (K, n) [N·m])``."""
        _, tau, W, _ = self._stack(*self.states(offset, a, b))
        sv = np.linalg.svd(W, compute_uv=False)
        return float(sv[0] / max(sv[-1], 1e-300)), tau

    def slopes(self, offset: np.ndarray, a: np.ndarray, b: np.ndarray):
        """``(∂ log cond / ∂s, ∂τ/∂s)`` at each sample's state ``s = (q, q̇, q̈)``: (K, 3n) and
        (K, n, 3n). ``cond = σ_1/σ_p`` of ``W D⁻¹`` (``D`` the column norms): ``∂ log cond /
        ∂(W D⁻¹) = u_1 v_1ᵀ/σ_1 − u_p v_pᵀ/σ_p``, through the normalization to ``∂/∂W``, then
        ``∂Y/∂s`` by forward differences (step 1e-6 in ``q`` and ``q̇``; exact in ``q̈``, where
        ``Y`` is linear)."""
        q, v, acc = self.states(offset, a, b)
        K, n = q.shape
        Y, _, Wn, norms = self._stack(q, v, acc)
        U, sv, Vt = np.linalg.svd(Wn, full_matrices=False)
        G = (np.outer(U[:, 0], Vt[0]) / sv[0] - np.outer(U[:, -1], Vt[-1]) / sv[-1])
        G = (G - Wn * np.sum(Wn * G, axis=0)) / norms  # ∂ log cond / ∂W
        G = G.reshape(K, n, self.columns.size)
        df = np.empty((K, 3 * n))
        dtau = np.empty((K, n, 3 * n))
        steps = (1e-6, 1e-6, 1.0)
        for k in range(K):
            state = [q[k].copy(), v[k].copy(), acc[k].copy()]
            for part, h in enumerate(steps):
                for i in range(n):
                    x0 = state[part][i]
                    state[part][i] = x0 + h
                    dY = (self.reg(*state) - Y[k]) / (state[part][i] - x0)
                    state[part][i] = x0
                    j = part * n + i
                    df[k, j] = np.sum(G[k] * dY[:, self.columns])
                    dtau[k, :, j] = dY @ self.pi
        # the dissipation's share: diagonal in q̇
        dv = self.viscous + self.coulomb / self.width / np.cosh(v / self.width) ** 2  # (K, n)
        dtau[:, np.arange(n), n + np.arange(n)] += dv
        return df, dtau


def design_excitation(model: ManipulatorModel, *, center, half_span, base_frequency: float = 0.1,
                      harmonics: int = 5, seeds: Iterable[int] = range(20),
                      limit_fraction: float = 0.9, samples: int = 200,
                      friction: str = "viscous", optimize: bool = False,
                      iterations: int = 60) -> ExcitationDesign:
    """The best-conditioned excitation among ``seeds`` whose peak velocity and torque (on
    ``model``) stay within ``limit_fraction`` of the URDF limits; ``ValueError`` when none
    does (narrow the half-span or lower the base frequency).

    With ``optimize``, its coefficients are then optimized (at most ``iterations`` SLSQP steps)
    for ``log cond`` of the base regressor with unit columns, subject to: the start at rest
    (``Σ_l a_il = 0``, ``Σ_l l b_il = 0``), ``q_d`` within ``center ± half_span`` and the URDF's
    position limits, ``|q̇_d| ≤ limit_fraction · velocity limit`` and ``|τ| ≤ limit_fraction ·
    effort limit`` at ``samples`` instants of a period (the offset and base frequency stay the
    seed's). The result is then checked at :data:`DENSE` instants (``τ`` the model's inverse
    dynamics): one a little outside a bound between the instants is drawn towards ``q0`` until it
    is within; the seed's series is returned if that fails or conditions no better. Its
    ``velocity_fraction`` and ``effort_fraction`` are those :data:`DENSE` instants' (the seed
    search's effort: at ``samples`` instants)."""
    crit = None
    best = None
    for seed in seeds:
        ref = Excitation.random(center=center, half_span=half_span,
                                base_frequency=base_frequency, harmonics=harmonics, seed=seed)
        if crit is None:
            t = np.linspace(0.0, ref.period, samples, endpoint=False)
            crit = _Criterion(model, friction, ref, t)
        vel = float(np.max(ref.peak(1) / model.limits.velocity))
        cond, tau = crit(ref.offset, ref.a, ref.b)
        eff = float(np.max(np.abs(tau).max(axis=0) / model.limits.effort))
        if vel > limit_fraction or eff > limit_fraction:
            continue
        if best is None or cond < best.condition:
            best = ExcitationDesign(int(seed), ref, cond, vel, eff, cond)
    if best is None:
        raise ValueError(f"no excitation among the seeds stays within {limit_fraction:g} of the "
                         "velocity and effort limits: narrow half_span or lower base_frequency")
    if not optimize:
        return best
    lower = np.maximum(np.asarray(center, dtype=float) - half_span, model.limits.position_lower)
    upper = np.minimum(np.asarray(center, dtype=float) + half_span, model.limits.position_upper)
    start = best.reference
    dense = np.linspace(0.0, start.period, DENSE, endpoint=False)
    ref, steps = _optimized(crit, start, lower, upper, limit_fraction * model.limits.velocity,
                            limit_fraction * model.limits.effort, iterations)
    # measured at DENSE instants: a result a little outside a bound between the criterion's
    # instants (or by SLSQP's tolerance) is drawn towards q0 until it is within (the rest start,
    # linear, stays), else the seed's series is kept
    for _ in range(50):
        vel, eff, inside = _measured(model, ref, dense, lower, upper)
        if vel <= limit_fraction and eff <= limit_fraction and inside:
            break
        shrink = min(1.0, limit_fraction / max(vel, 1e-300),
                     limit_fraction / max(eff, 1e-300)) * 0.999
        ref = Excitation(ref.offset, shrink * ref.a, shrink * ref.b, ref.base_frequency,
                         ref.order)
    else:
        return best
    cond, _ = crit(ref.offset, ref.a, ref.b)
    if cond >= best.condition:
        return best
    return ExcitationDesign(best.seed, ref, cond, vel, eff, best.condition, steps)


#: the instants per period the optimized series' position and velocity constraints and its
#: measured figures use (those of :meth:`Excitation.peak`)
DENSE = 2000


def _measured(model: ManipulatorModel, ref: Excitation, t: np.ndarray, lower: np.ndarray,
              upper: np.ndarray) -> tuple[float, float, bool]:
    """``(peak |q̇_d| / velocity limit, peak |τ| / effort limit, q_d within [lower, upper])`` at
    the instants ``t`` (the torque the model's inverse dynamics)."""
    peak_v, peak_tau = np.zeros(model.n), np.zeros(model.n)
    inside = True
    for s in t:
        d = ref.derivatives(s)
        inside = inside and bool(np.all(d[0] >= lower) and np.all(d[0] <= upper))
        peak_v = np.maximum(peak_v, np.abs(d[1]))
        peak_tau = np.maximum(peak_tau, np.abs(model.inverse_dynamics(d[0], d[1], d[2])))
    return (float(np.max(peak_v / model.limits.velocity)),
            float(np.max(peak_tau / model.limits.effort)), inside)


def _linear_maps(t: np.ndarray, w: np.ndarray, n: int):
    """The maps ``x = (a, b)`` (row-major, ``2 n L``) -> ``q_d − q0, q̇_d, q̈_d`` at the instants
    ``t``: each ``(K n, 2 n L)``, rows instant-major."""
    S, C = np.sin(np.outer(t, w)), np.cos(np.outer(t, w))
    eye = np.eye(n)
    K, L = S.shape

    def block(fa, fb):
        return np.hstack([np.einsum("kl,ij->kijl", f, eye).reshape(K * n, n * L)
                          for f in (fa, fb)])

    return block(S / w, -C / w), block(C, S), block(-S * w, C * w)


def _optimized(crit: _Criterion, start: Excitation, lower: np.ndarray, upper: np.ndarray,
               velocity: np.ndarray, effort: np.ndarray, iterations: int):
    """SLSQP on ``x = (a, b)`` row-major, every constraint at the criterion's instants:
    ``q_d`` and ``q̇_d`` are linear in ``x`` (their constraints with exact Jacobians); the
    criterion and the torque constraint share one regressor stack per ``x`` and their
    gradients (:meth:`_Criterion.slopes`, by the chain rule through the linear maps)."""
    n, L = crit.n, crit.L
    m = 2 * n * L
    K = crit.S.shape[0]

    def split(x):
        return x[:n * L].reshape(n, L), x[n * L:].reshape(n, L)

    q0 = start.offset
    Qd, Vd, Ad = _linear_maps(crit.t, crit.w, n)
    Q, V, A = (M.reshape(K, n, m) for M in (Qd, Vd, Ad))
    lo, hi = np.tile(lower - q0, K), np.tile(upper - q0, K)
    vmax, emax = np.tile(velocity, K), np.tile(effort, K)
    # a joint without a finite limit has no rows for it
    vrows, erows = np.isfinite(vmax), np.isfinite(emax)
    vmax, emax = vmax[vrows], emax[erows]
    rest = np.zeros((2 * n, m))  # q̇_d(0) = Σ_l a_il, q̈_d(0) = ω_f Σ_l l b_il
    for i in range(n):
        rest[i, i * L:(i + 1) * L] = 1.0
        rest[n + i, n * L + i * L:n * L + (i + 1) * L] = np.arange(1, L + 1)

    cache: dict[str, tuple[bytes, object]] = {}

    def value(x):  # (log cond, effort slack), the last x's kept
        key = x.tobytes()
        if cache.get("value", (None,))[0] != key:
            cond, tau = crit(q0, *split(x))
            tau = tau.ravel()[erows]
            cache["value"] = (key, (np.log(cond), np.concatenate([emax - tau, emax + tau])))
        return cache["value"][1]

    def slope(x):  # (∂ log cond/∂x, ∂ slack/∂x)
        key = x.tobytes()
        if cache.get("slope", (None,))[0] != key:
            df, dtau = crit.slopes(q0, *split(x))
            dq, dv, da = df[:, :n], df[:, n:2 * n], df[:, 2 * n:]
            grad = (np.einsum("ki,kim->m", dq, Q) + np.einsum("ki,kim->m", dv, V)
                    + np.einsum("ki,kim->m", da, A))
            J = (np.einsum("kji,kim->kjm", dtau[:, :, :n], Q)
                 + np.einsum("kji,kim->kjm", dtau[:, :, n:2 * n], V)
                 + np.einsum("kji,kim->kjm", dtau[:, :, 2 * n:], A)).reshape(K * n, m)
            J = J[erows]
            cache["slope"] = (key, (grad, np.vstack([-J, J])))
        return cache["slope"][1]

    position = np.vstack([-Qd, Qd])
    Vd = Vd[vrows]
    speed = np.vstack([-Vd, Vd])
    constraints = [
        dict(type="eq", fun=lambda x: rest @ x, jac=lambda x: rest),
        dict(type="ineq", fun=lambda x: np.concatenate([hi - Qd @ x, Qd @ x - lo]),
             jac=lambda x: position),
        dict(type="ineq", fun=lambda x: np.concatenate([vmax - Vd @ x, vmax + Vd @ x]),
             jac=lambda x: speed),
        dict(type="ineq", fun=lambda x: value(x)[1], jac=lambda x: slope(x)[1]),
    ]
    x0 = np.concatenate([start.a.ravel(), start.b.ravel()])
    res = scipy_optimize.minimize(lambda x: value(x)[0], x0, jac=lambda x: slope(x)[0],
                                  constraints=constraints, method="SLSQP",
                                  options=dict(maxiter=int(iterations), ftol=1e-6))
    # at rest exactly (SLSQP holds its equalities to its tolerance)
    x = res.x - np.linalg.lstsq(rest, rest @ res.x, rcond=None)[0]
    a, b = split(x)
    return Excitation(start.offset, a, b, start.base_frequency, start.order), int(res.nit)
