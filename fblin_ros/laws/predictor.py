"""The state a model reaches a horizon ahead: the predictive hold's and delay compensation's
prediction, by the package's one Runge–Kutta step (:func:`fblin_ros.integrate.rk_step`).
"""
from __future__ import annotations

import math
from collections.abc import Callable, Sequence

import numpy as np

from fblin_ros.integrate import STAGES, rk_step


def wrap_difference(dx: np.ndarray, angles: Sequence[int]) -> np.ndarray:
    """``dx`` with its ``angles`` components wrapped into ``[−π, π)`` (in place)."""
    for i in angles:
        dx[i] = (dx[i] + math.pi) % (2.0 * math.pi) - math.pi
    return dx


class Predictor:
    """The state a model reaches ``horizon`` seconds ahead: a fixed number of Runge–Kutta stages.

    Parameters
    ----------
    model
        The controller's own model, with the interface of a ``sim.py`` plant: ``dynamics(t, x,
        u) -> ẋ`` and optionally ``clip_input(u)`` (actuator limits), ``exact_step(x, u, h)`` (the
        exact solution under a held input: the unicycle's arc) and ``angle_states`` (indices of
        states that wrap at ±π).
    stages : {1, 2, 4}
        Euler, the midpoint method or classical RK4 over the whole horizon (one step).
    max_horizon : float [s]
        The longest horizon :meth:`predict` accepts.

    The prediction is O(h^{stages+1}) accurate: for the hold's ``h = T/2`` at 1 kHz the midpoint
    method's error is far below the hold's own.
    """

    def __init__(self, model, *, stages: int = 2, max_horizon: float = 0.5) -> None:
        if stages not in STAGES:
            raise ValueError(f"stages must be one of {list(STAGES)}, got {stages!r}")
        if not (math.isfinite(max_horizon) and max_horizon > 0):
            raise ValueError(f"max_horizon must be a number of seconds > 0, got {max_horizon}")
        self.model = model
        self.stages = int(stages)
        self.max_horizon = float(max_horizon)
        self._f = model.dynamics
        self._clip = getattr(model, "clip_input", None)
        self._exact = getattr(model, "exact_step", None)
        self.angles = tuple(int(i) for i in getattr(model, "angle_states", ()))

    def rate(self, t: float, x: np.ndarray, u: np.ndarray) -> np.ndarray:
        """``ẋ = f(t, x, u)`` of the model, ``u`` through its actuator limits."""
        return self._f(t, x, self._clip(u) if self._clip is not None else u)

    def predict(self, t: float, x: np.ndarray, xi: np.ndarray,
                u_or_law: np.ndarray | Callable, horizon: float, *,
                disturbance: np.ndarray | None = None, xi_dot: np.ndarray | None = None,
                first=None) -> tuple[np.ndarray, np.ndarray]:
        """``(x, ξ)`` at ``t + horizon`` [s].

        Parameters
        ----------
        t : float
            Time of ``x`` [s] (the law's and the reference's clock).
        x : ndarray, shape (n_x,)
            The plant state at ``t``.
        xi : ndarray, shape (n_ξ,)
            The compensator at ``t`` (empty for a static law).
        u_or_law : ndarray or callable
            A held input ``u`` (the commands sent: open loop; delay compensation), or the law
            ``law(t, x, ξ) -> Evaluation`` (a :class:`Controller`'s ``evaluate``): the closed loop,
            the law evaluated at every stage and ``ξ`` integrated with its ``ξ̇``.
        horizon : float
            ``0 ≤ horizon ≤ max_horizon`` [s]; outside raises ``ValueError``.
        disturbance : ndarray, optional
            ``d`` added to ``ẋ`` (the model correction of the hold).
        xi_dot : ndarray, optional
            Open loop only: ``ξ̇`` held over the horizon (default 0: ``ξ`` is returned as given).
        first : Evaluation, optional
            Closed loop only: ``law(t, x, ξ)``, if already evaluated (saves the first stage).

        Returns
        -------
        (ndarray, ndarray)
            The predicted state and compensator (new arrays).
        """
        h = float(horizon)
        if not 0.0 <= h <= self.max_horizon:
            raise ValueError(f"prediction horizon {horizon} s outside [0, {self.max_horizon}] s "
                             "(the state is older than the predictor's bound)")
        x = np.asarray(x, dtype=float)
        xi = np.asarray(xi, dtype=float)
        d = disturbance
        if not callable(u_or_law):
            u = np.asarray(u_or_law, dtype=float)
            if self._clip is not None:
                u = self._clip(u)
            xi_h = xi.copy() if xi_dot is None else xi + h * np.asarray(xi_dot, dtype=float)
            if self._exact is not None:
                x_h = np.asarray(self._exact(x, u, h), dtype=float)
                return (x_h if d is None else x_h + h * d), xi_h
            f = self._f
            rate = (lambda tt, xx: f(tt, xx, u)) if d is None else (
                lambda tt, xx: f(tt, xx, u) + d)
            return rk_step(rate, t, x, h, self.stages), xi_h
        law, f, clip = u_or_law, self._f, self._clip
        n = x.size

        def dx(tt, xx, ev):
            r = f(tt, xx, clip(ev.u) if clip is not None else ev.u)
            return r if d is None else r + d

        if not xi.size:  # a static law: the plant's state alone
            k1 = None if first is None else dx(t, x, first)
            return rk_step(lambda tt, xx: dx(tt, xx, law(tt, xx, xi)), t, x, h, self.stages,
                           k1), xi

        def rates(tt, w):  # (ẋ, ξ̇) with the law at every stage
            xx, xx_i = w[:n], w[n:]
            ev = law(tt, xx, xx_i)
            return np.concatenate([dx(tt, xx, ev), ev.xi_dot])

        k1 = None if first is None else np.concatenate([dx(t, x, first), first.xi_dot])
        w = rk_step(rates, t, np.concatenate([x, xi]), h, self.stages, k1)
        return w[:n], w[n:]
