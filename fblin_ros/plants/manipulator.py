"""Fixed-base manipulators from any URDF, through pinocchio: the terms of (6), with joint damping
and Coulomb friction.

``M(q) q̈ + C(q, q̇) q̇ + N(q) + D q̇ + F σ(q̇) = τ``  (6) plus the URDF's ``<dynamics damping=…
friction=…>``: ``N`` the gravity torque, ``D`` the diagonal viscous damping [N·m·s/rad or N·s/m],
``F σ(q̇)`` the Coulomb friction [N·m or N] with the sign smoothed, ``σ(q̇) = tanh(q̇ / w)``
(``w`` the stated width [rad/s or m/s]), and only when the model is built with
``friction="coulomb"`` (the URDF's friction values are always read; a controller compensates them
by choice, a sim models them by choice). ``D q̇`` is always in :meth:`ManipulatorModel.bias`, so a
law built on ``bias`` / ``inverse_dynamics`` cancels it.

Joints: revolute and prismatic (one coordinate), **continuous** (pinocchio's unbounded revolute,
configuration ``(cos θ, sin θ)``: the state every method takes and every node sees stays the angle
``θ``, any real number; the ``(cos, sin)`` configuration is formed inside, and
:meth:`ManipulatorModel.difference` / :meth:`~ManipulatorModel.integrate` are pinocchio's on that
configuration), and **mimic** joints (``<mimic joint=… multiplier=… offset=…>``: pinocchio's
mimic support — the mimicking joint is no coordinate of its own; its damping and friction are
reflected onto the joint it follows, ``D += k² D_mimic``, ``F += |k| F_mimic``). Floating,
planar, spherical and any other multi-DoF joint is refused with the joint's name and the reason.
The model is built once and its ``data`` workspace allocated once (STYLE.md 5).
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


@dataclass(frozen=True)
class Payload:
    """A rigid body fixed to a link: what a gripper, a tool or a carried load adds to the arm.

    link : str
        The URDF link it is attached to (any link; a link merged by a fixed joint too).
    mass : float
        [kg], > 0.
    com : ndarray, shape (3,)
        Its centre of mass in the link's frame [m].
    inertia : ndarray, shape (3, 3) or (6,)
        Its rotational inertia about the centre of mass, in the link's axes [kg·m²]: a matrix
        or ``(Ixx, Ixy, Iyy, Ixz, Iyz, Izz)``; default 0 (a point mass).
    """

    link: str
    mass: float
    com: tuple[float, float, float] = (0.0, 0.0, 0.0)
    inertia: tuple[float, ...] = (0.0,) * 6

    def __post_init__(self) -> None:
        if not (np.isfinite(self.mass) and self.mass > 0):
            raise ModelError(f"payload mass must be > 0 kg, got {self.mass}")
        com = np.asarray(self.com, dtype=float)
        if com.shape != (3,) or not np.all(np.isfinite(com)):
            raise ModelError(f"payload com needs 3 finite values [m], got {list(self.com)}")
        inertia = self.inertia_matrix()
        if not np.all(np.isfinite(inertia)) or np.linalg.eigvalsh(inertia)[0] < -1e-12:
            raise ModelError(f"payload inertia must be symmetric positive semi-definite "
                             f"[kg·m²], got {np.asarray(self.inertia).tolist()}")

    def inertia_matrix(self) -> np.ndarray:
        """The rotational inertia about the centre of mass as a 3×3 matrix [kg·m²]."""
        a = np.asarray(self.inertia, dtype=float)
        if a.shape == (3, 3):
            return 0.5 * (a + a.T)
        if a.shape != (6,):
            raise ModelError(f"payload inertia needs a 3x3 matrix or 6 values (Ixx, Ixy, Iyy, "
                             f"Ixz, Iyz, Izz), got shape {a.shape}")
        xx, xy, yy, xz, yz, zz = a
        return np.array([[xx, xy, xz], [xy, yy, yz], [xz, yz, zz]])

    def attach(self, model: pin.Model, where: str = "the model") -> None:
        """Add the payload to the body of ``model`` that carries ``link`` (in place)."""
        if not model.existFrame(self.link):
            links = [f.name for f in model.frames if f.type == pin.FrameType.BODY]
            raise ModelError(f"{where}: payload link '{self.link}' is not a link of the URDF "
                             f"(links: {links})")
        frame = model.frames[model.getFrameId(self.link)]
        body = pin.Inertia(float(self.mass), np.asarray(self.com, dtype=float),
                           self.inertia_matrix())
        model.inertias[frame.parentJoint] += frame.placement.act(body)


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


#: pinocchio joint kinds fblin_ros accepts, by ``shortname()``: one coordinate each
REVOLUTE = ("JointModelRX", "JointModelRY", "JointModelRZ", "JointModelRevoluteUnaligned")
PRISMATIC = ("JointModelPX", "JointModelPY", "JointModelPZ", "JointModelPrismaticUnaligned")
CONTINUOUS = ("JointModelRUBX", "JointModelRUBY", "JointModelRUBZ",
              "JointModelRevoluteUnboundedUnaligned")
MIMIC = ("JointModelMimic",)
#: the joints refused, and why (any other kind: "not a one-DoF joint")
_REFUSED = {
    "JointModelFreeFlyer": "floating (6 DoF, a free base)",
    "JointModelPlanar": "planar (3 DoF)",
    "JointModelSpherical": "spherical (3 DoF)",
    "JointModelSphericalZYX": "spherical (3 DoF)",
    "JointModelTranslation": "a 3-DoF translation",
}
#: Coulomb friction models: none, or ``F tanh(q̇ / w)``
FRICTION_MODELS = ("none", "coulomb")
#: default width ``w`` of the smoothed sign [rad/s or m/s]
FRICTION_WIDTH = 0.1


def joint_kind(shortname: str) -> str:
    """``revolute``, ``prismatic``, ``continuous`` or ``mimic`` for a pinocchio joint model's
    ``shortname()``; ``""`` for a joint fblin_ros refuses."""
    for kind, names in (("revolute", REVOLUTE), ("prismatic", PRISMATIC),
                        ("continuous", CONTINUOUS), ("mimic", MIMIC)):
        if shortname in names:
            return kind
    return ""


def wrap_to_pi(angle: np.ndarray) -> np.ndarray:
    """Angles [rad] wrapped to ``(−π, π]`` — what ``pin.difference`` gives on a continuous
    joint's circle (``atan2`` of the relative rotation)."""
    w = np.remainder(angle, 2.0 * np.pi)  # [0, 2π)
    return np.where(w > np.pi, w - 2.0 * np.pi, w)


