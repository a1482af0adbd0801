"""Functions annihilated by the input distribution: ``L_{g_j} η = 0`` for every input (3.3).

The internal coordinates ``η`` of the normal form solve the first-order linear PDEs
``∂η/∂x · g_j(x) = 0``, j = 1..m. Their solutions are the functions constant on the integral
manifolds of ``Δ = span{g_1, …, g_m}``, and by Frobenius' theorem ``n − m`` independent ones exist
near a point where ``Δ`` has rank m **iff ``Δ`` is involutive** (``[g_i, g_j] ∈ Δ``). If it is
not, no function annihilated by ``Δ`` completes the outputs' ``z`` to coordinates — no ``η`` with
``L_g η = 0`` exists, the internal dynamics depend on ``u`` — and :func:`check_involutive` says
which bracket leaves ``Δ``.

The solutions are constructed by straightening out ``Δ`` (the proof of Frobenius' theorem, by the
method of characteristics):

1. choose m rows ``K`` of ``g`` with ``g_K(x*)`` invertible and normalize ``g̃ = g g_K⁻¹``: the
   field ``g̃_j`` is ``∂/∂x_{k_j} + Σ_{i∉K} a_ij(x) ∂/∂x_i``. For an involutive ``Δ`` these fields
   commute (a bracket has zero ``K`` rows and lies in ``Δ``, so it is zero);
2. the characteristics of ``g̃_j`` are ``dx_i/dσ = a_ij(x)``, ``σ = x_{k_j}``: integrated in closed
   form one state at a time (a quadrature when ``a_ij`` does not involve ``x_i``, an integrating
   factor when it is linear in ``x_i``, sympy's ``dsolve`` otherwise);
3. ``η_i(x)`` (i ∉ K) is the ``x_i`` at which the integral manifold through ``x`` meets the slice
   ``x_K = x_K*``: the flows of ``g̃_m, …, g̃_1`` composed, each run back to ``x_{k_j} = x*_{k_j}``.

Every result is checked (``L_{g_j} η ≡ 0`` at random points) before it is used.
"""
from __future__ import annotations

import itertools
import time
from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np
import sympy

_TOL = 1e-9


def lie_bracket(a: sympy.MatrixBase, b: sympy.MatrixBase,
                states: Sequence[sympy.Symbol]) -> sympy.ImmutableMatrix:
    """``[a, b] = ∂b/∂x · a − ∂a/∂x · b``, shape (n, 1)."""
    xs = sympy.Matrix(states)
    a, b = sympy.Matrix(a), sympy.Matrix(b)
    return sympy.ImmutableMatrix(b.jacobian(xs) * a - a.jacobian(xs) * b)


@dataclass(frozen=True)
class Involutivity:
    """Whether ``Δ = span{g_1..g_m}`` is involutive, generically.

    Attributes
    ----------
    involutive : bool
    rank : int
        Generic rank of ``g``.
    pair : tuple of int or None
        Input indices ``(i, j)`` of the first bracket ``[g_i, g_j] ∉ Δ`` (None when involutive).
    bracket : sympy.ImmutableMatrix or None
        That bracket.
    """

    involutive: bool
    rank: int
    pair: tuple[int, int] | None = None
    bracket: sympy.ImmutableMatrix | None = None


def check_involutive(g: sympy.MatrixBase, states: Sequence[sympy.Symbol], zt,
                     simplify=lambda e: e) -> Involutivity:
    """Frobenius' condition for the columns of ``g``: every ``[g_i, g_j]`` in their span.

    ``zt`` is a :class:`~fblin_ros.symbolic.derive.ZeroTester` (generic rank at random points).
    """
    g = sympy.Matrix(g)
    m = g.shape[1]
    r = zt.rank(g)
    for i, j in itertools.combinations(range(m), 2):
        br = lie_bracket(g[:, i], g[:, j], states)
        br = sympy.ImmutableMatrix([simplify(e) for e in br])
        if all(zt.is_zero(e) for e in br):
            continue
        if zt.rank(g.row_join(sympy.Matrix(br))) > r:
            return Involutivity(False, r, (i, j), br)
    return Involutivity(True, r)


