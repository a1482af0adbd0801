"""Computed torque: static feedback linearization of a fully actuated manipulator, (6)–(10).

``u = M(q) v + C(q, q̇) q̇ + N(q)``  (7), ``v = q̈_d − k_d (q̇ − q̇_d) − k_p (q − q_d)``  (10).
With a perfect model the error ``z = (e, ė)`` obeys ``ż = A z``,
``A = [[0, I], [−diag(k_p), −diag(k_d)]]``, Hurwitz iff every ``k_p, k_d > 0``.
``M v + C q̇ + N`` is one RNEA pass (``model.inverse_dynamics(q, q̇, v)``); whatever else the model
holds — the URDF's joint damping ``D q̇``, Coulomb friction ``F σ(q̇)`` when the model is built to
compensate it — is in that call too, so the law cancels it.

A continuous joint's error is wrapped to ``(−π, π]`` (``wrap``, per joint; default on the model's
continuous joints): ``e = q − q_d`` on the circle, what ``pin.difference`` gives, so a reference
that runs past ``±π`` (or turns several times) gives no jump in the command.
"""
from __future__ import annotations

import math
from collections.abc import Sequence

import numpy as np

from fblin_ros.laws.controller import Controller, Evaluation
from fblin_ros.laws.gains import ChainGains, GainError, gains_from_natural_frequency
from fblin_ros.laws.hold import HoldConfig
from fblin_ros.plants.manipulator import ManipulatorPlant, ModelError, effort_limits, wrap_to_pi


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

    # each value given is checked on its own first (its length, a zero or negative gain), so
    # that a malformed one is named even beside the other form's values
    given = {"kp": kp, "kd": kd, "natural_frequency": natural_frequency, "damping": damping}
    for what, value in given.items():
        if value is None:
            continue
        arr = per_joint(value, what)
        bad = np.flatnonzero(arr <= 0)
        if bad.size:
            joint = names[bad[0]] if len(names) == n else f"joint {bad[0]}"
            label = "natural frequency" if what == "natural_frequency" else what
            raise GainError(f"{label} must be > 0 on every joint, got {arr[bad[0]]:g} for "
                            f"{joint}: gains for {joint} are not Hurwitz")
    direct = kp is not None or kd is not None
    modal = natural_frequency is not None or damping is not None
    if direct and modal:
        set_ = "natural_frequency and damping are" if natural_frequency is not None and (
            damping is not None) else ("natural_frequency is" if natural_frequency is not None
                                       else "damping is")
        raise GainError("give either kp and kd, or natural_frequency and damping, not both "
                        f"({set_} set too: change those instead, or unset them in the same "
                        "change)")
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
                    gains: ChainGains, wrap: np.ndarray | None = None
                    ) -> tuple[np.ndarray, np.ndarray]:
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
    wrap : ndarray of int, optional
        Joints whose position error is wrapped to ``(−π, π]`` (continuous joints).

    Returns
    -------
    u : ndarray, shape (n,)
        Joint torques [N·m] (before any saturation).
    z : ndarray, shape (2n,)
        The error ``(q − q_d, q̇ − q̇_d)``, the position part wrapped on ``wrap``.
    """
    return computed_torque_x(model, np.concatenate([q, qd]), ref, gains, wrap)


def computed_torque_x(model, x: np.ndarray, ref: np.ndarray, gains: ChainGains,
                      wrap: np.ndarray | None = None) -> tuple[np.ndarray, np.ndarray]:
    """:func:`computed_torque` of the state ``x = (q, q̇)`` as one array (what a controller
    holds): the error ``z = (e, ė)``, then :func:`computed_torque_error`."""
    z = x - ref[:2].ravel()  # (e, ė): rows 0 and 1 of ref are contiguous
    if wrap is not None:
        z[wrap] = wrap_to_pi(z[wrap])
    return computed_torque_error(model, x, z, ref, gains), z


def computed_torque_error(model, x: np.ndarray, z: np.ndarray, ref: np.ndarray,
                          gains: ChainGains) -> np.ndarray:
    """The torque (7) at ``x = (q, q̇)`` for the error ``z = (e, ė)`` [N·m]: ``v`` by (10) as
    one product ``q̈_d − [k_p, k_d] z``, then one RNEA pass (plus the model's ``D q̇`` where it
    holds one). On 7 joints numpy's per-call cost, not the arithmetic, is what the law costs:
    three array operations besides the RNEA."""
    n = z.size // 2
    v = ref[2] - np.dot(gains.feedback_matrix, z)  # (10)
    D = getattr(model, "viscous_damping", None)
    if D is None:  # the model adds its own dissipation, if any, in inverse_dynamics
        return model.inverse_dynamics(x[:n], x[n:], v)  # (7)
    qd = x[n:]
    u = model.rigid_inverse_dynamics(x[:n], qd, v)  # (7) ...
    u += D * qd  # ... plus D q̇
    return u


def pd_gravity(model, q: np.ndarray, qd: np.ndarray, ref: np.ndarray,
               gains: ChainGains, wrap: np.ndarray | None = None
               ) -> tuple[np.ndarray, np.ndarray]:
    """The baseline PD + gravity compensation: ``u = N(q) − k_p e − k_d ė`` (no feedforward, no
    inertia shaping), with the same numbers as computed torque taken as N·m/rad and N·m·s/rad."""
    e = q - ref[0]
    if wrap is not None:
        e[wrap] = wrap_to_pi(e[wrap])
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
    wrap : sequence of bool, optional
        Per joint (or one for all): wrap the position error to ``(−π, π]``. Default: on the
        model's continuous joints (``model.continuous``), off elsewhere; a prismatic joint's
        error cannot wrap (``ModelError``).
    hold : HoldConfig or str
        The command held between states in a sampled loop (:mod:`fblin_ros.laws.hold`); the
        prediction integrates ``model``'s forward dynamics under this law.
    safe_damping : float [1/s], > 0
        The rate at which the ``hold`` safe command brakes the joints (:func:`hold_command`).

    Notes
    -----
    :meth:`set_reference` with ``clip=True`` (a trajectory received at run time) keeps ``q_d``
    inside the model's position limits: a joint whose ``q_d`` is clipped gets ``q̇_d = q̈_d = 0``
    there, and ``status["reference_clipped"]`` names it.
    """

    n_xi = 0

    def __init__(self, model, reference, gains: ChainGains, *,
                 effort_limit: np.ndarray | None = None, law: str = "computed_torque",
                 wrap=None, hold: HoldConfig | str = HoldConfig(),
                 safe_damping: float = 10.0) -> None:
        super().__init__()
        if not (np.isfinite(safe_damping) and safe_damping > 0):
            raise ValueError(f"safe_damping must be a rate > 0 [1/s], got {safe_damping}")
        self.safe_damping = float(safe_damping)
        n = model.n
        if gains.n_outputs != n or gains.order != 2:
            raise GainError(f"need (k_p, k_d) for {n} joints, got gains of shape {gains.k.shape}")
        if law not in LAWS:
            raise ValueError(f"law must be one of {list(LAWS)}, got {law!r}")
        self.model = model
        self.n = n
        self.wrap = joint_wrap(model, wrap)
        self._wrap = np.flatnonzero(self.wrap) if self.wrap.any() else None
        self._clip = False
        self.set_reference(reference)
        self.gains = gains
        self.law = LAWS[law]
        self.effort_limit = effort_limits(model, override=effort_limit)
        self.configure_hold(hold)

    @property
    def gains(self) -> ChainGains:
        """Per-joint ``(k_p, k_d)`` (settable; :meth:`set_gains` checks the shape)."""
        return self._gains

    @gains.setter
    def gains(self, gains: ChainGains) -> None:
        self._gains = gains

    @property
    def effort_limit(self) -> np.ndarray:
        """``|u_i| ≤ effort_limit_i`` [N·m] (``inf``: unlimited); settable."""
        return self._effort_limit

    @effort_limit.setter
    def effort_limit(self, value) -> None:
        lim = np.array(value, dtype=float).reshape(self.n)
        self._effort_limit = lim
        self._limited = bool(np.isfinite(lim).any())
        self._limit_list = lim.tolist()

    def prediction_model(self) -> ManipulatorPlant:
        """``ẋ = (q̇, M⁻¹(u − C q̇ − N))`` of the controller's model (the law clips ``u`` itself)."""
        return ManipulatorPlant(self.model, effort_limit=False)

    @property
    def closed_loop_matrix(self) -> np.ndarray:
        return self.gains.closed_loop_matrix()

    def closed_loop_flow(self, t: float, x: np.ndarray, ev: Evaluation, h: float,
                         disturbance: np.ndarray | None) -> np.ndarray | None:
        """On its own model computed torque makes the error exactly linear, ``ż = A z`` (and
        ``ż = A z + d`` with a constant ``d`` added to ``ẋ``): ``z(t + h) = Φ z + Γ d`` with
        ``Φ = e^{A h}``, ``Γ = ∫₀ʰ e^{A s} ds``, and the state is the reference's plus it.
        What the predictive hold's Runge–Kutta prediction approximates, for one matrix
        product. ``None`` — integrate instead — while the command saturates, the reference is
        clipped, or the law is ``pd_gravity`` (the loop is not linear then)."""
        flow = self._error_flow(t, ev, h, disturbance)
        if flow is None:
            return None
        z, ref = flow
        return z + ref[:2].reshape(-1)

    def _error_flow(self, t: float, ev: Evaluation, h: float, disturbance: np.ndarray | None):
        """``(z(t + h) = Φ z + Γ d, the reference at t + h)``, or ``None`` where the loop is not
        linear (:meth:`closed_loop_flow`)."""
        if self.law is not computed_torque or self._clip or ev.status.get("saturated"):
            return None
        Phi, Gamma = self._flow_matrices(h)
        z = Phi @ ev.error
        if disturbance is not None:
            z += Gamma @ disturbance
        return z, self.reference.derivatives(t + h)

    def closed_loop_held(self, t: float, x: np.ndarray, ev: Evaluation, h: float,
                         disturbance: np.ndarray | None) -> tuple[np.ndarray, Evaluation] | None:
        """:meth:`closed_loop_flow` and the law at its state in one pass: the error there is the
        flow's ``z = Φ e + Γ d`` itself (``x_h − x_d`` without the round trip through ``x_h``)
        and the reference is evaluated once — the predictive hold's second law evaluation for
        the cost of its RNEA and a few array operations."""
        flow = self._error_flow(t, ev, h, disturbance)
        if flow is None:
            return None
        z, ref = flow
        x_h = z + ref[:2].ravel()
        u, status = self._saturate(computed_torque_error(self.model, x_h, z, ref, self.gains))
        return x_h, Evaluation(u, _EMPTY, z, ref, status)

    def cancel_model_error(self, x: np.ndarray, u: np.ndarray,
                           disturbance: np.ndarray) -> tuple[np.ndarray, dict]:
        """``u − M̂(q) â`` within the effort limits, ``â`` the acceleration part of
        ``disturbance`` (the robot's ``q̈`` minus the model's under the same command): the robot
        then accelerates as the model does under ``u`` — the cancellation (7) makes, with the
        robot's dynamics in place of the model's, to the extent ``â`` changes slowly with
        ``u`` (``M⁻¹ M̂`` near ``I``). The predictive hold's ``cancel``."""
        n = self.n
        return self._saturate(u - self.model.mass_matrix(x[:n]) @ disturbance[n:])

    def _flow_matrices(self, h: float) -> tuple[np.ndarray, np.ndarray]:
        """``(e^{A h}, ∫₀ʰ e^{A s} ds)`` of the designed ``A``; cached per gains object and
        ``h`` (recomputed when ``h`` moves by more than 1e-9 of itself)."""
        key = self.__dict__.get("_flow_key")
        if key is not None and key[0] is self.gains and abs(key[1] - h) <= 1e-9 * h:
            return key[2], key[3]
        from fblin_ros.laws.sampled_loop import expm  # numpy only: no scipy at the first cycle

        A = self.closed_loop_matrix
        m = A.shape[0]
        block = np.zeros((2 * m, 2 * m))
        block[:m, :m] = A
        block[:m, m:] = np.eye(m)
        E = expm(block * h)  # [[e^{Ah}, Γ], [0, I]]
        Phi, Gamma = np.ascontiguousarray(E[:m, :m]), np.ascontiguousarray(E[:m, m:])
        self._flow_key = (self.gains, h, Phi, Gamma)
        return Phi, Gamma

    def set_reference(self, reference, *, clip: bool = False) -> None:
        """Follow ``reference`` from now on: ``n`` joints with ``q̈_d`` (order ≥ 2), else
        ``ValueError`` and the current reference stays. ``clip``: keep ``q_d`` inside the
        position limits (class notes)."""
        if reference.dim != self.n:
            raise ValueError(f"the reference has {reference.dim} joints, the model {self.n}")
        if reference.order < 2:
            raise ValueError("computed torque needs a reference with q̈_d (order ≥ 2)")
        self.reference = reference
        limits = getattr(self.model, "limits", None)
        self._clip = bool(clip and limits is not None and (
            np.isfinite(limits.position_lower).any() or np.isfinite(limits.position_upper).any()))

    def safe_command(self, mode: str = "hold", elapsed: float = 0.0, *, start: float = 0.0,
                     period: float = 0.0) -> np.ndarray:
        """The command for a bad or stale state [N·m], within the effort limits (``zero`` before
        any valid state):

        * ``hold`` — gravity plus damping toward zero velocity (:func:`hold_command`): braking
          begins ``start`` [s] after the last valid state, from the state the model predicts
          for then under the last command (which the robot held meanwhile), at
          ``safe_damping`` [1/s]; the command for ``elapsed`` [s] after the last valid state,
          standing for ``period`` [s];
        * ``gravity`` — ``N(q)`` at the last valid configuration (no damping: the arm coasts);
        * ``zero``.
        """
        if mode not in SAFE_MODES:
            raise ValueError(f"safe mode must be one of {SAFE_MODES}, got {mode!r}")
        if mode == "zero" or self.x_last is None:
            return np.zeros(self.n)
        if mode == "gravity":
            u = self.model.gravity(self.x_last[:self.n])
        else:
            x = self._coast(start)
            u = hold_command(self.model, x[:self.n], x[self.n:], self.safe_damping,
                             elapsed - start, period=period)
        return np.clip(u, -self.effort_limit, self.effort_limit)

    def _coast(self, start: float) -> np.ndarray:
        """The state ``start`` [s] after the last valid one, predicted with the model under the
        last command (RK4, steps of at most :data:`COAST_STEP`; cached per last state)."""
        x0 = self.x_last
        if start <= 0.0 or self.last is None:
            return x0
        key = (id(x0), start)
        if getattr(self, "_coast_key", None) == key:
            return self._coast_state
        from fblin_ros.integrate import held_input_stepper

        plant = self.prediction_model()
        step = held_input_stepper(plant)
        u = np.clip(self.last.u, -self.effort_limit, self.effort_limit)
        k = max(1, int(math.ceil(start / COAST_STEP)))
        h = start / k
        x = np.array(x0, dtype=float)
        for i in range(k):
            x = step(i * h, x, u, h)
        self._coast_key, self._coast_state = key, x
        return x

    def set_gains(self, gains: ChainGains) -> None:
        if gains.k.shape != self.gains.k.shape:
            raise GainError(f"gains must keep shape {self.gains.k.shape}, got {gains.k.shape}")
        self.gains = gains

    def _saturate(self, u: np.ndarray) -> tuple[np.ndarray, dict]:
        """``u`` within the effort limits and the status saying whether it had to be clipped."""
        if self._limited:
            # the common case, every |u_i| within the smallest limit, on plain floats (a numpy
            # comparison and reduction on 7 values costs more than the law's arithmetic)
            for ui, li in zip(u.tolist(), self._limit_list):
                if ui > li or ui < -li:
                    saturated = np.abs(u) > self.effort_limit
                    return (np.clip(u, -self.effort_limit, self.effort_limit),
                            _saturated(np.flatnonzero(saturated).tolist()))
        return u, _UNSATURATED

    def evaluate(self, t: float, x: np.ndarray, xi: np.ndarray) -> Evaluation:
        n = self.n
        ref = self.reference.derivatives(t)
        clipped = None
        if self._clip:
            ref, clipped = clip_reference(ref, self.model.limits)
        if self.law is computed_torque:
            u, z = computed_torque_x(self.model, x, ref, self.gains, self._wrap)
        else:
            u, z = self.law(self.model, x[:n], x[n:], ref, self.gains, self._wrap)
        u, status = self._saturate(u)
        if clipped is not None:
            status = {**status, "reference_clipped": True, "clipped_joints": clipped}
        return Evaluation(u, _EMPTY, z, ref, status)


