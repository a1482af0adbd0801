"""Fixed-base manipulators from any URDF, through pinocchio: the terms of (6).

``M(q) q̈ + C(q, q̇) q̇ + N(q) = τ``  (6), with ``N`` the gravity torque. The model is built once and
its ``data`` workspace allocated once (STYLE.md 5); every method is a single pinocchio call.
Only revolute and prismatic one-DOF joints are accepted (``nq == nv``), so ``q`` is a plain vector.
"""
from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass
from pathlib import Path

import numpy as np
import pinocchio as pin


class ModelError(ValueError):
    """A URDF or a joint selection that fblin_ros cannot use, with the reason."""


@dataclass(frozen=True)
class JointLimits:
    """Per-joint limits read from the URDF, in joint order.

    position_lower, position_upper : rad or m; velocity : rad/s or m/s; effort : N·m or N.
    A URDF limit of 0 (unset) for velocity or effort is returned as ``inf``.
    """

    position_lower: np.ndarray
    position_upper: np.ndarray
    velocity: np.ndarray
    effort: np.ndarray


def joint_indices(joint_names: Sequence[str], names: Sequence[str]) -> np.ndarray:
    """Indices of ``names`` in ``joint_names``; an unknown or repeated name raises ModelError."""
    index = {n: i for i, n in enumerate(joint_names)}
    missing = [n for n in names if n not in index]
    if missing:
        raise ModelError(f"unknown joint(s) {missing}; the model has {list(joint_names)}")
    if len(set(names)) != len(names):
        raise ModelError(f"joint names repeat: {list(names)}")
    return np.array([index[n] for n in names], dtype=int)


def effort_limits(model, joints: Sequence[int] | np.ndarray | None = None,
                  override: float | Sequence[float] | np.ndarray | None = None) -> np.ndarray:
    """``|u|`` limits [N·m or N] of the ``joints`` (indices into the model; default all).

    ``override`` (one value for all, or one per joint) wins; otherwise the model's URDF limits,
    ``inf`` where it has none (a model without ``limits`` has none at all).
    """
    idx = np.arange(model.n) if joints is None else np.asarray(joints, dtype=int)
    if override is not None:
        out = np.asarray(override, dtype=float).ravel()
        if out.size not in (1, idx.size):
            raise ModelError(f"effort limits need 1 or {idx.size} values, got {out.size}")
        return np.broadcast_to(out, (idx.size,)).copy()
    limits = getattr(getattr(model, "limits", None), "effort", None)
    if limits is None:
        return np.full(idx.size, np.inf)
    return np.asarray(limits, dtype=float)[idx].copy()


class ClosedFormModel:
    """Base of the closed-form models (two-link, cart-pole): a subclass gives ``joint_names``,
    ``n``, ``limits``, ``mass_matrix(q)``, ``coriolis(q, v)`` (h) and ``gravity(q)`` (φ); the terms
    of (6) that follow from those are defined here once, with the interface of
    :class:`ManipulatorModel`."""

    joint_names: tuple[str, ...]
    n: int

    def joint_indices(self, names: Sequence[str]) -> np.ndarray:
        return joint_indices(self.joint_names, names)

    def bias(self, q: np.ndarray, v: np.ndarray) -> np.ndarray:
        """``h + φ`` [N·m]."""
        return self.coriolis(q, v) + self.gravity(q)

    def inverse_dynamics(self, q: np.ndarray, v: np.ndarray, a: np.ndarray) -> np.ndarray:
        return self.mass_matrix(q) @ a + self.bias(q, v)

    def forward_dynamics(self, q: np.ndarray, v: np.ndarray, tau: np.ndarray) -> np.ndarray:
        return np.linalg.solve(self.mass_matrix(q), tau - self.bias(q, v))


