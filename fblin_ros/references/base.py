"""The reference interface every law consumes."""
from __future__ import annotations

from typing import Protocol, runtime_checkable

import numpy as np


@runtime_checkable
class Reference(Protocol):
    """A desired output ``y_d(t)`` with exact time derivatives.

    ``derivatives(t)`` returns an array of shape ``(order + 1, dim)``: row ``k`` is ``y_d^(k)(t)``
    in the output's units per second**k. ``order`` is the highest derivative available.
    """

    dim: int
    order: int

    def derivatives(self, t: float) -> np.ndarray:  # pragma: no cover - protocol
        ...
