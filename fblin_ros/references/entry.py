"""Entering a reference from where the vehicle is: the base reference plus an offset that starts
at the measured error and fades to zero, smoothly, over a duration the vehicle can fly.

A feedback-linearizing law that starts far from its reference runs the designed error transient
``z(t) = e^{A t} z0``; with fast poles and a large ``z0`` that transient asks for more thrust,
tilt or torque than the vehicle has, the command saturates and the loop is no longer the linear
one the gains were proven for. Entering through :class:`EntryBlend` instead starts the law with
zero error on a reference that *is* the vehicle's state at ``t0`` and becomes the base reference
after ``duration``: nothing but the reference's own feasibility limits the entry, and that is
checked before the blend is used (``ThrustVectoredController.enter``).
"""
from __future__ import annotations

import math

import numpy as np

__all__ = ["EntryBlend", "blend_coefficients"]


def blend_coefficients(offset: np.ndarray, duration: float) -> np.ndarray:
    """Coefficients ``c[j, i]`` of the polynomials ``Δ_i(τ) = Σ_j c[j, i] τ^j`` of degree
    ``2m + 1`` with ``Δ_i^(k)(0) = offset[k, i]`` and ``Δ_i^(k)(duration) = 0`` for
    ``k = 0..m`` (``m + 1 = offset.shape[0]``): the unique rest-to-rest Hermite blend, ``C^m`` at
    both ends."""
    d = np.asarray(offset, dtype=float)
    m = d.shape[0] - 1
    T = float(duration)
    c = np.zeros((2 * m + 2, d.shape[1]))
    for k in range(m + 1):  # the start: Δ^(k)(0) = c_k k!
        c[k] = d[k] / math.factorial(k)
    # the end: Σ_j c_j j!/(j − k)! T^(j − k) = 0 for k = 0..m, unknowns c_{m+1..2m+1}
    M = np.zeros((m + 1, m + 1))
    rhs = np.zeros((m + 1, d.shape[1]))
    for k in range(m + 1):
        for j in range(2 * m + 2):
            if j < k:
                continue
            a = math.factorial(j) / math.factorial(j - k) * T ** (j - k)
            if j <= m:
                rhs[k] -= a * c[j]
            else:
                M[k, j - m - 1] = a
    c[m + 1:] = np.linalg.solve(M, rhs)
    return c


class EntryBlend:
    """``base(t) + Δ(t − t0)`` for ``t0 ≤ t < t0 + duration``, ``base(t)`` after (and its value at
    ``t0`` before).

    Parameters
    ----------
    base : Reference
        The reference to enter (``dim``, ``order``, ``derivatives``).
    t0 : float
        When the entry starts [s].
    offset : array, shape (m + 1, dim)
        ``Δ^(k)(0)``: the vehicle's output derivatives minus the base's at ``t0``, ``k = 0..m``
        (the measured error of a law of relative degree ``m + 1``; rows a chain does not have are
        zero).
    duration : float
        ``> 0`` [s]: from ``t0 + duration`` on the blend is ``base`` itself.

    ``Δ`` is the polynomial of degree ``2m + 1`` of :func:`blend_coefficients`: every derivative up
    to the ``m``-th is continuous at both ends, so a law of relative degree ``m + 1`` sees no jump
    in its feedforward when the blend ends.
    """

    def __init__(self, base, t0: float, offset, duration: float) -> None:
        if not (math.isfinite(duration) and duration > 0.0):
            raise ValueError(f"an entry blend needs a duration > 0 s, got {duration}")
        d = np.atleast_2d(np.asarray(offset, dtype=float))
        if d.shape[1] != base.dim or not np.all(np.isfinite(d)):
            raise ValueError(f"the offset needs finite rows of {base.dim} values, got shape "
                             f"{d.shape}")
        self.base = base.base if isinstance(base, EntryBlend) else base
        self.dim, self.order = base.dim, base.order
        self.t0, self.duration = float(t0), float(duration)
        self.offset = d
        c = blend_coefficients(d, duration)
        p = c.shape[0]
        # row k of the derivatives is Σ_j C[k, j] τ^j with C[k, j] = c_{j+k} (j+k)!/j!
        C = np.zeros((self.order + 1, p, self.dim))
        for k in range(min(self.order, p - 1) + 1):
            for j in range(p - k):
                C[k, j] = c[j + k] * (math.factorial(j + k) / math.factorial(j))
        self._C = C
        self._powers = np.arange(p)

    def offset_at(self, t: float) -> np.ndarray:
        """``Δ^(k)(t − t0)``, shape ``(order + 1, dim)`` (zero from ``t0 + duration`` on)."""
        tau = min(max(t - self.t0, 0.0), self.duration)
        if tau >= self.duration:
            return np.zeros((self.order + 1, self.dim))
        return np.tensordot(tau ** self._powers, self._C, axes=([0], [1]))

    def derivatives(self, t: float) -> np.ndarray:
        if t >= self.t0 + self.duration:
            return self.base.derivatives(t)
        return self.base.derivatives(max(t, self.t0)) + self.offset_at(t)


class LinearTransient:
    """What the outputs fly under the designed error dynamics from ``z0`` at ``t0``: ``base(t)``
    plus ``e(t)`` with ``z(t) = e^{A (t − t0)} z0`` — the path a law takes when it starts with
    the error ``z0`` and nothing saturates (its flat inputs tell whether it can).

    Parameters
    ----------
    base : Reference
    t0 : float
        [s]
    A : ndarray, shape (N, N)
        The designed closed loop ``ż = A z``.
    z0 : ndarray, shape (N,)
    layout : sequence of (int, int)
        ``layout[n] = (i, j)``: ``z[n]`` is output ``i``'s ``j``-th derivative error. Output
        ``i``'s highest ``j`` + 1 is its chain length ``γ_i``; its derivatives beyond come from
        ``A``: ``e_i^(γ_i + r) = (A^(r+1) z)[index of (i, γ_i − 1)]``.
    """

    def __init__(self, base, t0: float, A, z0, layout) -> None:
        from scipy.linalg import expm  # only a start-up check needs it

        self._expm = expm
        self.base, self.t0 = base, float(t0)
        self.dim, self.order = base.dim, base.order
        self.A = np.asarray(A, dtype=float)
        self.z0 = np.asarray(z0, dtype=float).reshape(-1)
        self.layout = [tuple(map(int, key)) for key in layout]
        self._top = {}
        for n, (i, j) in enumerate(self.layout):
            if j >= self._top.get(i, (-1, -1))[0]:
                self._top[i] = (j, n)

    def error(self, t: float) -> np.ndarray:
        """``e_i^(k)(t)``, shape ``(order + 1, dim)``."""
        z = self._expm(self.A * max(t - self.t0, 0.0)) @ self.z0
        out = np.zeros((self.order + 1, self.dim))
        for n, (i, j) in enumerate(self.layout):
            if j <= self.order:
                out[j, i] = z[n]
        w = z
        for r in range(1, self.order + 1):
            w = self.A @ w
            for i, (j, n) in self._top.items():
                if j + r <= self.order:
                    out[j + r, i] = w[n]
        return out

    def derivatives(self, t: float) -> np.ndarray:
        return self.base.derivatives(t) + self.error(t)
