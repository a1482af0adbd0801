"""The controller object shared by ``sim.py`` and the ROS nodes.

A law is a pure function; a :class:`Controller` wraps one, holds the compensator ``ξ`` (the only
state) and integrates it over the time stamps it is given (DESIGN.md). ``evaluate`` is the pure part
that the continuous closed loop of ``sim.py`` calls at every integrator stage; ``update`` is what a
sampled loop (a ROS node) calls once per state message.
"""
from __future__ import annotations

from dataclasses import dataclass, field
from typing import Any

import numpy as np


@dataclass
class Evaluation:
    """One evaluation of a law.

    Attributes
    ----------
    u : ndarray
        The command in the plant's input units.
    xi_dot : ndarray
        Derivative of the compensator state (empty for a static law).
    error : ndarray
        The linearized output error ``z`` (e.g. ``(e, ė)``), so that ``ż = A z`` in closed loop.
    reference : ndarray
        The reference derivatives used, shape ``(k+1, dim)``.
    status : dict
        Named flags for diagnostics, e.g. ``{"saturated": False, "singular": False}``.
    """

    u: np.ndarray
    xi_dot: np.ndarray
    error: np.ndarray
    reference: np.ndarray
    status: dict[str, Any] = field(default_factory=dict)


class Controller:
    """Base class: subclasses implement :meth:`evaluate`, and :meth:`initial_compensator` if dynamic.

    ``n_xi`` is the compensator dimension (0 for static feedback). ``A`` is the designed closed-loop
    matrix of the error ``z`` returned in :class:`Evaluation`.
    """

    n_xi: int = 0

    def __init__(self) -> None:
        self.xi = np.zeros(self.n_xi)
        self.t_last: float | None = None
        self.last: Evaluation | None = None
        self.x_last: np.ndarray | None = None  # the state of the last update

    # -- the pure part ------------------------------------------------------------------------
    def evaluate(self, t: float, x: np.ndarray, xi: np.ndarray) -> Evaluation:
        raise NotImplementedError

    def initial_compensator(self, t0: float, x0: np.ndarray) -> np.ndarray:
        """``ξ(t0)``; dynamic laws start it from the feedforward (never at a singular value)."""
        return np.zeros(self.n_xi)

    @property
    def closed_loop_matrix(self) -> np.ndarray:
        raise NotImplementedError

    # -- the stateful part --------------------------------------------------------------------
    def reset(self, t0: float, x0: np.ndarray) -> None:
        self.xi = np.asarray(self.initial_compensator(t0, np.asarray(x0, float)), float).copy()
        self.t_last = None
        self.last = None
        self.x_last = None

    def update(self, t: float, x: np.ndarray) -> Evaluation:
        """Advance ``ξ`` to ``t`` (explicit Euler on the last ``ξ̇``, i.e. ``v`` held) and evaluate.

        A time stamp that does not advance (a repeated or out-of-order message) leaves ``ξ`` as is.
        """
        if self.n_xi and self.last is not None and self.t_last is not None:
            dt = t - self.t_last
            if dt > 0.0:
                self.xi = self.constrain_compensator(self.xi + dt * self.last.xi_dot)
        ev = self.evaluate(t, x, self.xi)
        if self.t_last is None or t >= self.t_last:
            self.t_last = t
        self.last = ev
        self.x_last = x
        return ev

    def constrain_compensator(self, xi: np.ndarray) -> np.ndarray:
        """Keep ``ξ`` away from the law's singularity; the default leaves it unchanged."""
        return xi

    def set_reference(self, reference) -> None:
        """Follow ``reference`` from now on, after checking it fits the law (``ValueError``)."""
        raise NotImplementedError

    def safe_command(self, mode: str) -> np.ndarray:
        """The command for a bad or stale state in the documented ``mode`` (a law's own list)."""
        raise NotImplementedError