def joint_wrap(model, wrap=None) -> np.ndarray:
    """Per joint, whether its position error wraps to ``(−π, π]`` (bool array, shape (n,)):
    ``wrap`` (one value or one per joint), default the model's continuous joints. A prismatic
    joint cannot wrap (``ModelError`` naming it)."""
    n = model.n
    out = np.zeros(n, dtype=bool)
    if wrap is None:
        out[np.asarray(getattr(model, "continuous", []), dtype=int)] = True
        return out
    w = np.atleast_1d(np.asarray(wrap, dtype=bool))
    if w.size not in (1, n):
        raise ModelError(f"wrap needs 1 or {n} values (one per joint), got {w.size}")
    out[:] = w
    kinds = getattr(model, "kinds", ("revolute",) * n)
    bad = [model.joint_names[i] for i in np.flatnonzero(out) if kinds[i] == "prismatic"]
    if bad:
        raise ModelError(f"joint(s) {bad} are prismatic: a linear position error cannot wrap "
                         "(set wrap false for them)")
    return out


def clip_reference(ref: np.ndarray, limits) -> tuple[np.ndarray, list[int] | None]:
    """``ref`` (rows ``q_d, q̇_d, q̈_d, …``) with ``q_d`` clipped into the position limits and the
    higher rows zeroed where it was; the clipped joints (``None`` when none was)."""
    q = ref[0]
    out = (q < limits.position_lower) | (q > limits.position_upper)
    if not out.any():
        return ref, None
    ref = ref.copy()
    ref[0] = np.clip(q, limits.position_lower, limits.position_upper)
    ref[1:, out] = 0.0
    return ref, np.flatnonzero(out).tolist()


