"""Least-squares identification of an arm's dynamic parameters from joint positions and torques.

On the regressor of :mod:`fblin_ros.plants.inertial`, ``τ = Y(q, q̇, q̈) π``:

1. **Derivatives by zero-phase filtering.** ``q`` passes a Butterworth low-pass forwards and
   backwards (``scipy.signal.filtfilt``: no lag) at ``cutoff``; ``q̇, q̈`` are central
   differences of the filtered ``q``.
2. **Parallel filtering** (Gautier 1997; Khalil and Dombre, *Modeling, Identification and
   Control of Robots*, §12.5): the regressor rows ``Y(q_k, q̇_k, q̈_k)`` are built at about
   ``20 · cutoff`` and each of their columns and the torque ``τ_k`` (not filtered with ``q``;
   only anti-aliased for that rate, far above ``cutoff``) pass one and the same
   zero-phase low-pass at ``fit_cutoff`` (below ``cutoff``). ``τ_k = Y_k π`` holds sample by
   sample and the filter is linear, so the filtered equation holds exactly: no bias however low
   the cut-off (filtering ``τ`` and ``q`` alike does not, ``Y`` being non-linear in ``q``), while
   the noise the double differentiation puts near ``cutoff`` is filtered out of ``Y``. The
   filters' edges are dropped, the rows decimated to about four samples per ``fit_cutoff``
   period.
3. **Base parameters** (Gautier 1990): a QR decomposition with column pivoting of the regressor
   stacked at random states picks ``r`` independent columns; every other column is a combination
   of them, ``Y_d = Y_b K``, so only ``β = π_b + K π_d`` acts on the torques. A column that is
   zero at every state is a parameter with no effect (a mass on the base axis, the inertia about
   an axis a joint cannot turn); the others enter only through ``β``.
4. **Weighted least squares** ``W_b β = τ`` (a first pass gives each joint's residual ``σ_j``,
   the second weights its rows by ``1/σ_j``); standard errors ``sqrt(diag((Wᵀ W)⁻¹))`` of the
   weighted system.
5. **Physical consistency.** The full ``π`` written back is the one nearest the nominal model
   with exactly the identified ``β`` and every body's pseudo-inertia positive definite, by
   alternating projections between the affine set ``K_full π = β̂`` and the consistent set
   (:func:`~fblin_ros.plants.inertial.project_consistent`); what remains of the gap is reported.

Bad data are refused with :class:`IdentificationError`, naming what is missing and what to
record instead; the caller writes nothing then.
"""
from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass, field

import numpy as np
from scipy import linalg, signal

from fblin_ros.plants.inertial import MIN_EIGENVALUE, TorqueRegressor, pseudo_inertia_map
from fblin_ros.plants.manipulator import ManipulatorModel

#: |R_ii| / |R_00| below this in the pivoted QR: the column is a combination of the others
BASE_TOLERANCE = 1e-8
#: the column-scaled data regressor may be conditioned at most this badly (else: not exciting)
MAX_SCALED_CONDITION = 1e6
#: a joint whose fit residual RMS exceeds this fraction of its torque RMS is warned about
POOR_FIT = 0.1
#: the fewest periods of the filter's cut-off the data must span, after the dropped edges
MIN_CUTOFF_PERIODS = 20
#: the zero-phase low-pass cut-off [Hz]: above an excitation's harmonics (0.1 Hz × 5 in the
#: examples), well below the 1 kHz states' Nyquist rate, so noise differentiated twice stays small
DEFAULT_CUTOFF = 5.0
#: the parallel filter's cut-off on the regressor and the torque, as a fraction of ``cutoff``:
#: 2 Hz at the default 5 Hz, above the torques of an excitation of 0.1 Hz × 5 harmonics; on the
#: Panda with 1e-4 rad position noise it halves the worst base-parameter error of fitting at 5 Hz
FIT_CUTOFF_FRACTION = 0.4
#: the regressor rows are built at about this many samples per ``cutoff`` period
STATE_RATE_FACTOR = 20.0
#: the torque is anti-aliased at this fraction of the rows' rate before it is sampled there
#: (40 Hz at the default 100 Hz rows: 3e-8 of attenuation at 5 Hz, where Y's content ends)
ANTI_ALIAS = 0.4
#: what to record instead, in every refusal
RECORD_HINT = ("record an identification run: `fblin run` with the computed_torque reference "
               "`reference.type: excitation` (config/panda_identification.yaml) for at least "
               "20 s, the sim or robot publishing joint_states with position and effort")


