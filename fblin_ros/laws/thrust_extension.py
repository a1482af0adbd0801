"""The thrust extension ``ξ = (u1, u̇1)`` shared by the UAV laws: the planar UAV (lecture (51)) and
the quadrotor in 3-D (``laws/quadrotor.py``).

Both delay the thrust by two integrators so that the snap of the position becomes an input; both
start ``ξ`` on the reference's flat map and keep it above a thrust guard. This module holds that
once: the :class:`ThrustExtension` mixin (``ξ``'s start and guard), and
:class:`ThrustVectoredController`, the controller both laws are — the thrust guard's validation,
the reference's shape and feasibility check (refused with :class:`InfeasibleReference`), the
hover / zero safe command and the closed-loop matrix. Each law states its own ``evaluate``,
gains, flat map and feasibility check.
"""
from __future__ import annotations

import math
from dataclasses import dataclass, replace

import numpy as np

from fblin_ros.laws.controller import Controller, Evaluation
from fblin_ros.laws.hold import HoldConfig
from fblin_ros.laws.thrust_vectored import FeasibilityReport, FlatnessError, InfeasibleReference

#: the safe commands of :meth:`ThrustVectoredController.safe_command` (the first is the default)
SAFE_MODES = ("hover", "zero")


@dataclass(frozen=True)
class _Headroom:
    """:meth:`ThrustVectoredController._within`'s verdict and the feasibility report it read."""

    ok: bool
    report: FeasibilityReport

    def __bool__(self) -> bool:
        return self.ok


class ThrustExtension:
    """``initial_compensator`` and ``constrain_compensator`` of a controller with ``ξ = (u1, u̇1)``."""

    def initial_compensator(self, t0: float, x0: np.ndarray) -> np.ndarray:
        """``ξ(t0) = (u1_d, u̇1_d)`` from the flat map; ``ξ1`` never below ``thrust_min``.

        Where the flat map is singular or asks for less than ``thrust_min``, ``ξ(t0) = (thrust_min
        or hover thrust, 0)`` instead: the hover thrust ``m g`` if it is larger (within
        ``u1_max``).
        """
        try:
            xi = self.feedforward(t0).xi.copy()
        except FlatnessError:
            xi = np.array([self.params.hover_thrust, 0.0])
        if not xi[0] >= self.thrust_min:
            xi = np.array([max(self.thrust_min, min(self.params.hover_thrust, self.params.u1_max)),
                           0.0])
        return xi

    def constrain_compensator(self, xi: np.ndarray) -> np.ndarray:
        """The guard of the sampled loop: ``ξ1 ≥ thrust_min``, and at that bound ``ξ2 ≥ 0``."""
        if xi[0] < self.thrust_min:
            return np.array([self.thrust_min, max(float(xi[1]), 0.0)])
        return xi