class CharacteristicsError(ValueError):
    """The characteristics could not be integrated in closed form (the message says which)."""


def _pivot_rows(g: sympy.Matrix, point: dict, m: int) -> tuple[int, ...]:
    """m rows with ``g_K(point)`` invertible, preferring rows of constant entries."""
    n = g.shape[0]
    g_num = np.array(g.xreplace(point).evalf(), dtype=float)

    def cost(rows):
        return sum(0 if not g[i, j].free_symbols else 1 for i in rows for j in range(m))

    best = None
    for rows in sorted(itertools.combinations(range(n), m), key=cost):
        sub = g_num[list(rows), :]
        scale = max(1.0, np.abs(sub).max()) if np.all(np.isfinite(sub)) else np.inf
        if np.isfinite(scale) and abs(np.linalg.det(sub)) > _TOL * scale:
            best = rows
            break
    if best is None:
        raise CharacteristicsError("the input vector fields are linearly dependent at the "
                                   "point: Δ does not have rank m there")
    return tuple(best)


def _integral(expr, tau, lo, hi, deadline: float):
    if time.monotonic() > deadline:
        raise CharacteristicsError("out of time")
    if not expr.has(tau):
        return expr * (hi - lo)
    res = sympy.integrate(expr, (tau, lo, hi))
    if res.has(sympy.Integral) or res.has(sympy.Piecewise):
        raise CharacteristicsError(f"∫ {expr} d{tau} has no closed form sympy finds")
    _elementary(res, f"∫ {expr} d{tau}")
    return res


def _elementary(expr, what: str) -> None:
    """Refuse a closed form that needs a function a model cannot use (``erf``, ``Si``, ``LambertW``):
    ``η`` must stay in the model language (generated code, the JSON reader)."""
    from fblin_ros.symbolic.parse import FUNCTIONS

    allowed = {type(f(sympy.Symbol("t"))) if f is not sympy.atan2 else sympy.atan2
               for f in FUNCTIONS.values() if f is not sympy.sqrt}
    extra = sorted({type(a).__name__ for a in expr.atoms(sympy.Function)
                    if type(a) not in allowed})
    if extra:
        raise CharacteristicsError(f"{what} needs {', '.join(extra)}, which a model expression "
                                   "cannot use")


def _flow_back(a: dict, k: sympy.Symbol, c, others: Sequence[sympy.Symbol], canon,
               deadline: float) -> dict:
    """The map ``x ↦ (point where the characteristic of ∂/∂k + Σ a_i ∂/∂x_i through x reaches
    k = c)``, for the states in ``others`` (each a function of x)."""
    sigma = sympy.Dummy("sigma", real=True)
    tau = sympy.Dummy("tau", real=True)
    # dependency order: x_i's rate may involve states solved before it
    deps = {i: (a[i].free_symbols & set(others)) - {i} for i in others}
    order: list[sympy.Symbol] = []
    pending = list(others)
    while pending:
        ready = [i for i in pending if deps[i] <= set(order)]
        if not ready:
            raise CharacteristicsError(
                f"the characteristics of the field along {k} couple "
                f"{', '.join(map(str, pending))} in a cycle (no closed form sought)")
        order.extend(ready)
        pending = [i for i in pending if i not in ready]
    X: dict = {}  # X_i(σ), the characteristic through x, as a function of σ
    for i in order:
        rate = a[i].xreplace({k: sigma, **X})
        if time.monotonic() > deadline:
            raise CharacteristicsError("out of time")
        if i not in rate.free_symbols:
            Xi = i + _integral(rate.xreplace({sigma: tau}), tau, k, sigma, deadline)
        else:
            alpha = sympy.diff(rate, i)
            beta = canon(rate - alpha * i)
            if i not in alpha.free_symbols and i not in beta.free_symbols:
                A = _integral(alpha.xreplace({sigma: tau}), tau, k, sigma, deadline)
                At = A.xreplace({sigma: tau})
                inner = (_integral(canon(beta.xreplace({sigma: tau}) * sympy.exp(-At)), tau, k,
                                   sigma, deadline) if not beta == 0 else 0)
                Xi = sympy.exp(A) * (i + inner)
            else:
                Xi = _dsolve(rate, i, sigma, k, deadline)
        X[i] = Xi
    return {i: canon(X[i].xreplace({sigma: c})) for i in others}


