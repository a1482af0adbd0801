"""Internal and zero dynamics of partial feedback linearization, and the Theorem 1 verdict.

In closed loop with a PFL law the state splits into the linearized error ``z = (y − y_d, ẏ − ẏ_d)``,
``ż = A z`` (22)/(33), and the internal state ``η = (η1, η2)``, ``η̇ = w(z, η, t)`` (23)/(34):

* collocated (docs/theory.md errata 2: ``η ∈ R^{2ℓ}``): ``η = (q1, q̇1)``, ``η̇1 = η2`` (20),
  ``η̇2 = −M11⁻¹ (M12 (ÿ_d − k_p z1 − k_d z2) + h1 + φ1)`` (21);
* non-collocated (errata 2: the internal coordinates are ``q2``): ``η = (q2, q̇2)``, ``η̇1 = η2``
  (31), ``η̇2 = −M12† (M11 (ÿ_d − k_p z1 − k_d z2) + h1 + φ1)`` (32);

with ``M``, ``h``, ``φ`` evaluated at ``q = (y_d + z1, η1)``, ``q̇ = (ẏ_d + z2, η2)``. The zero
dynamics is ``η̇ = w(0, η, t)`` (24)/(35).

Theorem 1: if ``(0, η0)`` is an equilibrium and ``A`` is Hurwitz, ``(0, η0)`` is locally stable
(asymptotically stable, unstable) when ``η0`` is for the zero dynamics. :func:`classify` decides the
zero dynamics' ``η0`` from the linearization ``J = ∂w(0, η, ·)/∂η`` at ``η0`` (central differences):

* an eigenvalue with ``Re λ > 0`` → unstable (Lyapunov's indirect method);
* every ``Re λ < 0`` → asymptotically stable;
* otherwise (eigenvalues on the imaginary axis) the linearization alone does not decide, unless
  - ``w(0, ·)`` is affine near ``η0`` (checked numerically): then linear theory is exact —
    stable iff the imaginary-axis eigenvalues are semisimple, unstable with a Jordan block
    (the cart-pole non-collocated case: ``ẍ = 0``, the cart drifts);
  - the linearization is a centre (all ``λ`` non-zero and imaginary) and the zero dynamics is
    *conservative* (collocated law at a setpoint on a frictionless model: the locked actuated
    joints leave a Lagrangian system, ``K = ∂φ1/∂q1 ≻ 0`` ⇔ centre: stable by
    Lagrange–Dirichlet), or ``η ∈ R²`` and the zero dynamics is *reversible* (``η̇2`` even in
    ``η2``, checked numerically: stable by the reversible-centre theorem, Strogatz Thm 6.6.1);
  - else inconclusive.
"""
from __future__ import annotations

import enum
from collections.abc import Callable
from dataclasses import dataclass

import numpy as np

from fblin_ros.laws.gains import ChainGains
from fblin_ros.laws.joint_split import (COLLOCATED, JointSplit, PartialLinearizationError,
                                        check_mode, partition)
from fblin_ros.laws.partial import (DEFAULT_COUPLING_THRESHOLD, coupling_scale,
                                    right_pseudo_inverse)


class Verdict(enum.Enum):
    """Theorem 1's classes for an equilibrium ``η0`` of the zero dynamics."""

    ASYMPTOTICALLY_STABLE = "asymptotically stable"
    STABLE = "stable"
    UNSTABLE = "unstable"
    INCONCLUSIVE = "inconclusive"


class _Constant:
    """A setpoint reference ``y_d`` (all derivatives zero), for the equilibrium analysis."""

    order = 2

    def __init__(self, y_d: np.ndarray) -> None:
        self.y_d = np.atleast_1d(np.asarray(y_d, dtype=float))
        self.dim = self.y_d.size

    def derivatives(self, t: float) -> np.ndarray:
        out = np.zeros((3, self.dim))
        out[0] = self.y_d
        return out


