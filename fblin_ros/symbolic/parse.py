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
from collections.abc import Mapping, Sequence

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


def is_finite_number(value: object) -> bool:
    """``value`` is an int or float (not a bool) that a double holds finitely (an int of 400
    digits is not: it overflows)."""
    if isinstance(value, bool) or not isinstance(value, (int, float)):
        return False
    try:
        return math.isfinite(float(value))
    except OverflowError:
        return False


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


#: how many arguments each function takes (``log(x, base)`` and ``atan2(y, x)`` take two)
ARITY: dict[str, tuple[int, ...]] = {name: (1,) for name in FUNCTIONS}
ARITY.update({"atan2": (2,), "log": (1, 2)})
_OPERAND = "a number, a name or '('"


def _quote(text: str, limit: int = 60) -> str:
    text = " ".join(text.split())
    return repr(text if len(text) <= limit else text[:limit - 1] + "…")


def _balance(text: str, head: str) -> None:
    """Unbalanced parentheses, found before tokenizing (Python's tokenizer only says 'EOF')."""
    opened: list[int] = []
    for i, ch in enumerate(text):
        if ch == "(":
            opened.append(i)
        elif ch == ")":
            if not opened:
                raise ModelError(f"{head}: unbalanced parenthesis: the ')' at column {i + 1} "
                                 "has no matching '('")
            opened.pop()
    if opened:
        raise ModelError(f"{head}: unbalanced parenthesis: the '(' at column {opened[-1] + 1} is "
                         "never closed (expected a ')' before the end)")


def _tokens(text: str, head: str):
    try:
        return [t for t in tokenize.generate_tokens(io.StringIO(text).readline)
                if t.type not in (token.NEWLINE, token.NL, token.ENDMARKER, token.INDENT,
                                  token.DEDENT)]
    except (tokenize.TokenError, IndentationError, SyntaxError) as exc:
        msg = exc.args[0] if exc.args else "unreadable"
        raise ModelError(f"{head}: cannot be read as arithmetic ({msg})") from None


def _column(tok, text: str) -> int:
    """1-based column of ``tok`` in the (possibly multi-line) ``text``."""
    row, col = tok.start
    lines = text.splitlines(keepends=True)
    return sum(len(s) for s in lines[: row - 1]) + col + 1


def _describe_declared(symbols: Mapping[str, object],
                       groups: Mapping[str, Sequence[str]] | None) -> str:
    if groups:
        parts = [f"{kind} {', '.join(names)}" for kind, names in groups.items() if names]
        return "; ".join(parts) if parts else "no names"
    return ", ".join(symbols) or "none"


class _Grammar:
    """A recursive-descent check of ``text`` against arithmetic::

        expr  := term (('+' | '-') term)*          term := unary (('*' | '/') unary)*
        unary := ('+' | '-') unary | power         power := atom (('**' | '^') unary)?
        atom  := NUMBER | NAME | FUNCTION '(' expr (',' expr)* ')' | '(' expr ')'

    Every failure names the token, its column and what was expected, in one sentence."""

    def __init__(self, toks, text: str, head: str):
        self.toks, self.text, self.head, self.i = toks, text, head, 0

    def peek(self):
        return self.toks[self.i] if self.i < len(self.toks) else None

    def fail(self, problem: str):
        raise ModelError(f"{self.head}: {problem}")

    def at(self, tok) -> str:
        return f"{tok.string!r} at column {_column(tok, self.text)}"

    def is_op(self, tok, *ops) -> bool:
        return tok is not None and tok.type == token.OP and tok.string in ops

    def run(self) -> None:
        if not self.toks:
            self.fail("the expression is empty")
        self.expr()
        tok = self.peek()
        if tok is not None:
            prev = self.toks[self.i - 1]
            if self.is_op(tok, ","):
                self.fail(f"the comma at column {_column(tok, self.text)} is outside a function "
                          "call, so this is not a single expression (expected an operator)")
            self.fail(f"{self.at(tok)} follows {prev.string!r} with no operator between them "
                      "(expected an operator such as * or +)")

    def expr(self) -> None:
        self.term()
        while self.is_op(self.peek(), "+", "-"):
            self.i += 1
            self.term()

    def term(self) -> None:
        self.unary()
        while self.is_op(self.peek(), "*", "/"):
            self.i += 1
            self.unary()

    def unary(self) -> None:
        if self.is_op(self.peek(), "+", "-"):
            self.i += 1
            self.unary()
            return
        self.power()

    def power(self) -> None:
        self.atom()
        if self.is_op(self.peek(), "**", "^"):
            self.i += 1
            self.unary()

    def operand_expected(self):
        tok = self.peek()
        if tok is None:
            last = self.toks[self.i - 1]
            self.fail(f"the expression ends after {self.at(last)} (expected {_OPERAND})")
        self.fail(f"{self.at(tok)} stands where an operand was expected ({_OPERAND})")

    def atom(self) -> None:
        tok = self.peek()
        if tok is None or tok.type not in (token.NUMBER, token.NAME) and not self.is_op(tok, "("):
            self.operand_expected()
        self.i += 1
        if tok.type == token.NUMBER:
            return
        if tok.type == token.NAME:
            nxt = self.peek()
            if tok.string in FUNCTIONS:
                if not self.is_op(nxt, "("):
                    self.fail(f"the function {self.at(tok)} is not called (expected '(' after "
                              f"{tok.string!r}, as in {tok.string}(x1))")
                self.i += 1
                nargs = 0
                if self.is_op(self.peek(), ")"):
                    self.i += 1
                else:
                    while True:
                        self.expr()
                        nargs += 1
                        if self.is_op(self.peek(), ","):
                            self.i += 1
                            continue
                        if not self.is_op(self.peek(), ")"):
                            self.fail(f"{self.at(self.peek())} inside the call of {tok.string!r} "
                                      "(expected ',' or ')')")
                        self.i += 1
                        break
                allowed = ARITY[tok.string]
                if nargs not in allowed:
                    want = " or ".join(map(str, allowed))
                    self.fail(f"the function {self.at(tok)} takes {want} argument"
                              f"{'' if allowed == (1,) else 's'}, got {nargs}")
            return
        # '(' expr ')'
        if self.is_op(self.peek(), ")"):
            self.fail(f"the parentheses at column {_column(tok, self.text)} are empty "
                      f"(expected {_OPERAND})")
        self.expr()
        if not self.is_op(self.peek(), ")"):  # pragma: no cover - _balance catches it first
            self.fail(f"the '(' at column {_column(tok, self.text)} is never closed")
        self.i += 1


