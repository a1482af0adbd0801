"""Acrobot swing-up (Spong 1994/1995): collocated PFL with energy pumping, then LQR balance.

Beyond the lecture, the classic use of collocated PFL (18). By default angles are from the
horizontal (docs/theory.md errata 7, the closed-form model): hanging ``q = (−π/2, 0)``, upright
``q* = (π/2, 0)``, joint1 (shoulder) passive; a URDF acrobot gives its own ``upright``, ``hanging``
and passive joint (``config/robots/acrobot.urdf``: ``q = (0, 0)`` hangs, ``(π, 0)`` is up).

* **Swing** (far from the upright): collocated PFL (18) ``u_p = M̄22 v + h̄2 + φ̄2`` with
  ``v = −k_p q2 − k_d q̇2`` (the elbow held near straight) plus the energy pump
  ``u_e = k_e sat(E* − E) q̇2``: the energy obeys ``Ė = u q̇2``, so ``u_e`` feeds energy in until
  ``E`` reaches the upright's ``E* = V(q*)`` (``(m1 ℓc1 + m2 (ℓ1 + ℓc2)) g`` from the horizontal
  convention's zero; the form of Drake's
  ``AcrobotSpongController``; ``sat`` clips to ``±energy_clip``). At rest hanging straight down
  every term vanishes, so while ``E`` is within ``kick_energy`` of the hanging energy ``q2`` is
  measured from a ``kick`` offset (stateless), which starts the motion. ``q2`` is measured from
  the upright's elbow angle ``q2*``.
* **Balance** (near the upright): the LQR ``u = −K x̃`` of the linearization about ``q*``,
  ``K = R⁻¹ Bᵀ S`` with ``S`` from ``scipy.linalg.solve_continuous_are``; it takes over while
  ``x̃ᵀ S x̃ < balance_threshold`` (``x̃`` the state error with angles wrapped to ``(−π, π]``).

The command is saturated at ``torque_limit`` in both phases (flagged ``status["saturated"]``).

The robot is Spong's acrobot (:data:`fblin_ros.plants.acrobot.SPONG`: ``ℓ2 = 2 m``, ``ℓc2 = 1 m``,
as in his paper and Drake's example) with the gains of Drake's controller (``k_e = 5``,
``k_p = 50``, ``k_d = 5``, ``Q = diag(10, 10, 1, 1)``, ``R = 1``, threshold ``10³``, 20 N·m). On
``two_link.urdf``'s lighter second link (``M̄22 ≈ 0.07 kg·m²`` at ``q2 = 0``) no gain set searched
swung up reliably within 20 N·m: the balance gains alone need ~230 N·m/rad on ``q1``.
"""
from __future__ import annotations

from dataclasses import dataclass
from math import pi

import numpy as np
from scipy.linalg import solve_continuous_are

from fblin_ros.laws.controller import Controller, Evaluation
from fblin_ros.laws.joint_split import JointSplit, partition
from fblin_ros.laws.partial import collocated_terms

_EMPTY = np.zeros(0)
#: Upright state ``(q1, q2, q̇1, q̇2)`` [rad, rad/s].
UPRIGHT_STATE = np.array([pi / 2, 0.0, 0.0, 0.0])