class ThrustVectoredController(ThrustExtension, Controller):
    """Dynamic feedback linearization of a vehicle with one thrust along body ``z`` (the base of
    :class:`~fblin_ros.laws.planar_uav.PlanarUAVController` and
    :class:`~fblin_ros.laws.quadrotor.QuadrotorController`).

    Parameters
    ----------
    params
        The vehicle (``m`` [kg], ``g`` [m/s²], ``u1_max`` [N], ``hover_thrust`` [N], …): the
        controller's model and the limits it reports against.
    gains
        The law's gains (:meth:`set_gains` checks their shape).
    reference : Reference
        ``dim ==`` :attr:`reference_dim`, ``order ≥ 4``.
    thrust_min : float, optional
        Thrust guard [N]; default ``0.05 m g``. Must lie in ``(0, u1_max)``.
    hold : HoldConfig or str
        The command held between states in a sampled loop (:mod:`fblin_ros.laws.hold`).

    A subclass sets :attr:`n_u`, :attr:`reference_dim`, :attr:`reference_needs` and implements
    ``set_gains`` (storing ``gains`` and ``_A``), ``feedforward(t, reference=None)``,
    :meth:`feasibility` and ``evaluate``; anything ``feasibility`` needs is set before this
    ``__init__`` runs.
    """

    n_xi = 2
    #: inputs ``(u1, torques…)``
    n_u: int = 0
    #: the reference's ``dim`` (its outputs)
    reference_dim: int = 0
    #: the start of the error message for a reference of the wrong shape
    reference_needs: str = ""

    def __init__(self, params, gains, reference, *, thrust_min: float | None = None,
                 hold: HoldConfig | str = HoldConfig()) -> None:
        super().__init__()
        tmin = 0.05 * params.m * params.g if thrust_min is None else float(thrust_min)
        if not (math.isfinite(tmin) and 0.0 < tmin < params.u1_max):
            raise ValueError(f"thrust_min must lie in (0, u1_max = {params.u1_max:g}) N, got {tmin}")
        self.params = params
        self.thrust_min = tmin
        self.set_gains(gains)
        self.reference = None
        #: the feasibility of the last reference checked by :meth:`set_reference` (None: unchecked)
        self.reference_report: FeasibilityReport | None = None
        self.set_reference(reference)
        self.configure_hold(hold)

    def feasibility(self, reference, t0: float, t1: float, dt: float = 0.01
                    ) -> FeasibilityReport:
        """The vehicle's ``reference_feasibility`` of ``reference`` on ``[t0, t1]`` [s] with the
        controller's guards."""
        raise NotImplementedError

    def set_reference(self, reference, *, check: tuple[float, float] | None = None,
                      refuse_infeasible: bool = True) -> FeasibilityReport | None:
        """Track ``reference`` from now on (``ξ`` is kept: a new Path does not reset the loop).

        ``reference`` needs ``dim ==`` :attr:`reference_dim` and derivatives up to the 4th. With
        ``check = (t0, t1)`` [s] its flat inputs on ``[t0, t1]`` are checked against the limits
        (:meth:`feasibility`, stored in :attr:`reference_report` and returned); an infeasible one
        is refused when ``refuse_infeasible`` (else flown saturated, reported). A refused
        reference raises ``ValueError`` (:class:`InfeasibleReference` when infeasible) with the
        reason; the current one stays.
        """
        if (getattr(reference, "dim", None) != self.reference_dim
                or getattr(reference, "order", 0) < 4):
            raise ValueError(f"{self.reference_needs} with derivatives up to the 4th; got "
                             f"dim={getattr(reference, 'dim', None)}, "
                             f"order={getattr(reference, 'order', None)}")
        report = None
        if check is not None:
            report = self.feasibility(reference, check[0], check[1])
            if not report.ok and refuse_infeasible:
                raise InfeasibleReference(report)
        self.reference = reference
        self.reference_report = report
        return report

    def check_reference(self, t0: float, t1: float, dt: float = 0.01) -> FeasibilityReport:
        """:meth:`feasibility` of the current reference on ``[t0, t1]`` [s]."""
        return self.feasibility(self.reference, t0, t1, dt)

    # -- entering the reference from where the vehicle is -----------------------------------
    @property
    def error_layout(self) -> tuple[tuple[int, int], ...]:
        """``(output i, derivative j)`` of each entry of ``Evaluation.error`` (``z`` stacked by
        derivative, ``z[j p + i] = e_i^(j)``, as :class:`~fblin_ros.laws.gains.ChainGains`
        stacks it)."""
        p, g = self.gains.k.shape
        return tuple((i, j) for j in range(g) for i in range(p))

    def enter(self, t0: float, x0: np.ndarray, *, mode: str = "auto",
              duration: float | None = None, horizon: float | None = None,
              margin: float = 0.65, tilt: float = 0.65, shortest: float | None = None,
              longest: float = 30.0) -> float:
        """Start at ``(t0, x0)`` (:meth:`reset`) and, where the designed transient from there
        cannot be flown, enter the reference through an :class:`EntryBlend` instead.

        The law's error at ``x0`` is ``z0``; unblended, the outputs fly ``y_d + e(t)`` with
        ``z(t) = e^{A t} z0`` (:class:`LinearTransient`). Where that path needs more thrust or
        torque than the limits, or a tilt beyond the guard, the command would saturate and the
        loop would no longer be the designed one (a large start offset with fast poles: the
        vehicle can flip). The blend starts at the vehicle's own output derivatives (``z = 0``
        at ``t0``: no transient at all) and is the reference from ``t0 + T`` on, ``T`` the
        shortest in ``[shortest, longest]`` (steps of 1.1×) that leaves the actuators headroom
        (:meth:`_within`): a tilt of at most ``tilt``, and the flat inputs with the lead a
        motor lag needs within ``margin`` of the thrust above hover and of the torque limits —
        what the vehicle flies accurately, not just what it can fly at all. ``shortest``
        defaults to ``max(0.5 s, 10 τ)`` for a motor time constant ``τ``: a faster manoeuvre is
        mostly the lag's.

        Parameters
        ----------
        mode : {"auto", "blend", "direct"}
            ``auto``: blend only when the designed transient is infeasible; ``blend`` (unless
            the state is on the reference already); ``direct``: :meth:`reset` alone, the
            designed transient from the state.
        duration : float, optional
            The blend's ``T`` [s] instead of the search (still checked).
        horizon : float, optional
            How long the designed transient is checked [s] (default ``5 / |Re λ|`` of ``A``'s
            slowest eigenvalue).

        Returns
        -------
        float
            ``T`` [s], 0.0 when the reference is entered unblended.

        Raises
        ------
        InfeasibleReference
            No blend up to ``longest`` (or the given ``duration``) stays within the limits; the
            controller is reset, on its reference unblended.
        """
        from fblin_ros.references.entry import EntryBlend, LinearTransient

        if mode not in ("auto", "blend", "direct"):
            raise ValueError(f"entry mode must be auto, blend or direct, got {mode!r}")
        base = self.reference.base if isinstance(self.reference, EntryBlend) else self.reference
        self.reference = base
        self.reset(t0, x0)
        if mode == "direct":
            return 0.0
        z0 = np.asarray(self.evaluate(t0, np.asarray(x0, float), self.xi).error, dtype=float)
        if not np.any(z0):
            return 0.0  # on the reference already
        layout = self.error_layout
        if mode == "auto":
            if horizon is None:
                slowest = float(np.max(np.real(np.linalg.eigvals(self._A))))
                horizon = 5.0 / max(-slowest, 1e-3)
            path = LinearTransient(base, t0, self._A, z0, layout)
            if self.feasibility(path, t0, t0 + horizon).ok:  # nothing saturates on the way
                self.reference = base
                return 0.0
        offset = np.zeros((5, self.reference_dim))
        for n, (i, j) in enumerate(layout):
            offset[j, i] = z0[n]
        if shortest is None:  # a manoeuvre the actuators' lag lets through
            shortest = max(0.5, 10.0 * getattr(self.params, "motor_time_constant", 0.0))
        T = float(duration) if duration is not None else float(shortest)
        while True:
            blend = EntryBlend(base, t0, offset, T)
            report = self._within(blend, t0, t0 + T + 0.1, margin, tilt)
            if report:
                self.reference = blend  # ξ(t0) kept: z0 was the error with it, now zero
                return T
            if duration is not None or T >= longest:
                raise InfeasibleReference(report.report if not report.report.ok else replace(
                    report.report, ok=False, reason=f"an entry within {margin:g} of the "
                    f"limits (the motor lag's lead included) and a tilt of {tilt:g} rad takes "
                    f"longer than {T:.3g} s"))
            T = min(1.1 * T, longest)

    def _within(self, reference, t0: float, t1: float, margin: float, tilt: float,
                dt: float = 0.01) -> _Headroom:
        """Whether ``reference`` on ``[t0, t1]`` leaves the actuators headroom: feasible
        (:meth:`feasibility`), tilted at most ``tilt`` [rad], and its flat inputs ``u`` with the
        lead a motor lag ``τ`` needs, ``u + τ u̇`` (QL), within ``margin`` of what the limits leave
        above hover (thrust) and of the torque limits."""
        report = self.feasibility(reference, t0, t1, dt)
        if not (report.ok and report.tilt_peak <= tilt):
            return _Headroom(False, report)
        p = self.params
        tau = getattr(p, "motor_time_constant", 0.0)
        hover = p.hover_thrust
        thrust_cap = hover + margin * (p.u1_max - hover)
        torque_cap = margin * np.asarray(p.torque_max, dtype=float)
        prev = None
        try:
            for k in range(int(math.ceil((t1 - t0) / dt)) + 1):
                u = np.asarray(self.feedforward(t0 + k * dt, reference).u, dtype=float)
                lead = u if prev is None else u + (tau / dt) * (u - prev)
                prev = u
                if lead[0] > thrust_cap or np.any(np.abs(lead[1:]) > torque_cap):
                    return _Headroom(False, report)
        except ValueError:  # the flat map is singular on the way
            return _Headroom(False, report)
        return _Headroom(True, report)

    def safe_command(self, mode: str = "hover") -> np.ndarray:
        """The command for a bad or stale state: ``hover`` ``u = (m g, 0, …)`` [N, N·m] or
        ``zero`` (rotors off)."""
        if mode not in SAFE_MODES:
            raise ValueError(f"safe mode must be one of {list(SAFE_MODES)}, got {mode!r}")
        u = np.zeros(self.n_u)
        u[0] = self.params.hover_thrust if mode == "hover" else 0.0
        return u

    # -- the motor lag (QL) ------------------------------------------------------------------
    def reset(self, t0: float, x0: np.ndarray) -> None:
        super().reset(t0, x0)
        #: (QL) the actuators' own state, the model's ``u_act`` [N, N·m] (None: no lag modelled)
        self.actuator: np.ndarray | None = None
        self._command: np.ndarray | None = None
        if getattr(self.params, "motor_time_constant", 0.0) > 0.0:
            try:
                self.actuator = self.feedforward(t0).u.copy()
            except ValueError:
                self.actuator = self.safe_command("hover")

    def update(self, t: float, x: np.ndarray) -> Evaluation:
        """:meth:`Controller.update`, then (a motor lag modelled, ``params.motor_time_constant``)
        the lead (QL) on its command."""
        t_prev = self.t_last
        ev = super().update(t, x)
        if not getattr(self.params, "motor_time_constant", 0.0) > 0.0:
            return ev
        return self._lead(ev, None if t_prev is None else t - t_prev)

    def _lead(self, ev: Evaluation, dt: float | None) -> Evaluation:
        """(QL) The command that makes a first-order actuator ``T u̇_act = u_cmd − u_act`` deliver
        the held command on average over the next period ``h``.

        Held at ``c`` for ``h`` from ``u_act = a``, the actuator gives
        ``u_act(s) = c + (a − c) e^{−s/T}``, whose mean over ``[0, h]`` is ``c + (a − c) φ``
        with ``φ = (T/h)(1 − e^{−h/T})``; equal to the held ``u`` for
        ``c = (u − φ a)/(1 − φ)`` (``→ u + T u̇`` as ``h → 0``: the classical lead). ``a``
        is the model's actuator state, advanced exactly from the last command over the measured
        interval; ``c`` is clipped to the actuator limits, and the model advances with the
        clipped value, so it stays what the motors got. The period is the hold's estimate (the
        last interval before it has one); the first state holds the law's command.
        """
        T = self.params.motor_time_constant
        a = self.actuator
        if self._command is not None and dt is not None and dt > 0.0:
            a = self._command + (a - self._command) * math.exp(-dt / T)
        h = self.hold_period or dt
        if h is None or not h > 0.0:
            c = np.array(ev.u, dtype=float)
        else:
            phi = (T / h) * -math.expm1(-h / T)
            c = (np.asarray(ev.u, dtype=float) - phi * a) / (1.0 - phi)
        p = self.params
        c[0] = min(max(c[0], 0.0), p.u1_max)
        c[1:] = np.clip(c[1:], -np.asarray(p.torque_max), np.asarray(p.torque_max))
        self.actuator, self._command = a, c
        return Evaluation(c, ev.xi_dot, ev.error, ev.reference,
                          {**ev.status, "lag_lead": h is not None})

    @property
    def closed_loop_matrix(self) -> np.ndarray:
        return self._A
