"""The linear model of a sampled loop: the designed ``ż = A z`` discretized with the hold.

What the analysis of a bag predicts a sampled error against (:class:`SampledLoop`) and what a
gain check measures at the period that runs (:func:`check_sampled_loop`: the spectral radius of
:func:`sampled_transition`, and the largest frequency scale of the gains that would hold). numpy
only (:func:`expm`): a controller node checks its gains at start-up and on every live change.
The hold itself, the runtime part, is :mod:`fblin_ros.laws.hold`.
"""
from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from fblin_ros.laws.hold import HOLD_MODES, HoldConfig, chain_split, hold_instant


def expm(M: np.ndarray) -> np.ndarray:
    """``e^M`` of a small square matrix by scaling and squaring a Taylor series, numpy only
    (a node's start-up does not import scipy for it; scipy's ``expm`` is its reference in the
    tests). ``M`` is scaled by ``2^-s`` to a 1-norm ≤ 1/4, where 16 terms leave a remainder
    below ``(1/4)^17/17! ≈ 2e-25`` of the series, then squared ``s`` times."""
    M = np.asarray(M, dtype=float)
    norm = float(np.abs(M).sum(axis=0).max()) if M.size else 0.0
    if not math.isfinite(norm):
        raise ValueError("expm of a matrix with NaN or inf entries")
    s = max(0, math.ceil(math.log2(norm / 0.25))) if norm > 0.25 else 0
    X = M / (2.0 ** s)
    E = np.eye(M.shape[0]) + X
    term = X
    for j in range(2, 17):
        term = term @ X / j
        E += term
    for _ in range(s):
        E = E @ E
    return E


def _taylor(M: np.ndarray, order: int) -> np.ndarray:
    """``Σ_{j ≤ order} M^j / j!``: what an explicit Runge–Kutta method of ``order`` ≤ 4 stages
    does to a linear system over one step (its stability polynomial)."""
    out = np.eye(M.shape[0])
    term = out
    for j in range(1, order + 1):
        term = term @ M / j
        out = out + term
    return out


def sampled_transition(A: np.ndarray, dt: float, mode: str, horizon: float | None = None, *,
                       stages: int | None = None, instant: float | None = None) -> np.ndarray:
    """``Φ`` of ``z_{k+1} = Φ z_k``: the designed ``A`` sampled every ``dt`` [s] with the hold.

    With ``A = A0 − B0 K`` (:func:`chain_split`), ``E = expm(A0 dt)`` and
    ``Γ = ∫_0^dt expm(A0 s) ds B0``, the held ``v`` is ``−K P z_k``:

    * ``zoh``: ``P = I`` — ``Φ = E − Γ K``, the textbook sampled state feedback;
    * ``midpoint``: ``P = Φ_zoh(h)`` — the error ``h`` ahead with the plain ``v`` held;
    * ``predictive``: ``P = expm(A h)`` — the designed closed loop ``h`` ahead; with
      ``instant`` ``θ`` (:func:`hold_instant`, a static law's refinement)
      ``P = (1 − 2θ) I + 2θ expm(A h)``, the command interpolated at ``θ dt``;

    ``h`` = ``horizon`` (default ``dt/2``). ``stages`` replaces each prediction's ``expm`` by
    its Runge–Kutta polynomial (what the controller computes exactly). ``Φ → expm(A dt)`` as
    ``dt → 0``: ``predictive`` agrees with it to O(dt³), ``zoh`` to O(dt²) only. ``mode``
    "continuous" gives ``expm(A dt)``.
    """
    A = np.asarray(A, dtype=float)
    if mode == "continuous":
        return expm(A * dt)
    if mode not in HOLD_MODES:
        raise ValueError(f"hold must be one of {list(HOLD_MODES)} (or 'continuous'), got "
                         f"{mode!r}")
    h = 0.5 * dt if horizon is None else float(horizon)
    A0, B0, K = chain_split(A)
    n, m = B0.shape

    def held(step, exact=True):
        """``(E, Γ)`` of the chain with ``v`` held over ``step``."""
        aug = np.zeros((n + m, n + m))
        aug[:n, :n] = A0 * step
        aug[:n, n:] = B0 * step
        e = expm(aug) if exact or stages is None else _taylor(aug, stages)
        return e[:n, :n], e[:n, n:]

    E, G = held(dt)
    if mode == "zoh":
        return E - G @ K
    if mode == "predictive":
        P = expm(A * h) if stages is None else _taylor(A * h, stages)
        if instant is not None:
            P = (1.0 - 2.0 * instant) * np.eye(n) + (2.0 * instant) * P
        return E - G @ K @ P
    Eh, Gh = held(h, exact=False)
    return E - G @ K @ (Eh - Gh @ K)


