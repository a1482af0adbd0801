"""A mobile base's velocity response identified from a bag: ``τ_v, τ_w`` and the speed scales.

The model is :class:`~fblin_ros.plants.unicycle_base.LaggedUnicycle`'s: ``v̇ = (κ u − v)/τ`` per
channel, ``u`` the commanded speed (``cmd_vel``), ``v`` the reported one (the odometry's twist in
``base_link``). With the command held over each odometry interval ``Δt`` (a sampled loop) it is
exact in discrete time::

    v_{k+1} − v_k = β (κ u_k − v_k),   β = 1 − exp(−Δt/τ)

A linear least-squares fit of ``(p1, p2)`` in ``Δv = p1 u_k + p2 v_k`` (``β = −p2``,
``κ = p1/β``, ``τ = −Δt/ln(1 − β)``; intervals at a known acceleration limit left out) is the
first guess; noise on the measured ``v_k`` biases it, so the answer is the output-error fit: the
model's response to the recorded commands (its acceleration clipped at the known limit) against
the measured speed, in least squares over ``(τ, κ, v_0)``. ``u_k`` is the last command received
(log time) before the end of the interval, after ``t_k``.
"""
from __future__ import annotations

import math
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from fblin_ros.bag import cdr
from fblin_ros.bag.reader import BagError, BagReader

TWIST_TYPES = ("geometry_msgs/msg/Twist", "geometry_msgs/msg/TwistStamped")


class BaseIdentificationError(ValueError):
    """The bag or the data do not determine the base's response; the message says why."""


@dataclass(frozen=True)
class ChannelFit:
    """One channel's fit: ``tau`` [s], ``scale`` (κ), the fit's relative ``residual`` (RMS of
    ``Δv`` unexplained / RMS of ``Δv``) and the number of ``samples`` used."""

    tau: float
    scale: float
    residual: float
    samples: int


@dataclass(frozen=True)
class BaseFit:
    """``linear`` (``cmd_vel.linear.x`` → ``twist.linear.x``) and ``angular`` (``angular.z``)."""

    linear: ChannelFit
    angular: ChannelFit
    period: float

    def describe(self) -> str:
        lin, ang = self.linear, self.angular
        return (f"tau_v = {lin.tau:.4g} s (speed scale {lin.scale:.4f}, residual "
                f"{lin.residual:.2g}, {lin.samples} samples); tau_w = {ang.tau:.4g} s (turn "
                f"scale {ang.scale:.4f}, residual {ang.residual:.2g}, {ang.samples} samples); "
                f"odometry period {self.period * 1e3:.3g} ms")


def _equation_error(dt, v, u, period, max_accel):
    """The first guess: least squares on ``Δv = p1 u_k + p2 v_k`` (biased by noise on ``v``)."""
    dv = np.diff(v)
    keep = (np.abs(dt - period) <= 0.25 * period) & np.isfinite(u[:-1]) & np.isfinite(dv)
    if math.isfinite(max_accel):
        keep &= np.abs(dv) / period < 0.98 * max_accel
    X = np.column_stack([u[:-1][keep], v[:-1][keep]])
    y = dv[keep]
    if y.size < 10 or not np.any(y) or np.linalg.cond(X.T @ X) > 1e10:
        return None
    (p1, p2), *_ = np.linalg.lstsq(X, y, rcond=None)
    beta = -float(p2)
    return (beta, float(p1) / beta) if 0.0 < beta < 1.0 else None


def _response(tau, kappa, v0, dt, u, max_accel):
    """The model's speed at every stamp under the held commands, accelerations clipped."""
    out = np.empty(dt.size + 1)
    out[0] = v = v0
    decay = np.exp(-dt / tau)
    bound = max_accel * dt
    for k in range(dt.size):
        step = (1.0 - decay[k]) * (kappa * u[k] - v)
        v += min(max(step, -bound[k]), bound[k])
        out[k + 1] = v
    return out