class IdentificationError(ValueError):
    """The data cannot identify the parameters; the message says what is missing and what to
    record instead."""


@dataclass(frozen=True)
class Samples:
    """Recorded joint data, one row per sample.

    t : (N,) [s], increasing. q : (N, n) [rad or m]. tau : (N, n) [N·m or N], the torque the
    joints received, centred at ``t + tau_offset`` (a zero-order-held command applied from
    ``t`` is centred half a period later). joint_names : the columns' joints.
    """

    t: np.ndarray
    q: np.ndarray
    tau: np.ndarray
    joint_names: tuple[str, ...]
    tau_offset: float = 0.0


@dataclass(frozen=True)
class BaseParameters:
    """The identifiable combinations ``β = K_full π`` of a regressor's parameters.

    independent : indices of the columns kept; K_full : (r, p); names : one line per ``β_j``,
    its leading parameter and the others it absorbs; unidentifiable : ``{parameter: reason}``.
    """

    independent: np.ndarray
    K_full: np.ndarray
    names: tuple[str, ...]
    unidentifiable: dict[str, str]

    @property
    def rank(self) -> int:
        return int(self.independent.size)


def base_parameters(regressor: TorqueRegressor, *, samples: int | None = None,
                    seed: int = 0, tolerance: float = BASE_TOLERANCE) -> BaseParameters:
    """The base parameters of ``regressor`` from its stack at random states (uniform within the
    finite position limits, ±π elsewhere; normal velocities and accelerations)."""
    model = regressor.model
    rng = np.random.default_rng(seed)
    lo = np.where(np.isfinite(model.limits.position_lower), model.limits.position_lower, -np.pi)
    hi = np.where(np.isfinite(model.limits.position_upper), model.limits.position_upper, np.pi)
    p = regressor.n_params
    k = samples or max(40, 3 * p // max(1, regressor.n))
    W = np.vstack([regressor(rng.uniform(lo, hi), rng.standard_normal(model.n),
                             rng.standard_normal(model.n)).copy() for _ in range(k)])
    norms = np.linalg.norm(W, axis=0)
    zero = norms <= tolerance * max(norms.max(), 1e-300)
    _, R, perm = linalg.qr(W, mode="economic", pivoting=True)
    d = np.abs(np.diag(R))
    r = int(np.sum(d > tolerance * d[0]))
    ind, dep = perm[:r], perm[r:]
    K = linalg.solve_triangular(R[:r, :r], R[:r, r:])
    K[np.abs(K) < 1e-10] = 0.0
    K_full = np.zeros((r, p))
    K_full[np.arange(r), ind] = 1.0
    K_full[:, dep] = K
    names, unident = [], {}
    pn = regressor.names
    for j in range(r):
        extra = [f"{K[j, c]:+.4g}·{pn[dep[c]]}" for c in np.flatnonzero(K[j])]
        names.append(pn[ind[j]] + (" " + " ".join(extra) if extra else ""))
    for c, col in enumerate(dep):
        if zero[col]:
            unident[pn[col]] = "no effect on any joint torque"
        else:
            into = [pn[ind[j]] for j in np.flatnonzero(K[:, c])]
            unident[pn[col]] = "only in combination, absorbed into " + ", ".join(into)
    return BaseParameters(ind, K_full, tuple(names), unident)


@dataclass
class Identification:
    """The outcome of :func:`identify`.

    Attributes
    ----------
    regressor : TorqueRegressor
    base : BaseParameters
    beta, beta_std : (r,) the identified base parameters and their standard errors
    beta_nominal : (r,) the base parameters of the nominal model (the URDF)
    pi : (p,) a full, physically consistent parameter vector with ``K_full π ≈ β``
    consistency_margin : (n_bodies,) per body the smallest pseudo-inertia eigenvalue of ``pi``
    consistency_gap : the torque the consistency projection changes on the data, relative
    residual_rms, torque_rms : (n,) per joint the fit residual and the torque RMS [N·m]
    condition : the condition number of the weighted base regressor (raw units)
    scaled_condition : the same with unit-norm columns (what decides "exciting")
    rows, duration : samples used per joint, their time span [s]
    """

    regressor: TorqueRegressor
    base: BaseParameters
    beta: np.ndarray
    beta_std: np.ndarray
    beta_nominal: np.ndarray
    pi: np.ndarray
    consistency_margin: np.ndarray
    consistency_gap: float
    residual_rms: np.ndarray
    torque_rms: np.ndarray
    condition: float
    scaled_condition: float
    rows: int
    duration: float
    notes: list[str] = field(default_factory=list)

    def report(self) -> str:
        """A plain-text report: fit, conditioning, base parameters with standard errors, what
        could not be identified and why, consistency."""
        reg = self.regressor
        lines = [f"identification of {reg.model.source or 'the model'}: {self.rows} samples "
                 f"over {self.duration:.3g} s, {reg.n_params} parameters, {self.base.rank} "
                 "identifiable (base)",
                 f"regressor condition number {self.condition:.4g} (unit columns "
                 f"{self.scaled_condition:.4g})", "fit residual RMS per joint [N·m]:"]
        for name, r, s in zip(reg.model.joint_names, self.residual_rms, self.torque_rms):
            lines.append(f"  {name:<24} {r:.4g}  ({100 * r / max(s, 1e-300):.3g} % of its "
                         f"torque RMS {s:.4g})")
        lines.append("base parameters: identified ± standard error (nominal)")
        for name, b, s, b0 in zip(self.base.names, self.beta, self.beta_std, self.beta_nominal):
            lines.append(f"  {b:+.6g} ± {s:.2g} ({b0:+.6g})  {name}")
        lines.append(f"not identifiable ({len(self.base.unidentifiable)}):")
        for name, why in self.base.unidentifiable.items():
            lines.append(f"  {name}: {why}")
        worst = float(np.min(self.consistency_margin))
        lines.append(f"physical consistency: smallest pseudo-inertia eigenvalue {worst:.3g} "
                     f"kg·m², torque change by it on the data {100 * self.consistency_gap:.3g} %")
        lines.extend(self.notes)
        return "\n".join(lines)

    def relative_errors(self, beta_true: np.ndarray) -> np.ndarray:
        """Per base parameter ``|β̂ − β| / max(|β|, 1e-3 |β|_∞)`` (the floor keeps combinations
        that are nearly zero from dividing by nothing)."""
        floor = 1e-3 * np.max(np.abs(beta_true))
        return np.abs(self.beta - beta_true) / np.maximum(np.abs(beta_true), floor)


def _uniform(samples: Samples, model: ManipulatorModel, cutoff: float,
             fit_cutoff: float | None = None):
    """``(grid, q, τ, dt)``: the data in model joint order on a uniform grid (``τ`` shifted by
    its offset), after the checks every refusal of :func:`prepare` and :func:`identify` names
    (``fit_cutoff``: a second filter's edges are dropped too)."""
    names = list(samples.joint_names)
    missing = [j for j in model.joint_names if j not in names]
    if missing:
        raise IdentificationError(f"the data have no joint(s) {missing} of the model (it has "
                                  f"{names}); {RECORD_HINT}")
    col = [names.index(j) for j in model.joint_names]
    t = np.asarray(samples.t, dtype=float)
    q = np.asarray(samples.q, dtype=float)[:, col]
    tau = np.asarray(samples.tau, dtype=float)[:, col]
    if t.size < 10 or not np.all(np.diff(t) > 0):
        raise IdentificationError(f"{t.size} samples (need increasing stamps, many more than "
                                  f"10); {RECORD_HINT}")
    if not (np.all(np.isfinite(q)) and np.all(np.isfinite(tau))):
        raise IdentificationError("the data hold NaN or inf positions or efforts")
    dt = float(np.median(np.diff(t)))
    fs = 1.0 / dt
    if not (0 < cutoff < 0.4 * fs):
        raise IdentificationError(f"the filter cut-off {cutoff:g} Hz must be below 0.4 of the "
                                  f"sampling rate {fs:.4g} Hz")
    if fit_cutoff is not None and not (0 < fit_cutoff <= cutoff):
        raise IdentificationError(f"the fit cut-off {fit_cutoff:g} Hz must be > 0 and at most "
                                  f"the filter cut-off {cutoff:g} Hz")
    grid = np.arange(t[0], t[-1], dt)
    q_u = np.column_stack([np.interp(grid, t, q[:, i]) for i in range(model.n)])
    tau_u = np.column_stack([np.interp(grid, t + samples.tau_offset, tau[:, i])
                             for i in range(model.n)])
    last = cutoff if fit_cutoff is None else fit_cutoff
    need = int(np.ceil(((6.0 + MIN_CUTOFF_PERIODS) / last
                        + (0.0 if fit_cutoff is None else 6.0 / cutoff)) * fs))
    fit = "" if fit_cutoff is None else f" (fit at {fit_cutoff:g} Hz)"
    if grid.size < need:
        raise IdentificationError(
            f"the data span {t[-1] - t[0]:.3g} s; at a {cutoff:g} Hz cut-off{fit} "
            f"identification needs at least {need * dt:.3g} s (much more to "
            f"excite every parameter); {RECORD_HINT}")
    return grid, q_u, tau_u, dt


def _derivatives(q: np.ndarray, dt: float, cutoff: float):
    b, a = signal.butter(4, cutoff * 2.0 * dt)
    qf = signal.filtfilt(b, a, q, axis=0)
    v = np.gradient(qf, dt, axis=0)
    return qf, v, np.gradient(v, dt, axis=0)


def _kept(size: int, edge: int, step: int, jumps: np.ndarray, reach: int) -> np.ndarray:
    keep = np.zeros(size, dtype=bool)
    keep[edge:size - edge:step] = True
    for k in jumps:  # the filters smear a step over their reach: those rows are left out
        keep[max(0, k - reach):k + reach + 1] = False
    if not keep.any():
        raise IdentificationError(f"{jumps.size} torque jumps leave no data to fit; "
                                  f"{RECORD_HINT}")
    return keep


def prepare(samples: Samples, model: ManipulatorModel, *, cutoff: float = DEFAULT_CUTOFF,
            rate: float | None = None) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray,
                                                np.ndarray]:
    """``(t, q, q̇, q̈, τ)`` in model joint order: the data resampled on a uniform grid, filtered
    at ``cutoff`` [Hz] forwards and backwards, differentiated, trimmed and decimated to ``rate``
    [Hz] (default ``4 · cutoff``). The states along a run; :func:`identify` fits on
    :func:`parallel_rows`. Raises :class:`IdentificationError` for data that cannot."""
    grid, q_u, tau_u, dt = _uniform(samples, model, cutoff)
    fs = 1.0 / dt
    qf, v, acc = _derivatives(q_u, dt, cutoff)
    b, a = signal.butter(4, cutoff * 2.0 * dt)
    tf = signal.filtfilt(b, a, tau_u, axis=0)
    edge = int(np.ceil(3.0 * fs / cutoff))  # the filter's transient at each end
    step = max(1, int(round(fs / (rate or 4.0 * cutoff))))
    keep = _kept(grid.size, edge, step, torque_jumps(tau_u), edge)
    return grid[keep], qf[keep], v[keep], acc[keep], tf[keep]