@dataclass(frozen=True)
class SwingUpParams:
    """Gains and limits of the swing-up.

    Attributes
    ----------
    k_e : float
        Energy-pump gain [N·m·s/(J·rad)] of ``u_e = k_e sat(E* − E) q̇2``.
    energy_clip : float
        ``|E* − E|`` used by the pump is clipped at this [J].
    k_p, k_d : float
        Elbow PD of the swing phase's ``v`` [1/s², 1/s].
    kick : float
        Elbow offset [rad] while the energy is within ``kick_energy`` of hanging at rest.
    kick_energy : float
        [J] above the hanging-at-rest energy.
    torque_limit : float
        ``|u| ≤ torque_limit`` [N·m].
    q_weights, r_weight : tuple, float
        LQR state weights on ``(q1, q2, q̇1, q̇2)`` and the input weight.
    balance_threshold : float
        Switch to LQR while ``x̃ᵀ S x̃`` is below it (dimensionless cost).
    """

    k_e: float = 5.0
    energy_clip: float = 100.0
    k_p: float = 50.0
    k_d: float = 5.0
    kick: float = 0.1
    kick_energy: float = 0.05
    torque_limit: float = 20.0
    q_weights: tuple[float, float, float, float] = (10.0, 10.0, 1.0, 1.0)
    r_weight: float = 1.0
    balance_threshold: float = 1e3

    def __post_init__(self) -> None:
        for name in ("k_e", "energy_clip", "k_p", "k_d", "torque_limit", "r_weight",
                     "balance_threshold"):
            value = getattr(self, name)
            if not (np.isfinite(value) and value > 0):
                raise ValueError(f"swing-up parameter {name} must be a finite number > 0, "
                                 f"got {value}")
        if not (np.isfinite(self.kick) and np.isfinite(self.kick_energy)
                and self.kick_energy >= 0):
            raise ValueError(f"kick must be finite [rad] and kick_energy >= 0 J, got "
                             f"{self.kick}, {self.kick_energy}")
        if len(self.q_weights) != 4 or min(self.q_weights) <= 0:
            raise ValueError(f"q_weights needs 4 values > 0 for (q1, q2, q̇1, q̇2), got "
                             f"{self.q_weights}")


def wrap_angle(a: np.ndarray | float) -> np.ndarray:
    """Angles [rad] wrapped to ``[−π, π)``."""
    return (np.asarray(a) + pi) % (2 * pi) - pi


def upright_error(x: np.ndarray, upright: np.ndarray = UPRIGHT_STATE) -> np.ndarray:
    """``x̃ = x − x*`` with both angles wrapped, shape (4,)."""
    e = x - upright
    e[:2] = wrap_angle(e[:2])
    return e


def linearize_plant(model, actuated: int, x0: np.ndarray, step: float = 1e-6
                    ) -> tuple[np.ndarray, np.ndarray]:
    """``(A, B)`` of ``ẋ = (q̇, M⁻¹(B u − h − φ))`` at ``(x0, u = 0)`` by central differences.

    ``actuated`` is the index of the actuated joint; ``x0`` must be an equilibrium at ``u = 0``.
    """
    n = model.n

    def f(x, u):
        tau = np.zeros(n)
        tau[actuated] = u
        return np.concatenate([x[n:], model.forward_dynamics(x[:n], x[n:], tau)])

    A = np.empty((2 * n, 2 * n))
    for j in range(2 * n):
        d = np.zeros(2 * n)
        d[j] = step
        A[:, j] = (f(x0 + d, 0.0) - f(x0 - d, 0.0)) / (2 * step)
    B = ((f(x0, step) - f(x0, -step)) / (2 * step)).reshape(-1, 1)
    return A, B


def lqr(A: np.ndarray, B: np.ndarray, Q: np.ndarray, R: np.ndarray
        ) -> tuple[np.ndarray, np.ndarray]:
    """``(K, S)``: ``S`` solves the continuous ARE, ``K = R⁻¹ Bᵀ S``, so ``u = −K x``."""
    S = solve_continuous_are(A, B, Q, R)
    return np.linalg.solve(R, B.T @ S), S


def energy_pumping_pfl(model, split: JointSplit, q: np.ndarray, qd: np.ndarray,
                       params: SwingUpParams, target_energy: float,
                       hanging_energy: float, elbow_upright: float = 0.0) -> float:
    """The swing-phase command [N·m] (unsaturated): ``u_p + u_e`` of the module docstring;
    ``elbow_upright`` is ``q2*`` [rad]."""
    a = split.actuated[0]
    M22_bar, b2_bar = collocated_terms(partition(model.mass_matrix(q), model.bias(q, qd), 0.0,
                                                 split))
    E = model.energy(q, qd)
    # not wrapped: the PD stays continuous (a wrap would jump at ±π), so an elbow that has turned
    # is unwound — what Spong's law does; the balance phase wraps its error
    q2 = q[a] - elbow_upright - (params.kick if E - hanging_energy < params.kick_energy else 0.0)
    v = -params.k_p * q2 - params.k_d * qd[a]
    u_p = M22_bar[0, 0] * v + b2_bar[0]  # (18)
    deficit = min(max(target_energy - E, -params.energy_clip), params.energy_clip)
    return float(u_p + params.k_e * deficit * qd[a])


