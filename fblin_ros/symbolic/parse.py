"""Safe parsing of model expressions: declared symbols and whitelisted functions only.

``sympy.sympify`` and a bare ``parse_expr`` call Python's ``eval`` on the text, so a model file could
run ``__import__('os').system(...)``. Here a string is first checked token by token (names must be
declared symbols or whitelisted functions; only arithmetic operators, parentheses and commas; no
``__``, attribute access, keywords, strings, brackets or imaginary literals), then handed to
``parse_expr`` with a ``local_dict`` holding only those names and a ``global_dict`` with no builtins.
Numeric exponents are bounded before evaluation so ``9**9**9**9`` cannot hang the parser.
"""
from __future__ import annotations

import io
import keyword
import math
import re
import token
import tokenize
from collections.abc import Mapping

import sympy
from sympy.parsing.sympy_parser import auto_number, convert_xor, parse_expr


class ModelError(ValueError):
    """A model that cannot be parsed or feedback-linearized; the message is one actionable sentence."""


#: Functions a model may call, by the name used in the model text.
FUNCTIONS: dict[str, object] = {
    "sin": sympy.sin, "cos": sympy.cos, "tan": sympy.tan,
    "asin": sympy.asin, "acos": sympy.acos, "atan": sympy.atan, "atan2": sympy.atan2,
    "sinh": sympy.sinh, "cosh": sympy.cosh, "tanh": sympy.tanh,
    "exp": sympy.exp, "log": sympy.log, "sqrt": sympy.sqrt,
    "Abs": sympy.Abs, "abs": sympy.Abs, "sign": sympy.sign,
}
#: Constants a model may use.
CONSTANTS: dict[str, sympy.Expr] = {"pi": sympy.pi, "E": sympy.E}

RESERVED = frozenset(FUNCTIONS) | frozenset(CONSTANTS)

_NAME_RE = re.compile(r"^[A-Za-z][A-Za-z0-9_]*$")
_ALLOWED_OPS = frozenset({"+", "-", "*", "/", "**", "^", "(", ")", ","})
MAX_LENGTH = 20_000  # characters per expression
MAX_EXPONENT = 1000  # |numeric exponent| allowed in a power
MAX_DEPTH = 50  # nesting of parentheses

# What parse_expr's transformations emit; nothing else is reachable from the evaluated code.
_GLOBALS = {
    "__builtins__": {},
    "Integer": sympy.Integer, "Float": sympy.Float, "Rational": sympy.Rational,
    "Add": sympy.Add, "Mul": sympy.Mul, "Pow": sympy.Pow,
}
_TRANSFORMATIONS = (auto_number, convert_xor)


def check_name(name: object, kind: str) -> str:
    """Validate a declared state / input / parameter / output name and return it.

    Raises
    ------
    ModelError
        If the name is not a plain identifier, contains ``__``, is a Python keyword or shadows a
        whitelisted function or constant.
    """
    if not isinstance(name, str) or not _NAME_RE.match(name):
        raise ModelError(f"{kind} name {name!r} must be a letter followed by letters, digits or "
                         "underscores")
    if "__" in name:
        raise ModelError(f"{kind} name {name!r} must not contain '__'")
    if keyword.iskeyword(name) or keyword.issoftkeyword(name):
        raise ModelError(f"{kind} name {name!r} is a Python keyword; pick another "
                         f"(e.g. {name}_ or {name[:3]})")
    if name in RESERVED:
        raise ModelError(f"{kind} name {name!r} is reserved for a function or constant "
                         f"({', '.join(sorted(RESERVED))})")
    return name


def _tokens(text: str):
    try:
        return [t for t in tokenize.generate_tokens(io.StringIO(text).readline)
                if t.type not in (token.NEWLINE, token.NL, token.ENDMARKER, token.INDENT,
                                  token.DEDENT)]
    except (tokenize.TokenError, IndentationError, SyntaxError) as exc:
        raise ModelError(f"cannot read the expression: {exc}") from None


