"""A manipulator's dynamics linear in its parameters: ``τ = Y(q, q̇, q̈) π``.

``π`` stacks, for every body of the pinocchio model (one per joint), the ten inertial parameters
``(m, m c_x, m c_y, m c_z, I_xx, I_xy, I_yy, I_xz, I_yz, I_zz)`` [kg, kg·m, kg·m²] in the body's
joint frame (``I`` about the frame's origin, pinocchio's ``Inertia.toDynamicParameters``), then
per joint the viscous ``D`` [N·m·s/rad] and Coulomb ``F`` [N·m] friction when asked for. ``Y`` is
pinocchio's ``computeJointTorqueRegressor`` plus the friction columns ``diag(q̇)`` and
``diag(tanh(q̇ / w))``.

Physical consistency (Wensing, Kim, Slotine 2017): a body's parameters are realizable by a mass
distribution iff its pseudo-inertia ``J = [[½ tr(I) 1 − I, m c], [(m c)ᵀ, m]]`` is positive
definite; :func:`pseudo_inertia`, :func:`consistency_margin` and :func:`project_consistent` work on
that condition. A mimic joint is no coordinate of its own: the regressor is that of the model built
without mimic joints, ``Y = Gᵀ Y_full(G q + o, G q̇, G q̈)`` (``G`` the mimic map), since
pinocchio's regressor does not take mimic joints.
"""
from __future__ import annotations

from collections.abc import Sequence

import numpy as np
import pinocchio as pin

from fblin_ros.plants.manipulator import ManipulatorModel, ModelError

#: the ten inertial parameters of a body, in pinocchio's order
INERTIAL_NAMES = ("m", "mcx", "mcy", "mcz", "Ixx", "Ixy", "Iyy", "Ixz", "Iyz", "Izz")
#: the friction terms a regressor can carry: none, viscous D q̇, viscous and Coulomb F tanh(q̇/w)
FRICTION_TERMS = ("none", "viscous", "coulomb")
#: smallest pseudo-inertia eigenvalue [kg·m²] the projection keeps (a strictly consistent body)
MIN_EIGENVALUE = 1e-8


def pseudo_inertia(p: np.ndarray) -> np.ndarray:
    """The 4×4 pseudo-inertia ``J`` [kg·m², kg·m, kg] of one body's ten parameters ``p``."""
    m, h = p[0], p[1:4]
    Ixx, Ixy, Iyy, Ixz, Iyz, Izz = p[4:10]
    inertia = np.array([[Ixx, Ixy, Ixz], [Ixy, Iyy, Iyz], [Ixz, Iyz, Izz]])
    J = np.empty((4, 4))
    J[:3, :3] = 0.5 * np.trace(inertia) * np.eye(3) - inertia
    J[:3, 3] = J[3, :3] = h
    J[3, 3] = m
    return J


def pseudo_inertia_map() -> np.ndarray:
    """``T`` (16 × 10): ``vec(J) = T π_b`` for one body (linear and one-to-one onto the
    symmetric 4×4 matrices, so ``π_b = T⁺ vec J``)."""
    return np.column_stack([pseudo_inertia(e).ravel() for e in np.eye(10)])


def from_pseudo_inertia(J: np.ndarray) -> np.ndarray:
    """The ten parameters of a pseudo-inertia (the inverse of :func:`pseudo_inertia`)."""
    sigma = 0.5 * (J[:3, :3] + J[:3, :3].T)
    inertia = np.trace(sigma) * np.eye(3) - sigma
    h = 0.5 * (J[:3, 3] + J[3, :3])
    return np.array([J[3, 3], *h, inertia[0, 0], inertia[0, 1], inertia[1, 1], inertia[0, 2],
                     inertia[1, 2], inertia[2, 2]])


def consistency_margin(pi: np.ndarray, n_bodies: int) -> np.ndarray:
    """Per body the smallest eigenvalue of its pseudo-inertia [kg·m²]: > 0 is consistent."""
    return np.array([np.linalg.eigvalsh(pseudo_inertia(pi[10 * b:10 * b + 10]))[0]
                     for b in range(n_bodies)])