def parallel_rows(samples: Samples, regressor: TorqueRegressor, columns: np.ndarray, *,
                  cutoff: float = DEFAULT_CUTOFF, fit_cutoff: float | None = None,
                  rate: float | None = None):
    """``(t, W, τ, q, jumps)`` for the fit (module docstring, steps 1–2): ``W`` (N, n, len
    columns) the regressor's ``columns`` and ``τ`` (N, n), both low-passed at ``fit_cutoff``
    (default :data:`FIT_CUTOFF_FRACTION` · ``cutoff``) by the same zero-phase filter, trimmed
    and decimated to ``rate`` (default ``4 · fit_cutoff``); ``q`` the filtered positions at
    those rows; ``jumps`` the torque jumps left out (indices on the uniform grid ``t`` came
    from, and that grid)."""
    model = regressor.model
    fit_cutoff = FIT_CUTOFF_FRACTION * cutoff if fit_cutoff is None else float(fit_cutoff)
    grid, q_u, tau_u, dt = _uniform(samples, model, cutoff, fit_cutoff)
    qf, v, acc = _derivatives(q_u, dt, cutoff)
    sub = max(1, int(round(1.0 / (dt * STATE_RATE_FACTOR * cutoff))))
    edge1 = int(np.ceil(3.0 / (dt * cutoff)))
    rows = np.arange(edge1, grid.size - edge1, sub)
    W = np.stack([regressor(qf[k], v[k], acc[k])[:, columns] for k in rows])
    dts = dt * sub
    tau_rows = tau_u
    if sub > 1:  # anti-aliased for the rows' rate, far above what Y of the filtered q holds
        b, a = signal.butter(4, ANTI_ALIAS * 2.0 * dt / dts)
        tau_rows = signal.filtfilt(b, a, tau_u, axis=0)
    b, a = signal.butter(4, fit_cutoff * 2.0 * dts)
    Wf = signal.filtfilt(b, a, W, axis=0)
    tf = signal.filtfilt(b, a, tau_rows[rows], axis=0)
    edge2 = int(np.ceil(3.0 / (dts * fit_cutoff)))
    step = max(1, int(round(1.0 / (dts * (rate or 4.0 * fit_cutoff)))))
    jumps = torque_jumps(tau_u)
    reach = edge1 + edge2 * sub  # on the uniform grid
    on_rows = np.searchsorted(rows, jumps) if jumps.size else jumps
    keep = _kept(rows.size, edge2, step, on_rows, int(np.ceil(reach / sub)))
    return grid[rows[keep]], Wf[keep], tf[keep], qf[rows[keep]], (jumps, grid)