class ManipulatorModel:
    """Rigid-body dynamics of a fixed-base URDF robot (module docstring), on joint angles.

    Parameters
    ----------
    model : pinocchio.Model
        Built from a URDF (with ``mimic=True`` for mimic joints): revolute, prismatic, continuous
        and mimic joints only; anything else raises :class:`ModelError` naming the joint.
    source : str
        Where the model came from (the URDF path), for messages.
    friction : {"none", "coulomb"}
        Whether ``F σ(q̇)`` is part of the dynamics (a sim modelling it, a controller
        compensating it). ``D q̇`` always is.
    friction_width : float
        ``w`` of ``σ(q̇) = tanh(q̇ / w)`` [rad/s or m/s], > 0. A true sign (stiction) is not
        representable: at ``q̇ = 0`` the smoothed model gives zero friction.
    damping, coulomb : ndarray, optional
        Per coordinate ``D`` [N·m·s/rad] and ``F`` [N·m]; default the model's (the URDF's
        ``<dynamics>``).

    Attributes
    ----------
    joint_names : tuple of str
        The coordinates (one per joint with a DoF of its own), in the order of ``q`` and ``q̇``.
    kinds : tuple of str
        ``revolute`` | ``prismatic`` | ``continuous`` per coordinate.
    mimic_joints : dict
        ``{mimicking joint: (followed joint, multiplier, offset)}``.
    damping, coulomb : ndarray, shape (n,)
    limits : JointLimits
        Continuous joints have ``±inf`` position limits; a revolute or prismatic joint whose URDF
        limits are empty (``lower ≥ upper``) too.
    """

    def __init__(self, model: pin.Model, source: str = "", *, friction: str = "none",
                 friction_width: float = FRICTION_WIDTH, damping: np.ndarray | None = None,
                 coulomb: np.ndarray | None = None) -> None:
        where = source or "the model"
        names, kinds, mimic, iq, iv = [], [], {}, [], []
        for jid in range(1, model.njoints):
            joint, name = model.joints[jid], model.names[jid]
            kind = joint_kind(joint.shortname())
            if not kind:
                what = _REFUSED.get(joint.shortname(), f"a {joint.shortname()} joint with "
                                    f"{joint.nv} DoF")
                raise ModelError(
                    f"{where}: joint '{name}' is {what}; fblin_ros needs a fixed-base robot whose "
                    "joints are revolute, continuous, prismatic or mimic (make it fixed in the "
                    "URDF, or control that part with a floating-base controller)")
            if kind == "mimic":
                m = joint.extract()
                followed = next(model.names[k] for k in range(1, model.njoints)
                                if model.joints[k].nv and model.joints[k].idx_v == m.idx_v)
                mimic[name] = (followed, float(m.scaling), float(m.offset))
                continue
            names.append(name)
            kinds.append(kind)
            iq.append(joint.idx_q)
            iv.append(joint.idx_v)
        if not names:
            raise ModelError(f"{where} has no movable joints")
        if model.nv != len(names) or list(iv) != list(range(len(names))):
            raise ModelError(f"{where}: unexpected pinocchio layout (nv = {model.nv} for "
                             f"{len(names)} joints)")
        if friction not in FRICTION_MODELS:
            raise ModelError(f"friction must be one of {list(FRICTION_MODELS)}, got {friction!r}")
        if not (np.isfinite(friction_width) and friction_width > 0):
            raise ModelError(f"friction_width must be > 0 rad/s, got {friction_width}")
        self.model = model
        self.data = model.createData()
        self.source = source
        self.joint_names: tuple[str, ...] = tuple(names)
        self.kinds: tuple[str, ...] = tuple(kinds)
        self.mimic_joints = mimic
        self.n = n = int(model.nv)
        self.friction = friction
        self.friction_width = float(friction_width)
        self.damping = np.array(model.damping if damping is None else damping, dtype=float)
        self.coulomb = np.array(model.friction if coulomb is None else coulomb, dtype=float)
        for label, arr in (("damping", self.damping), ("friction", self.coulomb)):
            if arr.shape != (n,) or np.any(~np.isfinite(arr)) or np.any(arr < 0):
                raise ModelError(f"{where}: joint {label} needs {n} finite values >= 0, got "
                                 f"{arr.tolist()}")
        self.damping.setflags(write=False)
        self.coulomb.setflags(write=False)
        self._damped = bool(np.any(self.damping != 0))
        self._coulomb = friction == "coulomb" and bool(np.any(self.coulomb != 0))
        #: ``D`` when the model's whole dissipation is ``D q̇`` (no Coulomb term), else ``None``:
        #: a law may then fold ``D q̇`` into its own arithmetic around :meth:`rigid_inverse_dynamics`
        self.viscous_damping = self.damping if self._damped and not self._coulomb else None
        # the (cos θ, sin θ) configuration of the continuous joints
        iq, kinds_arr = np.array(iq), np.array(kinds)
        self.continuous = np.flatnonzero(kinds_arr == "continuous")
        self._cq = iq[self.continuous]
        self._lin = np.flatnonzero(kinds_arr != "continuous")
        self._lq = iq[self._lin]
        self._plain = self.continuous.size == 0 and model.nq == n  # mimic joints have nq = 0
        self._qp = pin.neutral(model)
        self._rnea_only = self._plain and not self._damped and not self._coulomb
        self._needs_solve = bool(mimic)  # pinocchio's ABA does not take mimic joints
        lower = np.full(n, -np.inf)
        upper = np.full(n, np.inf)
        lo, hi = np.array(model.lowerPositionLimit), np.array(model.upperPositionLimit)
        for k in self._lin:
            if lo[iq[k]] < hi[iq[k]]:
                lower[k], upper[k] = lo[iq[k]], hi[iq[k]]
        eff = np.array(model.effortLimit, dtype=float)
        vel = np.array(model.velocityLimit, dtype=float)
        self.limits = JointLimits(position_lower=lower, position_upper=upper,
                                  velocity=np.where(vel > 0, vel, np.inf),
                                  effort=np.where(eff > 0, eff, np.inf))
        self._zero = np.zeros(n)
        self._lower = np.tril_indices(n, -1)

    # -- construction -------------------------------------------------------------------------
    @classmethod
    def from_urdf(cls, path: str | Path, *, mass_scale: float | Sequence[float] = 1.0,
                  gravity: float = 9.81, friction: str = "none",
                  friction_width: float = FRICTION_WIDTH,
                  payload: Payload | None = None) -> ManipulatorModel:
        """Load ``path``; ``mass_scale`` scales each link's mass and rotational inertia.

        ``mass_scale`` is one factor for all links or one per joint's child link (one per joint
        of the model: a mimic joint's link takes the factor of the joint it follows; or one per
        pinocchio joint, mimic joints included); another count is a ``ModelError`` naming the
        counts. It is how the sim side models a mismatch against the controller's nominal
        model. ``payload`` adds a
        rigid body to a named link (after the scaling). Mimic joints are honoured (pinocchio's
        ``mimic=True``); their damping and friction are read from the URDF as written and
        reflected onto the joint they follow.
        """
        path = Path(path)
        if not path.is_file():
            raise ModelError(f"URDF file not found: {path}")
        try:
            model = pin.buildModelFromUrdf(str(path), mimic=True)
            full = pin.buildModelFromUrdf(str(path)) if _has_mimic(model) else model
        except Exception as exc:  # pinocchio raises ValueError/RuntimeError on a bad URDF
            raise ModelError(f"cannot parse URDF {path}: {exc}") from None
        model.gravity.linear = np.array([0.0, 0.0, -float(gravity)])
        scales = _link_scales(model, mass_scale, path)
        if np.any(~np.isfinite(scales)) or np.any(scales <= 0):
            raise ModelError(f"mass_scale must be positive, got {np.asarray(mass_scale).tolist()}")
        for i, s in enumerate(scales, start=1):
            if s != 1.0:
                I = model.inertias[i]
                model.inertias[i] = pin.Inertia(I.mass * s, I.lever.copy(), I.inertia * s)
        if payload is not None:
            payload.attach(model, where=str(path))
        damping, coulomb = _reflected_dissipation(model, full)
        return cls(model, source=str(path), friction=friction, friction_width=friction_width,
                   damping=damping, coulomb=coulomb)

    def joint_indices(self, names: Sequence[str]) -> np.ndarray:
        """Indices of ``names`` in the model's joint order; an unknown name raises ModelError
        (a mimic joint's name says which joint it follows)."""
        hidden = [n for n in names if n in self.mimic_joints]
        if hidden:
            n = hidden[0]
            raise ModelError(f"joint '{n}' mimics '{self.mimic_joints[n][0]}' and is no "
                             f"coordinate of its own; name '{self.mimic_joints[n][0]}' instead")
        return joint_indices(self.joint_names, names)

    # -- configurations -----------------------------------------------------------------------
    def configuration(self, q: np.ndarray) -> np.ndarray:
        """pinocchio's configuration (size ``nq``) for the joint angles/positions ``q`` (size
        ``n``): ``(cos θ, sin θ)`` for a continuous joint. The returned array is a workspace,
        overwritten by the next call (copy it to keep it)."""
        if self._plain:
            return q
        qp = self._qp
        qp[self._lq] = q[self._lin]
        c = q[self.continuous]
        qp[self._cq] = np.cos(c)
        qp[self._cq + 1] = np.sin(c)
        return qp

    def angles(self, qp: np.ndarray) -> np.ndarray:
        """The joint angles/positions (size ``n``) of a pinocchio configuration; a continuous
        joint's angle is ``atan2(sin, cos)`` in ``(−π, π]``."""
        q = np.empty(self.n)
        q[self._lin] = qp[self._lq]
        q[self.continuous] = np.arctan2(qp[self._cq + 1], qp[self._cq])
        return q

    def difference(self, q0: np.ndarray, q1: np.ndarray) -> np.ndarray:
        """``q1 ⊖ q0`` by ``pin.difference``: wrapped to ``(−π, π]`` on a continuous joint, the
        plain difference elsewhere, shape (n,)."""
        a = self.configuration(np.asarray(q0, dtype=float)).copy()
        b = self.configuration(np.asarray(q1, dtype=float))
        return np.array(pin.difference(self.model, a, b))

    def integrate(self, q: np.ndarray, dq: np.ndarray) -> np.ndarray:
        """``q ⊕ dq`` by ``pin.integrate``, as angles (a continuous joint's angle continued from
        ``q``, not wrapped: ``q + dq`` exactly, what an encoder reports)."""
        q = np.asarray(q, dtype=float)
        qp = pin.integrate(self.model, self.configuration(q).copy(), np.asarray(dq, float))
        out = self.angles(qp)
        c = self.continuous
        out[c] = q[c] + wrap_to_pi(out[c] - q[c])  # the rotation by dq, on the unwrapped angle
        return out

    # -- the terms of (6) ---------------------------------------------------------------------
    def dissipation(self, v: np.ndarray) -> np.ndarray | None:
        """``D q̇ + F σ(q̇)`` [N·m] (``F σ`` only with ``friction="coulomb"``), or ``None`` when
        the model has neither (nothing to add)."""
        if self._coulomb:
            out = self.coulomb * np.tanh(v / self.friction_width)
            if self._damped:
                out += self.damping * v
            return out
        if self._damped:
            return self.damping * v
        return None

    def mass_matrix(self, q: np.ndarray) -> np.ndarray:
        """``M(q)``, symmetric positive definite, shape (n, n) [kg·m²]."""
        M = pin.crba(self.model, self.data, self.configuration(q)).copy()  # the upper triangle
        M[self._lower] = M.T[self._lower]
        return M

    def bias(self, q: np.ndarray, v: np.ndarray) -> np.ndarray:
        """``C(q, q̇) q̇ + N(q) + D q̇ (+ F σ(q̇))`` = RNEA with zero acceleration plus the
        dissipation, shape (n,) [N·m]."""
        b = pin.rnea(self.model, self.data, self.configuration(q), v, self._zero).copy()
        d = self.dissipation(v)
        if d is not None:
            b += d
        return b

    def gravity(self, q: np.ndarray) -> np.ndarray:
        """``N(q)``, the gravity torque, shape (n,) [N·m]."""
        return pin.computeGeneralizedGravity(self.model, self.data, self.configuration(q)).copy()

    def coriolis(self, q: np.ndarray, v: np.ndarray) -> np.ndarray:
        """``C(q, q̇) q̇``, shape (n,) [N·m] (no dissipation)."""
        qp = self.configuration(q)
        return (pin.rnea(self.model, self.data, qp, v, self._zero)
                - pin.computeGeneralizedGravity(self.model, self.data, qp))

    def inverse_dynamics(self, q: np.ndarray, v: np.ndarray, a: np.ndarray) -> np.ndarray:
        """``M(q) a + C(q, q̇) q̇ + N(q) + D q̇ (+ F σ(q̇))`` in one RNEA pass — the computed
        torque (7) of this model (the returned array may be pinocchio's workspace)."""
        if self._rnea_only:  # no continuous joint, no dissipation: pinocchio's RNEA itself
            return pin.rnea(self.model, self.data, q, v, a)
        tau = pin.rnea(self.model, self.data, self.configuration(q), v, a)
        if self._damped and not self._coulomb:
            tau += self.damping * v  # the common case: one multiply-add
        elif self._coulomb:
            tau += self.dissipation(v)
        return tau

    def rigid_inverse_dynamics(self, q: np.ndarray, v: np.ndarray, a: np.ndarray) -> np.ndarray:
        """``M(q) a + C(q, q̇) q̇ + N(q)`` without the dissipation (one RNEA pass; the returned
        array may be pinocchio's workspace)."""
        return pin.rnea(self.model, self.data, self.configuration(q), v, a)

    def forward_dynamics(self, q: np.ndarray, v: np.ndarray, tau: np.ndarray) -> np.ndarray:
        """``q̈ = M⁻¹(τ − C q̇ − N − D q̇ − F σ)`` by the articulated-body algorithm (with mimic
        joints, which ABA does not take: CRBA and a solve), shape (n,) [rad/s²]."""
        if self._needs_solve:
            return np.linalg.solve(self.mass_matrix(q), tau - self.bias(q, v))
        d = self.dissipation(v)
        return pin.aba(self.model, self.data, self.configuration(q), v,
                       tau if d is None else tau - d)

    # -- energy (the swing-up) ----------------------------------------------------------------
    def kinetic_energy(self, q: np.ndarray, v: np.ndarray) -> float:
        """``½ q̇ᵀ M(q) q̇`` [J]."""
        return float(pin.computeKineticEnergy(self.model, self.data, self.configuration(q), v))

    def potential_energy(self, q: np.ndarray) -> float:
        """Gravitational potential energy [J], ``∂V/∂q = N(q)``."""
        return float(pin.computePotentialEnergy(self.model, self.data, self.configuration(q)))

    def energy(self, q: np.ndarray, v: np.ndarray) -> float:
        """``T + V`` [J]; ``Ė = q̇ᵀ(τ − D q̇ − F σ)`` along the motion."""
        return self.kinetic_energy(q, v) + self.potential_energy(q)