#: the laws a ComputedTorqueController runs, by name
LAWS = {"computed_torque": computed_torque, "pd_gravity": pd_gravity}
#: safe commands for a bad or stale state (:meth:`ComputedTorqueController.safe_command`)
SAFE_MODES = ("hold", "gravity", "zero")


def hold_command(model, q0: np.ndarray, qd0: np.ndarray, rate: float, braking: float, *,
                 period: float = 0.0) -> np.ndarray:
    """The ``hold`` safe command [N·m]: gravity plus joint damping toward zero velocity.

    Without a fresh state the controller brakes its own model of the arm from ``(q0, q̇0)``, the
    state when braking began: computed torque (7) with the closed loop ``q̈ = −rate q̇``, whose
    solution is ``q̇(τ) = q̇0 e^{−rate τ}``, ``q(τ) = q0 + q̇0 (1 − e^{−rate τ})/rate``, at
    ``τ = braking`` [s]. The command is ``u = M(q) v + C(q, q̇) q̇ + N(q)`` (+ the model's
    ``D q̇``) with ``v`` the acceleration that, held for ``period`` [s] (how long the command
    will stand: the watchdog's tick), takes ``q̇(τ)`` exactly to ``q̇(τ + period)``:
    ``v = −q̇(τ)(1 − e^{−rate period})/period`` (``−rate q̇`` for ``period`` 0), so the zero-order
    hold of a slow refresh leaves no drift. It decays to ``N(q_stop)``, the arm held where the
    braked model stops, ``|q̇0|/rate`` from ``q0``. Open loop — there is no state to close it on:
    a model error, or an arm off the prediction, moves it as gravity compensation at the wrong
    ``q`` would; the sim's (the robot driver's) own brake is the stiff hold.
    """
    tau = max(float(braking), 0.0)
    decay = np.exp(-rate * tau)
    qd = qd0 * decay
    q = q0 + qd0 * ((1.0 - decay) / rate)
    if period > 0.0:
        v = qd * (-(1.0 - math.exp(-rate * period)) / period)
    else:
        v = -rate * qd
    return model.inverse_dynamics(q, qd, v)