def _check_text(text: str, symbols: Mapping[str, sympy.Symbol], where: str,
                groups: Mapping[str, Sequence[str]] | None = None) -> None:
    head = f"{where} = {_quote(text)}"
    if len(text) > MAX_LENGTH:
        raise ModelError(f"{where} is longer than {MAX_LENGTH} characters")
    if "__" in text:
        raise ModelError(f"{head} contains '__', which is not allowed in a model expression "
                         f"(only declared symbols, numbers, + - * / ** ^ ( ) and functions "
                         f"{', '.join(sorted(FUNCTIONS))})")
    _balance(text, head)
    prev = None
    depth = 0
    run = 0  # consecutive unary/binary operators, e.g. "------x"
    toks = _tokens(text, head)
    for tok in toks:
        col = _column(tok, text)
        if tok.type == token.OP and tok.string in "+-":
            run += 1
            if run > 50:
                raise ModelError(f"{head} has more than 50 consecutive signs")
        else:
            run = 0
        if tok.type == token.OP and tok.string == "(":
            depth += 1
            if depth > MAX_DEPTH:
                raise ModelError(f"{head} nests parentheses deeper than {MAX_DEPTH}; split it "
                                 "with 'definitions'")
        elif tok.type == token.OP and tok.string == ")":
            depth -= 1
        s = tok.string
        if tok.type == token.NAME:
            if keyword.iskeyword(s) or keyword.issoftkeyword(s):
                raise ModelError(f"{head}: the Python keyword {s!r} at column {col}; a model "
                                 "expression is arithmetic on declared symbols only")
            if s not in symbols and s not in RESERVED:
                raise ModelError(f"{head}: unknown name {s!r} at column {col}, which is not a "
                                 "declared state, input, parameter or definition (declared: "
                                 f"{_describe_declared(symbols, groups)}) nor an allowed "
                                 f"function ({', '.join(sorted(FUNCTIONS))})")
        elif tok.type == token.NUMBER:
            if s[-1] in "jJ":
                raise ModelError(f"{head}: the imaginary literal {s!r} at column {col}; models "
                                 "are real")
            try:
                value = float(s.replace("_", ""))
            except (ValueError, OverflowError):
                value = math.inf
            if not math.isfinite(value):
                raise ModelError(f"{head}: the number {s!r} at column {col} is not a finite "
                                 "number (beyond ±1.8e308, the largest double)")
        elif tok.type == token.OP:
            if s == ".":
                raise ModelError(f"{head}: attribute access ('.') at column {col} is not "
                                 "allowed")
            if s not in _ALLOWED_OPS:
                raise ModelError(f"{head}: {s!r} at column {col} is not allowed; only "
                                 "+ - * / ** ^ ( ) and commas in function calls are")
        elif tok.type == token.ERRORTOKEN and not s.strip():
            continue  # the blank before a character the tokenizer cannot place (3.11)
        elif tok.type == token.ERRORTOKEN and s[:1] not in "'\"":
            raise ModelError(f"{head}: the character {s!r} at column {col} is not allowed; only "
                             "numbers, declared symbols, functions and + - * / ** ^ ( ) are")
        else:
            kind = token.tok_name.get(tok.type, "token").lower()
            kind = "string" if kind == "string" or s[:1] in "'\"" else kind
            raise ModelError(f"{head}: a {kind} ({s!r}) at column {col}; only numbers, "
                             "declared symbols, functions and arithmetic are allowed")
        if tok.type == token.OP and s == "(" and prev is not None and prev.type == token.NAME \
                and prev.string not in FUNCTIONS:
            raise ModelError(f"{head} calls {prev.string!r} at column {_column(prev, text)}, "
                             "which is not an allowed function "
                             f"({', '.join(sorted(FUNCTIONS))})")
        prev = tok
    _Grammar(toks, text, head).run()


