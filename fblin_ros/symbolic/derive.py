"""Input–output feedback linearization of a control-affine model (lecture section 3).

For ``ẋ = f(x) + g(x) u``, ``y = h(x)`` this module computes

* Lie derivatives ``L_f h = ∂h·f`` and ``L_g L_f^k h`` (3.1);
* the relative degree ``γ_i`` of each output, generically (``L_g L_f^k h_i ≡ 0`` for
  ``k < γ_i − 1``) and at ``x*`` (Definition 1: ``L_g L_f^{γ−1} h(x*) ≠ 0``; MIMO: ``G(x*)``
  non-singular, 3.2);
* the decoupling matrix ``G(x)`` (rows ``L_g L_f^{γ_i−1} h_i``), its determinant and, where sympy
  can solve ``det G = 0``, where it is singular;
* the linearizing law ``u = G⁻¹(x)(v − [L_f^{γ_i} h_i]_i)`` (errata 3; SISO:
  ``u = (v − L_f^γ h)/(L_g L_f^{γ−1} h)``), giving ``y_i^{(γ_i)} = v_i``;
* the normal form ``Φ(x) = (z, η)`` (3.3, Definition 2) with ``L_g η = 0`` and full-rank ``∂Φ``
  (``η`` checked when given; otherwise a fast candidate search, then Frobenius' condition on
  ``span{g_j}`` and the straightening-out of that distribution by characteristics,
  :mod:`fblin_ros.symbolic.frobenius`), ``Φ⁻¹`` by elimination (affine steps, polynomial roots),
  the internal dynamics ``η̇ = w(z, η)``, the zero dynamics ``η̇ = w(z*, η)`` and the
  minimum-phase verdict (Definition 3) from the eigenvalues of its linearization at
  ``η* = η(x*)``;
* when ``G`` is singular everywhere, a dynamic extension (integrators on inputs, as the lecture
  does for the unicycle (45)–(46) and the planar UAV (56)), the extended relative degree, and an
  operating point ``ξ*`` where the extended ``G`` is regular (:func:`_operating_point`).

Zero tests ("``≡ 0``") evaluate an expression at random points to 30 digits with the parameter
values substituted (:func:`fblin_ros.symbolic.numeric.evaluate`, over the expression's DAG); an
expression is zero when it vanishes at all of them, and only a value in the band between clearly
zero and clearly not is confirmed exactly. Ranks are numeric too. Expressions stay as computed
(shared subexpressions, unexpanded) unless they are small: :func:`canon` ``cancel``s only up to
:data:`CANON_TERMS` expanded terms, so no large expression is cancelled on the way to a number.
"""
from __future__ import annotations

import dataclasses
import functools
import itertools
import math
import random
import threading
import time
from collections.abc import Mapping, Sequence
from dataclasses import dataclass, field
from types import MappingProxyType

import numpy as np
import sympy
from sympy.matrices.utilities import dotprodsimp

from fblin_ros.symbolic.codegen import Compiled, compile_exprs
from fblin_ros.symbolic.frobenius import (CharacteristicsError, Involutivity, annihilators,
                                          check_involutive)
from fblin_ros.symbolic.model import Model
from fblin_ros.symbolic.numeric import NotNumeric, dag_size, evaluate, expanded_terms
from fblin_ros.symbolic.parse import ModelError

_DIGITS = 30
_ZERO_TOL = 1e-18
_NONZERO_TOL = 1e-10  # |e| above this at a sample point: not zero, no exact check needed
#: the largest expression :func:`canon` cancels, in terms once expanded
#: (:func:`numeric.expanded_terms`); larger ones are kept as computed (``cancel`` costs seconds
#: there, and only numbers are needed of them)
CANON_TERMS = 2000
_EIG_TOL = 1e-9
SOLVE_TIMEOUT = 3.0  # [s] for solving det G = 0 in the report


class SingularDecoupling(ModelError):
    """``G(x)`` is singular everywhere: no static feedback linearizes these outputs."""

    def __init__(self, message: str, gamma: tuple[int, ...], G: sympy.ImmutableMatrix):
        super().__init__(message)
        self.gamma = gamma
        self.G = G


# ------------------------------------------------------------------------------------------------
# Lie derivatives and zero tests
# ------------------------------------------------------------------------------------------------
def lie_derivative(h: sympy.Expr, vector_field: sympy.MatrixBase,
                   states: Sequence[sympy.Symbol]) -> sympy.Expr:
    """``L_v h = ∂h/∂x · v(x)`` (3.1), a scalar expression."""
    return sympy.Add(*[sympy.diff(h, x) * vector_field[i] for i, x in enumerate(states)])


def _is_sin_power(x) -> bool:
    return (x.is_Pow and isinstance(x.base, sympy.sin) and x.exp.is_Integer and x.exp >= 2)