def fit_channel(t: np.ndarray, measured: np.ndarray, commanded: np.ndarray, *,
                max_accel: float = math.inf, name: str = "channel") -> ChannelFit:
    """Fit ``τ, κ`` of one channel from the measured speed at stamps ``t`` [s] and the command
    ``commanded[k]`` held over ``(t_k, t_{k+1}]`` (module docstring): the output error of the
    model's response (its acceleration clipped at ``max_accel``) in least squares over
    ``(τ, κ, v_0)``, from the equation-error fit. Noise on the measured speed does not bias
    it (it would bias the equation error, whose regressor is the measured ``v_k``)."""
    from scipy.optimize import least_squares

    t = np.asarray(t, dtype=float)
    v = np.asarray(measured, dtype=float)
    u = np.asarray(commanded, dtype=float)
    if t.size < 12:
        raise BaseIdentificationError(f"{name}: {t.size} odometry samples; record a run")
    dt = np.diff(t)
    period = float(np.median(dt))
    u = u.copy()
    for k in range(u.size):  # an interval without a command of its own keeps the last one
        if not np.isfinite(u[k]):
            u[k] = u[k - 1] if k else 0.0
    guess = _equation_error(dt, v, u, period, max_accel)
    if guess is None or not np.any(np.diff(u)) or np.std(v) == 0.0:
        raise BaseIdentificationError(
            f"{name}: the commands do not excite the response (the command and the speed "
            "constant, or moving together): record a run whose command changes (steps, or a "
            "tracking run from rest)")
    beta, kappa = guess
    tau0 = -period / math.log1p(-beta)

    def residual(p):
        return _response(p[0], p[1], p[2], dt, u, max_accel) - v

    sol = least_squares(residual, [tau0, kappa, v[0]], x_scale=[tau0, 1.0, 0.1],
                        bounds=([1e-4, 0.2, -np.inf], [100.0, 5.0, np.inf]))
    tau, kappa = float(sol.x[0]), float(sol.x[1])
    scale = float(np.sqrt(np.mean((v - v.mean()) ** 2)))
    return ChannelFit(tau=tau, scale=kappa,
                      residual=float(np.sqrt(np.mean(sol.fun**2))) / scale,
                      samples=int(v.size))


def base_samples(path: str | Path, *, odom: str = "/odom", cmd_vel: str = "/cmd_vel"):
    """``(t, v, w, v_cmd, w_cmd)`` arrays from a bag: the odometry's stamps [s] and twist, and
    for each stamp the command received after it and before the next one (NaN if none)."""
    try:
        reader = BagReader(path)
    except (BagError, FileNotFoundError, OSError) as exc:
        raise BaseIdentificationError(f"cannot read the bag {path}: {exc}") from None
    for topic in (odom, cmd_vel):
        if topic not in reader.topics:
            raise BaseIdentificationError(
                f"the bag {path} has no topic {topic} (topics: {sorted(reader.topics)}): "
                "identification needs the odometry (with its twist) and the commands")
    stamped = reader.topics[cmd_vel].type.endswith("TwistStamped")
    t_odom, twist_odom, t_cmd, cmds = [], [], [], []
    for m in reader.messages([odom, cmd_vel], decode=False):
        if m.topic == odom:
            stamp, _pose, tw = cdr.odometry(m.data)
            t_odom.append(m.log_time)
            twist_odom.append((stamp * 1e-9, tw[0], tw[5]))
        else:
            tw = cdr.stamped_six(m.data)[1] if stamped else cdr.twist(m.data)
            t_cmd.append(m.log_time)
            cmds.append((tw[0], tw[5]))
    if len(t_odom) < 4 or not t_cmd:
        raise BaseIdentificationError(f"the bag {path} holds {len(t_odom)} odometry and "
                                      f"{len(t_cmd)} command messages; record a run")
    order = np.argsort(np.array([s for s, *_ in twist_odom]), kind="stable")
    log_odom = np.array(t_odom)[order]
    odo = np.array(twist_odom)[order]
    t_cmd_arr = np.array(t_cmd)
    cmds_arr = np.array(cmds)
    # the command of interval k: the last received before the odometry k + 1 arrived
    idx = np.searchsorted(t_cmd_arr, np.append(log_odom[1:], np.inf), side="left") - 1
    after = idx >= 0
    after &= t_cmd_arr[np.clip(idx, 0, None)] >= log_odom
    held = np.full((odo.shape[0], 2), np.nan)
    held[after] = cmds_arr[idx[after]]
    if np.any(np.abs(odo[:, 1:]).max(axis=0) == 0.0):
        raise BaseIdentificationError(
            f"the odometry on {odom} reports no twist (all zero on a channel): the response "
            "cannot be identified without the measured speed")
    return odo[:, 0], odo[:, 1], odo[:, 2], held[:, 0], held[:, 1]