class ManipulatorModel:
    """Rigid-body dynamics of a fixed-base URDF robot.

    Parameters
    ----------
    model : pinocchio.Model
        Built from a URDF; every joint must have one DOF (``nq == nv``).
    """

    def __init__(self, model: pin.Model, source: str = "") -> None:
        if model.nq != model.nv:
            raise ModelError(
                f"{source or 'the model'} has joints with nq != nv (continuous, floating or "
                f"spherical joints): use revolute or prismatic joints with limits")
        if model.nv == 0:
            raise ModelError(f"{source or 'the model'} has no movable joints")
        self.model = model
        self.data = model.createData()
        self.source = source
        self.joint_names: tuple[str, ...] = tuple(model.names[1:])
        self.n = int(model.nv)
        eff = np.array(model.effortLimit, dtype=float)
        vel = np.array(model.velocityLimit, dtype=float)
        self.limits = JointLimits(
            position_lower=np.array(model.lowerPositionLimit, dtype=float),
            position_upper=np.array(model.upperPositionLimit, dtype=float),
            velocity=np.where(vel > 0, vel, np.inf),
            effort=np.where(eff > 0, eff, np.inf),
        )
        self._zero = np.zeros(self.n)
        self._lower = np.tril_indices(self.n, -1)

    # -- construction -------------------------------------------------------------------------
    @classmethod
    def from_urdf(cls, path: str | Path, *, mass_scale: float | Sequence[float] = 1.0,
                  gravity: float = 9.81) -> ManipulatorModel:
        """Load ``path``; ``mass_scale`` scales each link's mass and rotational inertia.

        ``mass_scale`` is one factor for all links or one per joint's child link; it is how the
        sim side models a mismatch against the controller's nominal model.
        """
        path = Path(path)
        if not path.is_file():
            raise ModelError(f"URDF file not found: {path}")
        try:
            model = pin.buildModelFromUrdf(str(path))
        except Exception as exc:  # pinocchio raises ValueError/RuntimeError on a bad URDF
            raise ModelError(f"cannot parse URDF {path}: {exc}") from exc
        model.gravity.linear = np.array([0.0, 0.0, -float(gravity)])
        scales = np.broadcast_to(np.asarray(mass_scale, dtype=float), (model.njoints - 1,))
        if np.any(~np.isfinite(scales)) or np.any(scales <= 0):
            raise ModelError(f"mass_scale must be positive, got {np.asarray(mass_scale).tolist()}")
        for i, s in enumerate(scales, start=1):
            if s != 1.0:
                I = model.inertias[i]
                model.inertias[i] = pin.Inertia(I.mass * s, I.lever.copy(), I.inertia * s)
        return cls(model, source=str(path))

    def joint_indices(self, names: Sequence[str]) -> np.ndarray:
        """Indices of ``names`` in the model's joint order; an unknown name raises ModelError."""
        return joint_indices(self.joint_names, names)

    # -- the terms of (6) ---------------------------------------------------------------------
    def mass_matrix(self, q: np.ndarray) -> np.ndarray:
        """``M(q)``, symmetric positive definite, shape (n, n) [kg·m²]."""
        M = pin.crba(self.model, self.data, q).copy()  # pinocchio fills the upper triangle
        M[self._lower] = M.T[self._lower]
        return M

    def bias(self, q: np.ndarray, v: np.ndarray) -> np.ndarray:
        """``C(q, q̇) q̇ + N(q)`` = RNEA with zero acceleration, shape (n,) [N·m]."""
        return pin.rnea(self.model, self.data, q, v, self._zero).copy()

    def gravity(self, q: np.ndarray) -> np.ndarray:
        """``N(q)``, the gravity torque, shape (n,) [N·m]."""
        return pin.computeGeneralizedGravity(self.model, self.data, q).copy()

    def coriolis(self, q: np.ndarray, v: np.ndarray) -> np.ndarray:
        """``C(q, q̇) q̇``, shape (n,) [N·m]."""
        return self.bias(q, v) - self.gravity(q)

    def inverse_dynamics(self, q: np.ndarray, v: np.ndarray, a: np.ndarray) -> np.ndarray:
        """``M(q) a + C(q, q̇) q̇ + N(q)`` in one RNEA pass — the computed torque (7)."""
        return pin.rnea(self.model, self.data, q, v, a)

    def forward_dynamics(self, q: np.ndarray, v: np.ndarray, tau: np.ndarray) -> np.ndarray:
        """``q̈ = M⁻¹(τ − C q̇ − N)`` by the articulated-body algorithm, shape (n,) [rad/s²]."""
        return pin.aba(self.model, self.data, q, v, tau)


class ManipulatorPlant:
    """The plant ``ẋ = (q̇, q̈)`` of a manipulator for ``sim.py`` and the sim node.

    Parameters
    ----------
    model : ManipulatorModel or a closed-form model with the same interface (TwoLinkModel)
        The (possibly mismatched) dynamics the sim integrates.
    actuated : sequence of str, optional
        Names of the actuated joints, in the order of ``u``; the others are passive (zero
        torque, form (11)). Default: all joints, in model order.
    effort_limit : bool
        Clip ``u`` at the URDF effort limits (what real actuators do).
    """

    def __init__(self, model: ManipulatorModel, actuated: Sequence[str] | None = None, *,
                 effort_limit: bool = True) -> None:
        self.model = model
        names = list(model.joint_names if actuated is None else actuated)
        self.actuated = model.joint_indices(names)
        self.actuated_names = tuple(names)
        self.n_x = 2 * model.n
        self.n_u = len(names)
        self._tau = np.zeros(model.n)
        self.u_max = (effort_limits(model, self.actuated) if effort_limit
                      else np.full(self.n_u, np.inf))
        self._limited = bool(np.isfinite(self.u_max).any())

    def clip_input(self, u: np.ndarray) -> np.ndarray:
        """``u`` within ``±u_max`` (``u`` itself when there is no limit)."""
        return np.clip(u, -self.u_max, self.u_max) if self._limited else u

    def torque(self, u: np.ndarray) -> np.ndarray:
        """The full joint torque vector for the actuated inputs ``u``."""
        tau = np.zeros(self.model.n)
        tau[self.actuated] = u
        return tau

    def dynamics(self, t: float, x: np.ndarray, u: np.ndarray) -> np.ndarray:
        n = self.model.n
        q, v = x[:n], x[n:]
        self._tau[self.actuated] = u
        return np.concatenate([v, self.model.forward_dynamics(q, v, self._tau)])

    def rk4_step(self, t: float, x: np.ndarray, u: np.ndarray, dt: float) -> np.ndarray:
        """One RK4 step of :meth:`dynamics` with ``u`` held — the same arithmetic as
        ``sim.rk4_step``, written on ``(q, q̇)`` halves to avoid per-stage concatenation."""
        n = self.model.n
        tau = self._tau
        tau[self.actuated] = u
        fd = self.model.forward_dynamics  # pinocchio's ABA, or a closed-form model's solve
        q, v = x[:n], x[n:]
        h = 0.5 * dt
        a1 = np.array(fd(q, v, tau))  # a copy: ABA returns its workspace
        v2 = v + h * a1
        a2 = np.array(fd(q + h * v, v2, tau))
        v3 = v + h * a2
        a3 = np.array(fd(q + h * v2, v3, tau))
        v4 = v + dt * a3
        a4 = fd(q + dt * v3, v4, tau)
        out = np.empty(2 * n)
        out[:n] = q + (dt / 6.0) * (v + 2.0 * (v2 + v3) + v4)
        out[n:] = v + (dt / 6.0) * (a1 + 2.0 * (a2 + a3) + a4)
        return out