def _check_text(text: str, symbols: Mapping[str, sympy.Symbol], where: str) -> None:
    if len(text) > MAX_LENGTH:
        raise ModelError(f"{where} is longer than {MAX_LENGTH} characters")
    if "__" in text:
        raise ModelError(f"{where} contains '__', which is not allowed in a model expression "
                         f"(only declared symbols, numbers, + - * / ** ^ ( ) and functions "
                         f"{', '.join(sorted(FUNCTIONS))})")
    prev = None
    depth = 0
    run = 0  # consecutive unary/binary operators, e.g. "------x"
    for tok in _tokens(text):
        if tok.type == token.OP and tok.string in "+-":
            run += 1
            if run > 50:
                raise ModelError(f"{where} has more than 50 consecutive signs")
        else:
            run = 0
        if tok.type == token.OP and tok.string == "(":
            depth += 1
            if depth > MAX_DEPTH:
                raise ModelError(f"{where} nests parentheses deeper than {MAX_DEPTH}; split it "
                                 "with 'definitions'")
        elif tok.type == token.OP and tok.string == ")":
            depth -= 1
        s = tok.string
        if tok.type == token.NAME:
            if keyword.iskeyword(s) or keyword.issoftkeyword(s):
                raise ModelError(f"{where} uses the Python keyword {s!r}; a model expression "
                                 "is arithmetic on declared symbols only")
            if s not in symbols and s not in RESERVED:
                declared = ", ".join(symbols) or "none"
                raise ModelError(f"{where} uses {s!r}, which is not a declared state, input, "
                                 f"parameter or definition (declared: {declared}) nor an allowed "
                                 f"function ({', '.join(sorted(FUNCTIONS))})")
        elif tok.type == token.NUMBER:
            if s[-1] in "jJ":
                raise ModelError(f"{where} has the imaginary literal {s!r}; models are real")
        elif tok.type == token.OP:
            if s == ".":
                raise ModelError(f"{where} uses attribute access ('.'), which is not allowed")
            if s not in _ALLOWED_OPS:
                raise ModelError(f"{where} uses {s!r}; only + - * / ** ^ ( ) and commas in "
                                 "function calls are allowed")
        else:
            kind = token.tok_name.get(tok.type, "token")
            raise ModelError(f"{where} contains a {kind.lower()} ({s!r}); only numbers, declared "
                             "symbols, functions and arithmetic are allowed")
        if tok.type == token.OP and s == "(" and prev is not None and prev.type == token.NAME \
                and prev.string not in FUNCTIONS:
            raise ModelError(f"{where} calls {prev.string!r}, which is not an allowed function "
                             f"({', '.join(sorted(FUNCTIONS))})")
        prev = tok


def _check_exponents(expr: sympy.Basic, where: str) -> None:
    """Reject numeric exponents that would make exact evaluation explode (``9**9**9``)."""
    for node in sympy.preorder_traversal(expr):
        if isinstance(node, sympy.Pow) and not node.exp.free_symbols:
            try:
                mag = abs(complex(sympy.N(node.exp, 15)))
            except (TypeError, ValueError, OverflowError):
                mag = math.inf
            if not mag <= MAX_EXPONENT:
                raise ModelError(f"{where} raises to the exponent {node.exp}, beyond the allowed "
                                 f"magnitude {MAX_EXPONENT}")


def parse_expression(text: object, symbols: Mapping[str, sympy.Expr], where: str) -> sympy.Expr:
    """Parse one model expression safely.

    Parameters
    ----------
    text : str, int or float
        The expression, e.g. ``"2*w*(1 - mu*x1**2)*x2 - w**2*x1"``. Numbers are accepted as is.
    symbols : mapping
        The only names the expression may use besides :data:`FUNCTIONS` and :data:`CONSTANTS`:
        declared states, inputs, parameters and earlier definitions.
    where : str
        Where the expression comes from (``"f[2]"``), for error messages.

    Returns
    -------
    sympy.Expr

    Raises
    ------
    ModelError
        For anything but arithmetic on declared names (see the module docstring).
    """
    if isinstance(text, bool):
        raise ModelError(f"{where} is a boolean ({text}); expected an expression")
    if isinstance(text, (int, float)):
        if not math.isfinite(text):
            raise ModelError(f"{where} is {text}; expected a finite number")
        return sympy.Integer(text) if isinstance(text, int) else sympy.Float(text)
    if isinstance(text, sympy.Expr):
        return text
    if not isinstance(text, str):
        raise ModelError(f"{where} must be an expression string or a number, got "
                         f"{type(text).__name__} {text!r}")
    if not text.strip():
        raise ModelError(f"{where} is empty")
    _check_text(text, symbols, where)
    local = dict(FUNCTIONS)
    local.update(CONSTANTS)
    local.update(symbols)
    try:
        raw = parse_expr(text, local_dict=dict(local), global_dict=dict(_GLOBALS),
                         transformations=_TRANSFORMATIONS, evaluate=False)
        if not isinstance(raw, sympy.Basic):
            raise ModelError(f"{where} is not a single expression (a comma outside a function "
                             "call?)")
        _check_exponents(raw, where)
        expr = parse_expr(text, local_dict=dict(local), global_dict=dict(_GLOBALS),
                          transformations=_TRANSFORMATIONS)
    except ModelError:
        raise
    except (SyntaxError, TypeError, ValueError, AttributeError, NameError) as exc:
        raise ModelError(f"{where} is not a valid expression ({type(exc).__name__}: "
                         f"{str(exc).splitlines()[0] if str(exc) else 'bad syntax'})") from None
    except (RecursionError, MemoryError):
        raise ModelError(f"{where} is too long or nested too deeply to parse; split it with "
                         "'definitions'") from None
    if not isinstance(expr, sympy.Expr):
        raise ModelError(f"{where} is not a scalar expression (got {type(expr).__name__})")
    if expr.has(sympy.zoo, sympy.nan, sympy.oo, -sympy.oo):
        raise ModelError(f"{where} evaluates to an infinite or undefined value ({expr})")
    if expr.has(sympy.I):
        raise ModelError(f"{where} is complex ({expr}); models are real")
    return expr