#: the longest Runge–Kutta step [s] of the coast prediction of the ``hold`` safe command
COAST_STEP = 0.005


_EMPTY = np.zeros(0)
#: the status of an unsaturated step, shared by every such Evaluation (treat it as read-only)
_UNSATURATED = {"saturated": False, "saturated_joints": []}


def _saturated(joints: list[int]) -> dict:
    """The status of a step whose command was clipped on ``joints``."""
    return {"saturated": True, "saturated_joints": joints}


def sampled_spectral_radius(kp: float, kd: float, dt: float, rate: float = 0.0) -> float:
    """Spectral radius of one joint's error map over a control period ``dt`` [s] with the command
    held (zero-order hold), the law exact at the sample: ``ë = v_k − a (ė − ė_k)``,
    ``v_k = −k_p e_k − k_d ė_k``, ``a = D_ii / M_ii`` [1/s] the joint's damping rate (what the
    held cancellation of ``D q̇`` leaves between samples).

    ``< 1``: the sampled loop is stable. With ``a = 0`` this is the double integrator under a
    held PD, stable iff ``k_d dt < 2`` and ``k_p dt < 2 k_d``; the continuous loop's own figure is
    ``exp(max Re λ(A) · dt)``.
    """
    from scipy.linalg import expm

    A = np.zeros((4, 4))  # (e, ė, e_k, ė_k)
    A[0, 1] = 1.0
    A[1, 1], A[1, 2], A[1, 3] = -rate, -kp, rate - kd
    Phi = expm(A * dt)
    F = Phi[:2, :2] + Phi[:2, 2:]
    return float(np.max(np.abs(np.linalg.eigvals(F))))


