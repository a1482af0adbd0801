"""The closed-loop eigenvalues identified from the data: least squares ``z_{k+1} = F z_k``.

Over the uniformly spaced samples of the error state ``z`` (intervals equal to the nominal one,
the median of the first block's), the normal equations ``F Sxx = Syx`` (``Sxx = Σ z_k z_kᵀ``,
``Syx = Σ z_{k+1} z_kᵀ``) are accumulated in a stream; then ``A_id = log(F) / Δt`` and its
eigenvalues ``λ = log(μ) / Δt`` (``μ`` the eigenvalues of ``F``) sit next to the designed ones.

Only the transient is used: once ``|z|`` has decayed to :data:`IDENTIFY_FRACTION` of ``|z0|``,
what is left is driven (the hold of a sampled loop, noise, model error) rather than the
autonomous ``ż = A z``. A fit whose scaled Gram matrix is worse conditioned than
:data:`IDENTIFY_MAX_CONDITION` is not reported: some direction of ``z`` is not excited on its own.
"""
from __future__ import annotations

from dataclasses import dataclass

import numpy as np

IDENTIFY_FRACTION = 0.05  # identification uses the samples with |z| >= this · |z0|
IDENTIFY_MAX_CONDITION = 1e6  # of the scaled Gram matrix; beyond, the fit is not reported


@dataclass
class Identified:
    """Closed-loop eigenvalues identified from the data: ``eigenvalues`` [1/s] (sorted by real,
    then imaginary part), the ``sample_period`` [s] and number of ``samples`` (steps) of the fit,
    the ``condition`` number of its scaled Gram matrix."""

    eigenvalues: list[complex]
    sample_period: float
    samples: int
    condition: float


class Identifier:
    """Streaming least squares ``z_{k+1} ≈ F z_k`` of an error state of size ``n_z``.

    Feed blocks with :meth:`add_batch` (stamps [ns], ``z`` rows) after :attr:`z0` (the first
    error state, the reference of :data:`IDENTIFY_FRACTION`) is set; :meth:`result` gives the
    eigenvalues, or None when the data do not determine them.
    """

    def __init__(self, n_z: int) -> None:
        self.n_z = n_z
        self.z0: np.ndarray | None = None
        self._dt_nominal: int | None = None  # [ns]
        self._sxx = np.zeros((n_z, n_z))
        self._syx = np.zeros((n_z, n_z))
        self._n_id = 0
        self._z_prev: np.ndarray | None = None
        self._t_prev_ns: int | None = None
        #: why :meth:`result` gave None (a sentence), else None
        self.reason: str | None = None

    def add_batch(self, t_ns: np.ndarray, z: np.ndarray) -> None:
        """One block: stamps [ns] (N,) and error states (N, n_z), continuing the last block."""
        if self._z_prev is not None:
            t_all = np.concatenate([[self._t_prev_ns], t_ns])
            z_all = np.vstack([self._z_prev, z])
        else:
            t_all, z_all = t_ns, z
        if len(t_all) < 2:
            self._z_prev, self._t_prev_ns = z[-1], int(t_ns[-1])
            return
        dts = np.diff(t_all)
        if self._dt_nominal is None:
            pos = dts[dts > 0]
            if len(pos) == 0:
                self._z_prev, self._t_prev_ns = z[-1], int(t_ns[-1])
                return
            self._dt_nominal = int(np.median(pos))
        ok = np.abs(dts - self._dt_nominal) <= max(1, 0.001 * self._dt_nominal)
        big = np.linalg.norm(z_all[:-1], axis=1) >= IDENTIFY_FRACTION * np.linalg.norm(self.z0)
        ok &= big
        X, Y = z_all[:-1][ok], z_all[1:][ok]
        self._sxx += X.T @ X
        self._syx += Y.T @ X
        self._n_id += int(ok.sum())
        self._z_prev, self._t_prev_ns = z[-1], int(t_ns[-1])

    def result(self) -> Identified | None:
        """The identified eigenvalues, or None (too few steps, a direction not excited)."""
        n = self.n_z
        if self._n_id < 4 * n or self._dt_nominal is None:
            self.reason = (f"{self._n_id} evenly spaced steps with |z| >= {IDENTIFY_FRACTION:g} "
                           f"|z(0)|, {4 * n} needed: the transient is too short or too small")
            return None
        # scale each component of z to unit RMS: the eigenvalues of F do not change, and the
        # condition number then measures excitation, not units
        d = np.sqrt(np.diag(self._sxx))
        if np.any(d <= 0) or not np.all(np.isfinite(d)):
            self.reason = "a component of the error stays zero: nothing to fit it from"
            return None
        D = np.diag(1.0 / d)
        sxx, syx = D @ self._sxx @ D, D @ self._syx @ D
        cond = float(np.linalg.cond(sxx))
        if not np.isfinite(cond) or cond > IDENTIFY_MAX_CONDITION:
            # some direction of z is not excited on its own: nothing to identify
            self.reason = (f"the error's directions are not excited independently (condition "
                           f"{cond:.1e} > {IDENTIFY_MAX_CONDITION:.0e}): the errors moved alike, "
                           "or one barely moved")
            return None
        F = np.linalg.solve(sxx.T, syx.T).T  # F = Syx Sxx⁻¹ (scaled)
        dt = self._dt_nominal * 1e-9
        mu = np.linalg.eigvals(F)
        if np.any(np.abs(mu) < 1e-300):
            self.reason = "a step map eigenvalue is zero (no continuous-time eigenvalue)"
            return None
        lam = np.log(mu.astype(complex)) / dt
        order = np.lexsort((lam.imag, lam.real))
        return Identified([complex(x) for x in lam[order]], dt, self._n_id, cond)