#: a step between two samples larger than this many times the joint's median step is a jump
JUMP_FACTOR = 50.0


def torque_jumps(tau: np.ndarray) -> np.ndarray:
    """The sample indices where some joint's torque steps by more than :data:`JUMP_FACTOR`
    times its median step and by more than 1 % of its range: a command glitch, a contact, a
    safe action — events the smooth model and the filter cannot follow."""
    d = np.abs(np.diff(tau, axis=0))
    median = np.median(d, axis=0)
    span = np.ptp(tau, axis=0)
    big = (d > JUMP_FACTOR * median) & (d > 0.01 * span)
    return np.flatnonzero(big.any(axis=1)) + 1


def identify(model: ManipulatorModel, samples: Samples, *, friction: str = "viscous",
             cutoff: float = DEFAULT_CUTOFF, fit_cutoff: float | None = None,
             rate: float | None = None, max_scaled_condition: float = MAX_SCALED_CONDITION,
             consistency_iterations: int = 500) -> Identification:
    """Identify ``model``'s base parameters (and friction) from ``samples`` (module docstring).

    ``model`` is the nominal model: its structure (bodies, joints, frames) is trusted, its
    masses and inertias are the prior the consistent ``π`` stays nearest to. ``cutoff`` [Hz]
    filters the positions before differentiating, ``fit_cutoff`` [Hz] (default
    :data:`FIT_CUTOFF_FRACTION` · ``cutoff``) the regressor and the torque alike.
    Raises :class:`IdentificationError` when the data do not identify every base parameter.
    """
    reg = TorqueRegressor(model, friction=friction)
    base = base_parameters(reg)
    t, W3, tau, q, (jumps, grid) = parallel_rows(samples, reg, base.independent, cutoff=cutoff,
                                                 fit_cutoff=fit_cutoff, rate=rate)
    n, r = model.n, base.rank
    Wb = W3.reshape(-1, r)
    y = tau.reshape(-1)
    scale = np.linalg.norm(Wb, axis=0)
    dead = scale <= 1e-12 * max(scale.max(), 1e-300)
    if dead.any():
        which = [base.names[j].split(" ")[0] for j in np.flatnonzero(dead)]
        raise IdentificationError(f"the data do not excite {len(which)} base parameter(s) "
                                  f"({', '.join(which[:6])}{' …' if len(which) > 6 else ''}): "
                                  f"the joints barely moved; {RECORD_HINT}")
    sv = np.linalg.svd(Wb / scale, compute_uv=False)
    scaled_cond = float(sv[0] / max(sv[-1], 1e-300))
    if scaled_cond > max_scaled_condition:
        raise IdentificationError(
            f"the data are not exciting: the regressor is rank deficient (condition number "
            f"{scaled_cond:.3g} with unit columns, limit {max_scaled_condition:.3g}): some "
            "combinations of parameters never change the torques over this motion; "
            f"{RECORD_HINT}")
    # weighted least squares: each joint's rows by 1/σ_j of a first, unweighted fit
    beta0 = np.linalg.lstsq(Wb, y, rcond=None)[0]
    res0 = (y - Wb @ beta0).reshape(-1, n)
    sigma = np.sqrt(np.mean(res0 ** 2, axis=0))
    sigma = np.maximum(sigma, 1e-9 * max(float(np.max(np.abs(tau))), 1e-300))
    w = np.tile(1.0 / sigma, t.size)
    Ww, yw = Wb * w[:, None], y * w
    beta, *_ = np.linalg.lstsq(Ww, yw, rcond=None)
    resw = yw - Ww @ beta
    dof = max(1, yw.size - r)
    s2 = float(resw @ resw) / dof
    cov = s2 * np.linalg.inv(Ww.T @ Ww)
    beta_std = np.sqrt(np.maximum(np.diag(cov), 0.0))
    residual = (y - Wb @ beta).reshape(-1, n)
    pi_nominal = reg.parameters()
    pi, gap = consistent_parameters(reg, base, beta, pi_nominal, information=Ww.T @ Ww,
                                    iterations=consistency_iterations)
    notes = []
    if jumps.size:
        notes.append(f"note: {jumps.size} torque jump(s) (at t = "
                     f"{', '.join(f'{grid[k]:.3f}' for k in jumps[:5])}"
                     f"{' …' if jumps.size > 5 else ''} s) and the filter's reach around them "
                     "are left out of the fit")
    residual_rms = np.sqrt(np.mean(residual ** 2, axis=0))
    torque_rms = np.sqrt(np.mean(tau ** 2, axis=0))
    poor = [j for j, r, s_ in zip(model.joint_names, residual_rms, torque_rms)
            if r > POOR_FIT * s_]
    if poor:
        notes.append(f"warning: the fit leaves more than {100 * POOR_FIT:g} % of the torque of "
                     f"{poor} unexplained: the data hold what the model cannot (a saturated or "
                     "diverging run, contacts, friction not modelled: try --friction coulomb); "
                     "check the run before using the result")
    lim = model.limits
    outside = [j for i, j in enumerate(model.joint_names)
               if np.any(q[:, i] < lim.position_lower[i] - 1e-3)
               or np.any(q[:, i] > lim.position_upper[i] + 1e-3)]
    if outside:
        notes.append(f"warning: joint(s) {outside} left their URDF position limits during the "
                     "run")
    if gap > 1e-3:
        notes.append(f"note: no physically consistent parameters reproduce the identified base "
                     f"parameters exactly (gap {gap:.3g}); the written model is the nearest "
                     "consistent one")
    return Identification(
        regressor=reg, base=base, beta=beta, beta_std=beta_std,
        beta_nominal=base.K_full @ pi_nominal, pi=pi,
        consistency_margin=reg.consistency_margin(pi), consistency_gap=gap,
        residual_rms=residual_rms, torque_rms=torque_rms,
        condition=float(np.linalg.cond(Ww)), scaled_condition=scaled_cond,
        rows=int(t.size), duration=float(t[-1] - t[0]), notes=notes)