def _sin_powers_to_cos(e: sympy.Expr) -> sympy.Expr:
    """``sin(a)^k -> sin(a)^(k mod 2) (1 − cos(a)²)^(k div 2)``: with sine degree ≤ 1, polynomials in
    sin and cos have one form, so ``cancel`` sees identities like ``m11 m22 − m12² = det M``."""
    return e.replace(_is_sin_power, lambda x: sympy.sin(x.base.args[0]) ** (int(x.exp) % 2)
                     * (1 - sympy.cos(x.base.args[0]) ** 2) ** (int(x.exp) // 2))


def canon(e: sympy.Expr) -> sympy.Expr:
    """The working form of ``e``: sine powers rewritten (:func:`_sin_powers_to_cos`), then
    ``cancel`` (one fraction of expanded polynomials, trig calls as generators). Keeping every
    small intermediate result in this form lets cancellations such as ``adj(M⁻¹)/det(M⁻¹) = M``
    happen; an expression of more than :data:`CANON_TERMS` expanded terms is returned as it is."""
    e = sympy.sympify(e)
    if e.is_Number or e.is_Symbol or expanded_terms(e, CANON_TERMS) > CANON_TERMS:
        return e
    try:
        for _ in range(3):  # expansion can create new sine powers (sin·sin): repeat to a fixpoint
            c = sympy.cancel(_sin_powers_to_cos(e))
            if c == e:
                break
            e = c
    except (sympy.PolynomialError, TypeError, ValueError):  # pragma: no cover
        pass
    return e


@functools.lru_cache(maxsize=512)
def display(e: sympy.Expr, max_ops: int = 40) -> sympy.Expr:
    """A readable equal form of ``e`` for the report: ``simplify`` when small (trig simplification
    costs seconds on larger expressions), else common factors pulled out; beyond
    :data:`DISPLAY_NODES` distinct nodes, ``e`` itself."""
    e = sympy.sympify(e)
    if e.is_Number or e.is_Symbol or dag_size(e, DISPLAY_NODES) > DISPLAY_NODES:
        return e
    ops = sympy.count_ops(e)
    # trigsimp costs seconds on a 40-operation entry of M⁻¹, and simplify as long on a 15-operation
    # atan2: with trig calls, simplify only the smallest expressions; inverse trig, never
    trig = e.has(sympy.sin, sympy.cos, sympy.tan)
    inverse = e.has(sympy.atan2, sympy.atan, sympy.asin, sympy.acos)
    s = (sympy.simplify(e) if not inverse and ops <= (max_ops // 2 if trig else max_ops)
         else sympy.factor_terms(e))
    return s if sympy.count_ops(s) <= ops else e


#: :func:`display` simplifies expressions up to this many distinct nodes; larger ones are shown as
#: they are (the report shortens them, :mod:`fblin_ros.symbolic.report`)
DISPLAY_NODES = 400


class ZeroTester:
    """Decides ``e ≡ 0`` by evaluation at random points (30 digits, parameters substituted).

    The points are ``x* + U(−1, 1)`` per state, drawn once with a fixed seed, so results are
    reproducible; expressions singular at a point (division by zero there) skip that point.
    """

    def __init__(self, model: Model, n_points: int = 6, seed: int = 7):
        rng = random.Random(seed)
        params = {k: sympy.Float(v, _DIGITS) for k, v in model.parameters.items()}
        self.points = []
        for _ in range(n_points):
            pt = dict(params)
            for s, c in zip(model.states, model.equilibrium):
                pt[s] = sympy.Float(c + rng.uniform(-1.0, 1.0), _DIGITS)
            self.points.append(pt)
        self.parameters = params

        self._memos: list[dict] = [{} for _ in self.points]

    def _at_points(self, exprs: Sequence[sympy.Expr]) -> list[list[complex]]:
        """``exprs`` at each sample point where all are finite (one memo per point, kept: the
        chain's shared subexpressions are computed once per point for the whole derivation)."""
        out = []
        for k, (pt, memo) in enumerate(zip(self.points, self._memos)):
            try:
                try:
                    vals = evaluate(exprs, pt, memo)
                except NotNumeric:
                    # symbols beyond x and the parameters (the normal form's z, η, the law's v):
                    # identically zero means zero for every value of them too, so draw them
                    extra = set().union(*(sympy.sympify(e).free_symbols for e in exprs)) - set(pt)
                    for sym in sorted(extra, key=str):
                        rng = random.Random(f"{sym.name}/{k}")
                        pt[sym] = sympy.Float(rng.uniform(-1.0, 1.0), _DIGITS)
                    vals = evaluate(exprs, pt, memo)
            except (TypeError, ValueError, ZeroDivisionError, OverflowError, NotNumeric):
                continue
            if all(np.isfinite(v.real) and np.isfinite(v.imag) for v in vals):
                out.append(vals)
        return out

    def values(self, e: sympy.Expr) -> list[complex]:
        return [vals[0] for vals in self._at_points([sympy.sympify(e)])]

    def is_zero(self, e: sympy.Expr) -> bool:
        """``e ≡ 0``: zero at every sample point (30 digits). Values in the band between
        :data:`_ZERO_TOL` and :data:`_NONZERO_TOL` are confirmed exactly (``simplify``)."""
        e = sympy.sympify(e)
        if e.is_zero is True:
            return True
        if e.is_Number:
            return False
        vals = self.values(e)
        if not vals:
            return sympy.simplify(e.xreplace(self.parameters)) == 0
        worst = max(abs(v) for v in vals)
        if worst < _ZERO_TOL:
            return True
        if worst > _NONZERO_TOL:
            return False
        return sympy.simplify(canon(e.xreplace(self.parameters))) == 0

    def rank(self, M: sympy.MatrixBase) -> int:
        """Generic rank: the largest numeric rank over the sample points."""
        M = sympy.Matrix(M)
        best = 0
        for vals in self._at_points(list(M)):
            A = np.array(vals, dtype=complex).reshape(M.shape)
            best = max(best, int(np.linalg.matrix_rank(A, tol=1e-9 * max(1.0, np.abs(A).max()))))
        return best


def _point(model: Model, point: Sequence[float]) -> dict:
    subs = {k: sympy.Float(v, _DIGITS) for k, v in model.parameters.items()}
    subs.update({s: sympy.Float(v, _DIGITS) for s, v in zip(model.states, point)})
    return subs


def _one_at(e, subs: dict, memo: dict) -> complex:
    try:
        return evaluate([e], subs, memo)[0]
    except (TypeError, ValueError, ZeroDivisionError, OverflowError, NotNumeric):
        return complex(np.nan)


def _at(e, model: Model, point: Sequence[float]) -> complex:
    return _one_at(sympy.sympify(e), _point(model, point), {})


def _matrix_at(M, model: Model, point: Sequence[float]) -> np.ndarray:
    """``M`` at ``point`` (entries that cannot be evaluated there: nan), one memo for all."""
    M = sympy.Matrix(M)
    subs, memo = _point(model, point), {}
    out = np.array([[_one_at(M[i, j], subs, memo) for j in range(M.shape[1])]
                    for i in range(M.shape[0])], dtype=complex)
    return out.real if np.all(np.abs(out.imag) < 1e-12) else out


# ------------------------------------------------------------------------------------------------
# Results
# ------------------------------------------------------------------------------------------------
@dataclass(frozen=True)
class OutputDegree:
    """Relative degree of one output ``y_i = h_i(x)``.

    Attributes
    ----------
    name : str
    gamma : int
        Generic relative degree: ``L_g L_f^k h_i ≡ 0`` for ``k < γ − 1``, ``L_g L_f^{γ−1} h_i ≢ 0``.
    lf : tuple of sympy.Expr, length γ + 1
        ``L_f^k h_i`` for ``k = 0..γ``.
    lglf : tuple of sympy.ImmutableMatrix (1×m), length γ
        ``[L_{g_j} L_f^k h_i]_j`` for ``k = 0..γ−1`` (all zero but the last).
    at_point : ndarray, shape (m,)
        ``L_g L_f^{γ−1} h_i(x*)``.
    """

    name: str
    gamma: int
    lf: tuple[sympy.Expr, ...]
    lglf: tuple[sympy.ImmutableMatrix, ...]
    at_point: np.ndarray

    @property
    def strict_at_point(self) -> bool:
        """Definition 1 at ``x*``: the coefficient row does not vanish there."""
        return bool(np.any(np.abs(self.at_point) > _EIG_TOL))


@dataclass(frozen=True)
class NormalForm:
    """``Φ(x) = (z, η)`` and the internal / zero dynamics (3.3, Definitions 2–3).

    Attributes
    ----------
    z : tuple of sympy.Expr, length ρ = Σ γ_i
        ``(h_1, L_f h_1, …, L_f^{γ_1−1} h_1, h_2, …)``.
    eta : tuple of sympy.Expr or None, length n − ρ
        Internal coordinates with ``L_g η ≡ 0`` (None when none were found or the given ones fail).
    eta_source : str
        ``"none needed"``, ``"given"``, ``"found: ..."`` or ``"not found"``.
    problem : str
        Why ``eta`` is missing or was rejected ("" when fine).
    jacobian : sympy.ImmutableMatrix, shape (n, n)
        ``∂Φ/∂x`` (or of ``z`` alone when ``eta`` is None).
    rank_generic, rank_at_point : int
        Rank of ``∂Φ`` at random points and at ``x*``.
    z_symbols, eta_symbols : tuple of sympy.Symbol
        Names of the new coordinates.
    inverse : tuple of sympy.Expr or None
        ``x = Φ⁻¹(z, η)`` where found by elimination.
    internal : tuple of sympy.Expr or None
        ``w(z, η) = L_f η ∘ Φ⁻¹`` (inputs drop out since ``L_g η = 0``).
    zero_dynamics : tuple of sympy.Expr or None
        ``w(z*, η)`` with ``z* = z(x*)`` (``= 0`` when ``h(x*) = 0``).
    linearization : ndarray, shape (n − ρ, n − ρ), or None
        ``∂w/∂η`` at ``(z*, η*)``, from ``∂(L_f η)/∂x · (∂Φ/∂x)⁻¹`` at ``x*``.
    eigenvalues : ndarray or None
    verdict : str
        ``"minimum phase"``, ``"non-minimum phase"``, ``"inconclusive: ..."``,
        ``"not minimum phase, but stable: ..."`` (zero dynamics ``η̇ = 0``),
        ``"minimum phase (no internal dynamics)"`` or ``"not computed: ..."``.
    distribution : str
        Frobenius' condition on ``Δ = span{g_j}``: involutive, or which bracket leaves ``Δ``.
    involutive : bool or None
    """

    z: tuple[sympy.Expr, ...]
    eta: tuple[sympy.Expr, ...] | None
    eta_source: str
    problem: str
    jacobian: sympy.ImmutableMatrix
    rank_generic: int
    rank_at_point: int
    z_symbols: tuple[sympy.Symbol, ...]
    eta_symbols: tuple[sympy.Symbol, ...]
    inverse: tuple[sympy.Expr, ...] | None
    internal: tuple[sympy.Expr, ...] | None
    zero_dynamics: tuple[sympy.Expr, ...] | None
    linearization: np.ndarray | None
    eigenvalues: np.ndarray | None
    verdict: str
    distribution: str = ""
    involutive: bool | None = None

    @property
    def phi(self) -> tuple[sympy.Expr, ...]:
        return self.z + (self.eta or ())

    @property
    def minimum_phase(self) -> bool | None:
        if self.verdict.startswith("minimum phase"):
            return True
        if self.verdict.startswith(("non-minimum phase", "not minimum phase")):
            return False
        return None


@dataclass(frozen=True)
class Derivation:
    """Everything :func:`derive` finds for one model (see the module docstring).

    Attributes
    ----------
    model : Model
        The model that was linearized (the extended one after a dynamic extension).
    original : Model
        The model as given.
    extension : mapping input name -> number of integrators, or None
    original_gamma : tuple of int or None
        The original outputs' relative degree when a dynamic extension was applied.
    original_singular : bool
        Whether the model as given had a decoupling matrix singular everywhere.
    outputs : tuple of OutputDegree
    G : sympy.ImmutableMatrix, shape (p, p)
        Decoupling matrix, rows ``L_g L_f^{γ_i − 1} h_i``.
    b : sympy.ImmutableMatrix, shape (p, 1)
        ``[L_f^{γ_i} h_i]_i``.
    det_G : sympy.Expr
    singular_where : str
        Where ``det G = 0`` (solved where sympy can, and when :func:`derive` was asked to), as
        text.
    v : tuple of sympy.Symbol
        The virtual inputs ``v_i = y_i^{(γ_i)}``.
    law : sympy.ImmutableMatrix, shape (m, 1)
        ``u(x, v) = G⁻¹(v − b)``.
    G_at_point : ndarray, shape (p, p)
    equilibrium_input : ndarray, shape (m,)
        ``u*`` with ``f(x*) + g(x*) u* = 0`` (least squares); ``equilibrium_residual`` its residual.
    normal_form : NormalForm
    warnings : tuple of str
    original_singular : bool
    operating_point : str
        With a dynamic extension: which ``ξ*`` the point ``x*`` has and why (the equilibrium
        input, the user's, or one chosen where ``G`` is regular); "" without one.
    """

    model: Model
    original: Model
    extension: Mapping[str, int] | None
    original_gamma: tuple[int, ...] | None
    outputs: tuple[OutputDegree, ...]
    G: sympy.ImmutableMatrix
    b: sympy.ImmutableMatrix
    det_G: sympy.Expr
    singular_where: str
    v: tuple[sympy.Symbol, ...]
    law: sympy.ImmutableMatrix
    G_at_point: np.ndarray
    equilibrium_input: np.ndarray
    equilibrium_residual: float
    normal_form: NormalForm
    warnings: tuple[str, ...] = field(default=())
    original_singular: bool = False
    operating_point: str = ""

    @property
    def gamma(self) -> tuple[int, ...]:
        """Vector relative degree ``(γ_1, …, γ_p)``."""
        return tuple(o.gamma for o in self.outputs)

    @property
    def rho(self) -> int:
        """Total relative degree ``ρ = Σ γ_i``."""
        return sum(self.gamma)

    @property
    def strict_at_point(self) -> bool:
        """Relative degree well defined at ``x*``: ``G(x*)`` non-singular."""
        G = self.G_at_point
        return bool(np.all(np.isfinite(G)) and abs(np.linalg.det(G)) > _EIG_TOL)

    def compile(self) -> CompiledDerivation:
        """Generate the fast callables (:class:`CompiledDerivation`)."""
        return CompiledDerivation.from_derivation(self)


# ------------------------------------------------------------------------------------------------
# Relative degree, decoupling matrix, law
# ------------------------------------------------------------------------------------------------
def output_degree(model: Model, i: int, zt: ZeroTester) -> OutputDegree:
    """Relative degree of output ``i`` (Definition 1; each output separately, 3.2)."""
    h = model.h[i]
    name = model.output_names[i]
    lf = [h]
    lglf = []
    g_cols = [model.g[:, j] for j in range(model.m)]
    for k in range(model.n):
        row = sympy.ImmutableMatrix(
            [[canon(lie_derivative(lf[k], gj, model.states)) for gj in g_cols]])
        zero = [zt.is_zero(e) for e in row]
        if all(zero):
            lglf.append(sympy.ImmutableMatrix.zeros(1, model.m))
            lf.append(canon(lie_derivative(lf[k], model.f, model.states)))
            continue
        row = sympy.ImmutableMatrix([[0 if z else e for e, z in zip(row, zero)]])
        lglf.append(row)
        lf.append(canon(lie_derivative(lf[k], model.f, model.states)))
        at = _matrix_at(row, model, model.equilibrium).ravel()
        return OutputDegree(name=name, gamma=k + 1, lf=tuple(lf), lglf=tuple(lglf), at_point=at)
    raise ModelError(f"output {name} = {h} has no finite relative degree: L_g L_f^k h ≡ 0 for "
                     f"k = 0, …, {model.n - 1}, so no input ever reaches it")


#: ``Derivation.singular_where`` of a derivation that did not solve ``det G = 0`` on request
SINGULAR_NOT_SOLVED = "where det G = 0 (not solved: derive(solve_singular=False))"


def _solve_singular(det: sympy.Expr, model: Model, zt: ZeroTester, solve: bool = True) -> str:
    """Where ``det G = 0``, as text. ``solve=False`` answers only what needs no solve (``det G``
    free of ``x``) and starts no thread."""
    if not det.free_symbols & set(model.states):
        return "nowhere (det G does not depend on x)" if not zt.is_zero(det) else "everywhere"
    if not solve:
        return SINGULAR_NOT_SOLVED
    if dag_size(det, 60) > 60:
        return "where det G = 0 (not solved: expression too large)"
    box: dict = {}

    num, den = sympy.fraction(sympy.together(det))

    def work():
        # det G = N/D vanishes where N does and D does not: solving N alone is a third of the time
        try:
            sols = sympy.solve(num, [s for s in model.states if s in num.free_symbols], dict=True)
            box["sols"] = [s for s in sols if den == 1 or sympy.simplify(den.xreplace(s)) != 0]
        except Exception as exc:  # sympy raises NotImplementedError and many others here
            box["error"] = exc

    # sympy.solve has no time limit; a daemon thread is abandoned if it takes too long
    worker = threading.Thread(target=work, daemon=True)
    worker.start()
    worker.join(SOLVE_TIMEOUT)
    if "sols" not in box:
        why = "sympy could not solve it" if "error" in box else (
            f"not solved within {SOLVE_TIMEOUT:g} s")
        return f"where det G = 0 ({why})"
    sols = box["sols"]
    sols = [s for s in sols if all(v.is_real is not False for v in s.values())]
    if not sols:
        return "nowhere on the real state space (det G = 0 has no real solution)"
    parts = [", ".join(f"{k} = {v}" for k, v in s.items()) for s in sols]
    return "where " + " or ".join(parts)


def _decouple(model: Model, zt: ZeroTester):
    outs = tuple(output_degree(model, i, zt) for i in range(model.p))
    gamma = tuple(o.gamma for o in outs)
    G = sympy.ImmutableMatrix([list(o.lglf[-1]) for o in outs])
    b = sympy.ImmutableMatrix([o.lf[-1] for o in outs])
    with dotprodsimp(False):  # no simplification inside the products: canon decides what to cancel
        det = canon(G.det(method="berkowitz"))
    if zt.is_zero(det):
        r = zt.rank(G)
        raise SingularDecoupling(
            f"the decoupling matrix G(x) of relative degree {gamma} is singular everywhere "
            f"(rank {r} < {model.p}), so no static feedback linearizes these outputs", gamma, G)
    return outs, G, b, det


def _law(G: sympy.ImmutableMatrix, b: sympy.ImmutableMatrix, det: sympy.Expr,
         v: Sequence[sympy.Symbol]) -> sympy.ImmutableMatrix:
    """``u = G⁻¹(v − b)`` with ``G⁻¹ = adj(G)/det G`` (singular exactly where ``det G = 0``)."""
    rhs = sympy.Matrix(v) - sympy.Matrix(b)
    if G.shape == (1, 1):
        return sympy.ImmutableMatrix([canon(rhs[0] / G[0, 0])])
    with dotprodsimp(False):
        adj = sympy.Matrix(G).adjugate(method="berkowitz")
        return sympy.ImmutableMatrix([canon(e / det) for e in adj * rhs])


# ------------------------------------------------------------------------------------------------
# Normal form
# ------------------------------------------------------------------------------------------------
def _lg_zero(model: Model, eta: sympy.Expr, zt: ZeroTester) -> list[int]:
    """Indices of input columns ``g_j`` with ``L_{g_j} η ≢ 0``."""
    return [j for j in range(model.m)
            if not zt.is_zero(lie_derivative(eta, model.g[:, j], model.states))]


def _eta_candidates(model: Model):
    """``x_i``, ``x_i ± x_j`` and, with one input, the "momenta" ``g_b x_a − g_a x_b``.

    For a single input whose rows ``a, b`` of ``g`` do not depend on ``x_a, x_b``,
    ``η = N`` with ``N/D = g_b x_a − g_a x_b`` has ``∂η/∂x_a g_a + ∂η/∂x_b g_b = 0``: for a
    mechanical system ``ẋ = (q̇, M⁻¹(Bu − h − φ))`` it is the momentum ``(M q̇)`` of the passive
    joint (the acrobot's ``m11 q̇1 + m12 q̇2``). Every candidate is checked (``L_g η ≡ 0``)."""
    xs = model.states
    yield from ((x, f"{x}") for x in xs)
    for a, b in itertools.combinations(xs, 2):
        yield a + b, f"{a} + {b}"
        yield a - b, f"{a} − {b}"
    if model.m == 1:
        g = model.g[:, 0]
        rows = [i for i in range(model.n) if g[i] != 0]
        for i, j in itertools.combinations(rows, 2):
            a, b = xs[i], xs[j]
            if {a, b} & (g[i].free_symbols | g[j].free_symbols):
                continue
            num, _den = sympy.fraction(sympy.together(canon(g[j] * a - g[i] * b)))
            yield canon(sympy.expand(num)), f"momentum of rows {a}, {b}"


def _full_row_rank(A: np.ndarray) -> bool:
    if not np.all(np.isfinite(A)):
        return False
    return int(np.linalg.matrix_rank(A, tol=1e-9 * max(1.0, np.abs(A).max()))) == A.shape[0]


def _complete(model: Model, rows: sympy.Matrix, etas, need: int, zt: ZeroTester):
    """``need`` of ``etas`` (in order, greedily) that keep ``∂(z, η)`` of full row rank, or None.

    Preferred: η regular at ``x*`` too (``∂Φ(x*)`` of full rank, Definition 2 at the point the
    verdict is computed at), e.g. the quadrotor's ``qw`` rather than ``qx``, whose gradient at
    hover repeats that of the ``y``-chain's ``ÿ ∝ −qw qx``. Where the candidates give no such
    set, the first set of full rank generically."""
    xs = model.states
    star = _matrix_at(rows, model, model.equilibrium) if rows.shape[0] else np.zeros((0, model.n))
    generic: list = []
    g_rows = rows
    regular: list = []
    r_rows, r_star = rows, star
    for eta in etas:
        grad = sympy.Matrix([[sympy.diff(eta, x) for x in xs]])
        if len(generic) < need:
            trial = g_rows.col_join(grad)
            if zt.rank(trial) == trial.shape[0]:
                g_rows = trial
                generic.append(eta)
        trial = r_rows.col_join(grad)
        trial_star = np.vstack([r_star, _matrix_at(grad, model, model.equilibrium)])
        if _full_row_rank(trial_star) and zt.rank(trial) == trial.shape[0]:
            r_rows, r_star = trial, trial_star
            regular.append(eta)
            if len(regular) == need:
                return tuple(regular)
    return tuple(generic) if len(generic) == need else None


def input_distribution(model: Model, zt: ZeroTester) -> Involutivity:
    """Frobenius' condition on ``Δ = span{g_1, …, g_m}`` (:func:`frobenius.check_involutive`)."""
    if model.m == 1:
        return Involutivity(True, zt.rank(model.g))
    return check_involutive(model.g, model.states, zt, simplify=canon)


def describe_distribution(model: Model, inv: Involutivity) -> str:
    """One line on ``Δ = span g`` for the report."""
    if inv.involutive:
        return (f"involutive (rank {inv.rank}{'; one input: always' if model.m == 1 else ''}): "
                f"n − m = {model.n - model.m} independent η with L_g η = 0 exist (Frobenius)")
    i, j = inv.pair
    ui, uj = model.input_names[i], model.input_names[j]
    bracket = ", ".join(str(display(e)) for e in inv.bracket)
    return (f"not involutive: [g_{ui}, g_{uj}] = ({bracket}) is not in span{{g}}; by Frobenius "
            f"fewer than n − m = {model.n - model.m} independent functions have L_g η = 0, so "
            "no η with L_g η = 0 completes z (the internal dynamics depend on u)")


def _find_eta(model: Model, z: Sequence[sympy.Expr], need: int, zt: ZeroTester,
              inv: Involutivity | None = None, budget_s: float = 10.0):
    """``need`` functions ``η`` with ``L_g η ≡ 0`` completing ``∂z`` to full rank, and how they were
    found (or None and why not).

    Fast first tries: for a constant ``g`` the left null space; the candidates ``x_i``,
    ``x_i ± x_j`` and momenta (:func:`_eta_candidates`). Then the method: Frobenius' condition
    (a non-involutive ``Δ`` has no such η: said so) and the straightening-out of ``Δ`` by
    characteristics (:func:`frobenius.annihilators`)."""
    xs = sympy.Matrix(model.states)
    rows = sympy.Matrix(z).jacobian(xs) if z else sympy.zeros(0, model.n)
    inv = inv or input_distribution(model, zt)
    if not inv.involutive:
        ui, uj = (model.input_names[k] for k in inv.pair)
        return None, (f"no η exists: span{{g}} is not involutive ([g_{ui}, g_{uj}] ∉ span{{g}}), so "
                      "by Frobenius no η with L_g η = 0 completes z")
    g_const = not (model.g.free_symbols & set(model.states))
    tried = []
    if g_const:
        # η = c·x with cᵀ g = 0: the left null space of a constant g (3.3, Example 4).
        basis = sympy.Matrix(model.g).T.nullspace()
        etas = []
        for c in basis:
            c = c / max((abs(e) for e in c if e != 0), default=1) if all(e.is_number for e in c) \
                else c
            etas.append(canon((c.T * xs)[0]))
        found = _complete(model, rows, etas, need, zt)
        if found:
            return found, "found: linear, from the left null space of the constant g"
        tried.append("the left null space of the constant g")
    found = _complete(model, rows, (eta for eta, _label in _eta_candidates(model)
                                    if not _lg_zero(model, eta, zt)), need, zt)
    if found:
        return found, "found: candidate search over x_i, x_i ± x_j and momenta g_b x_a − g_a x_b"
    tried.append("the candidates x_i, x_i ± x_j and momenta g_b x_a − g_a x_b")
    try:
        etas, how = annihilators(model.g, model.states, model.equilibrium, dict(model.parameters),
                                 zt, canon=canon, budget_s=budget_s)
    except CharacteristicsError as exc:
        return None, (f"{' and '.join(tried)} gave none, and the characteristics of the input "
                      f"distribution were not integrated in closed form: {exc}")
    found = _complete(model, rows, etas, need, zt)
    if found:
        return found, how
    return None, (f"the {len(etas)} functions annihilated by the input distribution do not "
                  "complete ∂z to full rank")


def _affine_solution(eq: sympy.Expr, var: sympy.Symbol, zt: ZeroTester):
    c1 = sympy.diff(eq, var)
    if var in c1.free_symbols or zt.is_zero(c1):
        return None
    c0 = eq.xreplace({var: sympy.Integer(0)})
    return canon(-c0 / c1)


def _polynomial_solutions(eq: sympy.Expr, var: sympy.Symbol) -> list[sympy.Expr]:
    """The real-branch roots (no ``I`` in them) of ``eq = 0`` when ``eq`` is a polynomial of degree
    2–4 in ``var`` (closed-form radicals, ``sympy.roots``); [] otherwise."""
    num = sympy.fraction(sympy.together(eq))[0]
    try:
        poly = sympy.Poly(num, var)
    except sympy.PolynomialError:
        return []
    if not 2 <= poly.degree() <= 4 or any(var in c.free_symbols for c in poly.coeffs()):
        return []
    if any(c.has(sympy.sin, sympy.cos, sympy.exp, sympy.log) for c in poly.coeffs()) and \
            poly.degree() > 2:
        return []
    try:
        roots = sympy.roots(poly, multiple=True)
    except (NotImplementedError, sympy.PolynomialError):  # pragma: no cover
        return []
    return [r for r in roots if not r.has(sympy.I)]


def _eliminate(model: Model, phi: Sequence[sympy.Expr], new: Sequence[sympy.Symbol],
               targets: Sequence[sympy.Expr], zt: ZeroTester, budget_s: float = 3.0):
    """``x = Φ⁻¹(ζ)`` and ``targets`` written in the new coordinates ``ζ``, by elimination.

    Searches orders of the equations ``ζ_k = Φ_k(x)``: each step solves one equation for one
    state, affine in it (exact), or — where none is affine — a polynomial of degree 2–4 in it
    (its real-branch radicals, e.g. Cardano's formula for Example 4's cubic). An inverse that used
    a root is kept only if ``Φ⁻¹(Φ(x)) = x`` at the sample points (the right branch).

    Returns ``(inverse or None, targets_in_new or None)``.
    """
    xs = list(model.states)
    deadline = time.monotonic() + budget_s
    found_inv: list = [None]
    found_tgt: list = [None]
    seen: set = set()
    phi_num = [sympy.sympify(p) for p in phi]

    def rewrite(sub):
        out = []
        for t in targets:
            e = canon(sympy.sympify(t).xreplace(sub))
            if e.free_symbols & set(xs):
                return None
            out.append(e)
        return tuple(out)

    def valid(inverse) -> bool:
        for pt in zt.points[:3]:
            try:
                zeta = {s: sympy.Float(complex(p.xreplace(pt).evalf(_DIGITS)).real, _DIGITS)
                        for s, p in zip(new, phi_num)}
                zeta.update(zt.parameters)
                back = [complex(e.xreplace(zeta).evalf(_DIGITS)) for e in inverse]
            except (TypeError, ValueError, ZeroDivisionError):
                return False
            want = [complex(pt[x]) for x in xs]
            if not all(abs(b - w) < 1e-12 * (1 + abs(w)) for b, w in zip(back, want)):
                return False
        return True

    def dfs(eqs, sub, remaining, branch):
        if time.monotonic() > deadline or (found_inv[0] is not None and found_tgt[0] is not None):
            return
        key = (frozenset(remaining), branch)
        if key in seen:
            return
        seen.add(key)
        if found_tgt[0] is None and targets and not branch:
            found_tgt[0] = rewrite(sub)
        if not remaining:
            inverse = tuple(canon(sub[x]) if not branch else sub[x] for x in xs)
            if branch and not valid(inverse):
                return
            found_inv[0] = inverse
            if found_tgt[0] is None and targets:
                found_tgt[0] = rewrite(sub)
            return

        def step(ei, var, sol, tag):
            new_sub = {k: val.xreplace({var: sol}) for k, val in sub.items()}
            new_sub[var] = sol
            new_eqs = []
            for j, e in enumerate(eqs):
                if j == ei:
                    continue
                if time.monotonic() > deadline:  # the budget holds inside a step too
                    return
                new_eqs.append(canon(e.xreplace({var: sol})) if not tag else e.xreplace({var: sol}))
            dfs(new_eqs, new_sub, [r for r in remaining if r != var],
                branch + ((tag,) if tag else ()))

        affine_found = False
        for ei, eq in enumerate(eqs):
            for var in remaining:
                if var not in eq.free_symbols:
                    continue
                sol = _affine_solution(eq, var, zt)
                if sol is None:
                    continue
                affine_found = True
                step(ei, var, sol, None)
                if time.monotonic() > deadline:
                    return
        if affine_found or found_inv[0] is not None:
            return
        for ei, eq in enumerate(eqs):  # no affine step left: a polynomial root
            for var in remaining:
                if var not in eq.free_symbols:
                    continue
                for r, sol in enumerate(_polynomial_solutions(eq, var)):
                    step(ei, var, sol, (var.name, r))
                    if found_inv[0] is not None or time.monotonic() > deadline:
                        return

    eqs = [sympy.sympify(p) - s for p, s in zip(phi, new)]
    dfs(eqs, {}, xs, ())
    return found_inv[0], found_tgt[0]


#: ``NormalForm.verdict`` of a derivation asked for the law only
ZERO_DYNAMICS_SKIPPED = "not computed: derive(zero_dynamics=False) (the law only)"


#: seconds :func:`_eliminate` may search for ``Φ⁻¹`` (small models; beyond 8 states, a third:
#: closed-form inverses of large models are rare, and the verdict does not need one — it comes
#: from the linearization at ``x*`` and, when marginal, from points of ``z = z*``)
ELIMINATION_BUDGET_S = 3.0


def _elimination_budget(n: int, need: int) -> float:
    if not need:
        return 1.0
    return ELIMINATION_BUDGET_S if n <= 8 else ELIMINATION_BUDGET_S / 3


def _coordinate_names(model: Model, outputs: Sequence[OutputDegree]):
    taken = set(model.state_names) | set(model.input_names) | {p.name for p in model.parameters}
    if len(outputs) == 1:
        z_names = [f"z{k + 1}" for k in range(outputs[0].gamma)]
    else:
        z_names = [f"z{i + 1}_{k + 1}" for i, o in enumerate(outputs) for k in range(o.gamma)]
    z_syms = tuple(sympy.Symbol(_fresh(s, taken), real=True) for s in z_names)
    need = model.n - len(z_syms)
    eta_syms = tuple(sympy.Symbol(_fresh("eta" if need == 1 else f"eta{i + 1}", taken),
                                  real=True) for i in range(need))
    return z_syms, eta_syms


def _outputs_only(model: Model, outputs: Sequence[OutputDegree], zt: ZeroTester) -> NormalForm:
    """The ``z`` part of ``Φ`` only (what a controller needs): no η search, no elimination."""
    z = tuple(o.lf[k] for o in outputs for k in range(o.gamma))
    z_syms, eta_syms = _coordinate_names(model, outputs)
    J = sympy.ImmutableMatrix(sympy.Matrix(z).jacobian(sympy.Matrix(model.states)))
    return NormalForm(z=z, eta=None, eta_source="not searched", problem="", jacobian=J,
                      rank_generic=len(z), rank_at_point=len(z), z_symbols=z_syms,
                      eta_symbols=eta_syms, inverse=None, internal=None, zero_dynamics=None,
                      linearization=None, eigenvalues=None, verdict=ZERO_DYNAMICS_SKIPPED)


def normal_form(model: Model, outputs: Sequence[OutputDegree], zt: ZeroTester | None = None,
                eta: Sequence[sympy.Expr] | None = None) -> NormalForm:
    """``Φ(x) = (z, η)``, internal and zero dynamics, minimum-phase verdict (3.3, Def. 2–3).

    ``eta`` (or ``model.eta``) is checked when given: ``n − ρ`` functions with ``L_g η ≡ 0`` and
    full-rank ``∂Φ``. Otherwise it is searched for (:func:`_find_eta`).
    """
    zt = zt or ZeroTester(model)
    n = model.n
    z = tuple(o.lf[k] for o in outputs for k in range(o.gamma))
    z_syms, eta_syms = _coordinate_names(model, outputs)
    rho = len(z)
    need = n - rho
    given = eta if eta is not None else model.eta
    problem = ""
    # Frobenius' condition matters only when η are needed
    inv = input_distribution(model, zt) if need else Involutivity(True, model.m)
    if need == 0:
        eta_t, source = (), "none needed"
        if given is not None and len(given):
            problem = f"eta was given but ρ = n = {n}: there is no internal dynamics"
    elif given is not None:
        eta_t, source = tuple(sympy.sympify(e) for e in given), "given"
        if len(eta_t) != need:
            problem = f"{len(eta_t)} η given but n − ρ = {need} are needed"
            eta_t = None
        else:
            bad = [(i, _lg_zero(model, e, zt)) for i, e in enumerate(eta_t)]
            bad = [(i, js) for i, js in bad if js]
            if bad:
                problem = "; ".join(
                    f"L_g η{i + 1} ≢ 0 for input {', '.join(model.input_names[j] for j in js)}"
                    for i, js in bad)
                eta_t = None
    else:
        eta_t, source = _find_eta(model, z, need, zt, inv)
        if eta_t is None:
            problem, source = source, ("does not exist" if not inv.involutive else "not found")
    xs = sympy.Matrix(model.states)
    phi = list(z) + list(eta_t or ())
    J = sympy.ImmutableMatrix(sympy.Matrix(phi).jacobian(xs))
    rank_g = zt.rank(J)
    J_star = _matrix_at(J, model, model.equilibrium)
    rank_star = int(np.linalg.matrix_rank(J_star)) if np.all(np.isfinite(J_star)) else 0
    if eta_t is not None and rank_g < n and not problem:
        problem = f"∂Φ has rank {rank_g} < {n}: the η do not complete z to a diffeomorphism"
        eta_t = None if source == "given" else eta_t
    inverse = internal = zero = lin = eig = None
    verdict = ""
    if eta_t is None:
        verdict = ("not computed: no η with L_g η = 0 exists (the input distribution is not "
                   "involutive)" if not inv.involutive and need else "not computed: no valid η")
    else:
        lf_eta = [canon(lie_derivative(e, model.f, model.states)) for e in eta_t]
        inverse, internal = _eliminate(model, phi, z_syms + eta_syms, lf_eta, zt,
                                       budget_s=_elimination_budget(n, need))
        z_star = [_at(e, model, model.equilibrium).real for e in z]
        if internal is not None:
            zsub = {s: (sympy.Integer(0) if abs(v) < 1e-12 else sympy.Float(v))
                    for s, v in zip(z_syms, z_star)}
            zero = tuple(canon(e.xreplace(zsub)) for e in internal)
        f_star = _matrix_at(model.f, model, model.equilibrium).ravel()
        g_star = _matrix_at(model.g, model, model.equilibrium)
        if need == 0:
            verdict = "minimum phase (no internal dynamics: full-state linearization)"
        elif rank_star < n:
            verdict = (f"not computed: ∂Φ(x*) has rank {rank_star} < {n} at the equilibrium"
                       + _degenerate(J_star, z, eta_t, z_syms, eta_syms))
        else:
            u_star = np.linalg.lstsq(g_star, -f_star, rcond=None)[0]
            res = float(np.linalg.norm(f_star + g_star @ u_star))
            if res > 1e-9:
                verdict = ("not computed: x* is not an equilibrium (f(x*) + g(x*)u ≠ 0 for "
                           "every u)")
            else:
                dLf = _matrix_at(sympy.Matrix(lf_eta).jacobian(xs), model, model.equilibrium)
                full = np.linalg.solve(J_star.T, dLf.T).T  # ∂w/∂(z, η) = ∂(L_f η)/∂x · ∂Φ⁻¹
                lin = np.real_if_close(full[:, rho:])
                eig = np.linalg.eigvals(lin)
                if np.all(eig.real < -_EIG_TOL):
                    verdict = "minimum phase"
                elif np.any(eig.real > _EIG_TOL):
                    verdict = "non-minimum phase"
                else:
                    verdict = ("inconclusive: the zero dynamics' linearization has eigenvalues on "
                               "the imaginary axis")
                    still = _still_on_zero_manifold(model, z, z_star, lf_eta, zt)
                    if still:
                        names = ", ".join(f"{s} = {e}" for s, e in zip(eta_syms, eta_t))
                        verdict = (
                            "not minimum phase, but stable: the zero dynamics vanish (η̇ = "
                            f"w(z*, η) = 0 at {still} points of z = z* near x*), so every η is an "
                            f"equilibrium and {names} is conserved while y holds y*; Definition 3 "
                            "asks for asymptotic stability. A coordinate the outputs never move "
                            "is often a redundant state, such as a quaternion's norm, whose "
                            "constraint the model does not impose")
    return NormalForm(z=z, eta=eta_t, eta_source=source, problem=problem, jacobian=J,
                      rank_generic=rank_g, rank_at_point=rank_star, z_symbols=z_syms,
                      eta_symbols=eta_syms, inverse=inverse, internal=internal,
                      zero_dynamics=zero, linearization=lin, eigenvalues=eig, verdict=verdict,
                      distribution=describe_distribution(model, inv) if need else "",
                      involutive=inv.involutive if need else None)


def _degenerate(J_star: np.ndarray, z, eta, z_syms, eta_syms) -> str:
    """Which internal coordinate makes ``∂Φ(x*)`` singular, and what to change: the ``η_i`` whose
    gradient at ``x*`` lies in the span of the other rows', with the ``z`` rows it repeats."""
    if not np.all(np.isfinite(J_star)):
        return " (∂Φ is not finite there)"
    rho = len(z)

    def rank(A):
        return int(np.linalg.matrix_rank(A, tol=1e-9 * max(1.0, np.abs(A).max()))) if len(A) else 0

    full = rank(J_star)
    parts = []
    for i in range(len(eta)):
        others = np.delete(J_star, rho + i, axis=0)
        if rank(others) == full:  # removing η_i loses nothing: it is the dependent row
            zs = [str(z_syms[k]) for k in range(rho)
                  if rank(np.delete(J_star[:rho], k, axis=0).tolist() + [J_star[rho + i]])
                  < rank(np.vstack([J_star[:rho], J_star[rho + i]]))]
            parts.append(f"{eta_syms[i]} = {eta[i]}: its gradient at x* lies in the span of the "
                         f"other rows'" + (f" (it repeats {', '.join(zs)})" if zs else ""))
    if not parts:
        return ""
    return ("; " + "; ".join(parts) + ". Give the model an η regular at x* (`eta:` in the model "
            "file, or --eta) whose gradient there is independent of z's")


def _still_on_zero_manifold(model: Model, z, z_star, lf_eta, zt: ZeroTester,
                            n_points: int = 4, radius: float = 0.1) -> int:
    """The number of points of ``Z* = {x : z(x) = z*}`` near ``x*`` (random offsets of size
    ``radius`` projected onto ``Z*`` by Gauss–Newton) where ``w = L_f η`` vanishes, if it vanishes
    at all ``n_points`` of them and they spread over ``η`` (else 0): the zero dynamics are
    ``η̇ = 0`` there."""
    rng = np.random.default_rng(11)
    xs = list(model.states)
    Jz = sympy.Matrix(z).jacobian(sympy.Matrix(xs)) if z else sympy.zeros(0, model.n)
    x_star = np.array(model.equilibrium, float)
    zs = np.array(z_star, float)
    scale = 1.0 + np.abs(np.array(_matrix_at(sympy.Matrix(lf_eta).jacobian(sympy.Matrix(xs)),
                                             model, x_star))).max()
    spread = []
    zm = sympy.Matrix(z)
    for _ in range(n_points):
        x = x_star + rng.uniform(-radius, radius, model.n)
        A = None
        for it in range(40):
            zv = np.real(_matrix_at(zm, model, x).ravel()) - zs
            if not np.all(np.isfinite(zv)):
                return 0
            if np.abs(zv).max() < 1e-13:
                break
            if it % 4 == 0:  # the Jacobian refreshed every 4 steps (a chord method in between)
                A = np.real(_matrix_at(Jz, model, x))
            x = x - np.linalg.lstsq(A, zv, rcond=None)[0]
        else:
            return 0
        w = np.real(_matrix_at(sympy.Matrix(lf_eta), model, x).ravel())
        if not np.all(np.abs(w) < 1e-9 * scale):
            return 0
        spread.append(x)
    # the points must not all have collapsed onto x* (a single equilibrium proves nothing)
    return n_points if np.ptp(np.array(spread), axis=0).max() > radius / 10 else 0


# ------------------------------------------------------------------------------------------------
# Dynamic extension
# ------------------------------------------------------------------------------------------------
def _fresh(name: str, taken: set[str]) -> str:
    while name in taken:
        name += "_"
    taken.add(name)
    return name


def derivative_name(name: str, k: int) -> str:
    """``u1``, ``u1dot``, ``u1ddot``, ``u1dddot``, ``u1_d4``, …: the k-th derivative's symbol
    name (sympy prints the first three as ``\\dot{u1}``, ``\\ddot{u1}``, ``\\dddot{u1}``)."""
    return name if k == 0 else (f"{name}{'d' * (k - 1)}dot" if k <= 3 else f"{name}_d{k}")


def extend_model(model: Model, integrators: Mapping[str, int]) -> Model:
    """Add ``k_j`` integrators in front of input ``u_j`` (dynamic extension, 2.2).

    The chain states are ``u_j, u_jdot, …`` (the input and its derivatives, named by
    :func:`derivative_name`) and the new input is its ``k``-th derivative; the other inputs stay. This is the lecture's compensator: the unicycle's
    ``ξ = u1`` (45) is ``{u1: 1}``, the planar UAV's ``ξ = (u1, u̇1)`` (56) is ``{u1: 2}``.
    """
    taken = set(model.state_names) | {p.name for p in model.parameters}
    f = sympy.Matrix(model.f)
    new_states: list[sympy.Symbol] = []
    chain_f: list[sympy.Expr] = []
    new_inputs: list[sympy.Symbol] = []
    last_index: dict[int, int] = {}
    for j, u in enumerate(model.inputs):
        k = int(integrators.get(u.name, 0))
        if k == 0:
            continue
        chain = [sympy.Symbol(_fresh(derivative_name(u.name, i), taken), real=True)
                 for i in range(k)]
        f = f + model.g[:, j] * chain[0]
        for i in range(k):
            chain_f.append(chain[i + 1] if i + 1 < k else sympy.Integer(0))
        new_states.extend(chain)
        last_index[j] = model.n + len(new_states) - 1
    n_new = model.n + len(new_states)
    cols = []
    for j, u in enumerate(model.inputs):
        k = int(integrators.get(u.name, 0))
        if k == 0:
            new_inputs.append(sympy.Symbol(_fresh(u.name, taken), real=True) if u.name in {
                s.name for s in new_states} else u)
            cols.append(list(model.g[:, j]) + [0] * len(new_states))
        else:
            new_inputs.append(sympy.Symbol(_fresh(derivative_name(u.name, k), taken), real=True))
            col = [0] * n_new
            col[last_index[j]] = 1
            cols.append(col)
    u_star = equilibrium_input(model)
    eq = list(model.equilibrium)
    for j, u in enumerate(model.inputs):
        k = int(integrators.get(u.name, 0))
        eq.extend([float(u_star[j])] + [0.0] * (k - 1) if k else [])
    return Model(states=tuple(model.states) + tuple(new_states), inputs=tuple(new_inputs),
                 f=sympy.ImmutableMatrix(list(f) + chain_f),
                 g=sympy.ImmutableMatrix(cols).T, h=model.h, parameters=dict(model.parameters),
                 name=f"{model.name} (extended)", description=model.description,
                 output_names=model.output_names, equilibrium=tuple(eq))


def equilibrium_input(model: Model) -> np.ndarray:
    """``u*`` with ``f(x*) + g(x*) u* = 0`` in the least-squares sense, shape (m,)."""
    f_star = _matrix_at(model.f, model, model.equilibrium).ravel().real
    g_star = _matrix_at(model.g, model, model.equilibrium).real
    return np.linalg.lstsq(g_star, -f_star, rcond=None)[0]


def find_dynamic_extension(model: Model, max_total: int = 4,
                           budget_s: float = 20.0) -> dict[str, int] | None:
    """The fewest integrators on inputs that make ``G`` non-singular, or None.

    Tries every distribution of 1, 2, … ``max_total`` integrators over the inputs, in that order,
    for at most ``budget_s`` seconds.
    """
    names = model.input_names
    deadline = time.monotonic() + budget_s
    for total in range(1, max_total + 1):
        for combo in itertools.product(range(total + 1), repeat=len(names)):
            if sum(combo) != total:
                continue
            if time.monotonic() > deadline:
                return None
            ext = {n: k for n, k in zip(names, combo) if k}
            try:
                em = extend_model(model, ext)
                _decouple(em, ZeroTester(em))
            except ModelError:
                continue
            return ext
    return None


def _describe(ext: Mapping[str, int]) -> str:
    parts = [f"{'one integrator' if k == 1 else f'{k} integrators'} on {u}" for u, k in ext.items()]
    return " and ".join(parts)


# ------------------------------------------------------------------------------------------------
# The whole derivation
# ------------------------------------------------------------------------------------------------
#: offsets tried on an extension's input states when the equilibrium input makes ``G`` singular
OPERATING_OFFSETS = (1.0, -1.0, 2.0, -2.0, 0.5, -0.5, 5.0, 10.0)


def _regular(G, model: Model, point) -> tuple[bool, float]:
    Gs = _matrix_at(G, model, point)
    if not np.all(np.isfinite(Gs)):
        return False, float("nan")
    det = float(np.real(np.linalg.det(Gs)))
    return abs(det) > _EIG_TOL, det


def _point_text(model: Model, names: Sequence[str], point) -> str:
    idx = {s: i for i, s in enumerate(model.state_names)}
    return ", ".join(f"{nm} = {point[idx[nm]]:g}" for nm in names)


def _operating_point(model: Model, original: Model, G, given: Mapping[str, float]):
    """``x* = (x*, ξ*)`` of an extended model: the user's ``ξ*`` (``at``), else the equilibrium
    input, else the first of :data:`OPERATING_OFFSETS` added to it where ``G`` is regular; and a
    sentence saying which."""
    chain = list(model.state_names[original.n:])
    eq = list(model.equilibrium)
    idx = {s: i for i, s in enumerate(model.state_names)}
    if given:
        for k, val in given.items():
            eq[idx[k]] = float(val)
        ok, det = _regular(G, model, eq)
        how = "given" if ok else ("given; G is singular there (det G = 0): the relative degree "
                                  "is not defined at it")
        return tuple(eq), f"ξ* = ({_point_text(model, chain, eq)}), {how}"
    ok, det = _regular(G, model, eq)
    if ok:
        return tuple(eq), (f"ξ* = ({_point_text(model, chain, eq)}), the equilibrium input "
                           "(G is regular there)")
    # the first state of each chain is the input itself: move it off the singular value
    heads = [model.state_names[original.n + s] for s in _chain_starts(model, original)]
    for offsets in itertools.product(OPERATING_OFFSETS, repeat=len(heads)):
        trial = list(eq)
        for nm, off in zip(heads, offsets):
            trial[idx[nm]] = eq[idx[nm]] + off
        if _regular(G, model, trial)[0]:
            return tuple(trial), (
                f"ξ* = ({_point_text(model, chain, trial)}), chosen where G is regular: the "
                f"equilibrium input ({_point_text(model, heads, eq)}) makes G singular there "
                "(det G = 0), so x* is an operating point on a trajectory rather than an "
                "equilibrium (give another with --at)")
    return tuple(eq), (f"ξ* = ({_point_text(model, chain, eq)}), the equilibrium input; G is "
                       "singular there and at every offset tried: the relative degree is not "
                       "defined at it")


def _chain_starts(model: Model, original: Model) -> list[int]:
    """Offsets (in the extension's states) of each chain's first state, the delayed input."""
    names = model.state_names[original.n:]
    inputs = set(original.input_names)
    starts = [i for i, nm in enumerate(names) if nm.rstrip("_") in inputs]
    return starts or [0]


def _split_point(at: Mapping[str, float] | None, model: Model):
    """``at`` → (original states' values, the rest); values must be finite numbers."""
    if not at:
        return {}, {}
    for k, v in at.items():
        try:
            finite = math.isfinite(float(v))
        except (TypeError, ValueError, OverflowError):
            finite = False
        if not finite:
            raise ModelError(f"the operating point {k} = {v!r} must be a finite number")
    own = {k: float(v) for k, v in at.items() if k in model.state_names}
    return own, {k: float(v) for k, v in at.items() if k not in own}


def derive(model: Model, *, extend=None, eta: Sequence[sympy.Expr] | None = None,
           solve_singular: bool = True, at: Mapping[str, float] | None = None,
           zero_dynamics: bool = True) -> Derivation:
    """Derive the feedback-linearizing law, normal form and zero dynamics of ``model``.

    Parameters
    ----------
    model : Model
    extend : None, "auto" or mapping input name -> integrators
        Dynamic extension; default ``model.dynamic_extension``. ``"auto"`` extends only when ``G``
        is singular everywhere, with :func:`find_dynamic_extension`; a mapping always extends.
    eta : sequence of sympy.Expr, optional
        Internal coordinates to check (default ``model.eta``, else searched for).
    solve_singular : bool
        Solve ``det G = 0`` for ``singular_where`` (the report's line). ``sympy.solve`` has no
        time limit, so it runs on a daemon thread that is abandoned after
        :data:`SOLVE_TIMEOUT` s — and may keep computing in the background. ``False`` skips it
        (``singular_where`` is then :data:`SINGULAR_NOT_SOLVED` unless ``det G`` is free of
        ``x``) and starts no thread: what a controller needs, which only runs the law and
        checks ``|det G(x)|`` at every state.

    Raises
    ------
    ModelError
        No finite relative degree, a singular-everywhere ``G`` (the message proposes the dynamic
        extension that fixes it), more outputs than inputs.
    """
    ext = model.dynamic_extension if extend is None else extend
    own, rest = _split_point(at, model)
    if own:
        eq = list(model.equilibrium)
        for k, val in own.items():
            eq[model.state_names.index(k)] = val
        model = dataclasses.replace(model, equilibrium=tuple(eq))
    if model.p != model.m:
        raise ModelError(f"the model has {model.p} output(s) and {model.m} input(s); the "
                         "decoupling matrix must be square, so give one output per input")
    original = model
    warnings: list[str] = []
    original_gamma = None
    original_singular = False
    applied = None
    if isinstance(ext, Mapping) and any(ext.values()):
        applied = dict(ext)
        try:
            original_gamma = _decouple(model, ZeroTester(model))[0]
            original_gamma = tuple(o.gamma for o in original_gamma)
        except SingularDecoupling as exc:
            original_gamma, original_singular = exc.gamma, True
        model = extend_model(model, applied)
    zt = ZeroTester(model)
    try:
        outs, G, b, det = _decouple(model, zt)
    except SingularDecoupling as exc:
        if applied is not None:
            raise ModelError(f"with {_describe(applied)} {exc}") from None
        proposal = find_dynamic_extension(model)
        if ext != "auto":
            hint = (f"; dynamic extension with {_describe(proposal)} makes it non-singular (add "
                    f"`dynamic_extension: auto` to the model or run with --extend auto)"
                    if proposal else "; no dynamic extension with up to 4 integrators helps")
            raise SingularDecoupling(str(exc) + hint, exc.gamma, exc.G) from None
        if proposal is None:
            raise ModelError(f"{exc}, and no dynamic extension with up to 4 integrators makes it "
                             "non-singular") from None
        original_gamma, applied, original_singular = exc.gamma, proposal, True
        model = extend_model(model, proposal)
        zt = ZeroTester(model)
        outs, G, b, det = _decouple(model, zt)
    operating = ""
    if applied is not None:
        unknown = sorted(set(rest) - set(model.state_names[original.n:]))
        if unknown:
            raise ModelError(f"the operating point names {', '.join(unknown)}, which is neither "
                             f"a state ({', '.join(original.state_names)}) nor a compensator "
                             f"state ({', '.join(model.state_names[original.n:])})")
        point, operating = _operating_point(model, original, G, rest)
        if point != model.equilibrium:
            model = dataclasses.replace(model, equilibrium=point)
            outs = tuple(dataclasses.replace(o, at_point=_matrix_at(o.lglf[-1], model,
                                                                    point).ravel())
                         for o in outs)
    elif rest:
        raise ModelError(f"the operating point names {', '.join(sorted(rest))}, which is not a "
                         f"state ({', '.join(model.state_names)})")
    taken = set(model.state_names) | set(model.input_names) | {p.name for p in model.parameters}
    v = tuple(sympy.Symbol(_fresh("v" if len(outs) == 1 else f"v{i + 1}", taken), real=True)
              for i in range(len(outs)))
    law = _law(G, b, det, v)
    G_star = _matrix_at(G, model, model.equilibrium)
    for o in outs:
        if model.p == 1 and not o.strict_at_point:
            warnings.append(f"L_g L_f^{o.gamma - 1} h vanishes at x*: the relative degree is not "
                            "defined at x* (Definition 1), only near points where it does not")
    if model.p > 1 and not (np.all(np.isfinite(G_star)) and abs(np.linalg.det(G_star)) > _EIG_TOL):
        warnings.append("G(x*) is singular: the vector relative degree is not defined at x*"
                        + (f" ({operating})" if operating else ""))
    u_star = equilibrium_input(model)
    f_star = _matrix_at(model.f, model, model.equilibrium).ravel().real
    g_star = _matrix_at(model.g, model, model.equilibrium).real
    residual = float(np.linalg.norm(f_star + g_star @ u_star))
    if residual > 1e-9:
        warnings.append(f"x* = {list(model.equilibrium)} is not an equilibrium: "
                        f"|f(x*) + g(x*)u| ≥ {residual:.3g} for every u")
    nf = (normal_form(model, outs, zt, eta=eta if applied is None else None) if zero_dynamics
          else _outputs_only(model, outs, zt))
    if nf.problem:
        warnings.append(f"normal form: {nf.problem}")
    return Derivation(model=model, original=original,
                      extension=MappingProxyType(applied) if applied else None,
                      original_gamma=original_gamma, outputs=outs, G=G, b=b, det_G=det,
                      singular_where=_solve_singular(det, model, zt, solve_singular), v=v, law=law,
                      G_at_point=G_star, equilibrium_input=u_star, equilibrium_residual=residual,
                      normal_form=nf, warnings=tuple(warnings),
                      original_singular=original_singular, operating_point=operating)


# ------------------------------------------------------------------------------------------------
# Generated code
# ------------------------------------------------------------------------------------------------
@dataclass(frozen=True)
class CompiledDerivation:
    """Plain-float callables generated from a :class:`Derivation` (cse + lambdify, math module).

    All take sequences of floats (``list``/``tuple``, or a 1-D array) and return tuples of floats.

    Attributes
    ----------
    law : Compiled
        ``law(x, v) -> u`` (m,): ``u = G⁻¹(x)(v − b(x))``.
    outputs : Compiled
        ``outputs(x) -> z`` (ρ,): ``(h_1, …, L_f^{γ_1−1} h_1, h_2, …)`` — ``y_i^{(k)}`` under the law.
    det_G : Compiled
        ``det_G(x) -> (det G(x),)``.
    decoupling : Compiled
        ``decoupling(x) -> (G row-major …, b …)``: ``G`` (p·p entries) then ``b`` (p).
    dynamics : Compiled
        ``dynamics(x, u) -> ẋ`` (n,): ``f(x) + g(x) u``.
    phi : Compiled or None
        ``phi(x) -> (z, η)`` where η was found.
    phi_inverse : Compiled or None
        ``phi_inverse(zeta) -> x`` where the inverse was found.
    tracking : Compiled
        ``tracking(x, r, k) -> (u…, e…, det G)``, the whole control cycle in one cse'd function:
        ``r`` is the reference ``y_d^{(j)}_i`` flattened row-major from an array of shape
        ``(max γ + 1, p)``, ``k`` the chain gains ``k_{i,j}`` output-major (Σ γ_i values),
        ``e_{i,j} = L_f^j h_i(x) − y_{d,i}^{(j)}`` (output-major) and
        ``u = G⁻¹(v − b)`` with ``v_i = y_{d,i}^{(γ_i)} − Σ_j k_{i,j} e_{i,j}``.
    """

    law: Compiled
    outputs: Compiled
    det_G: Compiled
    decoupling: Compiled
    dynamics: Compiled
    phi: Compiled | None
    phi_inverse: Compiled | None
    tracking: Compiled
    gamma: tuple[int, ...]
    n: int
    m: int

    @classmethod
    def from_derivation(cls, d: Derivation) -> CompiledDerivation:
        m = d.model
        x = list(m.states)
        P = dict(m.parameters)
        law = compile_exprs([x, list(d.v)], list(d.law), P)
        outputs = compile_exprs([x], list(d.normal_form.z), P)
        det = compile_exprs([x], [d.det_G], P)
        dec = compile_exprs([x], list(d.G) + list(d.b), P)
        dyn = compile_exprs([x, list(m.inputs)], list(m.vector_field()), P)
        nf = d.normal_form
        phi = compile_exprs([x], list(nf.phi), P) if nf.eta is not None else None
        inv = (compile_exprs([list(nf.z_symbols + nf.eta_symbols)], list(nf.inverse), P)
               if nf.inverse is not None and nf.eta is not None else None)
        # the tracking cycle: v substituted into the law
        p, gmax = len(d.gamma), max(d.gamma)
        r = [[sympy.Symbol(f"r_{j}_{i}", real=True) for i in range(p)] for j in range(gmax + 1)]
        k = [[sympy.Symbol(f"k_{i}_{j}", real=True) for j in range(g)]
             for i, g in enumerate(d.gamma)]
        errors, vsub = [], {}
        zs = list(d.normal_form.z)
        off = 0
        for i, g in enumerate(d.gamma):
            e_i = [zs[off + j] - r[j][i] for j in range(g)]
            errors.extend(e_i)
            vsub[d.v[i]] = r[g][i] - sum(k[i][j] * e_i[j] for j in range(g))
            off += g
        u_track = [e.xreplace(vsub) for e in d.law]
        track = compile_exprs([x, [s for row in r for s in row], [s for row in k for s in row]],
                              u_track + errors + [d.det_G], P)
        return cls(law=law, outputs=outputs, det_G=det, decoupling=dec, dynamics=dyn, phi=phi,
                   phi_inverse=inv, tracking=track, gamma=d.gamma, n=m.n, m=m.m)
