"""Code generation: sympy expressions -> plain-float Python callables (``math`` module, cse).

``lambdify(..., modules="math", cse=True)`` writes one Python function whose common
subexpressions are computed once (small integer powers of symbols as products); it takes sequences (a list, a tuple or a 1-D array, unpacked on
entry) and returns a tuple of floats. Feed it ``x.tolist()`` rather than an ndarray: Python-float
arithmetic is several times faster than numpy-scalar arithmetic on single numbers.
"""
from __future__ import annotations

import inspect
from collections.abc import Callable, Sequence
from dataclasses import dataclass

import sympy
from sympy.printing.precedence import precedence
from sympy.printing.pycode import PythonCodePrinter


class _FloatPrinter(PythonCodePrinter):
    """Python code with small integer powers of symbols written as products (``(x*x*x)``):
    CPython's float ``**`` costs several multiplications. Other powers print as usual; repeated
    subexpressions are symbols after ``cse``, so they get the products too. The product is
    parenthesized: the printers around it take it for a power (which binds tighter than ``*`` and
    ``/``), so ``y/x**2`` would otherwise print as ``y/x*x``."""

    def _print_Pow(self, expr, rational=False):
        b, e = expr.as_base_exp()
        if b.is_Symbol and e.is_Integer and 2 <= abs(int(e)) <= 4:
            prod = "*".join([self._print(b)] * abs(int(e)))
            return f"({prod})" if e > 0 else f"(1/({prod}))"
        return super()._print_Pow(expr, rational=rational)

    def _print_Add(self, expr, order=None):
        """A sum that would start with a negated term starts with a positive one instead:
        ``x3 - x2*x2*x2``, not ``-x2*x2*x2 + x3`` (one negation fewer)."""
        terms = list(self._as_ordered_terms(expr, order=order))
        printed = [self._print(t) for t in terms]
        if printed and printed[0].startswith("-"):
            first = next((i for i, t in enumerate(printed) if not t.startswith("-")), None)
            if first is not None:
                terms.insert(0, terms.pop(first))
        prec = precedence(expr)
        out = []
        for term in terms:
            t = self._print(term)
            sign = "+"
            if t.startswith("-") and not term.is_Add:
                sign, t = "-", t[1:]
            out.extend([sign, f"({t})" if precedence(term) < prec or term.is_Add else t])
        sign = out.pop(0)
        return ("" if sign == "+" else sign) + " ".join(out)


def _printer() -> _FloatPrinter:
    # the settings lambdify gives its own printer (names imported into the function's namespace)
    return _FloatPrinter({"fully_qualified_modules": False, "inline": True,
                          "allow_unknown_functions": True, "user_functions": {}})


@dataclass(frozen=True)
class Compiled:
    """A generated callable with its signature and source.

    Attributes
    ----------
    fn : callable
        ``fn(*groups) -> tuple[float, ...]``; each group a sequence of floats.
    groups : tuple of tuple of str
        The symbol names each argument group unpacks into, in order.
    n_out : int
        Length of the returned tuple.
    source : str
        The generated Python source (for the report and for debugging).
    """

    fn: Callable[..., tuple]
    groups: tuple[tuple[str, ...], ...]
    n_out: int
    source: str

    def __call__(self, *args):
        return self.fn(*args)


def compile_exprs(groups: Sequence[Sequence[sympy.Symbol]], exprs: Sequence[sympy.Expr],
                  parameters: dict | None = None) -> Compiled:
    """Lambdify ``exprs`` (parameters substituted as constants) into a plain-float callable.

    Parameters
    ----------
    groups : sequence of sequences of sympy.Symbol
        Argument groups, e.g. ``[x, v]`` for ``law(x, v)``.
    exprs : sequence of sympy.Expr
        The outputs; the callable returns ``tuple(float(e) for e in exprs)``.
    parameters : dict Symbol -> float, optional
        Values folded into the code as constants.

    Raises
    ------
    ValueError
        If an expression has a free symbol not in ``groups`` (an unsubstituted parameter).
    """
    subs = {k: sympy.Float(v) for k, v in (parameters or {}).items()}
    exprs = [sympy.sympify(e).xreplace(subs) for e in exprs]
    known = {s for grp in groups for s in grp}
    for e in exprs:
        extra = e.free_symbols - known
        if extra:
            raise ValueError(f"cannot compile {e}: {', '.join(sorted(map(str, extra)))} has no "
                             "value (declare it as a parameter)")
    args = [list(g) for g in groups]
    fn = sympy.lambdify(args, tuple(exprs), modules="math", cse=True, printer=_printer())
    try:
        src = inspect.getsource(fn)
    except (OSError, TypeError):  # pragma: no cover - lambdify always registers its source
        src = ""
    return Compiled(fn=fn, groups=tuple(tuple(s.name for s in g) for g in groups),
                    n_out=len(exprs), source=src)
