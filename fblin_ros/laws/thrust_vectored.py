"""What the thrust-vectored vehicles' flat maps share: the planar UAV (lecture 2.3, Theorem 2) and
the quadrotor in 3-D (its restriction to the ``y``–``z`` plane is the planar UAV).

Both steer one thrust ``u1`` [N] along body ``z`` by their attitude, so both flat maps are
singular where the reference asks for zero thrust (:class:`FlatnessError`), and both references
are checked the same way before they are flown (:func:`scan_feasibility`): the flat inputs sampled
on ``[t0, t1]`` against ``thrust_min ≤ u1 ≤ u1_max``, the tilt and the torque limits, the first
violation reported with its time (:class:`FeasibilityReport`); a caller that refuses it raises
:class:`InfeasibleReference`.
"""
from __future__ import annotations

import math
from collections.abc import Callable, Sequence
from dataclasses import dataclass

import numpy as np


class FlatnessError(ValueError):
    """The flat map is undefined here: the reference asks for (near) zero thrust (the planar
    UAV's and the quadrotor's flat maps both raise it)."""


@dataclass(frozen=True)
class FeasibilityReport:
    """The flat inputs of a reference sampled over ``[t0, t1]`` against the vehicle's limits.

    Attributes
    ----------
    ok : bool
        Every sample needs ``thrust_min ≤ u1 ≤ u1_max``, a tilt ``≤ tilt_max`` (where one is
        given) and every torque within its limit.
    reason : str
        Empty when ``ok``; otherwise the first violation, with its time.
    thrust_range : (float, float)
        Smallest and largest ``u1`` [N] on the upright branch.
    torque_peak : float or (float, float, float)
        Largest ``|u2|`` [N·m] of the planar UAV's one torque, or largest ``|τ_i|`` per body axis
        of the quadrotor (NaN where the map was singular somewhere).
    tilt_peak : float
        Largest tilt [rad]: the angle between body ``z`` and world ``z`` (the planar UAV's
        ``|roll|``).
    """

    ok: bool
    reason: str
    thrust_range: tuple[float, float]
    torque_peak: float | tuple[float, ...]
    tilt_peak: float = 0.0


class InfeasibleReference(ValueError):
    """A reference the vehicle cannot fly (:func:`scan_feasibility`): ``report`` says why."""

    def __init__(self, report: FeasibilityReport) -> None:
        super().__init__(f"infeasible: {report.reason}")
        self.report = report


def scan_feasibility(reference, flat_map: Callable, t0: float, t1: float, *, dt: float,
                     thrust_min: float, u1_max: float, g: float, vertical: int,
                     torque_max: Sequence[float], torque_axes: str = "",
                     tilt_max: float | None = None) -> FeasibilityReport:
    """Sample ``flat_map(reference.derivatives(t))`` every ``dt`` [s] on ``[t0, t1]``.

    Parameters
    ----------
    reference : Reference
        ``derivatives(t)`` gives the rows ``y_d^(k)`` the flat map takes.
    flat_map : callable
        ``derivatives -> FlatState`` (upright branch) with ``u = (u1, torques…)`` and ``tilt``
        [rad]; raises :class:`FlatnessError` where singular.
    thrust_min, u1_max : float
        The thrust the law needs at least (its guard) and can have at most [N].
    g : float
        Gravity [m/s²], named in the reason for a negative thrust.
    vertical : int
        Column of world ``z`` in the derivatives (its acceleration is in the reason).
    torque_max : sequence of float
        One limit [N·m] per torque ``u[1:]``.
    torque_axes : str
        The torques' body axes (``"xyz"``), named in the reason; empty for a single torque.
    tilt_max : float, optional
        Tilt limit [rad]; None: no tilt check.
    """
    if not (t1 >= t0 and dt > 0):
        raise ValueError(f"need t1 >= t0 and dt > 0, got t0={t0}, t1={t1}, dt={dt}")
    n = max(2, int(math.ceil((t1 - t0) / dt)) + 1)
    lo, hi, tilt_peak = math.inf, -math.inf, 0.0
    peak = np.zeros(len(torque_max))
    reason = ""
    for t in np.linspace(t0, t1, n):
        d = reference.derivatives(float(t))
        try:
            fs = flat_map(d)
        except FlatnessError as exc:
            lo = min(lo, 0.0)
            peak[:] = math.nan
            reason = reason or f"t = {t:.3f} s: {exc}"
            continue
        u1 = float(fs.u[0])
        lo, hi = min(lo, u1), max(hi, u1)
        peak = np.maximum(peak, np.abs(fs.u[1:]))
        tilt_peak = max(tilt_peak, fs.tilt)
        if not reason:
            reason = _violation(t, d, fs, u1, thrust_min, u1_max, g, vertical, torque_max,
                                torque_axes, tilt_max)
    torque_peak = (float(peak[0]) if len(torque_max) == 1 else tuple(float(v) for v in peak))
    return FeasibilityReport(ok=not reason, reason=reason, thrust_range=(lo, hi),
                             torque_peak=torque_peak, tilt_peak=tilt_peak)


def _violation(t, d, fs, u1, thrust_min, u1_max, g, vertical, torque_max, torque_axes,
               tilt_max) -> str:
    """The first limit a sample of the flat map breaks, worded with its time ("" for none)."""
    if u1 < thrust_min:
        return (f"t = {t:.3f} s: the reference needs thrust {u1:.4g} N < {thrust_min:g} N "
                f"(it accelerates down at {-d[2, vertical]:.4g} m/s², faster than g = "
                f"{g:g} m/s² allows with upright rotors)" if u1 < 0 else
                f"t = {t:.3f} s: the reference needs thrust {u1:.4g} N below the guard "
                f"{thrust_min:g} N")
    if u1 > u1_max:
        return f"t = {t:.3f} s: the reference needs thrust {u1:.4g} N > u1_max {u1_max:g} N"
    if tilt_max is not None and fs.tilt > tilt_max:
        return (f"t = {t:.3f} s: the reference needs a tilt of {math.degrees(fs.tilt):.1f}° "
                f"> tilt_max {math.degrees(tilt_max):.1f}°")
    for i, limit in enumerate(torque_max):
        tau = float(fs.u[1 + i])
        if abs(tau) > limit:
            what = f"a torque about body {torque_axes[i]} of" if torque_axes else "torque"
            return f"t = {t:.3f} s: the reference needs {what} {tau:.4g} N·m beyond ±{limit:g} N·m"
    return ""