def reference_effort(model, reference, t0: float, t1: float, step: float = 0.01
                     ) -> tuple[np.ndarray, np.ndarray]:
    """The torque the reference itself needs, ``τ_d = M(q_d) q̈_d + C(q_d, q̇_d) q̇_d + N(q_d)``
    (+ the model's ``D q̇_d``: zero error, the law's feedforward), sampled every ``step`` [s]
    over ``[t0, t1]``: per joint its peak ``|τ_d|`` [N·m] and the time [s] of that peak. What
    the effort limits must hold along the reference, whatever the gains."""
    ts = np.arange(t0, t1 + 0.5 * step, step)
    peak = np.zeros(model.n)
    when = np.full(model.n, t0)
    for t in ts:
        ref = reference.derivatives(float(t))
        tau = np.abs(model.inverse_dynamics(ref[0], ref[1], ref[2]))
        more = tau > peak
        peak[more], when[more] = tau[more], t
    return peak, when


#: a resume blend's own torque stays within this fraction of the effort limits (the rest is the
#: feedback's: the blend starts from a measured state the law then tracks)
BLEND_EFFORT_MARGIN = 0.5
#: the longest a resume blend is stretched to [s]
BLEND_LONGEST = 60.0


def resume_blend_within_limits(model, reference, t: float, x: np.ndarray, duration: float,
                               effort_limit: np.ndarray, margin: float = BLEND_EFFORT_MARGIN,
                               longest: float = BLEND_LONGEST):
    """``(ResumeBlend, T)``: back onto ``reference`` from the state ``x`` at ``t`` over
    ``duration`` [s], or over the shortest ``1.25^k`` stretch of it (from a first guess, the
    quintic's peak acceleration ``5.8 |Δq| / T²`` within what ``margin`` of each limit gives
    ``M_ii``) whose own torque (:func:`reference_effort`, 40 samples) stays within ``margin`` of
    ``effort_limit`` — far from the reference a blend of the configured length would ask more
    than the arm has (a robot that drifted tens of rad under a held torque while its
    controller restarted). At most ``longest``; unstretched without finite limits."""
    from fblin_ros.references.joint import ResumeBlend

    n = model.n
    T = float(duration)
    lim = np.asarray(effort_limit, dtype=float)
    finite = np.isfinite(lim) & (lim > 0)
    if finite.any():
        dq = np.abs(reference.derivatives(t + T)[0] - x[:n])
        reach = margin * lim / np.diag(model.mass_matrix(x[:n]))
        T = float(min(max(T, np.sqrt(5.8 * dq[finite] / reach[finite]).max()), longest))
    while True:
        blend = ResumeBlend(reference, t, x[:n], x[n:], T)
        if not finite.any() or T >= longest:
            return blend, T
        peak, _ = reference_effort(model, blend, t, t + T, step=T / 40)
        if np.all(peak[finite] <= margin * lim[finite]):
            return blend, T
        T = min(1.25 * T, longest)


def saturation_ratio(controller: ComputedTorqueController, gains: ChainGains, t: float,
                     x: np.ndarray) -> float:
    """``max_i |u_i| / limit_i`` of the law with ``gains`` at the state ``(t, x)`` before
    clipping (> 1: it saturates; 0 without finite limits)."""
    ref = controller.reference.derivatives(t)
    u, _ = computed_torque_x(controller.model, x, ref, gains, controller._wrap)
    lim = controller.effort_limit
    finite = np.isfinite(lim) & (lim > 0)
    return float(np.max(np.abs(u[finite]) / lim[finite])) if finite.any() else 0.0