def consistent_parameters(reg: TorqueRegressor, base: BaseParameters, beta: np.ndarray,
                          prior: np.ndarray, *, information: np.ndarray | None = None,
                          iterations: int = 500) -> tuple[np.ndarray, float]:
    """``(π, gap)``: a physically consistent ``π`` whose base parameters fit ``β``, nearest the
    ``prior`` among those; ``gap = |W (K_full π − β)| / |W β|``, the torque the consistency
    changes on the data relative to the torque (``WᵀW = information``).

    With cvxpy (the ``identify`` extra): the semidefinite program
    ``min |L (K π − β)|² + ρ |T (π − prior)|²`` subject to every body's ``J_b(π) ⪰ ε I`` and the
    friction ``≥ 0`` (``L`` the Cholesky factor of ``information``, the weighted regressor's
    ``WᵀW``, so the first term is the data fit; ``ρ`` small), tried when alternating
    projections between ``K π = β`` and the consistent set (both in the metric ``|T π_b|``)
    leave a gap; the better of the two is kept and its gap reported."""
    T = pseudo_inertia_map()
    p = reg.n_params
    metric_inv = np.eye(p)
    block = np.linalg.inv(T.T @ T)
    for b in range(reg.n_bodies):
        metric_inv[10 * b:10 * b + 10, 10 * b:10 * b + 10] = block
    K = base.K_full
    info = K @ K.T if information is None else information

    def gap_of(x):
        d = K @ x - beta
        return float(np.sqrt(max(d @ info @ d, 0.0) / max(beta @ info @ beta, 1e-300)))

    pi = reg.project(_alternating_projections(reg, K, beta, prior, metric_inv, iterations))
    gap = gap_of(pi)
    if gap > 1e-6:
        try:
            import cvxpy  # noqa: F401
        except ImportError:
            return pi, gap
        other = reg.project(_semidefinite(reg, K, beta, prior, T, info))
        if gap_of(other) < gap:
            pi, gap = other, gap_of(other)
    return pi, gap