class SwingUpController(Controller):
    """Spong's swing-up and LQR balance of the acrobot (module docstring).

    Parameters
    ----------
    model : TwoLinkUnderactuated or ManipulatorModel
        The controller's two-joint model (``mass_matrix``, ``bias``, ``forward_dynamics``,
        ``energy``, ``potential_energy``; a URDF's damping is in ``bias``, so the PFL cancels it).
    params : SwingUpParams
    passive : str
        The passive joint (the shoulder); the other one is driven.
    upright, hanging : ndarray, shape (2,), optional
        ``q*`` and the hanging configuration [rad]; default ``(π/2, 0)`` and ``(−π/2, 0)``
        (angles from the horizontal).

    Notes
    -----
    ``Evaluation.error`` is ``x̃ = x − x*`` (angles wrapped), ``Evaluation.reference`` the rows
    ``(q*, 0, 0)``; ``closed_loop_matrix`` is the balance loop ``A − B K``. ``status``: ``phase`` ("swing" / "balance"), ``energy_error``
    ``E − E*`` [J], ``lqr_cost`` ``x̃ᵀ S x̃``, ``saturated``.
    """

    n_xi = 0

    def __init__(self, model, params: SwingUpParams | None = None, *, passive: str = "joint1",
                 upright: np.ndarray | None = None, hanging: np.ndarray | None = None) -> None:
        super().__init__()
        if model.n != 2:
            raise ValueError(f"the swing-up is for a two-joint acrobot, the model has {model.n} "
                             f"joints {list(model.joint_names)}")
        self.model = model
        self.params = params or SwingUpParams()
        self.split = JointSplit.from_names(model.joint_names, passive=[passive])
        q_up = UPRIGHT_STATE[:2] if upright is None else np.asarray(upright, dtype=float)
        q_hang = np.array([-pi / 2, 0.0]) if hanging is None else np.asarray(hanging, float)
        if q_up.shape != (2,) or q_hang.shape != (2,):
            raise ValueError("upright and hanging need 2 angles each [rad]")
        self.upright = np.concatenate([q_up, np.zeros(2)])
        self.A, self.B = linearize_plant(model, int(self.split.actuated[0]), self.upright)
        Q = np.diag(self.params.q_weights)
        R = np.array([[self.params.r_weight]])
        self.K, self.S = lqr(self.A, self.B, Q, R)
        self.target_energy = model.potential_energy(q_up)
        self.hanging_energy = model.potential_energy(q_hang)
        self._elbow_up = float(q_up[self.split.actuated[0]])
        self._reference = np.zeros((3, 2))  # (q*, q̇* = 0, q̈* = 0), as the telemetry wants
        self._reference[0] = q_up

    def safe_command(self, mode: str = "zero") -> np.ndarray:
        """Zero torque at the elbow (the one safe command of a swing-up)."""
        return np.zeros(1)

    @property
    def closed_loop_matrix(self) -> np.ndarray:
        return self.A - self.B @ self.K

    def evaluate(self, t: float, x: np.ndarray, xi: np.ndarray) -> Evaluation:
        q, qd = x[:2], x[2:]
        e = upright_error(x, self.upright)
        cost = float(e @ self.S @ e)
        if cost < self.params.balance_threshold:
            u, phase = float(-(self.K @ e)[0]), "balance"
        else:
            u = energy_pumping_pfl(self.model, self.split, q, qd, self.params,
                                   self.target_energy, self.hanging_energy, self._elbow_up)
            phase = "swing"
        lim = self.params.torque_limit
        saturated = abs(u) > lim
        u = min(max(u, -lim), lim)
        return Evaluation(u=np.array([u]), xi_dot=_EMPTY, error=e, reference=self._reference,
                          status={"phase": phase, "saturated": saturated, "lqr_cost": cost,
                                  "energy_error": self.model.energy(q, qd) - self.target_energy})
