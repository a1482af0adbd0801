"""Fixed-step explicit Runge–Kutta integration: the package's one integrator.

``rk_step(f, t, w, h, stages)`` advances ``ẇ = f(t, w)`` by one step of ``h`` [s] with
``stages`` stages: 1 explicit Euler, 2 the midpoint method, 4 classical RK4 (local error
O(h^{stages+1})). The simulation (``sim.py``), the sim nodes, the predictive hold's prediction
and the safe command's coast all step through it. Only numpy: every layer may use it.
"""
from __future__ import annotations

from collections.abc import Callable

import numpy as np

#: the stage counts :func:`rk_step` takes: explicit Euler, the midpoint method, classical RK4
STAGES = (1, 2, 4)


def rk_step(f: Callable[[float, np.ndarray], np.ndarray], t: float, w: np.ndarray, h: float,
            stages: int = 4, k1: np.ndarray | None = None) -> np.ndarray:
    """One explicit Runge–Kutta step of ``ẇ = f(t, w)`` over ``h`` [s].

    Parameters
    ----------
    f : callable
        ``f(t, w) -> ẇ``, arrays of ``w``'s shape.
    t : float
        Time of ``w`` [s].
    w : ndarray
        The state at ``t``.
    h : float
        The step [s].
    stages : {1, 2, 4}
        Euler, the midpoint method or classical RK4.
    k1 : ndarray, optional
        ``f(t, w)``, when the caller has it already (the first stage is then not evaluated).

    Returns
    -------
    ndarray
        The state at ``t + h`` (a new array).
    """
    if k1 is None:
        k1 = f(t, w)
    if stages == 1:
        return w + h * k1
    h2 = 0.5 * h
    k2 = f(t + h2, w + h2 * k1)
    if stages == 2:
        return w + h * k2
    if stages != 4:
        raise ValueError(f"stages must be one of {list(STAGES)} (Euler, midpoint, RK4), got "
                         f"{stages!r}")
    k3 = f(t + h2, w + h2 * k2)
    k4 = f(t + h, w + h * k3)
    return w + (h / 6.0) * (k1 + 2.0 * (k2 + k3) + k4)


def rk4_step(f: Callable[[float, np.ndarray], np.ndarray], t: float, w: np.ndarray,
             dt: float) -> np.ndarray:
    """One classical Runge–Kutta step of ``ẇ = f(t, w)`` (:func:`rk_step` with 4 stages)."""
    return rk_step(f, t, w, dt, 4)


def held_input_stepper(plant) -> Callable[[float, np.ndarray, np.ndarray, float], np.ndarray]:
    """``step(t, x, u, dt)``: one RK4 step of ``plant.dynamics(t, x, u)`` with ``u`` held (what a
    sampled loop's plant does between commands; the sim nodes and ``sim.py`` both use it). A
    plant with its own ``held_step(t, x, u, dt)`` (a foreign simulator, rotorpy's) steps itself."""
    own = getattr(plant, "held_step", None)
    if own is not None:
        return own
    dynamics = plant.dynamics

    def step(t, x, u, dt):
        return rk_step(lambda tt, xx: dynamics(tt, xx, u), t, x, dt, 4)

    return step