def _semidefinite(reg, K, beta, prior, T, information) -> np.ndarray:
    import cvxpy as cp

    p, nb = reg.n_params, reg.n_bodies
    info = information / np.trace(information)
    L = np.linalg.cholesky(info + 1e-12 * np.trace(info) / info.shape[0] * np.eye(len(beta))).T
    scale = np.linalg.norm(L @ beta) or 1.0
    pi = cp.Variable(p)
    fit = cp.sum_squares(L @ (K @ pi - beta)) / scale ** 2
    prior_terms = [T @ (pi[10 * b:10 * b + 10] - prior[10 * b:10 * b + 10]) for b in range(nb)]
    ref = max(float(np.linalg.norm(T @ prior[10 * b:10 * b + 10])) for b in range(nb)) or 1.0
    regular = sum(cp.sum_squares(t) for t in prior_terms) / ref ** 2
    constraints = []
    for b in range(nb):
        if b in reg.massless:
            constraints.append(pi[10 * b:10 * b + 10] == 0)
            continue
        J = cp.reshape(T @ pi[10 * b:10 * b + 10], (4, 4), order="C")
        constraints.append(0.5 * (J + J.T) >> 2 * MIN_EIGENVALUE * np.eye(4))
    if p > 10 * nb:
        constraints.append(pi[10 * nb:] >= 0)
    problem = cp.Problem(cp.Minimize(fit + 1e-12 * regular), constraints)
    try:
        problem.solve(solver=cp.CLARABEL)
    except cp.error.SolverError:
        problem.solve(solver=cp.SCS, eps=1e-9)
    if pi.value is None:
        raise IdentificationError(f"the consistency program did not solve ({problem.status})")
    return np.asarray(pi.value, dtype=float)


