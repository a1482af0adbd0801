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

import numpy as np

from fblin_ros.laws.controller import Controller, Evaluation
from fblin_ros.laws.hold import HoldConfig
from fblin_ros.laws.thrust_vectored import FeasibilityReport, FlatnessError, InfeasibleReference

#: the safe commands of :meth:`ThrustVectoredController.safe_command` (the first is the default)
SAFE_MODES = ("hover", "zero")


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
    ``set_gains`` (storing ``gains`` and ``_A``), ``feedforward``, :meth:`feasibility` and
    ``evaluate``; anything ``feasibility`` needs is set before this ``__init__`` runs.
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
