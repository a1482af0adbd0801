"""A simulation plant for any model: ``ẋ = f(x) + g(x) u`` from the generated code.

Used by ``sim.py`` (``simulate(plant=ModelPlant(model), ...)``) and the ``model_sim`` node, so a
model written down in a YAML file closes the loop with the law derived from the same file.
"""
from __future__ import annotations

import numpy as np

from fblin_ros.symbolic.codegen import compile_exprs
from fblin_ros.symbolic.model import Model


class ModelPlant:
    """``dynamics(t, x, u) = f(x) + g(x) u`` of a :class:`Model` (parameters as given there).

    Attributes
    ----------
    n_x, n_u : int
        State and input dimensions.
    model : Model
    u_min, u_max : array_like, optional
        Actuator limits applied by :meth:`clip_input` (default none).
    """

    def __init__(self, model: Model, u_min=None, u_max=None) -> None:
        self.model = model
        self.n_x = model.n
        self.n_u = model.m
        self._f = compile_exprs([list(model.states), list(model.inputs)],
                                list(model.vector_field()), dict(model.parameters))
        lo = np.full(self.n_u, -np.inf) if u_min is None else np.asarray(u_min, float).ravel()
        hi = np.full(self.n_u, np.inf) if u_max is None else np.asarray(u_max, float).ravel()
        if lo.shape != (self.n_u,) or hi.shape != (self.n_u,) or np.any(lo > hi):
            raise ValueError(f"input limits need {self.n_u} values each with u_min <= u_max, got "
                             f"{None if u_min is None else list(u_min)}, "
                             f"{None if u_max is None else list(u_max)}")
        self.u_min, self.u_max = lo, hi
        self._limited = bool(np.isfinite(lo).any() or np.isfinite(hi).any())

    def clip_input(self, u: np.ndarray) -> np.ndarray:
        """``u`` clipped to ``[u_min, u_max]`` (actuator limits on the plant side)."""
        return np.clip(u, self.u_min, self.u_max) if self._limited else u

    def dynamics(self, t: float, x: np.ndarray, u: np.ndarray) -> np.ndarray:
        """``ẋ`` [state units / s], shape (n_x,): a new array (RK4 keeps its stages)."""
        return np.array(self._f.fn(np.asarray(x, float).tolist(), np.asarray(u, float).tolist()))
