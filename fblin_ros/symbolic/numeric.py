"""Numbers from sympy expressions without ``evalf`` on the whole tree: the derivation's cheap half.

Deciding ``e ≡ 0``, a generic rank or a value at ``x*`` needs ``e`` at a few points, not ``e``
simplified. :func:`evaluate` walks the expression as the DAG it is in memory (a subexpression
shared by several entries, as the Lie chain and an adjugate share theirs, is computed once per
point), in 30-digit ``mpmath`` arithmetic; :func:`dag_size` counts the distinct nodes (what the
derivation's budgets measure: ``count_ops`` walks the tree, which for an unexpanded chain is
exponentially larger than the DAG).
"""
from __future__ import annotations

import math
from collections.abc import Iterable, Mapping

import mpmath
import sympy

DIGITS = 30

_FUNCTIONS = {
    sympy.sin: mpmath.sin, sympy.cos: mpmath.cos, sympy.tan: mpmath.tan,
    sympy.asin: mpmath.asin, sympy.acos: mpmath.acos, sympy.atan: mpmath.atan,
    sympy.sinh: mpmath.sinh, sympy.cosh: mpmath.cosh, sympy.tanh: mpmath.tanh,
    sympy.exp: mpmath.exp, sympy.log: mpmath.log, sympy.Abs: abs,
}


class NotNumeric(ValueError):
    """An expression has a free symbol without a value, or a node this evaluator cannot compute."""


def dag_size(e: sympy.Basic, limit: int | None = None) -> int:
    """The number of distinct nodes of ``e`` (capped at ``limit + 1`` when given: the walk stops
    there, so asking whether ``e`` is small costs little however large it is)."""
    seen: set = set()
    stack = [e]
    while stack:
        node = stack.pop()
        if node in seen:
            continue
        seen.add(node)
        if limit is not None and len(seen) > limit:
            return limit + 1
        stack.extend(node.args)
    return len(seen)


def tree_size(e: sympy.Basic, limit: int) -> int:
    """The number of nodes of ``e`` as a tree (each use of a shared subexpression counted: what a
    printer writes), capped at ``limit + 1``."""
    count = 0
    stack = [e]
    while stack:
        node = stack.pop()
        count += 1
        if count > limit:
            return limit + 1
        stack.extend(node.args)
    return count


def expanded_terms(e: sympy.Basic, limit: int) -> int:
    """An upper estimate of the number of terms ``e`` has once expanded (numerator and
    denominators alike; function calls count as one generator), capped at ``limit + 1``: what
    ``cancel`` will have to multiply out, known before it starts."""
    memo: dict = {}

    def est(node) -> int:
        try:
            return memo[node]
        except KeyError:
            pass
        if node.is_Add:
            val = sum(est(a) for a in node.args)
        elif node.is_Mul:
            val = 1
            for a in node.args:
                val *= est(a)
                if val > limit:
                    break
        elif node.is_Pow and node.args[1].is_Integer:
            b, k = est(node.args[0]), abs(int(node.args[1]))
            val = b if b == 1 else (limit + 1 if k * math.log(b) > math.log(limit + 1)
                                    else b ** k)
        else:
            val = 1
        val = min(val, limit + 1)
        memo[node] = val
        return val

    return est(e)


def _number(e: sympy.Basic):
    if e.is_Integer:
        return mpmath.mpf(int(e))
    if e.is_Rational:
        return mpmath.mpf(int(e.p)) / int(e.q)
    if e.is_Float:
        return mpmath.mpf(e._mpf_)
    if e is sympy.pi:
        return +mpmath.pi
    if e is sympy.E:
        return +mpmath.e
    if e is sympy.I:
        return mpmath.mpc(0, 1)
    return mpmath.mpmathify(complex(e.evalf(DIGITS)))


def evaluate(exprs: Iterable[sympy.Basic], point: Mapping[sympy.Symbol, float],
             memo: dict | None = None) -> list[complex]:
    """``exprs`` at ``point`` (symbols → numbers; every free symbol needs a value), as complex
    numbers, in ``DIGITS``-digit arithmetic with one memo for all of them (pass ``memo`` to share
    it across calls at the same point).

    Raises
    ------
    ZeroDivisionError
        Where an expression divides by zero at the point.
    NotNumeric
        For a symbol without a value.
    """
    memo = {} if memo is None else memo
    with mpmath.workdps(DIGITS):
        for s, v in point.items():
            if s not in memo:
                if isinstance(v, sympy.Float):
                    memo[s] = mpmath.mpf(v._mpf_)
                elif isinstance(v, sympy.Basic):
                    memo[s] = _number(v)
                else:
                    memo[s] = mpmath.mpmathify(v)

        def ev(node):
            try:
                return memo[node]
            except KeyError:
                pass
            if node.is_Number or node.is_NumberSymbol or node is sympy.I:
                val = _number(node)
            elif node.is_Symbol:
                raise NotNumeric(f"the symbol {node} has no value")
            elif node.is_Add:
                val = mpmath.fsum(ev(a) for a in node.args)
            elif node.is_Mul:
                val = mpmath.mpf(1)
                for a in node.args:
                    val = val * ev(a)
            elif node.is_Pow:
                base, ex = node.args
                b = ev(base)
                if ex.is_Integer:
                    k = int(ex)
                    if k < 0 and b == 0:
                        raise ZeroDivisionError("a negative power of zero")
                    val = b ** k
                else:
                    if b == 0 and ev(ex).real < 0:
                        raise ZeroDivisionError("a negative power of zero")
                    val = b ** ev(ex)
            elif isinstance(node, sympy.atan2):
                y, x = (ev(a) for a in node.args)
                if y == 0 and x == 0:
                    raise ZeroDivisionError("atan2(0, 0)")
                val = mpmath.atan2(mpmath.re(y), mpmath.re(x))
            elif node.func in _FUNCTIONS:
                val = _FUNCTIONS[node.func](*(ev(a) for a in node.args))
            elif isinstance(node, sympy.sign):
                a = ev(node.args[0])
                val = mpmath.mpf(0) if a == 0 else mpmath.sign(mpmath.re(a))
            else:  # anything else: sympy's own evalf of the node with its arguments' values
                sub = {a: sympy.Float(complex(ev(a)).real, DIGITS) for a in node.args}
                try:
                    val = mpmath.mpmathify(complex(node.xreplace(sub).evalf(DIGITS)))
                except (TypeError, ValueError) as exc:
                    raise NotNumeric(f"cannot evaluate {node.func}: {exc}") from None
            memo[node] = val
            return val

        return [complex(ev(sympy.sympify(e))) for e in exprs]