def _check_finite(expr: sympy.Basic, where: str) -> None:
    """Every number in ``expr`` and every constant subexpression (``10**400``, ``exp(1000)``) must
    be a finite double."""
    stack = [expr]
    while stack:
        node = stack.pop()
        if isinstance(node, (sympy.NumberSymbol, sympy.Symbol)) or node is sympy.E:
            continue
        if node.is_number:
            try:
                value = complex(sympy.N(node, 17))
            except (TypeError, ValueError, OverflowError, ZeroDivisionError):
                value = complex(math.inf)
            if not (math.isfinite(value.real) and math.isfinite(value.imag)):
                text = str(node)
                text = text if len(text) <= 40 else text[:39] + "…"
                try:
                    approx = f" ≈ {sympy.N(node, 3)}"
                except (TypeError, ValueError):  # pragma: no cover
                    approx = ""
                approx = "" if approx == f" ≈ {text}" else approx
                raise ModelError(f"{where} evaluates {text}{approx}, which is not a finite number "
                                 "(beyond ±1.8e308, the largest double)")
            continue  # finite as a whole: its parts are too
        stack.extend(node.args)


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


def parse_expression(text: object, symbols: Mapping[str, sympy.Expr], where: str, *,
                     groups: Mapping[str, Sequence[str]] | None = None) -> sympy.Expr:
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
    groups : mapping kind -> names, optional
        What the declared names are (``{"states": [...], "parameters": [...]}``), so an unknown
        name's message lists them by kind.

    Returns
    -------
    sympy.Expr

    Raises
    ------
    ModelError
        For anything but arithmetic on declared names (see the module docstring), in one
        sentence naming the field, its text, the column and what was expected.
    """
    if isinstance(text, bool):
        raise ModelError(f"{where} is a boolean ({text}); expected an expression")
    if isinstance(text, (int, float)):
        try:
            finite = math.isfinite(float(text))
        except OverflowError:
            finite = False
        if not finite:
            digits = str(text)
            shown = digits if len(digits) <= 20 else f"{digits[:12]}… ({len(digits)} digits)"
            raise ModelError(f"{where} is {shown}; expected a finite number (within ±1.8e308)")
        return sympy.Integer(text) if isinstance(text, int) else sympy.Float(text)
    if isinstance(text, sympy.Expr):
        return text
    if not isinstance(text, str):
        raise ModelError(f"{where} must be an expression string or a number, got "
                         f"{type(text).__name__} {text!r}")
    if not text.strip():
        raise ModelError(f"{where} is empty")
    head = f"{where} = {_quote(text)}"
    try:
        _check_text(text, symbols, where, groups)
    except RecursionError:
        raise ModelError(f"{where} is too long or nested too deeply to parse; split it with "
                         "'definitions'") from None
    local = dict(FUNCTIONS)
    local.update(CONSTANTS)
    local.update(symbols)
    try:
        raw = parse_expr(text, local_dict=dict(local), global_dict=dict(_GLOBALS),
                         transformations=_TRANSFORMATIONS, evaluate=False)
        if not isinstance(raw, sympy.Basic):  # pragma: no cover - the grammar refuses commas
            raise ModelError(f"{head} is not a single expression (a comma outside a function "
                             "call?)")
        _check_exponents(raw, head)
        expr = parse_expr(text, local_dict=dict(local), global_dict=dict(_GLOBALS),
                          transformations=_TRANSFORMATIONS)
    except ModelError:
        raise
    except (SyntaxError, TypeError, ValueError, AttributeError, NameError) as exc:
        raise ModelError(f"{head} is not a valid expression ({type(exc).__name__}: "
                         f"{str(exc).splitlines()[0] if str(exc) else 'bad syntax'})") from None
    except (RecursionError, MemoryError):
        raise ModelError(f"{where} is too long or nested too deeply to parse; split it with "
                         "'definitions'") from None
    if not isinstance(expr, sympy.Expr):
        raise ModelError(f"{head} is not a scalar expression (got {type(expr).__name__})")
    if expr.has(sympy.zoo, sympy.nan, sympy.oo, -sympy.oo):
        raise ModelError(f"{head} evaluates to an infinite or undefined value ({expr})")
    if expr.has(sympy.I):
        raise ModelError(f"{head} is complex ({expr}); models are real")
    _check_finite(expr, head)
    return expr
