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
    """

    def __init__(self, model: Model) -> None:
        self.model = model
        self.n_x = model.n
        self.n_u = model.m
        self._f = compile_exprs([list(model.states), list(model.inputs)],
                                list(model.vector_field()), dict(model.parameters))
        self._out = np.empty(self.n_x)

    def dynamics(self, t: float, x: np.ndarray, u: np.ndarray) -> np.ndarray:
        """``ẋ`` [state units / s], shape (n_x,): a new array (RK4 keeps its stages)."""
        return np.array(self._f.fn(np.asarray(x, float).tolist(), np.asarray(u, float).tolist()))