def project_consistent(pi: np.ndarray, n_bodies: int, *, min_eigenvalue: float = MIN_EIGENVALUE,
                       massless: Sequence[int] = ()) -> np.ndarray:
    """``π`` with every body's pseudo-inertia eigenvalues floored at ``min_eigenvalue`` (the
    nearest consistent body in the Frobenius norm of ``J``) and the friction terms after the
    bodies floored at 0. Bodies in ``massless`` (no mass in the model either) are set to 0."""
    out = np.array(pi, dtype=float)
    for b in range(n_bodies):
        s = slice(10 * b, 10 * b + 10)
        if b in massless:
            out[s] = 0.0
            continue
        w, V = np.linalg.eigh(pseudo_inertia(out[s]))
        if w[0] < min_eigenvalue:
            out[s] = from_pseudo_inertia((V * np.maximum(w, min_eigenvalue)) @ V.T)
    out[10 * n_bodies:] = np.maximum(out[10 * n_bodies:], 0.0)
    return out


class TorqueRegressor:
    """``τ = Y(q, q̇, q̈) π`` for a :class:`ManipulatorModel` (module docstring).

    Parameters
    ----------
    model : ManipulatorModel
        The robot; its bodies, in pinocchio's joint order, are the parameter blocks.
    friction : {"none", "viscous", "coulomb"}
        Friction columns after the bodies: ``viscous`` adds ``D`` per joint, ``coulomb`` adds
        ``D`` and ``F`` (``F tanh(q̇ / w)``, ``w`` the model's ``friction_width``).

    Attributes
    ----------
    n_bodies, n_params : int
    names : tuple of str
        One per column of ``Y``: ``"<joint>.<parameter>"`` (the body a joint moves), then
        ``"<joint>.viscous"`` / ``"<joint>.coulomb"``.
    """

    def __init__(self, model: ManipulatorModel, *, friction: str = "viscous") -> None:
        if friction not in FRICTION_TERMS:
            raise ModelError(f"friction must be one of {list(FRICTION_TERMS)}, got {friction!r}")
        self.model = model
        self.friction = friction
        self.n = n = model.n
        self.width = float(model.friction_width)
        self._pin, self._G, self._offset = _unmimicked(model)
        self._data = self._pin.createData()
        self._plain = model._plain and not model.mimic_joints
        if model.continuous.size and model.mimic_joints:
            raise ModelError(f"{model.source or 'the model'}: the regressor takes continuous or "
                             "mimic joints, not both in one robot")
        self.n_bodies = self._pin.njoints - 1
        n_fric = {"none": 0, "viscous": n, "coulomb": 2 * n}[friction]
        self.n_params = 10 * self.n_bodies + n_fric
        bodies = [self._pin.names[j] for j in range(1, self._pin.njoints)]
        names = [f"{b}.{p}" for b in bodies for p in INERTIAL_NAMES]
        if friction != "none":
            names += [f"{j}.viscous" for j in model.joint_names]
        if friction == "coulomb":
            names += [f"{j}.coulomb" for j in model.joint_names]
        self.names: tuple[str, ...] = tuple(names)
        self.body_names: tuple[str, ...] = tuple(bodies)
        #: bodies without mass in the model (a massless link a URDF uses as a frame): kept at 0
        self.massless = tuple(b for b in range(self.n_bodies)
                              if self._pin.inertias[b + 1].mass <= 0.0)
        self._Y = np.zeros((n, self.n_params))

    # -- parameters ---------------------------------------------------------------------------
    def parameters(self, model: ManipulatorModel | None = None) -> np.ndarray:
        """``π`` of ``model`` (default the regressor's own): its bodies' inertias and, as the
        columns ask, its joint damping and Coulomb friction."""
        model = self.model if model is None else model
        full = _unmimicked(model)[0]
        if full.njoints != self._pin.njoints:
            raise ModelError("the model has other bodies than the regressor's")
        parts = [full.inertias[j].toDynamicParameters() for j in range(1, full.njoints)]
        if self.friction != "none":
            parts.append(np.asarray(model.damping, dtype=float))
        if self.friction == "coulomb":
            parts.append(np.asarray(model.coulomb, dtype=float))
        return np.concatenate(parts)

    def apply(self, pi: np.ndarray) -> pin.Model:
        """A copy of the (unmimicked) pinocchio model with the bodies' inertias of ``π``."""
        model = self._pin.copy()
        for b in range(self.n_bodies):
            model.inertias[b + 1] = pin.Inertia.FromDynamicParameters(
                np.asarray(pi[10 * b:10 * b + 10], dtype=float))
        return model

    def consistency_margin(self, pi: np.ndarray) -> np.ndarray:
        """Per body the smallest pseudo-inertia eigenvalue [kg·m²] (massless bodies: +inf)."""
        margin = consistency_margin(pi, self.n_bodies)
        margin[list(self.massless)] = np.inf
        return margin

    def project(self, pi: np.ndarray, min_eigenvalue: float = MIN_EIGENVALUE) -> np.ndarray:
        """:func:`project_consistent` of ``π`` for this regressor's bodies."""
        return project_consistent(pi, self.n_bodies, min_eigenvalue=min_eigenvalue,
                                  massless=self.massless)

    # -- the regressor ------------------------------------------------------------------------
    def __call__(self, q: np.ndarray, v: np.ndarray, a: np.ndarray) -> np.ndarray:
        """``Y(q, q̇, q̈)``, shape (n, n_params): ``Y π = M q̈ + C q̇ + N (+ D q̇ + F tanh)``.
        The returned array is a workspace, overwritten by the next call."""
        Y = self._Y
        nb = 10 * self.n_bodies
        Y[:, :nb] = self._inertial(q, v, a)
        self._friction_columns(Y, v, v)
        return Y

    def passivity(self, q: np.ndarray, v: np.ndarray, v_r: np.ndarray,
                  a_r: np.ndarray) -> np.ndarray:
        """Slotine–Li's ``Y(q, q̇, q̇_r, q̈_r)`` with ``Y π = M q̈_r + C(q, q̇) q̇_r + N`` for the
        Christoffel ``C`` (``Ṁ − 2C`` skew), the viscous columns on ``q̇_r``, the Coulomb ones on
        ``q̇``. ``C(q, q̇) q̇_r`` is the symmetric Christoffel form ``B(q̇, q̇_r)``, so by
        polarization ``¼ (B(q̇+q̇_r) − B(q̇−q̇_r))`` with ``B(w) = Y(q, w, 0) − Y(q, 0, 0)``:
        three regressor calls, no second dynamics (a new array)."""
        Y = np.zeros((self.n, self.n_params))
        nb = 10 * self.n_bodies
        zero = np.zeros(self.n)
        Y[:, :nb] = self._inertial(q, zero, a_r)
        Y[:, :nb] += 0.25 * self._inertial(q, v + v_r, zero)
        Y[:, :nb] -= 0.25 * self._inertial(q, v - v_r, zero)
        self._friction_columns(Y, v_r, v)
        return Y

    def _inertial(self, q, v, a) -> np.ndarray:
        if self._G is None:
            qp = q if self._plain else self.model.configuration(q)
            return pin.computeJointTorqueRegressor(self._pin, self._data, qp, v, a).copy()
        G = self._G
        Y = pin.computeJointTorqueRegressor(self._pin, self._data, G @ q + self._offset, G @ v,
                                            G @ a)
        return G.T @ Y

    def _friction_columns(self, Y: np.ndarray, v_viscous: np.ndarray, v: np.ndarray) -> None:
        nb, n = 10 * self.n_bodies, self.n
        if self.friction != "none":
            Y[:, nb:nb + n] = np.diag(v_viscous)
        if self.friction == "coulomb":
            Y[:, nb + n:nb + 2 * n] = np.diag(np.tanh(v / self.width))


def _unmimicked(model: ManipulatorModel) -> tuple[pin.Model, np.ndarray | None, np.ndarray]:
    """``(pinocchio model without mimic joints, G, o)``: every URDF joint its own coordinate,
    ``q_full = G q + o`` (``G`` None when the model has no mimic joint: the model itself). The
    inertias and gravity are the model's (a mass scale or payload carried over)."""
    if not model.mimic_joints:
        return model.model, None, np.zeros(0)
    if not model.source:
        raise ModelError("a model with mimic joints needs its URDF (source) for the regressor")
    full = pin.buildModelFromUrdf(str(model.source))
    full.gravity = model.model.gravity
    for j in range(1, full.njoints):
        full.inertias[j] = model.model.inertias[model.model.getJointId(full.names[j])]
    G = np.zeros((full.nv, model.n))
    offset = np.zeros(full.nv)
    col = {name: i for i, name in enumerate(model.joint_names)}
    for j in range(1, full.njoints):
        name, iv = full.names[j], full.joints[j].idx_v
        if name in col:
            G[iv, col[name]] = 1.0
        else:
            followed, k, o = model.mimic_joints[name]
            G[iv, col[followed]] = k
            offset[iv] = o
    return full, G, offset
