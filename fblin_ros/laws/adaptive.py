"""Adaptive computed torque (Slotine and Li 1987): computed torque whose model parameters adapt.

With the reference velocity ``q̇_r = q̇_d − Λ e`` and the sliding variable ``s = ė + Λ e``
(``e = q − q_d``),

``τ = Y(q, q̇, q̇_r, q̈_r) π̂ − K_D s``,  ``π̂̇ = −Γ Y(q, q̇, q̇_r, q̈_r)ᵀ s``  (then projected),

``Y π = M(q) q̈_r + C(q, q̇) q̇_r + N(q) (+ D q̇_r)`` the regressor of the lecture's (6) in the
parameters ``π`` (:meth:`~fblin_ros.plants.inertial.TorqueRegressor.passivity`, ``C`` the
Christoffel matrix). With the exact model (``π̂ = π``) and ``Γ = 0`` the law is computed
torque (7) with the velocity feedback shaped by ``M``: ``M ṡ + (C + K_D) s = 0``. Stability
(docs/identification.md): ``V = ½ sᵀ M s + ½ π̃ᵀ Γ⁻¹ π̃`` has ``V̇ = −sᵀ K_D s ≤ 0`` by the skew
symmetry of ``Ṁ − 2C``, so ``s → 0`` (Barbalat) and ``e → 0`` for any initial parameter error;
the projection onto a convex set holding the true ``π``, taken in the metric ``Γ⁻¹``, does not
increase ``V``.

The estimate ``π̂`` is the controller's compensator ``ξ`` (``n_xi`` = number of parameters); the
projection (:meth:`AdaptiveComputedTorqueController.constrain_compensator`) keeps every body's
pseudo-inertia between ``ε I`` and ``bound`` times the nominal body's largest eigenvalue (physically
consistent and bounded) and the friction in ``[0, bound · max(D_0, 1)]``. ``Γ`` is per body
``γ (TᵀT)⁻¹`` with ``T`` the linear map ``π_b ↦ J_b`` to the pseudo-inertia: the eigenvalue
clipping of ``J`` is then exactly the projection in the metric ``Γ⁻¹``.
"""
from __future__ import annotations

from collections.abc import Sequence

import numpy as np

from fblin_ros.laws.computed_torque import clip_reference, joint_wrap
from fblin_ros.laws.controller import Controller, Evaluation
from fblin_ros.plants.inertial import (MIN_EIGENVALUE, TorqueRegressor, pseudo_inertia,
                                       pseudo_inertia_map)
from fblin_ros.plants.manipulator import effort_limits, wrap_to_pi


def slotine_li_gains(model, q: np.ndarray, rate: float | Sequence[float], *,
                     shape: str = "diagonal") -> tuple[np.ndarray, np.ndarray]:
    """``(Λ [1/s], K_D [N·m·s/rad])`` for a critically damped error at ``rate`` [rad/s]:
    ``Λ = rate`` and, with ``shape="diagonal"``, ``K_D = rate · M_ii(q)`` per joint (decoupled
    on the model's diagonal inertia at ``q``: ``ė = −Λ e + s``, ``ṡ ≈ −rate s``); with
    ``shape="mass"`` the matrix ``K_D = R^½ M(q) R^½`` (``R = diag rate``; ``rate · M(q)``
    for one rate, when ``M(q)⁻¹ K_D = rate`` exactly at ``q``) — the coupling through ``M``
    then no longer makes ``M⁻¹ K_D`` far faster than the rate (an arm with light distal
    links: the Panda URDF's ``M⁻¹ diag M`` reaches 236 on a reference, ``M(q)⁻¹ M(q_d(0))``
    7.7)."""
    rate = np.broadcast_to(np.asarray(rate, dtype=float), (model.n,)).copy()
    if np.any(~np.isfinite(rate)) or np.any(rate <= 0):
        raise ValueError(f"rate must be > 0 rad/s per joint, got {rate.tolist()}")
    M = model.mass_matrix(np.asarray(q, dtype=float))
    if shape == "diagonal":
        return rate, rate * np.diag(M)
    if shape == "mass":
        r = np.sqrt(rate)
        return rate, r[:, None] * M * r[None, :]
    raise ValueError(f"shape must be 'diagonal' or 'mass', got {shape!r}")