class InternalDynamics:
    """``w(z, η, t)`` of (20)–(21) or (31)–(32) for one model, split, mode, gains and reference.

    Parameters
    ----------
    model
        ``mass_matrix(q)``, ``bias(q, q̇)`` (``= h + φ``), ``joint_names``, ``n``.
    split : JointSplit
    mode : {"collocated", "noncollocated"}
    gains : ChainGains
        The law's ``(k_p, k_d)`` per output joint.
    reference
        ``derivatives(t)`` of the output, shape ``(≥3, p)``; or an array ``y_d`` for a setpoint.
    coupling_threshold : float
        As in :func:`~fblin_ros.laws.partial.noncollocated_pfl` (the same damped ``M12†``).
    """

    def __init__(self, model, split: JointSplit, mode: str, gains: ChainGains, reference,
                 coupling_threshold: float = DEFAULT_COUPLING_THRESHOLD) -> None:
        self.mode = check_mode(mode)
        if not hasattr(reference, "derivatives"):
            reference = _Constant(reference)
        self.model, self.split, self.gains, self.reference = model, split, gains, reference
        self.output = split.output(mode)
        self.internal = split.internal(mode)
        if reference.dim != self.output.size:
            raise PartialLinearizationError(f"the reference has dimension {reference.dim}, the "
                                            f"{mode} output {self.output.size}")
        self.coupling_threshold = coupling_threshold
        self.n = int(model.n)
        self.p = self.output.size
        self.n_eta = 2 * self.internal.size
        #: The zero dynamics is a conservative (Lagrangian) system: collocated, setpoint reference.
        self.conservative = (self.mode == COLLOCATED and isinstance(reference, _Constant))

    # -- coordinates --------------------------------------------------------------------------
    def coordinates(self, t: float, x: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """``(z, η)`` of the plant state ``x = (q, q̇)`` at time ``t`` [s]."""
        n = self.n
        ref = self.reference.derivatives(t)
        z = np.concatenate([x[self.output] - ref[0], x[n + self.output] - ref[1]])
        return z, np.concatenate([x[self.internal], x[n + self.internal]])

    def state(self, t: float, z: np.ndarray, eta: np.ndarray) -> np.ndarray:
        """The plant state ``x = (q, q̇)`` of ``(z, η)`` at ``t`` (:meth:`coordinates` inverted)."""
        n, p, k = self.n, self.p, self.internal.size
        ref = self.reference.derivatives(t)
        x = np.empty(2 * n)
        x[self.output] = ref[0] + z[:p]
        x[n + self.output] = ref[1] + z[p:]
        x[self.internal] = eta[:k]
        x[n + self.internal] = eta[k:]
        return x

    # -- w ------------------------------------------------------------------------------------
    def __call__(self, z: np.ndarray, eta: np.ndarray, t: float) -> np.ndarray:
        """``η̇ = w(z, η, t)``, shape ``(n_eta,)``."""
        n, p, k = self.n, self.p, self.internal.size
        x = self.state(t, z, eta)
        q, qd = x[:n], x[n:]
        ref = self.reference.derivatives(t)
        errors = np.stack([z[:p], z[p:]])
        v = ref[2] - self.gains.feedback(errors)  # ÿ = v, (19)/(30)
        M = self.model.mass_matrix(q)
        blk = partition(M, self.model.bias(q, qd), 0.0, self.split)
        out = np.empty(self.n_eta)
        out[:k] = eta[k:]  # (20)/(31)
        if self.mode == COLLOCATED:
            out[k:] = -np.linalg.solve(blk.M11, blk.M12 @ v + blk.b1)  # (21)
        else:
            c = right_pseudo_inverse(blk.M12, coupling_scale(M), self.coupling_threshold)
            out[k:] = -c.pinv @ (blk.M11 @ v + blk.b1)  # (32)
        return out

    def zero_dynamics(self, eta: np.ndarray, t: float = 0.0) -> np.ndarray:
        """``η̇ = w(0, η, t)`` (24)/(35)."""
        return self(np.zeros(2 * self.p), eta, t)


@dataclass(frozen=True)
class ZeroDynamicsAnalysis:
    """The zero dynamics' local behaviour at an equilibrium ``η0``.

    Attributes
    ----------
    eta0 : ndarray, shape (n_eta,)
    jacobian : ndarray, shape (n_eta, n_eta)
        ``∂w(0, η)/∂η`` at ``η0``.
    eigenvalues : ndarray (complex), shape (n_eta,)
    verdict : Verdict
    reason : str
        Which rule decided (module docstring).
    residual : float
        ``|w(0, η0)|``, how exactly ``η0`` is an equilibrium.
    """

    eta0: np.ndarray
    jacobian: np.ndarray
    eigenvalues: np.ndarray
    verdict: Verdict
    reason: str
    residual: float


def linearize(f: Callable[[np.ndarray], np.ndarray], eta0: np.ndarray,
              step: float = 1e-6) -> np.ndarray:
    """``∂f/∂η`` at ``η0`` by central differences (relative step), shape ``(n, n)``."""
    eta0 = np.asarray(eta0, dtype=float)
    n = eta0.size
    J = np.empty((n, n))
    for j in range(n):
        h = step * max(1.0, abs(eta0[j]))
        e = np.zeros(n)
        e[j] = h
        J[:, j] = (f(eta0 + e) - f(eta0 - e)) / (2.0 * h)
    return J


def _is_affine(f, eta0, J, rng, radius) -> bool:
    for r in (radius, 10.0 * radius):
        for _ in range(4):
            d = rng.standard_normal(eta0.size)
            d *= r / np.linalg.norm(d)
            lin = J @ d
            if np.linalg.norm(f(eta0 + d) - f(eta0) - lin) > 1e-7 * max(np.linalg.norm(lin), r):
                return False
    return True


def _is_reversible(f, eta0, rng, radius) -> bool:
    """``η̇1 = η2`` and ``η̇2(η1, −η2) = η̇2(η1, η2)`` near ``η0`` (which must have ``η2 = 0``)."""
    k = eta0.size // 2
    if np.any(np.abs(eta0[k:]) > 1e-12):
        return False
    for _ in range(8):
        d = rng.standard_normal(eta0.size) * radius
        a, b = eta0 + d, eta0 + d
        b[k:] = -b[k:]
        fa, fb = f(a), f(b)
        scale = max(np.linalg.norm(fa), radius)
        if (np.linalg.norm(fa[:k] - a[k:]) > 1e-9 * scale
                or np.linalg.norm(fa[k:] - fb[k:]) > 1e-9 * scale):
            return False
    return True


def _semisimple(J: np.ndarray, lam: complex, count: int, tol: float) -> bool:
    n = J.shape[0]
    rank = np.linalg.matrix_rank(J - lam * np.eye(n), tol=tol * max(1.0, np.abs(J).max()))
    return n - rank >= count


def classify(f: Callable[[np.ndarray], np.ndarray], eta0: np.ndarray, *,
             conservative: bool = False, eigen_tol: float = 1e-6,
             equilibrium_tol: float = 1e-8, radius: float = 1e-3) -> ZeroDynamicsAnalysis:
    """Theorem 1 verdict for the equilibrium ``η0`` of ``η̇ = f(η)`` (module docstring rules).

    Parameters
    ----------
    f : callable
        The zero dynamics ``η ↦ w(0, η)`` (autonomous: a setpoint reference).
    eta0 : ndarray
        The equilibrium; ``|f(η0)| > equilibrium_tol`` raises ValueError.
    conservative : bool
        The caller knows ``f`` is a Lagrangian system (:attr:`InternalDynamics.conservative`).
    eigen_tol : float
        ``|Re λ| ≤ eigen_tol`` [1/s] counts as on the imaginary axis.
    radius : float
        Neighbourhood size for the numerical affine and reversibility checks.
    """
    eta0 = np.asarray(eta0, dtype=float)
    residual = float(np.linalg.norm(f(eta0)))
    if not residual <= equilibrium_tol:
        raise ValueError(f"η0 = {eta0.tolist()} is not an equilibrium of the zero dynamics: "
                         f"|w(0, η0)| = {residual:.3g} (Theorem 1 needs w(0, η0, t) = 0; use a "
                         "setpoint reference and find_equilibrium)")
    J = linearize(f, eta0)
    lam = np.linalg.eigvals(J)
    order = np.lexsort((lam.imag, -lam.real))
    lam = lam[order]
    re = lam.real

    def done(verdict: Verdict, reason: str) -> ZeroDynamicsAnalysis:
        return ZeroDynamicsAnalysis(eta0, J, lam, verdict, reason, residual)

    if np.any(re > eigen_tol):
        return done(Verdict.UNSTABLE, f"eigenvalue {lam[0]:.4g} has a positive real part "
                    "(Lyapunov's indirect method)")
    if np.all(re < -eigen_tol):
        return done(Verdict.ASYMPTOTICALLY_STABLE, "every eigenvalue has a negative real part")
    rng = np.random.default_rng(0)
    critical = lam[np.abs(re) <= eigen_tol]
    if _is_affine(f, eta0, J, rng, radius):
        for value in np.unique(np.round(critical, 6)):
            count = int(np.sum(np.abs(critical - value) < 1e-5))
            if not _semisimple(J, complex(value), count, 1e-6):
                return done(Verdict.UNSTABLE, f"the zero dynamics is linear and its eigenvalue "
                            f"{value:.4g} (multiplicity {count}) has a Jordan block: it drifts")
        return done(Verdict.STABLE, "the zero dynamics is linear with semisimple eigenvalues on "
                    "the imaginary axis")
    centre = critical.size == lam.size and np.all(np.abs(lam) > eigen_tol)
    if centre and conservative:
        return done(Verdict.STABLE, "linear centre of a conservative (Lagrangian) zero dynamics: "
                    "strict potential minimum, stable by Lagrange–Dirichlet")
    if centre and eta0.size == 2 and _is_reversible(f, eta0, rng, radius):
        return done(Verdict.STABLE, "linear centre of a reversible planar zero dynamics: "
                    "stable by the reversible-centre theorem")
    return done(Verdict.INCONCLUSIVE, "eigenvalues on the imaginary axis and no structure that "
                "decides: the linearization is inconclusive")


def find_equilibrium(f: Callable[[np.ndarray], np.ndarray], guess: np.ndarray,
                     tol: float = 1e-10) -> np.ndarray:
    """An equilibrium of ``η̇ = f(η)`` near ``guess`` (scipy ``root``, hybrid Powell)."""
    from scipy.optimize import root

    sol = root(f, np.asarray(guess, dtype=float), method="hybr", tol=tol)
    if not np.linalg.norm(f(sol.x)) <= 1e-9:
        raise ValueError(f"no equilibrium of the zero dynamics found near {np.asarray(guess)}: "
                         f"{sol.message}")
    return sol.x


def analyze(model, split: JointSplit, mode: str, gains: ChainGains, y_d: np.ndarray,
            eta_guess: np.ndarray, **kwargs) -> tuple[InternalDynamics, ZeroDynamicsAnalysis]:
    """Zero dynamics of PFL holding the output at the setpoint ``y_d``, at the equilibrium near
    ``eta_guess`` (internal positions, then velocities): ``(w, analysis)``."""
    w = InternalDynamics(model, split, mode, gains, np.asarray(y_d, dtype=float),
                         kwargs.pop("coupling_threshold", DEFAULT_COUPLING_THRESHOLD))
    f = w.zero_dynamics
    eta0 = find_equilibrium(f, eta_guess)
    return w, classify(f, eta0, conservative=w.conservative, **kwargs)
