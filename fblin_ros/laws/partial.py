"""Partial feedback linearization of underactuated manipulators, lecture 2.1.2, (11)–(30).

The robot ``M(q) q̈ + h(q, q̇) + φ(q) = (0, u)`` (11) is split by joint name into ``ℓ`` passive
joints ``q1`` and ``m`` actuated joints ``q2`` (:class:`~fblin_ros.laws.joint_split.JointSplit`),
and ``M``, ``h``, ``φ`` are permuted into the blocks of (12)–(13)
(:func:`~fblin_ros.laws.joint_split.partition`):

* **collocated** (output ``y = q2``, the actuated joints): ``M̄22 = M22 − M21 M11⁻¹ M12`` (15),
  ``h̄2 = h2 − M21 M11⁻¹ h1`` (16), ``φ̄2 = φ2 − M21 M11⁻¹ φ1`` (17),
  ``u = M̄22 v + h̄2 + φ̄2`` (18) gives ``q̈2 = v``. ``M11`` is a principal block of an SPD
  matrix, so always invertible.
* **non-collocated** (output ``y = q1``, the passive joints): needs ``ℓ ≤ m`` and
  ``rank M12 = ℓ`` (strong inertial coupling). With the right pseudo-inverse
  ``M12† = M12ᵀ (M12 M12ᵀ)⁻¹``: ``M̃21 = M21 − M22 M12† M11`` (26), ``h̃2 = h2 − M22 M12† h1``
  (27), ``φ̃2 = φ2 − M22 M12† φ1`` (28), ``u = M̃21 v + h̃2 + φ̃2`` (29) gives ``q̈1 = v`` (and
  ``q̈2 = −M12† (M11 v + h1 + φ1)``, the internal dynamics (32)).

``v = ÿ_d − k_d (ẏ − ẏ_d) − k_p (y − y_d)`` (19)/(30), so ``z = (y − y_d, ẏ − ẏ_d)`` obeys
``ż = A z`` with ``A = [[0, I], [−k_p, −k_d]]``.

Only ``h + φ`` enters (16)–(17) and (27)–(28); a caller that has ``C q̇ + N`` from one RNEA pass may
pass it as ``h`` with ``φ = 0``.

Near-singular coupling (safe behaviour). The coupling is measured every step as
``c = σ_min(M12) / tr M`` (dimensionless; ``tr M`` is within a factor ``n`` of ``λ_max(M)``).
When ``c`` drops below the threshold ``c_min`` the exact pseudo-inverse would blow up; the law
then uses the singularity-robust (damped) inverse ``M12ᵀ (M12 M12ᵀ + λ² I)⁻¹`` with
``λ² = ε² − σ_min²``, ``ε = c_min tr M``: continuous at the threshold, bounded by ``1/ε`` at the
singularity, never NaN. There the output is no longer exactly linearized, and
``Evaluation.status["singular"]`` says so.
"""
from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np

from fblin_ros.laws.controller import Controller, Evaluation
from fblin_ros.laws.gains import ChainGains, GainError
from fblin_ros.laws.hold import HoldConfig
# the split (11) and its blocks (12)–(13) are part of this law's interface: importable from here
from fblin_ros.laws.joint_split import (COLLOCATED, MODES, NONCOLLOCATED, Blocks,  # noqa: F401
                                        JointSplit, PartialLinearizationError, check_mode,
                                        partition)
from fblin_ros.plants.manipulator import ManipulatorPlant, effort_limits

#: Default coupling threshold ``c_min`` on ``σ_min(M12) / tr M``.
DEFAULT_COUPLING_THRESHOLD = 1e-2
#: The safe commands of :meth:`PFLController.safe_command`: zero effort
SAFE_MODES = ("zero",)

_EMPTY = np.zeros(0)


def collocated_terms(blocks: Blocks) -> tuple[np.ndarray, np.ndarray]:
    """``(M̄22, h̄2 + φ̄2)`` of (15)–(17), shapes (m, m) and (m,)."""
    if blocks.M11.shape == (1, 1):  # one passive joint: M11⁻¹ is a division
        W = blocks.M21 / blocks.M11[0, 0]
        return blocks.M22 - W @ blocks.M12, blocks.b2 - W[:, 0] * blocks.b1[0]
    X = np.linalg.solve(blocks.M11, np.column_stack([blocks.M12, blocks.b1]))  # M11⁻¹ [M12, b1]
    m = blocks.M22.shape[0]
    M22_bar = blocks.M22 - blocks.M21 @ X[:, :m]
    b2_bar = blocks.b2 - blocks.M21 @ X[:, m]
    return M22_bar, b2_bar


