"""The quadrotor's references: ``(x, y, z, ψ)`` with exact derivatives up to snap.

The law (Q57) needs the position to its 4th derivative and the heading ``ψ`` [rad] to its 2nd; a
yaw reference is always part of the reference (``dim == 4``). The horizontal shapes are those of
:mod:`fblin_ros.references.planar` (one place for each fact) in the world ``x, y`` plane, at an
altitude, stacked with a heading that is constant, turns at a constant rate, or faces along the
velocity. Minimum-snap trajectories through poses are
:func:`fblin_ros.references.minsnap.minimum_snap_with_yaw`.

``derivatives(t)`` returns shape ``(order + 1, 4)``, row ``k`` the ``k``-th derivative.
"""
from __future__ import annotations

import math
from collections.abc import Sequence

import numpy as np

from fblin_ros.references.planar import Circle, FigureEight

__all__ = ["Stacked", "Ramp", "hover", "circle", "figure_eight", "period", "YAW_MODES"]

#: how the heading of a circle / figure-eight is given
YAW_MODES = ("fixed", "rate", "forward")


class Ramp:
    """``y_d(t) = start + rate · t`` per coordinate (a constant when ``rate`` is 0), any order."""

    def __init__(self, start: Sequence[float], rate: Sequence[float] | None = None,
                 order: int = 4) -> None:
        self.start = np.asarray(start, dtype=float).ravel()
        self.rate = np.zeros_like(self.start) if rate is None else np.asarray(
            rate, dtype=float).ravel()
        if self.rate.shape != self.start.shape or not (
                np.all(np.isfinite(self.start)) and np.all(np.isfinite(self.rate))):
            raise ValueError(f"start and rate must be finite and of one length, got "
                             f"{self.start.tolist()} and {self.rate.tolist()}")
        if int(order) != order or order < 1:
            raise ValueError(f"order must be a positive integer, got {order!r}")
        self.order = int(order)
        self.dim = self.start.size

    def derivatives(self, t: float) -> np.ndarray:
        out = np.zeros((self.order + 1, self.dim))
        out[0] = self.start + self.rate * t
        out[1] = self.rate
        return out


class Stacked:
    """References side by side: the columns of each part, in order (``dim`` = the sum)."""

    def __init__(self, *parts) -> None:
        if not parts:
            raise ValueError("Stacked needs at least one reference")
        self.parts = parts
        self.order = min(p.order for p in parts)
        self.dim = sum(p.dim for p in parts)

    def derivatives(self, t: float) -> np.ndarray:
        n = self.order + 1
        return np.hstack([p.derivatives(t)[:n] for p in self.parts])


class ForwardYaw:
    """A horizontal reference with the heading along its velocity: ``ψ = atan2(ẏ, ẋ)``, unwrapped.

    ``ψ̇ = (ẋ ÿ − ẏ ẍ)/(ẋ² + ẏ²)`` and ``ψ̈`` likewise exact (the horizontal part needs order ≥ 4:
    ``ψ̈`` uses the jerk); the horizontal speed must never vanish (a circle, a figure-eight).
    Columns ``(x, y, z, ψ)`` with the altitude ``z``; rows 3–4 of ``ψ`` are 0 (unused by the law).
    """

    def __init__(self, horizontal, altitude: float, order: int = 4) -> None:
        if horizontal.order < 4:
            raise ValueError("the horizontal reference needs derivatives up to the 4th")
        self.horizontal = horizontal
        self.altitude = float(altitude)
        self.order = int(order)
        self.dim = 4
        self._last = None

    def derivatives(self, t: float) -> np.ndarray:
        d = self.horizontal.derivatives(t)
        out = np.zeros((self.order + 1, 4))
        out[:, :2] = d[:self.order + 1]
        out[0, 2] = self.altitude
        (vx, vy), (ax, ay), (jx, jy) = d[1], d[2], d[3]
        s2 = vx * vx + vy * vy
        if not s2 > 1e-12:
            raise ValueError(f"the heading along the velocity is undefined at t = {t:.3f} s "
                             "(the horizontal speed is zero)")
        num = vx * ay - vy * ax
        psi = math.atan2(vy, vx)
        out[0, 3] = psi
        out[1, 3] = num / s2
        out[2, 3] = (vx * jy - vy * jx) / s2 - 2.0 * num * (vx * ax + vy * ay) / (s2 * s2)
        return out