def _link_scales(model: pin.Model, mass_scale, where) -> np.ndarray:
    """One mass factor per pinocchio joint's child link (joints 1…, mimic joints included) from
    ``mass_scale``: one factor for all links, one per joint of the model (mimic joints
    included), or one per coordinate (``n``: a mimic joint's child link takes the factor of the
    joint it follows); any other count is a ``ModelError`` naming the counts."""
    s = np.atleast_1d(np.asarray(mass_scale, dtype=float)).ravel()
    links = model.njoints - 1
    if s.size == 1:
        return np.full(links, s[0])
    if s.size == links:
        return s
    coords = [j for j in range(1, model.njoints)
              if joint_kind(model.joints[j].shortname()) != "mimic"]
    if s.size == len(coords):
        by_v = {model.joints[j].idx_v: k for k, j in enumerate(coords)}
        return np.array([s[by_v[model.joints[j].idx_v]] for j in range(1, model.njoints)])
    names = [model.names[j] for j in coords]
    raise ModelError(f"{where}: mass_scale needs 1 factor, {len(coords)} (one per joint: "
                     f"{names})" + (f" or {links} (one per joint, mimic joints included)"
                                    if links != len(coords) else "")
                     + f", got {s.size}")


def _has_mimic(model: pin.Model) -> bool:
    return any(joint_kind(model.joints[j].shortname()) == "mimic" for j in range(1, model.njoints))


