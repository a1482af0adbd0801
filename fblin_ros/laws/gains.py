"""Gains of the linear error dynamics that feedback linearization leaves behind.

After linearization each output ``y_i`` obeys ``y_i^(γ) = v_i`` and the tracking law
``v = y_d^(γ) − Σ_{j<γ} k_j (y^(j) − y_d^(j))`` gives the error chain ``e^(γ) + k_{γ−1} e^(γ−1) + … +
k_0 e = 0``, i.e. ``ż = A z`` with ``A`` in companion form. This module builds ``A``, checks it is
Hurwitz (eigenvalues and, for γ ≤ 4, the Routh–Hurwitz conditions of docs/theory.md) and turns
closed-loop poles or (ω_n, ζ) into gains.
"""
from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass, field

import numpy as np


class GainError(ValueError):
    """A gain set that does not give a Hurwitz (exponentially stable) error dynamics."""


def _as_float_array(values, name: str) -> np.ndarray:
    arr = np.asarray(values, dtype=float)
    if not np.all(np.isfinite(arr)):
        raise GainError(f"{name} must be finite, got {arr.tolist()}")
    return arr


def gains_from_poles(poles: Sequence[complex]) -> np.ndarray:
    """Coefficients ``k_0..k_{γ−1}`` of ``Π (s − p_i) = s^γ + k_{γ−1} s^{γ−1} + … + k_0``.

    Complex poles must come in conjugate pairs; every pole must have a negative real part.
    Returns the gains in ascending order of derivative, shape ``(γ,)``.
    """
    p = np.asarray(poles, dtype=complex).ravel()
    if p.size == 0:
        raise GainError("at least one closed-loop pole is needed")
    if np.any(~np.isfinite(p)):
        raise GainError(f"poles must be finite, got {p.tolist()}")
    if np.any(p.real >= 0.0):
        raise GainError(f"every closed-loop pole needs a negative real part, got {p.tolist()}")
    coeffs = np.poly(p)  # [1, c_{γ-1}, ..., c_0]
    if np.max(np.abs(coeffs.imag)) > 1e-9 * max(1.0, np.max(np.abs(coeffs.real))):
        raise GainError(f"complex poles must come in conjugate pairs, got {p.tolist()}")
    return coeffs.real[1:][::-1].copy()


def gains_from_natural_frequency(omega_n: float, zeta: float) -> tuple[float, float]:
    """``(k_p, k_d) = (ω_n², 2 ζ ω_n)`` for the second-order chain ``ë + k_d ė + k_p e = 0``."""
    if not (np.isfinite(omega_n) and omega_n > 0.0):
        raise GainError(f"natural frequency must be > 0 rad/s, got {omega_n}")
    if not (np.isfinite(zeta) and zeta > 0.0):
        raise GainError(f"damping ratio must be > 0, got {zeta}")
    return float(omega_n**2), float(2.0 * zeta * omega_n)


def companion_matrix(chain_gains: Sequence[float]) -> np.ndarray:
    """``A`` of ``e^(γ) = −Σ k_j e^(j)`` in the state ``(e, ė, …, e^(γ−1))``, shape ``(γ, γ)``."""
    k = _as_float_array(chain_gains, "chain gains").ravel()
    g = k.size
    A = np.zeros((g, g))
    A[:-1, 1:] = np.eye(g - 1)
    A[-1, :] = -k
    return A


def routh_hurwitz(chain_gains: Sequence[float]) -> tuple[bool, str]:
    """Routh–Hurwitz test of ``s^γ + k_{γ−1} s^{γ−1} + … + k_0`` for γ = 1..4.

    Returns ``(ok, reason)``; for γ = 4 the conditions are those of docs/theory.md:
    all ``k_i > 0``, ``k3 k2 > k1`` and ``k3 k2 k1 > k1² + k3² k0``.
    """
    k = np.asarray(chain_gains, dtype=float).ravel()
    g = k.size
    if np.any(k <= 0.0):
        return False, f"every gain must be > 0 (Routh–Hurwitz), got {k.tolist()}"
    if g <= 2:
        return True, "all coefficients positive"
    if g == 3:
        k0, k1, k2 = k
        if k2 * k1 > k0:
            return True, "k2 k1 > k0"
        return False, f"need k2·k1 > k0, got {k2 * k1:g} <= {k0:g}"
    if g == 4:
        k0, k1, k2, k3 = k
        if not k3 * k2 > k1:
            return False, f"need k3·k2 > k1, got {k3 * k2:g} <= {k1:g}"
        if not k3 * k2 * k1 > k1**2 + k3**2 * k0:
            return False, (
                f"need k3·k2·k1 > k1² + k3²·k0, got {k3 * k2 * k1:g} <= {k1**2 + k3**2 * k0:g}"
            )
        return True, "k_i > 0, k3 k2 > k1, k3 k2 k1 > k1² + k3² k0"
    eig = np.linalg.eigvals(companion_matrix(k))
    return bool(np.all(eig.real < 0)), f"eigenvalues {np.round(eig, 6).tolist()}"