class AdaptiveComputedTorqueController(Controller):
    """Slotine–Li adaptive computed torque on a :class:`ManipulatorModel` (module docstring).

    Parameters
    ----------
    model : ManipulatorModel
        The nominal model: its parameters are the initial estimate ``π̂(0)``.
    reference
        A Reference of dimension ``n`` with ``order ≥ 2``.
    lam : (n,) or float
        ``Λ`` [1/s], > 0.
    kd : (n,), float or (n, n)
        ``K_D`` [N·m·s/rad], > 0 per joint; or the whole ``K_D``, symmetric positive definite
        (the proof holds for any: ``V̇ = −sᵀ K_D s``). :func:`slotine_li_gains` with
        ``shape="mass"`` gives ``rate · M(q)``.
    gamma : float, (n_bodies,) or (n_params, n_params)
        Adaptation gain per body ``γ`` (``Γ_b = γ (TᵀT)⁻¹``), ≥ 0 (0: no adaptation); or the
        whole ``Γ``, symmetric positive definite (``gamma_friction`` is then not used). With a
        ``Γ`` not of the per-body form the projection still keeps the estimate consistent and
        bounded, but it is no longer the projection in the metric ``Γ⁻¹``, so it is not proven
        not to increase ``V``.
    gamma_friction : float
        Adaptation gain of the friction parameters [(N·m·s/rad)²/(N·m·s)… per unit], ≥ 0.
    friction : {"none", "viscous", "coulomb"}
        The friction terms estimated (:class:`~fblin_ros.plants.inertial.TorqueRegressor`).
    bound : float
        The estimate stays within ``bound`` times the nominal body's largest pseudo-inertia
        eigenvalue (and the friction within ``bound · max(D_0, 1)``), > 1.
    effort_limit : (n,), optional
        ``|u_i|`` limits [N·m]; default the model's.
    """

    def __init__(self, model, reference, *, lam, kd, gamma: float | Sequence[float] = 1.0,
                 gamma_friction: float = 1.0, friction: str = "viscous", bound: float = 10.0,
                 effort_limit: np.ndarray | None = None, wrap=None) -> None:
        self.regressor = reg = TorqueRegressor(model, friction=friction)
        self.n_xi = reg.n_params
        super().__init__()
        n = model.n
        self.model = model
        self.n = n
        self.lam = _positive(lam, n, "lam (Λ, 1/s)")
        #: ``K_D`` as a matrix was given (else per joint, ``kd``)
        self.kd_full = np.ndim(kd) == 2
        if self.kd_full:
            self.KD = _spd(kd, n, "kd (K_D, N·m·s/rad)")
            self.kd = np.diag(self.KD).copy()
        else:
            self.kd = _positive(kd, n, "kd (K_D, N·m·s/rad)")
            self.KD = np.diag(self.kd)
        full = np.ndim(gamma) == 2
        if full:
            G = gamma_matrix(gamma, reg.n_params)
            gam = np.zeros(reg.n_bodies)
        else:
            gam = np.broadcast_to(np.asarray(gamma, dtype=float), (reg.n_bodies,)).copy()
        if np.any(~np.isfinite(gam)) or np.any(gam < 0):
            raise ValueError(f"gamma must be >= 0 per body, got {gam.tolist()}")
        if not (np.isfinite(gamma_friction) and gamma_friction >= 0):
            raise ValueError(f"gamma_friction must be >= 0, got {gamma_friction}")
        if not (np.isfinite(bound) and bound > 1):
            raise ValueError(f"bound must be > 1, got {bound}")
        self._T = T = pseudo_inertia_map()
        self._T_pinv = np.linalg.pinv(T)
        metric_inv = np.linalg.inv(T.T @ T)
        nb = 10 * reg.n_bodies
        if not full:
            G = np.zeros((reg.n_params, reg.n_params))
            for b in range(reg.n_bodies):
                G[10 * b:10 * b + 10, 10 * b:10 * b + 10] = gam[b] * metric_inv
            G[nb:, nb:] = float(gamma_friction) * np.eye(reg.n_params - nb)
        #: ``Γ`` (n_params, n_params) of the update law
        self.gamma = G
        self.bound = float(bound)
        self.nominal = reg.parameters()
        self._ceiling = np.array([
            self.bound * np.linalg.eigvalsh(pseudo_inertia(self.nominal[10 * b:10 * b + 10]))[-1]
            for b in range(reg.n_bodies)])
        self._friction_ceiling = self.bound * np.maximum(self.nominal[nb:], 1.0)
        self.wrap = joint_wrap(model, wrap)
        self._wrap = np.flatnonzero(self.wrap) if self.wrap.any() else None
        self.effort_limit = effort_limits(model, override=effort_limit)
        self.set_reference(reference)

    def set_reference(self, reference, *, clip: bool = False) -> None:
        """Follow ``reference`` (``n`` joints, order ≥ 2, else ``ValueError``); ``clip`` keeps
        ``q_d`` inside the position limits, as computed torque does."""
        if reference.dim != self.n:
            raise ValueError(f"the reference has {reference.dim} joints, the model {self.n}")
        if reference.order < 2:
            raise ValueError("adaptive computed torque needs a reference with q̈_d (order ≥ 2)")
        self.reference = reference
        self._clip = bool(clip)

    def linear_part(self, q: np.ndarray) -> np.ndarray:
        """The loop's linear part at rest at ``q`` [rad], ``(2n, 2n)`` on ``z = (e, ė)``.

        With the exact model and at rest (``C = 0``) the error obeys ``ė = −Λ e + s``,
        ``M ṡ = −K_D s``: ``ë = −K Λ e − (Λ + K) ė`` with ``K = M(q)⁻¹ K_D`` — integrator
        chains ``A = [[0, I], [−K Λ, −(Λ + K)]]`` (the lecture's (10) with ``k_p = K Λ``,
        ``k_d = Λ + K``; coupled through ``M``, so its fast modes are ``K``'s largest
        eigenvalues, not ``K_D,ii / M_ii``)."""
        n = self.n
        K = np.linalg.solve(self.model.mass_matrix(np.asarray(q, dtype=float)), self.KD)
        A = np.zeros((2 * n, 2 * n))
        A[:n, n:] = np.eye(n)
        A[n:, :n] = -K * self.lam[None, :]
        A[n:, n:] = -(np.diag(self.lam) + K)
        return A

    @property
    def closed_loop_matrix(self) -> np.ndarray:
        """:meth:`linear_part` at the pose of the reference's first 10 s (every 50 ms) where
        ``M(q)⁻¹ K_D`` has its largest eigenvalue: the linear loop the sampled-gain check
        holds (the adaptive error itself, ``M ṡ + (C + K_D) s = Y π̃``, is not a fixed linear
        system; this is its exact-model part, the lecture's CT as a special case)."""
        end = float(min(getattr(self.reference, "duration", None) or 10.0, 10.0))
        worst, q_worst = -np.inf, None
        for t in np.arange(0.0, end + 1e-9, 0.05):
            q = self.reference.derivatives(float(t))[0]
            K = np.linalg.solve(self.model.mass_matrix(q), self.KD)
            rho = float(np.max(np.abs(np.linalg.eigvals(K))))
            if rho > worst:
                worst, q_worst = rho, q
        return self.linear_part(q_worst)

    def prediction_model(self):
        """Not available: the model changes with the estimate every state, so the predicted
        holds and dead reckoning (``fill_in``) are not available (``NotImplementedError``)."""
        raise NotImplementedError("adaptive computed torque has no fixed model to predict with "
                                  "(its estimate changes every state): hold zoh, fill_in 0")

    def initial_compensator(self, t0: float, x0: np.ndarray) -> np.ndarray:
        """``π̂(0)``: the nominal model's parameters."""
        return self.nominal.copy()

    def constrain_compensator(self, xi: np.ndarray) -> np.ndarray:
        """The projection of the estimate: each body's pseudo-inertia eigenvalues clipped to
        ``[ε, ceiling]`` (massless bodies stay 0), friction to ``[0, ceiling]``; all bodies'
        ``J = T π_b`` in one batched eigenvalue call, rebuilt (``π_b = T⁺ vec J``) only for the
        bodies outside the set."""
        reg = self.regressor
        nb = 10 * reg.n_bodies
        out = np.array(xi, dtype=float)
        bodies = out[:nb].reshape(reg.n_bodies, 10)
        J = (bodies @ self._T.T).reshape(-1, 4, 4)
        w = np.linalg.eigvalsh(J)
        outside = (w[:, 0] < MIN_EIGENVALUE) | (w[:, -1] > self._ceiling)
        outside[list(reg.massless)] = False
        for b in np.flatnonzero(outside):
            wb, V = np.linalg.eigh(J[b])
            Jb = (V * np.clip(wb, MIN_EIGENVALUE, self._ceiling[b])) @ V.T
            bodies[b] = self._T_pinv @ Jb.ravel()
        bodies[list(reg.massless)] = 0.0
        out[nb:] = np.clip(out[nb:], 0.0, self._friction_ceiling)
        return out

    def evaluate(self, t: float, x: np.ndarray, xi: np.ndarray) -> Evaluation:
        n = self.n
        ref = self.reference.derivatives(t)
        clipped = None
        if self._clip:
            ref, clipped = clip_reference(ref, self.model.limits)
        q, qd = x[:n], x[n:]
        e = q - ref[0]
        if self._wrap is not None:
            e[self._wrap] = wrap_to_pi(e[self._wrap])
        de = qd - ref[1]
        s = de + self.lam * e
        v_r = ref[1] - self.lam * e
        a_r = ref[2] - self.lam * de
        Y = self.regressor.passivity(q, qd, v_r, a_r)
        u = Y @ xi - (self.KD @ s if self.kd_full else self.kd * s)
        xi_dot = -self.gamma @ (Y.T @ s)
        saturated = np.abs(u) > self.effort_limit
        status = {"saturated": bool(saturated.any())}
        if status["saturated"]:
            u = np.clip(u, -self.effort_limit, self.effort_limit)
            status["saturated_joints"] = np.flatnonzero(saturated).tolist()
        if clipped is not None:
            status.update(reference_clipped=True, clipped_joints=clipped)
        return Evaluation(u, xi_dot, np.concatenate([e, de]), ref, status)

    @property
    def estimate(self) -> np.ndarray:
        """``π̂`` now (a copy)."""
        return self.xi.copy()

    def safe_command(self, mode: str = "hold", *args, **kwargs) -> np.ndarray:
        """The command for a bad or stale state [N·m], within the effort limits: ``hold`` —
        ``N(q)`` of the current estimate at the last valid state minus ``K_D q̇`` (braking);
        ``gravity`` — ``N(q)`` alone; ``zero``."""
        if mode == "zero" or self.x_last is None:
            return np.zeros(self.n)
        q, qd = self.x_last[:self.n], self.x_last[self.n:]
        zero = np.zeros(self.n)
        u = self.regressor.passivity(q, zero, zero, zero) @ self.xi
        if mode == "hold":
            u = u - (self.KD @ qd if self.kd_full else self.kd * qd)
        return np.clip(u, -self.effort_limit, self.effort_limit)


