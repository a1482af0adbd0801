"""Closed-loop simulation without ROS: one code path for tests, demos and the sim nodes.

Two loops (docs/architecture.md):

* ``mode="continuous"``: the law is evaluated at every RK4 stage and the compensator ``ξ`` is
  integrated together with the plant state — the loop in which the output error must equal
  ``expm(A t) z0`` to integrator precision.
* ``mode="sampled"``: the controller ticks every ``control_period`` through ``Controller.update``
  and its command is held in between, as in a ROS loop. Which command is held is the
  controller's ``hold`` (:mod:`fblin_ros.laws.hold`): the plain law (``zoh``, error O(T)) or the
  law half a period ahead of its model's prediction (``midpoint``, ``predictive``: O(T²)).

The plant interface is ``plant.n_x``, ``plant.dynamics(t, x, u) -> ẋ`` and, optionally,
``plant.clip_input(u) -> u`` (actuator limits applied on the plant side).
"""
from __future__ import annotations

import enum
from collections.abc import Callable
from dataclasses import dataclass, field
from typing import Any, Protocol

import numpy as np

from fblin_ros.integrate import held_input_stepper, rk4_step
from fblin_ros.laws.controller import Controller

#: the settling band of an error channel, ``max(SETTLE_ABS, SETTLE_FRACTION · |e_i(t0)|)``: what
#: ``fblin analyze`` calls settled and what ``fblin config``'s offline check warns about
SETTLE_FRACTION, SETTLE_ABS = 0.02, 1e-3


class Plant(Protocol):
    n_x: int
    n_u: int

    def dynamics(self, t: float, x: np.ndarray, u: np.ndarray) -> np.ndarray:  # pragma: no cover
        ...


class ExitStatus(enum.Enum):
    """How a simulation ended."""

    COMPLETED = "completed"
    NAN_VALUE = "a state, command or compensator became NaN or inf"
    DIVERGED = "the state norm exceeded the divergence bound"
    CONTROLLER_ERROR = "the controller raised an error"


@dataclass
class Run:
    """The recorded closed loop. Row ``k`` of each array is the sample at ``t[k]``.

    ``u[k]`` is the command applied from ``t[k]`` (after plant-side limits); ``error[k]`` the law's
    linearized error ``z``; ``xi[k]`` the compensator.
    """

    t: np.ndarray
    x: np.ndarray
    u: np.ndarray
    xi: np.ndarray
    error: np.ndarray
    status: ExitStatus
    message: str = ""
    flags: list[dict[str, Any]] = field(default_factory=list)

    @property
    def ok(self) -> bool:
        return self.status is ExitStatus.COMPLETED


def _health(w: np.ndarray, x: np.ndarray, bound: float) -> ExitStatus:
    """``NAN_VALUE`` if ``w`` (the state, with the compensator) is not finite, ``DIVERGED`` if
    the plant state ``x`` left the ball of radius ``bound``, else ``COMPLETED`` (go on)."""
    if not np.all(np.isfinite(w)):
        return ExitStatus.NAN_VALUE
    if np.linalg.norm(x) > bound:
        return ExitStatus.DIVERGED
    return ExitStatus.COMPLETED


def _clip(plant: Plant, u: np.ndarray) -> np.ndarray:
    clip = getattr(plant, "clip_input", None)
    return clip(u) if clip is not None else u