@dataclass(frozen=True)
class ChainGains:
    """Per-output gains of ``γ``-th order error chains, validated Hurwitz on creation.

    Attributes
    ----------
    k : ndarray, shape (p, γ)
        ``k[i, j]`` multiplies ``e_i^(j)``: row ``i`` is output ``i``, column ``j`` the derivative.
        For computed torque (γ = 2) column 0 is ``k_p`` [1/s²] and column 1 is ``k_d`` [1/s].
    kp, kd : ndarray, shape (p,)
        For γ = 2 only: ``k[:, 0]`` and ``k[:, 1]`` as contiguous vectors (``None`` otherwise).
    feedback_matrix : ndarray, shape (p, γ p)
        ``K = [diag(k[:, 0]), …, diag(k[:, γ−1])]``, read-only: ``v = y_d^(γ) − K z`` for the
        error ``z = (e, ė, …, e^(γ−1))`` stacked derivative-major (one product per cycle).
    """

    k: np.ndarray
    names: tuple[str, ...] = field(default=())
    kp: np.ndarray = field(init=False, repr=False, compare=False, default=None)
    kd: np.ndarray = field(init=False, repr=False, compare=False, default=None)
    feedback_matrix: np.ndarray = field(init=False, repr=False, compare=False, default=None)

    def __post_init__(self) -> None:
        k = np.atleast_2d(_as_float_array(self.k, "gains"))
        object.__setattr__(self, "k", k)
        k.setflags(write=False)
        # second-order chains (computed torque, PFL): the columns as contiguous vectors
        if k.shape[1] == 2:
            object.__setattr__(self, "kp", np.ascontiguousarray(k[:, 0]))
            object.__setattr__(self, "kd", np.ascontiguousarray(k[:, 1]))
        K = np.hstack([np.diag(col) for col in k.T])
        K.setflags(write=False)
        object.__setattr__(self, "feedback_matrix", K)
        for i, row in enumerate(k):
            ok, reason = routh_hurwitz(row)
            label = self.names[i] if i < len(self.names) else f"output {i}"
            if not ok:
                raise GainError(f"gains for {label} are not Hurwitz: {reason}")

    @property
    def order(self) -> int:
        """Relative degree ``γ`` of each chain."""
        return int(self.k.shape[1])

    @property
    def n_outputs(self) -> int:
        return int(self.k.shape[0])

    @classmethod
    def from_poles(cls, poles: Sequence[complex] | Sequence[Sequence[complex]], n_outputs: int,
                   names: tuple[str, ...] = ()) -> ChainGains:
        """The same poles for every output (a flat list) or one pole list per output."""
        arr = np.asarray(poles, dtype=complex)
        if arr.ndim == 1:
            rows = [gains_from_poles(arr)] * n_outputs
        else:
            if arr.shape[0] != n_outputs:
                raise GainError(f"expected pole lists for {n_outputs} outputs, got {arr.shape[0]}")
            rows = [gains_from_poles(r) for r in arr]
        return cls(np.array(rows), names)

    def closed_loop_matrix(self) -> np.ndarray:
        """``A`` of ``ż = A z`` with ``z = (e, ė, …, e^(γ−1))`` stacked by derivative.

        ``z[j*p + i] = e_i^(j)``, i.e. for γ = 2 ``z = (e, ė)`` and
        ``A = [[0, I], [−diag(k_p), −diag(k_d)]]`` — the lecture's (10) with per-joint gains.
        """
        p, g = self.k.shape
        A = np.zeros((p * g, p * g))
        A[: p * (g - 1), p:] = np.eye(p * (g - 1))
        for j in range(g):
            A[p * (g - 1):, p * j: p * (j + 1)] = -np.diag(self.k[:, j])
        return A

    def eigenvalues(self) -> np.ndarray:
        return np.linalg.eigvals(self.closed_loop_matrix())

    def feedback(self, errors: np.ndarray) -> np.ndarray:
        """``Σ_j k_j ⊙ e^(j)`` for ``errors`` of shape ``(γ, p)`` (row j is the j-th derivative)."""
        return np.einsum("ij,ji->i", self.k, errors)