def _reflected_dissipation(model: pin.Model, full: pin.Model) -> tuple[np.ndarray, np.ndarray]:
    """``(D, F)`` per coordinate of ``model``: the URDF's values (read from ``full``, the model
    built without mimic joints, which keeps every joint's ``<dynamics>``), a mimic joint's
    reflected onto the joint it follows (``q_m = k q + offset`` ⇒ ``D += k² D_m``,
    ``F += |k| F_m``)."""
    D, F = np.array(model.damping, dtype=float), np.array(model.friction, dtype=float)
    if full is model:
        return D, F
    for jid in range(1, model.njoints):
        joint = model.joints[jid]
        if joint_kind(joint.shortname()) != "mimic":
            continue
        m = joint.extract()
        fj = full.joints[full.getJointId(model.names[jid])]
        k = float(m.scaling)
        D[m.idx_v] += k * k * full.damping[fj.idx_v]
        F[m.idx_v] += abs(k) * full.friction[fj.idx_v]
    return D, F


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
        self._all_actuated = list(self.actuated) == list(range(model.n))
        self.n_x = 2 * model.n
        self.n_u = len(names)
        self._tau = np.zeros(model.n)
        self.u_max = (effort_limits(model, self.actuated) if effort_limit
                      else np.full(self.n_u, np.inf))
        #: the state's angles that live on the circle (continuous joints): a predictor wraps
        #: their differences (an encoder may report them wrapped)
        self.angle_states = tuple(int(i) for i in getattr(model, "continuous", ()))

    @property
    def u_max(self) -> np.ndarray:
        """``|u|`` limits [N·m or N], one per actuated joint (``inf``: none); settable."""
        return self._u_max

    @u_max.setter
    def u_max(self, value) -> None:
        self._u_max = np.broadcast_to(np.asarray(value, dtype=float), (self.n_u,)).copy()
        self._limited = bool(np.isfinite(self._u_max).any())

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
        if self._all_actuated:  # every joint, in model order: u is the torque vector itself
            tau = u
        else:
            tau = self._tau
            tau[self.actuated] = u
        return np.concatenate([v, self.model.forward_dynamics(q, v, tau)])
