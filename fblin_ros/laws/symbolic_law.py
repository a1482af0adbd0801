"""The law derived from any model file, as a :class:`Controller` (lecture section 3).

For each output ``y_i`` of relative degree ``γ_i`` the derived law ``u = G⁻¹(x)(v − b(x))`` gives
``y_i^{(γ_i)} = v_i`` (3.2, errata 3); the tracking input is

    v_i = y_{d,i}^{(γ_i)} − Σ_{k<γ_i} k_{i,k} (y_i^{(k)} − y_{d,i}^{(k)}),      y_i^{(k)} = L_f^k h_i(x)

so the error ``z = (e_1, ė_1, …, e_1^{(γ_1−1)}, e_2, …)`` (output-major: the order of ``Φ``'s ``z``)
obeys ``ż = A z`` with ``A`` block-diagonal in companion form. When the derivation used a dynamic
extension (integrators on inputs, lecture 2.2), the chain states are the compensator ``ξ``: the
plant input ``u_j`` of an extended input is ``ξ_{j,0}`` and ``ξ̇`` shifts the chain, its last entry
being the law's output — the unicycle's (45)–(46) and the planar UAV's (56) in general form.

Singularity: where ``|det G(x)| ≤ singular_tol`` the law is not evaluated; the command is NaN and
``status["singular"]`` is set, so a sim stops with ``ExitStatus.NAN_VALUE`` and a node refuses to
publish it, rather than dividing by (nearly) zero.
"""
from __future__ import annotations

import math
from collections.abc import Sequence

import numpy as np
from scipy.linalg import block_diag

from fblin_ros.laws.controller import Controller, Evaluation
from fblin_ros.laws.gains import ChainGains, GainError, companion_matrix
from fblin_ros.laws.hold import HoldConfig
from fblin_ros.symbolic.derive import CompiledDerivation, Derivation, equilibrium_input
from fblin_ros.symbolic.plant import ModelPlant

#: Default closed-loop poles [1/s] of a chain of order γ: the first γ of these.
DEFAULT_POLES = (-2.0, -2.5, -3.0, -3.5, -4.0, -4.5, -5.0, -5.5)
#: the safe commands of :meth:`SymbolicController.safe_command` (the first is the default)
SAFE_MODES = ("zero", "equilibrium")


def output_gains(gamma: Sequence[int], *, poles=None, k=None,
                 names: Sequence[str] = ()) -> tuple[ChainGains, ...]:
    """One Hurwitz-checked :class:`ChainGains` (shape (1, γ_i)) per output.

    Parameters
    ----------
    gamma : sequence of int
        Relative degree of each output.
    poles : sequence, optional
        Closed-loop poles [1/s]: one list of γ poles for every output (when all γ_i are equal) or
        one list per output. Default: the first γ_i of :data:`DEFAULT_POLES`.
    k : sequence, optional
        Coefficients ``k_{i,0..γ_i−1}`` (``k_0`` multiplies the error, units 1/s^{γ−k}): one list
        for every output (all γ_i equal) or one per output. Exclusive with ``poles``.

    Raises
    ------
    GainError
        A wrong count or a non-Hurwitz chain (naming the output).
    """
    gamma = [int(g) for g in gamma]
    p = len(gamma)
    names = tuple(names) or tuple(f"output {i}" for i in range(p))
    if poles is not None and k is not None:
        raise GainError("give either closed-loop poles or gains k, not both")

    def per_output(values, what):
        rows = list(values)
        if rows and all(np.ndim(r) == 0 for r in rows):
            if len(set(gamma)) != 1 or len(rows) != gamma[0]:
                raise GainError(f"{what}: a flat list applies only when every output has the same "
                                f"relative degree and has that many entries; relative degrees are "
                                f"{tuple(gamma)}, got {len(rows)} values — give one list per output")
            rows = [rows] * p
        if len(rows) != p:
            raise GainError(f"{what}: expected one list per output ({p}), got {len(rows)}")
        for i, (r, g) in enumerate(zip(rows, gamma)):
            if len(r) != g:
                raise GainError(f"{what} for {names[i]}: relative degree {g} needs {g} values, "
                                f"got {len(r)}")
        return rows

    if k is not None:
        rows = per_output(k, "gains k")
        return tuple(ChainGains(np.array([r], float), (names[i],)) for i, r in enumerate(rows))
    rows = per_output(poles, "poles") if poles is not None else [DEFAULT_POLES[:g] for g in gamma]
    return tuple(ChainGains.from_poles(list(r), 1, (names[i],)) for i, r in enumerate(rows))