@dataclass(frozen=True)
class SampledLoop:
    """The designed ``A`` of a controller and the hold its sampled loop used: the linear model a
    sampled bag is predicted against (:meth:`transition`).

    Attributes
    ----------
    A : ndarray (n_z, n_z)
        The designed continuous closed loop ``ż = A z``.
    hold : HoldConfig
    telemetry_every : int
        The controller published its error every this many states (``telemetry_every``).
    static : bool
        A static law (no compensator): ``predictive`` refines the held command to
        :func:`hold_instant` when ``hold.refine``.
    exact_flow : bool
        The controller predicts its closed loop in closed form
        (``Controller.closed_loop_flow``: computed torque), so ``predictive`` holds
        ``expm(A h)``, not its ``hold.stages`` Runge–Kutta polynomial.
    """

    A: np.ndarray
    hold: HoldConfig = HoldConfig()
    telemetry_every: int = 1
    static: bool = True
    exact_flow: bool = False

    def transition(self, dt: float, period: float, first: bool = False) -> np.ndarray:
        """``Φ`` over ``dt`` [s] between two error samples of a loop sampled every ``period``
        [s]: ``round(dt/period)`` (at least 1) equal steps, each with the hold half a period
        ahead; the ``first`` state and a gap beyond ``max_gap`` hold the plain command."""
        n = max(1, int(round(dt / period)))
        step = dt / n
        hold = self.hold
        if hold.mode == "zoh" or step > hold.max_gap:
            return np.linalg.matrix_power(sampled_transition(self.A, step, "zoh"), n)
        instant = (hold_instant(self.A, period) if hold.mode == "predictive" and hold.refine
                   and self.static else None)
        stages = None if self.exact_flow and hold.mode == "predictive" else hold.stages
        rest = sampled_transition(self.A, step, hold.mode, 0.5 * period, stages=stages,
                                  instant=instant)
        if first:
            return np.linalg.matrix_power(rest, n - 1) @ sampled_transition(self.A, step, "zoh")
        return np.linalg.matrix_power(rest, n)

    def eigenvalues(self, period: float) -> list[complex]:
        """The sampled loop's poles as continuous-time eigenvalues ``log(μ)/T`` [1/s] (``μ`` the
        eigenvalues of ``Φ(T)``), sorted by real, then imaginary part."""
        mu = np.linalg.eigvals(self.transition(period, period))
        lam = np.log(mu.astype(complex)) / period
        return sorted((complex(v) for v in lam), key=lambda v: (v.real, v.imag))


# -- the gain check: does the sampled loop that runs hold these gains? ----------------------------
def chain_depths(A: np.ndarray) -> np.ndarray:
    """Each error state's derivative order in its chain (0: a chain's ``e``, 1: its ``ė``, …)."""
    A0, _, _ = chain_split(A)
    n = A0.shape[0]
    depth = np.full(n, -1)
    depth[~A0.any(axis=0)] = 0  # no state's derivative: each chain's e
    for _ in range(n):
        for i, j in zip(*np.nonzero(A0)):  # ż_i = z_j: z_j is one derivative above z_i
            if depth[i] >= 0 and depth[j] < 0:
                depth[j] = depth[i] + 1
    if (depth < 0).any():
        raise ValueError("the closed-loop matrix is not a set of integrator chains")
    return depth


def frequency_scaled(A: np.ndarray, scale: float) -> np.ndarray:
    """The designed loop ``scale`` times faster: every eigenvalue of ``A`` times ``scale``, the
    damping ratios kept — in each chain ``e⁽ʳ⁾ + k_{r−1} e⁽ʳ⁻¹⁾ + … + k_0 e = 0`` the gain
    ``k_j`` becomes ``scale^{r−j} k_j`` (``k_p → s² k_p``, ``k_d → s k_d``;
    ``natural_frequency → s ω_n``)."""
    A0, B0, K = chain_split(A)
    depth = chain_depths(A)
    top = np.flatnonzero(B0.any(axis=1))  # the rows ż_i = v: the chains' top derivatives
    power = (depth[top] + 1)[:, None] - depth[None, :]
    return A0 - B0 @ (K * float(scale) ** power)


