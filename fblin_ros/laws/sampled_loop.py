"""The linear model of a sampled loop: the designed ``ż = A z`` discretized with the hold.

What the analysis of a bag predicts a sampled error against (:class:`SampledLoop`) and what a
gain check measures at the period that runs (the spectral radius of :func:`sampled_transition`).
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
    import scipy.linalg  # the analysis of a bag, not a node's start-up

    A = np.asarray(A, dtype=float)
    if mode == "continuous":
        return scipy.linalg.expm(A * dt)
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
        e = scipy.linalg.expm(aug) if exact or stages is None else _taylor(aug, stages)
        return e[:n, :n], e[:n, n:]

    E, G = held(dt)
    if mode == "zoh":
        return E - G @ K
    if mode == "predictive":
        P = scipy.linalg.expm(A * h) if stages is None else _taylor(A * h, stages)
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