def gamma_matrix(gamma, n_params: int) -> np.ndarray:
    """``gamma`` as the update law's ``Γ``: an ``(n_params, n_params)`` symmetric positive
    definite matrix, else ``ValueError`` saying which."""
    G = np.asarray(gamma, dtype=float)
    if G.shape != (n_params, n_params):
        raise ValueError(f"Γ must be {n_params}×{n_params} (one row per parameter), got "
                         f"{'×'.join(map(str, G.shape))}")
    if not np.all(np.isfinite(G)):
        raise ValueError("Γ has NaN or infinite entries")
    if not np.allclose(G, G.T, rtol=1e-9, atol=1e-12 * max(1.0, float(np.abs(G).max()))):
        raise ValueError("Γ must be symmetric")
    low = float(np.linalg.eigvalsh(G)[0])
    if low <= 0.0:
        raise ValueError(f"Γ must be positive definite: its smallest eigenvalue is {low:.3g}")
    return 0.5 * (G + G.T)


def _spd(value, n: int, what: str) -> np.ndarray:
    K = np.asarray(value, dtype=float)
    if K.shape != (n, n) or not np.all(np.isfinite(K)):
        raise ValueError(f"{what} as a matrix must be {n}×{n} and finite, got shape {K.shape}")
    if not np.allclose(K, K.T, rtol=1e-9, atol=1e-12 * max(1.0, float(np.abs(K).max()))):
        raise ValueError(f"{what} as a matrix must be symmetric")
    if np.linalg.eigvalsh(K)[0] <= 0:
        raise ValueError(f"{what} as a matrix must be positive definite")
    return 0.5 * (K + K.T)


def _positive(value, n: int, what: str) -> np.ndarray:
    arr = np.broadcast_to(np.asarray(value, dtype=float), (n,)).copy()
    if np.any(~np.isfinite(arr)) or np.any(arr <= 0):
        raise ValueError(f"{what} must be > 0, one per joint or one for all, got {arr.tolist()}")
    return arr