def fit_base_time_constants(bag: str | Path, *, odom: str = "/odom", cmd_vel: str = "/cmd_vel",
                            max_accel: float = math.inf,
                            max_angular_accel: float = math.inf) -> BaseFit:
    """``τ_v, τ_w`` (and the speed scales) of the base in the bag at ``bag`` (module docstring);
    :class:`BaseIdentificationError` when the bag or its data do not determine them."""
    t, v, w, v_cmd, w_cmd = base_samples(bag, odom=odom, cmd_vel=cmd_vel)
    lin = fit_channel(t, v, v_cmd, max_accel=max_accel, name="linear.x")
    ang = fit_channel(t, w, w_cmd, max_accel=max_angular_accel, name="angular.z")
    return BaseFit(lin, ang, float(np.median(np.diff(t))))


# -- command line: python -m fblin_ros.bag.base_identify BAG ------------------------------------
def add_arguments(parser) -> None:
    """The options of the base identification (for a ``fblin identify`` dispatch too)."""
    parser.add_argument("bag", help="the run directory (or .mcap) with /odom and /cmd_vel")
    parser.add_argument("--odom", default="/odom", help="the Odometry topic (default /odom)")
    parser.add_argument("--cmd-vel", default="/cmd_vel",
                        help="the Twist or TwistStamped command topic (default /cmd_vel)")
    parser.add_argument("--max-accel", type=float, default=math.inf,
                        help="the base's linear.x.max_acceleration [m/s²] (default none)")
    parser.add_argument("--max-angular-accel", type=float, default=math.inf,
                        help="the base's angular.z.max_acceleration [rad/s²] (default none)")
    parser.add_argument("-o", "--output", metavar="FILE",
                        help="write the unicycle_controller base.* parameters found (YAML)")


def main(args) -> int:
    """Print the fit; exit status 2 (nothing written) when the bag does not determine it."""
    try:
        fit = fit_base_time_constants(args.bag, odom=args.odom, cmd_vel=args.cmd_vel,
                                      max_accel=args.max_accel,
                                      max_angular_accel=args.max_angular_accel)
    except BaseIdentificationError as exc:
        print(f"base identification: {exc}\nnothing was written.")
        return 2
    print(fit.describe())
    if args.output:
        import yaml

        section = {"unicycle_controller": {"ros__parameters": {"base": {
            "tau_v": round(fit.linear.tau, 6), "tau_w": round(fit.angular.tau, 6)}}}}
        Path(args.output).write_text(yaml.safe_dump(section, sort_keys=False))
        print(f"wrote {args.output}")
    return 0


if __name__ == "__main__":  # pragma: no cover - exercised through the test's subprocess
    import argparse
    import sys

    _parser = argparse.ArgumentParser(prog="python -m fblin_ros.bag.base_identify",
                                      description="a mobile base's tau_v, tau_w from a bag")
    add_arguments(_parser)
    sys.exit(main(_parser.parse_args()))