def _alternating_projections(reg, K, beta, prior, metric_inv, iterations) -> np.ndarray:
    gain = metric_inv @ K.T @ np.linalg.inv(K @ metric_inv @ K.T)

    def onto_affine(x):
        return x - gain @ (K @ x - beta)

    pi = onto_affine(prior)
    for _ in range(iterations):
        projected = reg.project(pi)
        if np.allclose(projected, pi, rtol=0.0, atol=1e-12):
            break
        pi = onto_affine(projected)
    return pi


def base_of(regressor: TorqueRegressor, base: BaseParameters,
            model: ManipulatorModel) -> np.ndarray:
    """``β`` of another model of the same robot (a true plant, for a comparison)."""
    return base.K_full @ regressor.parameters(model)


def samples_of(t: np.ndarray, x: np.ndarray, u: np.ndarray, names: Sequence[str], *,
               noise: float = 0.0, seed: int = 0, held: bool = True) -> Samples:
    """:class:`Samples` from a ``sim.py`` run (``x = (q, q̇)``, ``u`` held from ``t`` on:
    centred half a period later when ``held``), with Gaussian position noise [rad]."""
    n = len(names)
    q = np.array(x[:, :n], dtype=float)
    if noise:
        q += np.random.default_rng(seed).normal(0.0, noise, q.shape)
    dt = float(np.median(np.diff(t)))
    return Samples(np.asarray(t, float), q, np.asarray(u, float), tuple(names),
                   0.5 * dt if held else 0.0)