class SymbolicController(Controller):
    """Tracking with the law of a :class:`~fblin_ros.symbolic.derive.Derivation`.

    Parameters
    ----------
    derivation : Derivation
        From :func:`fblin_ros.symbolic.derive`; compiled here unless ``compiled`` is given.
    reference
        A Reference with ``dim = p`` outputs and ``order ≥ max γ_i``; evaluated at the stamp ``t``.
    gains : sequence of ChainGains, optional
        From :func:`output_gains`; default poles :data:`DEFAULT_POLES`.
    xi0 : sequence of float, optional
        Initial compensator (dynamic extension only), in the order of the extended states; default
        from the reference at ``t0`` (:meth:`initial_compensator`).
    singular_tol : float
        ``|det G| ≤ singular_tol`` counts as singular (module docstring).
    u_min, u_max : sequence of float, optional
        Input limits [input units]; a clipped command sets ``status["saturated"]`` (the loop is then
        not linear).
    hold : HoldConfig or str
        The command held between states in a sampled loop (:mod:`fblin_ros.laws.hold`); the
        prediction integrates the model's ``f + g u`` (the original model, before any extension)
        and the compensator with the law.
    """

    def __init__(self, derivation: Derivation, reference, gains: Sequence[ChainGains] | None = None,
                 *, compiled: CompiledDerivation | None = None, xi0: Sequence[float] | None = None,
                 singular_tol: float = 1e-9, u_min: Sequence[float] | None = None,
                 u_max: Sequence[float] | None = None,
                 hold: HoldConfig | str = HoldConfig()) -> None:
        d = derivation
        orig = d.original
        self.derivation = d
        self.n_x = orig.n
        self.n_u = orig.m
        self.n_xi = d.model.n - orig.n
        super().__init__()
        self.compiled = compiled or d.compile()
        self.gamma = d.gamma
        self.p = len(self.gamma)
        self.output_names = d.model.output_names
        # dynamic extension bookkeeping: chain start index in ξ and length, per original input
        self._chain: list[tuple[int, int] | None] = []
        start = 0
        ext = dict(d.extension or {})
        for name in orig.input_names:
            kk = int(ext.get(name, 0))
            self._chain.append((start, kk) if kk else None)
            start += kk
        if not (math.isfinite(singular_tol) and singular_tol >= 0):
            raise ValueError(f"singular_tol must be a finite number >= 0, got {singular_tol}")
        self.singular_tol = float(singular_tol)
        if xi0 is not None:
            xi0 = np.asarray(xi0, float).ravel()
            if xi0.shape != (self.n_xi,):
                raise ValueError(f"xi0 needs {self.n_xi} values (the compensator states "
                                 f"{', '.join(d.model.state_names[orig.n:])}), got {xi0.size}")
        self._xi0 = xi0
        self.u_min = self._limit(u_min, -np.inf, "u_min")
        self.u_max = self._limit(u_max, np.inf, "u_max")
        if np.any(self.u_min > self.u_max):
            raise ValueError(f"u_min {self.u_min.tolist()} exceeds u_max {self.u_max.tolist()}")
        self._limited = bool(np.isfinite(self.u_min).any() or np.isfinite(self.u_max).any())
        self._bounds = list(zip(self.u_min.tolist(), self.u_max.tolist()))
        self._track = self.compiled.tracking.fn
        self._rows = max(self.gamma) + 1
        #: ``u*`` holding the model's equilibrium ``x*``: ``f(x*) + g(x*) u* = 0`` (least squares)
        self.equilibrium_input = equilibrium_input(orig)
        self.set_reference(reference)
        self.set_gains(gains if gains is not None else output_gains(self.gamma,
                                                                     names=self.output_names))
        self.configure_hold(hold)

    def prediction_model(self):
        """``ẋ = f(x) + g(x) u`` of the model the law was derived from (before any extension;
        the law clips ``u`` itself)."""
        return ModelPlant(self.derivation.original)

    def _limit(self, value, default: float, name: str) -> np.ndarray:
        if value is None:
            return np.full(self.n_u, default)
        arr = np.broadcast_to(np.asarray(value, float), (self.n_u,)).copy() if np.ndim(value) == 0 \
            else np.asarray(value, float).ravel()
        if arr.shape != (self.n_u,) or np.any(np.isnan(arr)):
            raise ValueError(f"{name} needs {self.n_u} numbers (one per input), got {value!r}")
        return arr

    # -- configuration -----------------------------------------------------------------------
    def set_gains(self, gains: Sequence[ChainGains]) -> None:
        """New per-output chain gains (validated against the relative degrees)."""
        gains = tuple(gains)
        if len(gains) != self.p:
            raise GainError(f"need gains for {self.p} outputs, got {len(gains)}")
        for i, (gn, g) in enumerate(zip(gains, self.gamma)):
            if gn.k.shape != (1, g):
                raise GainError(f"gains for {self.output_names[i]} must have {g} coefficients "
                                f"(relative degree {g}), got shape {gn.k.shape}")
        self.gains = gains
        self._k_flat = [float(v) for gn in gains for v in gn.k[0]]
        self._A = block_diag(*[companion_matrix(gn.k[0]) for gn in gains])

    def set_reference(self, reference) -> None:
        """Track ``reference`` (``dim = p``, ``order ≥ max γ``) from the next evaluation on; else
        ``ValueError`` and the current reference stays."""
        dim = getattr(reference, "dim", None)
        order = getattr(reference, "order", None)
        if dim != self.p:
            raise ValueError(f"the reference has dimension {dim}, the model {self.p} outputs "
                             f"({', '.join(self.output_names)})")
        if order is None or order < max(self.gamma):
            raise ValueError(f"the reference must provide derivatives up to order "
                             f"{max(self.gamma)} (the largest relative degree), it has {order}")
        self.reference = reference

    @property
    def closed_loop_matrix(self) -> np.ndarray:
        """``A`` of ``ż = A z``, ``z`` output-major (module docstring), shape (ρ, ρ)."""
        return self._A

    def safe_command(self, mode: str = "zero") -> np.ndarray:
        """The command for a bad or stale state or a singular ``G`` [input units], shape (m,):
        ``zero`` or ``equilibrium`` (:attr:`equilibrium_input`, the ``u*`` holding ``x*``)."""
        if mode not in SAFE_MODES:
            raise ValueError(f"safe mode must be one of {list(SAFE_MODES)}, got {mode!r}")
        return np.zeros(self.n_u) if mode == "zero" else self.equilibrium_input.copy()

    def initial_compensator(self, t0: float, x0: np.ndarray) -> np.ndarray:
        """``ξ(t0)``: ``xi0`` if given, else the ``ξ`` that puts the output derivatives on the
        reference at ``t0`` (least squares of ``z(x0, ξ) − z_d(t0)``, the feedforward of
        docs/architecture.md:
        for the unicycle the reference speed along the heading), else the equilibrium input —
        whichever of the last two keeps ``G`` non-singular."""
        if self._xi0 is not None:
            return self._xi0.copy()
        eq = np.asarray(self.derivation.model.equilibrium[self.n_x:], float)
        if not self.n_xi:
            return eq.copy()
        from scipy.optimize import least_squares

        x = np.asarray(x0, float).tolist()
        zd = self._ref_vector(self.reference.derivatives(t0))
        outputs = self.compiled.outputs.fn

        def residual(xi):
            return np.array(outputs(x + xi.tolist())) - zd

        start = eq + 1e-3  # off an exactly singular equilibrium input (ξ* = 0)
        try:
            fit = least_squares(residual, start, method="lm" if len(zd) >= self.n_xi else "trf")
            cand = fit.x
        except (ValueError, ArithmeticError):
            cand = eq
        det = self.compiled.det_G.fn
        for xi in (cand, eq):
            try:
                if abs(det(x + xi.tolist())[0]) > max(self.singular_tol, 1e-6):
                    return np.array(xi, float)
            except ZeroDivisionError:
                continue
        return np.array(cand, float)

    # -- the law ----------------------------------------------------------------------------
    def evaluate(self, t: float, x: np.ndarray, xi: np.ndarray) -> Evaluation:
        # plain floats throughout: the generated law is a few hundred nanoseconds of float
        # arithmetic, numpy's per-call cost would be most of the cycle
        xs = x.tolist() if type(x) is np.ndarray else np.asarray(x, float).tolist()
        if self.n_xi:
            xs = xs + (xi.tolist() if type(xi) is np.ndarray else np.asarray(xi, float).tolist())
        ref = self.reference.derivatives(t)
        try:
            out = self._track(xs, ref[: self._rows].ravel().tolist(), self._k_flat)
            det = out[-1]
        except ZeroDivisionError:  # det G exactly 0 (Python floats raise instead of giving inf)
            out, det = None, 0.0
        singular = not (abs(det) > self.singular_tol)
        nu = self.n_u
        if out is None:
            w = (math.nan,) * nu
            err = np.array(self.compiled.outputs.fn(xs)) - self._ref_vector(ref)
        else:
            w = (math.nan,) * nu if singular else out[:nu]
            err = np.array(out[nu:-1])
        u = [0.0] * nu
        xi_dot = [0.0] * self.n_xi
        for j, ch in enumerate(self._chain):
            if ch is None:
                u[j] = w[j]
            else:
                s, kk = ch
                u[j] = xs[self.n_x + s]
                for q in range(kk - 1):
                    xi_dot[s + q] = xs[self.n_x + s + q + 1]
                xi_dot[s + kk - 1] = w[j]
        saturated = False
        if self._limited:
            for j, (lo, hi) in enumerate(self._bounds):
                uj = u[j]
                if uj < lo:
                    u[j], saturated = lo, True
                elif uj > hi:
                    u[j], saturated = hi, True
                elif uj != uj:  # NaN (a singular law): flagged, as numpy's clip compared it
                    saturated = True
        return Evaluation(u=np.array(u), xi_dot=np.array(xi_dot), error=err, reference=ref,
                          status={"singular": singular, "det_G": float(det),
                                  "saturated": saturated})

    def _ref_vector(self, ref: np.ndarray) -> np.ndarray:
        return np.array([ref[j, i] for i, g in enumerate(self.gamma) for j in range(g)])
