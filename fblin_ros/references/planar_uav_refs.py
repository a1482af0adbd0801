"""2-D references in the world ``(y, z)`` plane with exact derivatives up to any order (default 4).

The planar UAV law (57) needs ``y_d`` up to its 4th derivative (snap), which the unicycle's
references (order 2) do not provide; these are the same shapes written to any order:

* :class:`Hover` — a fixed point;
* :class:`Circle` — ``c + r (cos(ω t + φ), sin(ω t + φ))``;
* :class:`FigureEight` — the lemniscate of Gerono ``c + (a sin(ω t + φ), (b/2) sin(2(ω t + φ)))``.

``derivatives(t)`` returns shape ``(order + 1, 2)``: row ``k`` is ``d^k/dt^k (y, z)`` [m/s**k].
"""
from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np


def _check(name: str, value: float, *, positive: bool = False, nonneg: bool = False) -> float:
    value = float(value)
    if not math.isfinite(value):
        raise ValueError(f"{name} must be finite, got {value}")
    if positive and not value > 0:
        raise ValueError(f"{name} must be > 0, got {value}")
    if nonneg and value < 0:
        raise ValueError(f"{name} must be >= 0, got {value}")
    return value


def _check_order(order: int) -> int:
    if not (isinstance(order, (int, np.integer)) and 0 <= order <= 12):
        raise ValueError(f"order must be an integer in 0..12, got {order!r}")
    return int(order)


@dataclass(frozen=True)
class Hover:
    """Hold ``(y, z)`` [m]; all derivatives zero."""

    y: float = 0.0
    z: float = 1.0
    order: int = 4
    dim: int = 2

    def __post_init__(self) -> None:
        object.__setattr__(self, "y", _check("hover y", self.y))
        object.__setattr__(self, "z", _check("hover z", self.z))
        object.__setattr__(self, "order", _check_order(self.order))

    def derivatives(self, t: float) -> np.ndarray:
        out = np.zeros((self.order + 1, 2))
        out[0] = (self.y, self.z)
        return out


@dataclass(frozen=True)
class Circle:
    """``(y, z) = c + r (cos(ω t + φ), sin(ω t + φ))``.

    Attributes: ``center`` (y, z) [m], ``radius`` [m], ``omega`` [rad/s] (sign = direction),
    ``phase`` [rad].
    """

    center: tuple[float, float] = (0.0, 1.5)
    radius: float = 1.0
    omega: float = 0.5
    phase: float = 0.0
    order: int = 4
    dim: int = 2

    def __post_init__(self) -> None:
        c = tuple(_check("circle center", v) for v in self.center)
        if len(c) != 2:
            raise ValueError(f"circle center must be (y, z), got {self.center}")
        object.__setattr__(self, "center", c)
        object.__setattr__(self, "radius", _check("circle radius", self.radius, positive=True))
        object.__setattr__(self, "omega", _check("circle omega", self.omega))
        object.__setattr__(self, "phase", _check("circle phase", self.phase))
        object.__setattr__(self, "order", _check_order(self.order))

    @property
    def period(self) -> float:
        return math.inf if self.omega == 0 else 2 * math.pi / abs(self.omega)

    def derivatives(self, t: float) -> np.ndarray:
        w, r = self.omega, self.radius
        th = w * t + self.phase
        sc = (math.sin(th), math.cos(th))
        rows = []
        wk = r
        for k in range(self.order + 1):         # d^k (cos, sin) = w^k (cos, sin)(θ + kπ/2)
            q = k % 4
            sin_k = (sc[0], sc[1], -sc[0], -sc[1])[q]
            cos_k = (sc[1], -sc[0], -sc[1], sc[0])[q]
            rows.append((wk * cos_k, wk * sin_k))
            wk *= w
        out = np.array(rows)
        out[0] += self.center
        return out


@dataclass(frozen=True)
class FigureEight:
    """Lemniscate of Gerono ``(y, z) = c + (a sin(ω t + φ), (b/2) sin(2(ω t + φ)))``.

    Attributes: ``center`` (y, z) [m], ``a`` half-width along ``y`` [m], ``b`` full height of the
    lobes along ``z`` [m] (``z`` spans ``c_z ± b/2``), ``omega`` [rad/s], ``phase`` [rad].
    One loop takes ``2π/|ω|`` s.
    """

    center: tuple[float, float] = (0.0, 1.5)
    a: float = 1.0
    b: float = 0.8
    omega: float = 0.6
    phase: float = 0.0
    order: int = 4
    dim: int = 2

    def __post_init__(self) -> None:
        c = tuple(_check("figure-eight center", v) for v in self.center)
        if len(c) != 2:
            raise ValueError(f"figure-eight center must be (y, z), got {self.center}")
        object.__setattr__(self, "center", c)
        object.__setattr__(self, "a", _check("figure-eight a", self.a, positive=True))
        object.__setattr__(self, "b", _check("figure-eight b", self.b, nonneg=True))
        object.__setattr__(self, "omega", _check("figure-eight omega", self.omega))
        object.__setattr__(self, "phase", _check("figure-eight phase", self.phase))
        object.__setattr__(self, "order", _check_order(self.order))

    @property
    def period(self) -> float:
        return math.inf if self.omega == 0 else 2 * math.pi / abs(self.omega)

    def derivatives(self, t: float) -> np.ndarray:
        w = self.omega
        th = w * t + self.phase
        s1, c1 = math.sin(th), math.cos(th)
        s2, c2 = math.sin(2.0 * th), math.cos(2.0 * th)
        d1 = (s1, c1, -s1, -c1)                 # d^k sin θ / (w^k) for k mod 4
        d2 = (s2, c2, -s2, -c2)
        rows = []
        a_k, b_k = self.a, 0.5 * self.b
        for k in range(self.order + 1):
            rows.append((a_k * d1[k % 4], b_k * d2[k % 4]))
            a_k *= w
            b_k *= 2.0 * w
        out = np.array(rows)
        out[0] += self.center
        return out
