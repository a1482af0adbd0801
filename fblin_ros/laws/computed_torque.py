"""Computed torque: static feedback linearization of a fully actuated manipulator, (6)–(10).

``u = M(q) v + C(q, q̇) q̇ + N(q)``  (7), ``v = q̈_d − k_d (q̇ − q̇_d) − k_p (q − q_d)``  (10).
With a perfect model the error ``z = (e, ė)`` obeys ``ż = A z``,
``A = [[0, I], [−diag(k_p), −diag(k_d)]]``, Hurwitz iff every ``k_p, k_d > 0``.
``M v + C q̇ + N`` is one RNEA pass (``model.inverse_dynamics(q, q̇, v)``).
"""
from __future__ import annotations

from collections.abc import Sequence

import numpy as np

from fblin_ros.laws.controller import Controller, Evaluation
from fblin_ros.laws.gains import ChainGains, GainError, gains_from_natural_frequency
from fblin_ros.laws.hold import HoldConfig
from fblin_ros.plants.manipulator import ManipulatorPlant, effort_limits


def joint_gains(*, n: int, kp: Sequence[float] | float | None = None,
                kd: Sequence[float] | float | None = None,
                natural_frequency: Sequence[float] | float | None = None,
                damping: Sequence[float] | float | None = None,
                names: Sequence[str] = ()) -> ChainGains:
    """Per-joint ``(k_p [1/s²], k_d [1/s])``, given directly or as ``(ω_n [rad/s], ζ)``.

    A scalar applies to every joint; a vector needs one value per joint. Non-Hurwitz gains
    (any ``k_p ≤ 0`` or ``k_d ≤ 0``) raise :class:`GainError` naming the joint.
    """
    def per_joint(value, what):
        arr = np.atleast_1d(np.asarray(value, dtype=float))
        if arr.size == 1:
            return np.full(n, float(arr[0]))
        if arr.size != n:
            raise GainError(f"{what} needs {n} values (one per joint), got {arr.size}")
        return arr

    direct = kp is not None or kd is not None
    modal = natural_frequency is not None or damping is not None
    if direct and modal:
        raise GainError("give either kp and kd, or natural_frequency and damping, not both")
    if modal:
        if natural_frequency is None or damping is None:
            raise GainError("natural_frequency and damping must be given together")
        wn, zeta = per_joint(natural_frequency, "natural_frequency"), per_joint(damping, "damping")
        rows = [gains_from_natural_frequency(w, z) for w, z in zip(wn, zeta)]
        return ChainGains(np.array(rows), tuple(names))
    if kp is None or kd is None:
        raise GainError("kp and kd must be given together")
    return ChainGains(np.column_stack([per_joint(kp, "kp"), per_joint(kd, "kd")]), tuple(names))


def computed_torque(model, q: np.ndarray, qd: np.ndarray, ref: np.ndarray,
                    gains: ChainGains) -> tuple[np.ndarray, np.ndarray]:
    """The computed-torque law (7), (10).

    Parameters
    ----------
    model
        Anything with ``inverse_dynamics(q, q̇, a) = M a + C q̇ + N`` (ManipulatorModel, TwoLinkModel).
    q, qd : ndarray, shape (n,)
        Joint positions [rad] and velocities [rad/s].
    ref : ndarray, shape (≥3, n)
        ``q_d, q̇_d, q̈_d``.
    gains : ChainGains
        ``k[:, 0] = k_p``, ``k[:, 1] = k_d``.

    Returns
    -------
    u : ndarray, shape (n,)
        Joint torques [N·m] (before any saturation).
    z : ndarray, shape (2n,)
        The error ``(q − q_d, q̇ − q̇_d)``.
    """
    z = np.concatenate([q, qd])
    z -= ref[:2].reshape(-1)  # (e, ė)
    v = ref[2] - gains.kd * z[q.size:] - gains.kp * z[: q.size]  # (10)
    return model.inverse_dynamics(q, qd, v), z  # (7)


def pd_gravity(model, q: np.ndarray, qd: np.ndarray, ref: np.ndarray,
               gains: ChainGains) -> tuple[np.ndarray, np.ndarray]:
    """The baseline PD + gravity compensation: ``u = N(q) − k_p e − k_d ė`` (no feedforward, no
    inertia shaping), with the same numbers as computed torque taken as N·m/rad and N·m·s/rad."""
    e = q - ref[0]
    de = qd - ref[1]
    return model.gravity(q) - gains.kp * e - gains.kd * de, np.concatenate([e, de])