def hover(position: Sequence[float] = (0.0, 0.0, 1.0), yaw: float = 0.0,
          order: int = 4) -> Ramp:
    """Hold ``position`` [m] with heading ``yaw`` [rad]: every derivative zero."""
    return Ramp((*position, yaw), order=order)


def _with_yaw(horizontal, altitude: float, yaw: float, yaw_mode: str, yaw_rate: float,
              order: int):
    if yaw_mode not in YAW_MODES:
        raise ValueError(f"yaw mode must be one of {list(YAW_MODES)}, got {yaw_mode!r}")
    if yaw_mode == "forward":
        return ForwardYaw(horizontal, altitude, order)
    rate = yaw_rate if yaw_mode == "rate" else 0.0
    return Stacked(horizontal, Ramp((altitude, yaw), (0.0, rate), order))


def circle(center: Sequence[float] = (0.0, 0.0, 1.0), radius: float = 1.0, omega: float = 0.5,
           phase: float = 0.0, yaw: float = 0.0, yaw_mode: str = "fixed", yaw_rate: float = 0.0,
           order: int = 4):
    """A horizontal circle ``c_xy + r (cos θ, sin θ)``, ``θ = ω t + φ``, at altitude ``c_z`` [m];
    heading ``yaw`` [rad] (``fixed``), ``yaw + yaw_rate t`` (``rate``) or along the velocity
    (``forward``)."""
    if len(center) != 3:
        raise ValueError(f"center needs (x, y, z), got {list(center)}")
    return _with_yaw(Circle(center=center[:2], radius=radius, omega=omega, phase=phase,
                            order=order), center[2], yaw, yaw_mode, yaw_rate, order)


def figure_eight(center: Sequence[float] = (0.0, 0.0, 1.0), a: float = 1.0, b: float = 0.8,
                 omega: float = 0.6, phase: float = 0.0, yaw: float = 0.0,
                 yaw_mode: str = "fixed", yaw_rate: float = 0.0, order: int = 4):
    """The lemniscate of Gerono ``c_xy + (a sin θ, (b/2) sin 2θ)`` at altitude ``c_z`` [m], heading
    as :func:`circle`."""
    if len(center) != 3:
        raise ValueError(f"center needs (x, y, z), got {list(center)}")
    return _with_yaw(FigureEight(center=center[:2], a=a, b=b, omega=omega, phase=phase,
                                 order=order), center[2], yaw, yaw_mode, yaw_rate, order)


def period(reference) -> float:
    """``2π/|ω|`` [s] of a circle or figure-eight; ``inf`` for anything without one."""
    horizontal = getattr(reference, "horizontal", None)
    if horizontal is None:
        parts = getattr(reference, "parts", ())
        horizontal = parts[0] if parts else None
    omega = getattr(horizontal, "omega", 0.0)
    return 2.0 * math.pi / abs(omega) if omega else math.inf


class RotorpyReference:
    """A rotorpy trajectory's flat outputs (anything with rotorpy's ``update(t) -> dict``) as a
    Reference: ``(x, y, z, ψ)`` [m, rad] up to snap, ψ to its 2nd derivative (what the law
    uses). Its derivatives are rotorpy's as they are, errors included: check them by finite
    differences before blaming a law."""

    dim, order = 4, 4
    KEYS = ("x", "x_dot", "x_ddot", "x_dddot", "x_ddddot")

    def __init__(self, traj) -> None:
        self.traj = traj

    def derivatives(self, t: float) -> np.ndarray:
        f = self.traj.update(t)
        out = np.zeros((5, 4))
        for k, key in enumerate(self.KEYS):
            out[k, :3] = f[key]
        out[0, 3], out[1, 3], out[2, 3] = f["yaw"], f["yaw_dot"], f["yaw_ddot"]
        return out