@dataclass(frozen=True)
class LoopCheck:
    """The spectral radius of a sampled loop (:func:`check_sampled_loop`).

    Attributes
    ----------
    radius : float
        The largest spectral radius of ``Φ`` over the periods and holds checked (``< 1``: the
        sampled error decays).
    period : float [s]
        The period it was found at.
    hold : str
        The hold it was found with (``predictive``; ``predictive, RK<stages> prediction (…)``:
        the Runge–Kutta prediction a computed-torque controller uses while its command
        saturates or its reference is clipped; ``zoh``; …).
    scale : float
        The largest frequency scale of the gains (:func:`frequency_scaled`) at which every
        loop checked still holds (1 when these gains hold; below 1 when they do not).
    """

    radius: float
    period: float
    hold: str
    scale: float = 1.0

    @property
    def holds(self) -> bool:
        return self.radius < 1.0

    def describe(self) -> str:
        """One sentence: the radius, the period and the hold."""
        mode, _, staged = self.hold.partition(", ")
        hold = f"the {mode} hold" + (f"'s {staged}" if staged else "")
        return (f"spectral radius {self.radius:.4f} {'<' if self.holds else '≥'} 1 at "
                f"T = {self.period * 1e3:g} ms with {hold}")


def _loops(loop: SampledLoop) -> list[tuple[str, SampledLoop]]:
    """The holds a loop runs with: the configured one; with a closed-form flow its Runge–Kutta
    prediction too (used while the command saturates or the reference is clipped)."""
    out = [(loop.hold.mode, loop)]
    if loop.exact_flow and loop.hold.mode == "predictive":
        staged = SampledLoop(loop.A, loop.hold, loop.telemetry_every, loop.static, False)
        out.append((f"predictive, RK{loop.hold.stages} prediction (used while the command "
                    "saturates)", staged))
    return out


def spectral_radius(loop: SampledLoop, period: float) -> tuple[float, str]:
    """``(ρ, hold)``: the largest spectral radius of ``Φ(T)`` over the holds the loop runs with
    (:func:`_loops`) at period ``T`` [s], and the hold it belongs to."""
    worst = (-1.0, loop.hold.mode)
    for name, lp in _loops(loop):
        with np.errstate(all="ignore"):
            Phi = lp.transition(period, period)
            rho = float(np.max(np.abs(np.linalg.eigvals(Phi)))) if np.isfinite(Phi).all() \
                else math.inf
        if not math.isfinite(rho):
            rho = math.inf
        if rho > worst[0]:
            worst = (rho, name)
    return worst


def check_sampled_loop(loop: SampledLoop, periods) -> LoopCheck:
    """Whether the sampled loop holds its gains at every period in ``periods`` [s] (None or
    non-positive entries skipped): the worst :func:`spectral_radius`, and — when it is ≥ 1 — the
    largest frequency scale ``s < 1`` of the gains (:func:`frequency_scaled`) at which the loop
    holds at every period (halving from 1 to a stable scale, then bisection to 1e-3 of it).

    This is the check a controller node runs on its gains at start-up (its ``control_period``)
    and on every live change (that and the measured period); ``fblin config`` refuses the same
    way offline.
    """
    periods = sorted({float(T) for T in periods if T is not None and T > 0.0})
    if not periods:
        raise ValueError("check_sampled_loop needs at least one period > 0 [s]")

    def worst(A):
        lp = SampledLoop(A, loop.hold, loop.telemetry_every, loop.static, loop.exact_flow)
        return max(((*spectral_radius(lp, T), T) for T in periods), key=lambda r: r[0])

    rho, hold, T = worst(loop.A)
    if rho < 1.0:
        return LoopCheck(rho, T, hold, 1.0)
    hi, lo = 1.0, 0.5
    while lo > 1e-9 and worst(frequency_scaled(loop.A, lo))[0] >= 1.0:
        hi, lo = lo, lo / 2.0
    while hi - lo > 1e-3 * lo:
        mid = 0.5 * (lo + hi)
        if worst(frequency_scaled(loop.A, mid))[0] < 1.0:
            lo = mid
        else:
            hi = mid
    return LoopCheck(rho, T, hold, lo)


def sampled_loop_of(controller, A: np.ndarray | None = None) -> SampledLoop:
    """The sampled loop a :class:`~fblin_ros.laws.controller.Controller` runs: its designed
    ``A`` (its ``augmented_closed_loop_matrix`` where it has one: the loop with an observer's
    errors; or ``A``, a candidate gain set's) with its hold; static when it has no compensator,
    in closed form when it predicts its loop so (``closed_loop_flow`` overridden)."""
    from fblin_ros.laws.controller import Controller

    exact = (type(controller).closed_loop_flow is not Controller.closed_loop_flow
             and getattr(controller, "law", None) is not None
             and getattr(controller.law, "__name__", "") == "computed_torque")
    if A is None:  # a law with an observer: the loop with the observer's errors
        A = getattr(controller, "augmented_closed_loop_matrix", None)
        A = controller.closed_loop_matrix if A is None else A
    return SampledLoop(np.asarray(A, dtype=float), controller.hold_config,
                       static=controller.n_xi == 0, exact_flow=exact)