def collocated_pfl(M: np.ndarray, h: np.ndarray, phi: np.ndarray | float, v: np.ndarray,
                   split: JointSplit) -> np.ndarray:
    """Collocated PFL (18): ``u = M̄22 v + h̄2 + φ̄2``, so that ``q̈2 = v``.

    Parameters
    ----------
    M : ndarray, shape (n, n)
        Mass matrix in the model's joint order [kg·m², kg·m, kg].
    h, phi : ndarray, shape (n,)
        Coriolis/centrifugal and gravity terms in the model's joint order [N·m or N].
    v : ndarray, shape (m,)
        Desired actuated-joint accelerations ``q̈2`` [rad/s² or m/s²], in ``split.actuated`` order.
    split : JointSplit

    Returns
    -------
    ndarray, shape (m,)
        Actuator efforts ``u`` [N·m or N], in ``split.actuated`` order.
    """
    M22_bar, b2_bar = collocated_terms(partition(M, h, phi, split))
    return M22_bar @ v + b2_bar


@dataclass(frozen=True)
class Coupling:
    """The inertial coupling of the non-collocated law at one configuration.

    Attributes
    ----------
    pinv : ndarray, shape (m, ℓ)
        ``M12†`` (exact, or damped when ``singular``).
    ratio : float
        ``σ_min(M12) / tr M`` (dimensionless, 0 when the coupling vanishes).
    singular : bool
        ``ratio`` is below the threshold: the damped inverse was used, the output is not exactly
        linearized.
    """

    pinv: np.ndarray
    ratio: float
    singular: bool


def right_pseudo_inverse(M12: np.ndarray, scale: float,
                         threshold: float = DEFAULT_COUPLING_THRESHOLD) -> Coupling:
    """``M12† = M12ᵀ (M12 M12ᵀ)⁻¹``, damped when ``σ_min(M12) < threshold · scale``.

    Parameters
    ----------
    M12 : ndarray, shape (ℓ, m), ``ℓ ≤ m``
    scale : float
        ``tr M`` > 0 (:func:`coupling_scale`), which makes the threshold dimensionless.
    threshold : float
        ``c_min`` in (0, 1).

    Returns
    -------
    Coupling
        With ``λ² = ε² − σ_min²`` (``ε = threshold · scale``) in the damped case (module docstring).
    """
    eps = threshold * scale
    if M12.shape[0] == 1:  # one passive joint: σ_min = |M12|, M12 M12ᵀ a scalar
        g = float(M12[0] @ M12[0])
        sigma_min = g**0.5
        singular = sigma_min < eps
        return Coupling(M12.T / (eps**2 if singular else g), sigma_min / scale, singular)
    G = M12 @ M12.T
    sigma_min = float(np.sqrt(max(np.linalg.eigvalsh(G)[0], 0.0)))
    singular = sigma_min < eps
    if singular:
        G = G + (eps**2 - sigma_min**2) * np.eye(G.shape[0])
    return Coupling(np.linalg.solve(G, M12).T, sigma_min / scale, singular)


def coupling_scale(M: np.ndarray) -> float:
    """``tr M`` [mixed units of M], the scale of the coupling threshold (``≥ λ_max(M)``)."""
    return float(np.trace(M))


def noncollocated_terms(M: np.ndarray, blocks: Blocks,
                        threshold: float = DEFAULT_COUPLING_THRESHOLD
                        ) -> tuple[np.ndarray, np.ndarray, Coupling]:
    """``(M̃21, h̃2 + φ̃2, coupling)`` of (26)–(28), shapes (m, ℓ), (m,)."""
    c = right_pseudo_inverse(blocks.M12, coupling_scale(M), threshold)
    M22P = blocks.M22 @ c.pinv
    return blocks.M21 - M22P @ blocks.M11, blocks.b2 - M22P @ blocks.b1, c