def simulate(*, plant: Plant, controller: Controller, x0: np.ndarray, t_final: float,
             dt: float = 1e-3, mode: str = "continuous", control_period: float | None = None,
             t0: float = 0.0, measure: Callable[[float, np.ndarray], np.ndarray] | None = None,
             divergence_bound: float = 1e6, record_every: int = 1) -> Run:
    """Simulate ``plant`` under ``controller`` from ``x0`` over ``[t0, t0 + t_final]``.

    Parameters
    ----------
    plant, controller
        See the module docstring; ``controller.reset(t0, x0)`` is called first.
    x0 : ndarray, shape (n_x,)
        Initial plant state.
    t_final : float
        Duration [s].
    dt : float
        Integrator step [s] (RK4, fixed).
    mode : {"continuous", "sampled"}
        The closed loop to simulate (module docstring).
    control_period : float, optional
        Sampled mode only: the controller's tick [s], a multiple of ``dt``; default ``dt``.
    measure : callable, optional
        ``measure(t, x) -> x_measured`` fed to the controller in sampled mode (noise, delay).
    divergence_bound : float
        Stop with ``ExitStatus.DIVERGED`` when ``|x|`` exceeds it.
    record_every : int
        Record one sample every this many steps.

    Returns
    -------
    Run
    """
    if mode not in ("continuous", "sampled"):
        raise ValueError(f"mode must be 'continuous' or 'sampled', got {mode!r}")
    if not (dt > 0 and np.isfinite(dt)):
        raise ValueError(f"dt must be a positive number of seconds, got {dt}")
    x = np.array(x0, dtype=float)
    if x.shape != (plant.n_x,):
        raise ValueError(f"x0 must have shape ({plant.n_x},), got {x.shape}")
    n_steps = int(round(t_final / dt))
    controller.reset(t0, x)
    n_x = plant.n_x

    ts, xs, us, xis, errs, flags = [], [], [], [], [], []
    status, message = ExitStatus.COMPLETED, ""

    def record(t, x, xi, ev, u):
        ts.append(t)
        xs.append(x.copy())
        us.append(np.array(u, dtype=float))
        xis.append(np.array(xi, dtype=float))
        errs.append(np.array(ev.error, dtype=float))
        flags.append(dict(ev.status))

    try:
        if mode == "continuous":
            xi = controller.xi.copy()

            def f(t, w):
                xs_, xi_ = w[:n_x], w[n_x:]
                ev = controller.evaluate(t, xs_, xi_)
                u = _clip(plant, ev.u)
                return np.concatenate([plant.dynamics(t, xs_, u), ev.xi_dot])

            w = np.concatenate([x, xi])
            for k in range(n_steps + 1):
                t = t0 + k * dt
                x, xi = w[:n_x], w[n_x:]
                if k % record_every == 0 or k == n_steps:
                    ev = controller.evaluate(t, x, xi)
                    record(t, x, xi, ev, _clip(plant, ev.u))
                    if not (np.all(np.isfinite(w)) and np.all(np.isfinite(ev.u))):
                        status = ExitStatus.NAN_VALUE
                        break
                if k == n_steps:
                    break
                w = rk4_step(f, t, w, dt)
                status = _health(w, w[:n_x], divergence_bound)
                if status is not ExitStatus.COMPLETED:
                    break
        else:
            period = dt if control_period is None else control_period
            ratio = int(round(period / dt))
            if ratio < 1 or abs(ratio * dt - period) > 1e-9 * max(period, 1.0):
                raise ValueError(f"control_period {period} must be a multiple of dt {dt}")
            u = np.zeros(getattr(plant, "n_u", 0))
            ev = None
            step = held_input_stepper(plant)
            for k in range(n_steps + 1):
                t = t0 + k * dt
                if k % ratio == 0:
                    xm = measure(t, x) if measure is not None else x
                    ev = controller.update(t, xm)
                    u = _clip(plant, ev.u)
                    if not np.all(np.isfinite(u)):
                        record(t, x, controller.xi, ev, u)
                        status = ExitStatus.NAN_VALUE
                        break
                if k % record_every == 0 or k == n_steps:
                    record(t, x, controller.xi, ev, u)
                if k == n_steps:
                    break
                x = step(t, x, u, dt)
                status = _health(x, x, divergence_bound)
                if status is not ExitStatus.COMPLETED:
                    break
    except (ArithmeticError, ValueError, np.linalg.LinAlgError) as exc:
        status, message = ExitStatus.CONTROLLER_ERROR, f"{type(exc).__name__}: {exc}"

    def stack(rows, width):
        return np.array(rows, dtype=float) if rows else np.zeros((0, width))

    return Run(t=np.array(ts), x=stack(xs, n_x), u=stack(us, 0), xi=stack(xis, 0),
               error=stack(errs, 0), status=status, message=message or status.value
               if status is not ExitStatus.COMPLETED else "", flags=flags)


def linear_error_prediction(A: np.ndarray, z0: np.ndarray, t: np.ndarray) -> np.ndarray:
    """``z(t) = expm(A (t − t[0])) z0`` at each time of ``t``, shape ``(len(t), len(z0))``.

    Uses the eigen-decomposition-free ``scipy.linalg.expm`` on a fixed step where ``t`` is uniform.
    """
    from scipy.linalg import expm

    t = np.asarray(t, dtype=float)
    z0 = np.asarray(z0, dtype=float)
    out = np.empty((t.size, z0.size))
    if t.size == 0:
        return out
    steps = np.diff(t)
    uniform = t.size > 2 and np.allclose(steps, steps[0], rtol=1e-9, atol=1e-12)
    if uniform:
        Phi = expm(A * steps[0])
        z = z0.copy()
        # Re-anchor periodically to keep round-off from accumulating over long horizons.
        for k in range(t.size):
            if k % 500 == 0:
                z = expm(A * (t[k] - t[0])) @ z0
            out[k] = z
            z = Phi @ z
    else:
        for k, tk in enumerate(t):
            out[k] = expm(A * (tk - t[0])) @ z0
    return out