class ComputedTorqueController(Controller):
    """Computed torque on a manipulator model with effort saturation at the model's limits.

    Parameters
    ----------
    model
        The controller's model (ManipulatorModel or TwoLinkModel).
    reference
        A Reference of dimension ``n`` with ``order ≥ 2``.
    gains : ChainGains
        Per-joint ``(k_p, k_d)``.
    effort_limit : ndarray, optional
        ``|u_i| ≤ effort_limit_i`` [N·m]; default the model's URDF limits (``inf`` when unknown).
        When a torque is clipped the loop is no longer linear: ``status["saturated"]`` says so.
    law : {"computed_torque", "pd_gravity"}
        ``pd_gravity`` runs the baseline of :func:`pd_gravity` for comparisons.
    hold : HoldConfig or str
        The command held between states in a sampled loop (:mod:`fblin_ros.laws.hold`); the
        prediction integrates ``model``'s forward dynamics under this law.
    """

    n_xi = 0

    def __init__(self, model, reference, gains: ChainGains, *,
                 effort_limit: np.ndarray | None = None, law: str = "computed_torque",
                 hold: HoldConfig | str = HoldConfig()) -> None:
        super().__init__()
        n = model.n
        if gains.n_outputs != n or gains.order != 2:
            raise GainError(f"need (k_p, k_d) for {n} joints, got gains of shape {gains.k.shape}")
        if law not in LAWS:
            raise ValueError(f"law must be one of {list(LAWS)}, got {law!r}")
        self.model = model
        self.n = n
        self.set_reference(reference)
        self.gains = gains
        self.law = LAWS[law]
        self.effort_limit = effort_limits(model, override=effort_limit)
        self._limited = bool(np.isfinite(self.effort_limit).any())
        self.configure_hold(hold)

    def prediction_model(self) -> ManipulatorPlant:
        """``ẋ = (q̇, M⁻¹(u − C q̇ − N))`` of the controller's model (the law clips ``u`` itself)."""
        return ManipulatorPlant(self.model, effort_limit=False)

    @property
    def closed_loop_matrix(self) -> np.ndarray:
        return self.gains.closed_loop_matrix()

    def set_reference(self, reference) -> None:
        """Follow ``reference`` from now on: ``n`` joints with ``q̈_d`` (order ≥ 2), else
        ``ValueError`` and the current reference stays."""
        if reference.dim != self.n:
            raise ValueError(f"the reference has {reference.dim} joints, the model {self.n}")
        if reference.order < 2:
            raise ValueError("computed torque needs a reference with q̈_d (order ≥ 2)")
        self.reference = reference

    def safe_command(self, mode: str = "gravity") -> np.ndarray:
        """The command for a bad or stale state [N·m]: ``gravity`` holds the arm — ``N(q)`` at the
        last valid configuration, within the effort limits — or ``zero`` (also ``gravity``
        before any valid state)."""
        if mode not in SAFE_MODES:
            raise ValueError(f"safe mode must be one of {SAFE_MODES}, got {mode!r}")
        if mode == "gravity" and self.x_last is not None:
            u = self.model.gravity(self.x_last[:self.n])
            return np.clip(u, -self.effort_limit, self.effort_limit)
        return np.zeros(self.n)

    def set_gains(self, gains: ChainGains) -> None:
        if gains.k.shape != self.gains.k.shape:
            raise GainError(f"gains must keep shape {self.gains.k.shape}, got {gains.k.shape}")
        self.gains = gains

    def evaluate(self, t: float, x: np.ndarray, xi: np.ndarray) -> Evaluation:
        n = self.n
        ref = self.reference.derivatives(t)
        u, z = self.law(self.model, x[:n], x[n:], ref, self.gains)
        status = _UNSATURATED
        if self._limited:
            saturated = np.abs(u) > self.effort_limit
            if saturated.any():
                u = np.clip(u, -self.effort_limit, self.effort_limit)
                status = {"saturated": True,
                          "saturated_joints": np.flatnonzero(saturated).tolist()}
        return Evaluation(u=u, xi_dot=_EMPTY, error=z, reference=ref, status=status)


#: the laws a ComputedTorqueController runs, by name
LAWS = {"computed_torque": computed_torque, "pd_gravity": pd_gravity}
#: safe commands for a bad or stale state
SAFE_MODES = ("gravity", "zero")
_EMPTY = np.zeros(0)
#: the status of an unsaturated step, shared by every such Evaluation (treat it as read-only)
_UNSATURATED = {"saturated": False, "saturated_joints": []}