def noncollocated_pfl(M: np.ndarray, h: np.ndarray, phi: np.ndarray | float, v: np.ndarray,
                      split: JointSplit, threshold: float = DEFAULT_COUPLING_THRESHOLD
                      ) -> tuple[np.ndarray, Coupling]:
    """Non-collocated PFL (29): ``u = M̃21 v + h̃2 + φ̃2``, so that ``q̈1 = v``.

    Parameters
    ----------
    M, h, phi
        As in :func:`collocated_pfl`.
    v : ndarray, shape (ℓ,)
        Desired passive-joint accelerations ``q̈1``, in ``split.passive`` order.
    split : JointSplit
        Needs ``ℓ ≤ m`` (else PartialLinearizationError).
    threshold : float
        Coupling threshold ``c_min`` (module docstring).

    Returns
    -------
    u : ndarray, shape (m,)
        Actuator efforts, in ``split.actuated`` order; finite even where ``M12`` loses rank.
    coupling : Coupling
        ``coupling.singular`` flags the damped (not exactly linearizing) case.
    """
    if split.ell > split.m:
        raise PartialLinearizationError(
            f"non-collocated PFL needs ℓ ≤ m (at least as many actuated as passive joints), got "
            f"ℓ = {split.ell} passive {list(split.passive_names)} and m = {split.m} actuated")
    M21_t, b2_t, c = noncollocated_terms(M, partition(M, h, phi, split), threshold)
    return M21_t @ v + b2_t, c


def pfl_one_passive(m11: float, m12: float, m22: float, b1: float, b2: float, v: float,
                    mode: str, scale: float = 1.0,
                    threshold: float = DEFAULT_COUPLING_THRESHOLD) -> tuple[float, float, bool]:
    """(18) or (29) for one passive and one actuated joint, on floats: ``(u, coupling, singular)``.

    Collocated: ``u = (m22 − m12²/m11) v + b2 − m12 b1 / m11``. Non-collocated:
    ``M12† = 1/m12`` (damped to ``m12/ε²`` when ``|m12| < ε = threshold · scale``),
    ``u = (m12 − m22 M12† m11) v + b2 − m22 M12† b1``. ``b = h + φ``; ``coupling`` is
    ``|m12| / scale`` (``nan`` collocated). The same law as :func:`collocated_pfl` /
    :func:`noncollocated_pfl` without the array overhead (a test checks they agree).
    """
    if mode == COLLOCATED:
        w = m12 / m11
        return (m22 - w * m12) * v + b2 - w * b1, float("nan"), False
    eps = threshold * scale
    a = abs(m12)
    singular = a < eps
    pinv = m12 / (eps * eps) if singular else 1.0 / m12
    k = m22 * pinv
    return (m12 - k * m11) * v + b2 - k * b1, a / scale, singular