def _dsolve(rate, i, sigma, k, deadline):
    y = sympy.Function("y")
    if time.monotonic() > deadline:
        raise CharacteristicsError("out of time")
    try:
        sol = sympy.dsolve(sympy.Eq(y(sigma).diff(sigma), rate.xreplace({i: y(sigma)})), y(sigma),
                           ics={y(k): i})
    except (NotImplementedError, ValueError, TypeError) as exc:
        raise CharacteristicsError(f"d{i}/d{k} = {rate} is not solved by sympy's dsolve "
                                   f"({type(exc).__name__})") from None
    if isinstance(sol, list) or not isinstance(sol, sympy.Eq) or sol.rhs.has(y):
        raise CharacteristicsError(f"d{i}/d{k} = {rate} has no explicit solution")
    _elementary(sol.rhs, f"the solution of d{i}/d{k} = {rate}")
    return sol.rhs


def annihilators(g: sympy.MatrixBase, states: Sequence[sympy.Symbol], point: Sequence[float],
                 parameters: dict, zt, canon=lambda e: e,
                 budget_s: float = 10.0) -> tuple[tuple[sympy.Expr, ...], str]:
    """``n − m`` independent functions ``η`` with ``L_{g_j} η = 0`` for all j, by straightening
    out ``Δ = span g`` (module docstring), and a sentence saying how.

    ``point`` is ``x*`` (the slice ``x_K = x_K*`` goes through it); ``parameters`` the numeric
    values used only to choose the pivot rows. ``Δ`` must be involutive (:func:`check_involutive`).

    Raises
    ------
    CharacteristicsError
        When a characteristic has no closed form sympy finds, within ``budget_s`` seconds.
    """
    deadline = time.monotonic() + budget_s
    g = sympy.Matrix(g)
    n, m = g.shape
    xs = list(states)
    num = {p: sympy.Float(v) for p, v in parameters.items()}
    at = dict(num)
    at.update({s: sympy.Float(v) for s, v in zip(xs, point)})
    try:
        K = _pivot_rows(g.xreplace(num), at, m)
    except CharacteristicsError:
        # rank drops at x*: straighten out around a generic point instead
        K = _pivot_rows(g.xreplace(num), zt.points[0], m)
    gK = g.extract(list(K), list(range(m)))
    gt = g * (gK.inv() if m > 1 else sympy.Matrix([[1 / gK[0, 0]]]))
    gt = sympy.Matrix(n, m, [canon(e) for e in gt])
    others = [xs[i] for i in range(n) if i not in K]
    P = {x: x for x in xs}  # the current point, as functions of x
    for j in reversed(range(m)):
        k = xs[K[j]]
        c = sympy.nsimplify(point[K[j]], [sympy.pi], tolerance=1e-12, rational=True) \
            if point[K[j]] != 0 else sympy.Integer(0)
        a = {xs[i]: gt[i, j] for i in range(n) if i not in K}
        step = _flow_back(a, k, c, others, canon, deadline)
        flow = {x: step.get(x, x) for x in xs}
        flow[k] = c
        P = {x: canon(flow[x].xreplace(P)) for x in xs}
    eta = tuple(P[x] for x in others)
    for e in eta:
        for j in range(m):
            lg = sum(sympy.diff(e, x) * g[i, j] for i, x in enumerate(xs))
            if not zt.is_zero(lg):
                raise CharacteristicsError(f"the straightened coordinate {e} fails L_g η = 0 "
                                           "(the fields do not commute: Δ is not involutive?)")
    along = ", ".join(str(xs[i]) for i in K)
    return eta, (f"found: by the method of characteristics, the input distribution straightened "
                 f"out along {along} (η = the other states where the integral manifold through x "
                 f"meets {along} = {', '.join(f'{point[i]:g}' for i in K)})")