class PFLController(Controller):
    """Collocated or non-collocated PFL tracking ``y_d(t)`` on any passive/actuated split.

    Parameters
    ----------
    model
        Anything with ``joint_names``, ``n``, ``mass_matrix(q)``, ``bias(q, q̇)`` (``= h + φ``):
        ManipulatorModel, TwoLinkModel, CartPoleModel. The state is ``x = (q, q̇)`` in its order.
    reference
        A Reference of dimension ``len(output)`` (``m`` collocated, ``ℓ`` non-collocated) with
        ``order ≥ 2``, in the order of the output joints (``split.actuated`` or ``split.passive``).
    gains : ChainGains
        ``(k_p [1/s²], k_d [1/s])`` per output joint.
    passive, actuated : sequence of str
        The split, by joint name (either or both, :meth:`JointSplit.from_names`); ``u`` is in the
        order of the actuated joints.
    mode : {"collocated", "noncollocated"}
    coupling_threshold : float
        ``c_min`` of the non-collocated coupling check, in (0, 1).
    effort_limit : ndarray, optional
        ``|u_i| ≤ effort_limit_i``; default the model's limits for the actuated joints (``inf`` when
        unknown). A clipped command is flagged ``status["saturated"]``.
    hold : HoldConfig or str
        The command held between states in a sampled loop (:mod:`fblin_ros.laws.hold`); the
        prediction integrates ``model``'s forward dynamics with zero torque on the passive joints.

    Notes
    -----
    ``Evaluation.error`` is ``z = (y − y_d, ẏ − ẏ_d)`` stacked by derivative, so that ``ż = A z``
    with ``A = gains.closed_loop_matrix()`` while not saturated and not singular.
    ``Evaluation.status``: ``mode``, ``saturated``, ``singular``, ``coupling`` (``σ_min(M12) /
    tr M``, ``nan`` in the collocated case, where ``M11`` is always invertible),
    ``coupling_threshold``.
    """

    n_xi = 0

    def __init__(self, model, reference, gains: ChainGains, *,
                 passive: Sequence[str] | None = None, actuated: Sequence[str] | None = None,
                 mode: str = COLLOCATED,
                 coupling_threshold: float = DEFAULT_COUPLING_THRESHOLD,
                 effort_limit: np.ndarray | None = None,
                 hold: HoldConfig | str = HoldConfig()) -> None:
        super().__init__()
        self.mode = check_mode(mode)
        self.split = JointSplit.from_names(model.joint_names, passive=passive, actuated=actuated)
        if mode == NONCOLLOCATED and self.split.ell > self.split.m:
            raise PartialLinearizationError(
                f"non-collocated PFL needs ℓ ≤ m, got ℓ = {self.split.ell} passive and m = "
                f"{self.split.m} actuated joints")
        if not (0.0 < coupling_threshold < 1.0):
            raise PartialLinearizationError(
                f"coupling_threshold must be in (0, 1), got {coupling_threshold}")
        self.output = self.split.output(mode)
        # one passive, one actuated joint (acrobot, pendubot, cart-pole): the float fast path
        self._pair = ((int(self.split.passive[0]), int(self.split.actuated[0]))
                      if model.n == 2 and self.split.ell == self.split.m == 1 else None)
        self.model = model
        self.set_reference(reference)
        self._check_gains(gains, self.output.size)
        self.gains = gains
        self.coupling_threshold = float(coupling_threshold)
        self.n = int(model.n)
        self.effort_limit = effort_limits(model, self.split.actuated, effort_limit)
        self._output_index = int(self.output[0]) if self.output.size == 1 else None
        self.configure_hold(hold)

    @property
    def gains(self) -> ChainGains:
        """Per-output ``(k_p, k_d)`` (validated Hurwitz); settable (:meth:`set_gains` checks)."""
        return self._gains

    @gains.setter
    def gains(self, gains: ChainGains) -> None:
        self._gains = gains
        self._output_gains = tuple(gains.k[0].tolist()) if gains.k.shape[0] == 1 else None

    @property
    def effort_limit(self) -> np.ndarray:
        """``|u_i| ≤ effort_limit_i`` on the actuated joints [N·m or N]; settable."""
        return self._effort_limit

    @effort_limit.setter
    def effort_limit(self, value) -> None:
        self._effort_limit = np.asarray(value, dtype=float)
        lim = self._effort_limit.reshape(-1)
        self._effort_limit_value = float(lim[0]) if lim.size == 1 else None

    def prediction_model(self) -> ManipulatorPlant:
        """Form (11) of the controller's model: ``u`` on the actuated joints, zero on the passive
        ones (the law clips ``u`` itself)."""
        return ManipulatorPlant(self.model, self.split.actuated_names, effort_limit=False)

    def set_reference(self, reference) -> None:
        """Follow ``reference`` from now on: one dimension per output joint, with ``ÿ_d`` (order
        ≥ 2); else PartialLinearizationError (a ValueError) and the current reference stays."""
        p = self.output.size
        if reference.dim != p:
            raise PartialLinearizationError(
                f"the {self.mode} output has {p} joint(s) {list(self.output_names)}, the "
                f"reference has dimension {reference.dim}")
        if reference.order < 2:
            raise PartialLinearizationError("PFL needs a reference with ÿ_d (order ≥ 2)")
        self.reference = reference

    def safe_command(self, mode: str = "zero") -> np.ndarray:
        """The command for a bad or stale state, shape (m,) [N·m or N]: ``zero`` effort on every
        actuated joint (the only mode, :data:`SAFE_MODES`), as with the drives switched off."""
        if mode not in SAFE_MODES:
            raise ValueError(f"safe mode must be one of {SAFE_MODES}, got {mode!r}")
        return np.zeros(self.split.m)

    @staticmethod
    def _check_gains(gains: ChainGains, p: int) -> None:
        if gains.n_outputs != p or gains.order != 2:
            raise GainError(f"need (k_p, k_d) for {p} output joint(s), got gains of shape "
                            f"{gains.k.shape}")

    @property
    def closed_loop_matrix(self) -> np.ndarray:
        return self.gains.closed_loop_matrix()

    @property
    def output_names(self) -> tuple[str, ...]:
        return tuple(self.split.joint_names[i] for i in self.output)

    def set_gains(self, gains: ChainGains) -> None:
        self._check_gains(gains, self.output.size)
        self.gains = gains

    def virtual_control(self, t: float, x: np.ndarray) -> tuple[np.ndarray, np.ndarray,
                                                                   np.ndarray]:
        """``(v, z, ref)``: (19)/(30) ``v = ÿ_d − k_d ė − k_p e``, the error ``z``, ``y_d^(k)``."""
        n = self.n
        ref = self.reference.derivatives(t)
        e = x[self.output] - ref[0]
        de = x[n + self.output] - ref[1]
        k = self.gains.k
        v = ref[2] - k[:, 0] * e - k[:, 1] * de  # (19)/(30)
        return v, np.concatenate([e, de]), ref

    def evaluate(self, t: float, x: np.ndarray, xi: np.ndarray) -> Evaluation:
        n = self.n
        q, qd = x[:n], x[n:]
        if self._pair is not None:
            return self._evaluate_pair(t, x, q, qd)
        return self.evaluate_arrays(t, x, xi)

    def evaluate_arrays(self, t: float, x: np.ndarray, xi: np.ndarray) -> Evaluation:
        """:meth:`evaluate` on arrays for any split — the readable twin of the float path of a
        one-passive, one-actuated robot (a test holds them equal)."""
        n = self.n
        q, qd = x[:n], x[n:]
        v, z, ref = self.virtual_control(t, x)
        M = self.model.mass_matrix(q)
        b = self.model.bias(q, qd)  # h + φ in one call; (16)–(17), (27)–(28) need only the sum
        if self._pair is not None:
            i, j = self._pair
            uf, ratio, singular = pfl_one_passive(
                float(M[i, i]), float(M[i, j]), float(M[j, j]), float(b[i]), float(b[j]),
                float(v[0]), self.mode, float(M[0, 0] + M[1, 1]), self.coupling_threshold)
            u = np.array([uf])
        elif self.mode == COLLOCATED:
            u = collocated_pfl(M, b, 0.0, v, self.split)
            ratio, singular = float("nan"), False
        else:
            u, c = noncollocated_pfl(M, b, 0.0, v, self.split, self.coupling_threshold)
            ratio, singular = c.ratio, c.singular
        saturated = np.abs(u) > self.effort_limit
        if saturated.any():
            u = np.clip(u, -self.effort_limit, self.effort_limit)
        return Evaluation(u=u, xi_dot=_EMPTY, error=z, reference=ref,
                          status={"mode": self.mode, "saturated": bool(saturated.any()),
                                  "singular": singular, "coupling": ratio,
                                  "coupling_threshold": self.coupling_threshold})

    def _evaluate_pair(self, t: float, x: np.ndarray, q: np.ndarray,
                       qd: np.ndarray) -> Evaluation:
        """:meth:`evaluate` for one passive and one actuated joint (acrobot, pendubot,
        cart-pole) on plain floats: the output, its error, (19)/(30) and (18)/(29) are scalars,
        and on scalars numpy's per-call cost is all a numpy law would spend. The general path
        (:meth:`virtual_control`, :func:`collocated_pfl`, :func:`noncollocated_pfl`) is its
        twin (a test holds them equal)."""
        ref = self.reference.derivatives(t)
        r = ref[:3, 0].tolist()
        xs = x.tolist()
        o = self._output_index
        e = xs[o] - r[0]
        de = xs[self.n + o] - r[1]
        kp, kd = self._output_gains
        v = r[2] - kp * e - kd * de  # (19)/(30)
        (m11, m12), (_, m22) = self.model.mass_matrix(q).tolist()
        b = self.model.bias(q, qd).tolist()  # h + φ in one call
        i, j = self._pair
        mii, mij, mjj = ((m11, m12, m22) if i == 0 else (m22, m12, m11))
        uf, ratio, singular = pfl_one_passive(mii, mij, mjj, b[i], b[j], v, self.mode,
                                              m11 + m22, self.coupling_threshold)
        lim = self._effort_limit_value
        saturated = uf > lim or uf < -lim
        if saturated:
            uf = lim if uf > 0 else -lim
        return Evaluation(u=np.array([uf]), xi_dot=_EMPTY, error=np.array([e, de]),
                          reference=ref,
                          status={"mode": self.mode, "saturated": saturated,
                                  "singular": singular, "coupling": ratio,
                                  "coupling_threshold": self.coupling_threshold})
