"""A control-affine model ``ẋ = f(x) + g(x) u``, ``y = h(x)`` (lecture section 3), validated.

A model is built from sympy objects (:class:`Model`) or read from a YAML model file
(:func:`load_model`, :func:`model_from_dict`). The file format::

    name: example3
    description: Van der Pol-like oscillator (lecture Example 3)
    states: [x1, x2]                 # x, in this order
    inputs: [u]                      # u, in this order
    parameters: {w: 1.0, mu: 0.5}    # name: value (numbers)
    definitions: {}                  # optional named subexpressions, in order, usable below
    f: [x2, "2*w*(1 - mu*x1**2)*x2 - w**2*x1"]
    g: [0, 1]                        # one column per input: a flat list when there is one input,
                                     # n rows of m entries, or {input: column}
    h: [x1]                          # outputs y = h(x)
    outputs: [y]                     # optional output names
    equilibrium: [0, 0]              # optional x* (default 0), with f(x*) = 0
    eta: ["x2 + x3"]                 # optional internal coordinates η(x) (checked, not trusted)
    dynamic_extension: auto          # optional: integrators on inputs when G is singular
                                     # ("auto" or {input: number of integrators})

Every expression goes through :func:`fblin_ros.symbolic.parse.parse_expression` (no ``eval`` of
arbitrary Python). Every problem raises :class:`ModelError` with one sentence.
"""
from __future__ import annotations

import dataclasses
import math
from collections.abc import Mapping, Sequence
from dataclasses import dataclass, field
from pathlib import Path
from types import MappingProxyType
from typing import Any

import numpy as np
import sympy

from fblin_ros.symbolic.parse import ModelError, check_name, is_finite_number, parse_expression

_KEYS = {"name", "description", "states", "inputs", "parameters", "definitions", "f", "g", "h",
         "outputs", "equilibrium", "eta", "dynamic_extension"}


@dataclass(frozen=True)
class Model:
    """``ẋ = f(x) + g(x) u``, ``y = h(x)`` with named states, inputs and parameters.

    Attributes
    ----------
    states : tuple of sympy.Symbol, length n
        The state ``x`` (real symbols).
    inputs : tuple of sympy.Symbol, length m
        The input ``u``.
    f : sympy.ImmutableMatrix, shape (n, 1)
        Drift vector field; a function of ``x`` and parameters only.
    g : sympy.ImmutableMatrix, shape (n, m)
        Input vector fields, one column ``g_j`` per input.
    h : sympy.ImmutableMatrix, shape (p, 1)
        Outputs; each a non-constant function of ``x``.
    parameters : mapping Symbol -> float
        Numeric values substituted for code generation and numeric checks; the derivation keeps
        them symbolic.
    equilibrium : tuple of float, length n
        ``x*`` used for the relative degree at a point and the zero dynamics.
    eta : sympy.ImmutableMatrix or None
        User-given internal coordinates ``η(x)``, shape (n − ρ, 1); checked by the derivation.
    dynamic_extension : None, "auto" or mapping input name -> number of integrators
        What to do when the decoupling matrix is singular everywhere.
    """

    states: tuple[sympy.Symbol, ...]
    inputs: tuple[sympy.Symbol, ...]
    f: sympy.ImmutableMatrix
    g: sympy.ImmutableMatrix
    h: sympy.ImmutableMatrix
    parameters: Mapping[sympy.Symbol, float] = field(default_factory=dict)
    name: str = "model"
    description: str = ""
    output_names: tuple[str, ...] = ()
    equilibrium: tuple[float, ...] = ()
    eta: sympy.ImmutableMatrix | None = None
    dynamic_extension: Any = None

    def __post_init__(self) -> None:
        states = tuple(self.states)
        inputs = tuple(self.inputs)
        object.__setattr__(self, "states", states)
        object.__setattr__(self, "inputs", inputs)
        n, m = len(states), len(inputs)
        if n == 0:
            raise ModelError("the model needs at least one state")
        if m == 0:
            raise ModelError("the model needs at least one input")
        names = [s.name for s in states] + [u.name for u in inputs] + [
            p.name for p in self.parameters]
        dup = sorted({s for s in names if names.count(s) > 1})
        if dup:
            raise ModelError(f"the names {', '.join(dup)} are declared more than once (states, "
                             "inputs and parameters must all differ)")
        f = sympy.ImmutableMatrix(self.f)
        if f.shape == (1, n) and n > 1:
            f = f.T
        if f.shape != (n, 1):
            raise ModelError(f"f has {f.shape[0] * f.shape[1]} entries but there are {n} states")
        g = sympy.ImmutableMatrix(self.g)
        if g.shape == (1, n) and m == 1 and n > 1:
            g = g.T
        if g.shape != (n, m):
            raise ModelError(f"g must have one row per state and one column per input ({n}×{m}), "
                             f"got {g.shape[0]}×{g.shape[1]}")
        h = sympy.ImmutableMatrix(self.h)
        if h.shape[1] != 1 and h.shape[0] == 1:
            h = h.T
        if h.shape[1] != 1 or h.shape[0] == 0:
            raise ModelError(f"h must be a list of output expressions, got shape {h.shape}")
        for p, v in dict(self.parameters).items():
            if not is_finite_number(v) and not (isinstance(v, (np.floating, np.integer))
                                                and np.isfinite(v)):
                raise ModelError(f"parameter {p} = {v} must be a finite number")
        params = MappingProxyType({
            sympy.Symbol(p.name, real=True) if not isinstance(p, sympy.Symbol) else p: float(v)
            for p, v in dict(self.parameters).items()})
        object.__setattr__(self, "f", f)
        object.__setattr__(self, "g", g)
        object.__setattr__(self, "h", h)
        object.__setattr__(self, "parameters", params)
        allowed = set(states) | set(params)
        uset = set(inputs)
        for what, M in (("f", f), ("g", g)):
            for idx, e in enumerate(M):
                fs = e.free_symbols
                if fs & uset:
                    raise ModelError(f"{what}[{idx}] = {e} contains the input "
                                     f"{', '.join(sorted(str(s) for s in fs & uset))}; the model "
                                     "must be control-affine, ẋ = f(x) + g(x) u")
                extra = fs - allowed
                if extra:
                    raise ModelError(f"{what}[{idx}] uses {', '.join(sorted(map(str, extra)))}, "
                                     "which is not a declared state or parameter")
        for i, e in enumerate(h):
            fs = e.free_symbols
            if fs & uset:
                raise ModelError(f"output h[{i}] = {e} depends on the input; outputs must be "
                                 "functions of the state only")
            extra = fs - allowed
            if extra:
                raise ModelError(f"output h[{i}] uses {', '.join(sorted(map(str, extra)))}, "
                                 "which is not a declared state or parameter")
            if not (fs & set(states)):
                raise ModelError(f"output h[{i}] = {e} is not a function of the state x")
        p = h.shape[0]
        if p > m:
            raise ModelError(f"there are {p} outputs but only {m} inputs; input-output "
                             "linearization needs at most as many outputs as inputs")
        out_names = tuple(self.output_names) or tuple(f"y{i + 1}" if p > 1 else "y"
                                                      for i in range(p))
        if len(out_names) != p:
            raise ModelError(f"{len(out_names)} output names for {p} outputs")
        object.__setattr__(self, "output_names", out_names)
        try:
            eq = tuple(float(v) for v in self.equilibrium) if len(self.equilibrium) else (0.0,) * n
        except (TypeError, ValueError, OverflowError):
            raise ModelError(f"the equilibrium x* must be {n} finite numbers, got "
                             f"{list(self.equilibrium)}") from None
        if len(eq) != n or not all(math.isfinite(v) for v in eq):
            raise ModelError(f"the equilibrium x* must be {n} finite numbers, got {list(eq)}")
        object.__setattr__(self, "equilibrium", eq)
        if self.eta is not None:
            eta = sympy.ImmutableMatrix(self.eta)
            if eta.shape[1] != 1:
                eta = eta.T
            for i, e in enumerate(eta):
                extra = e.free_symbols - allowed
                if extra:
                    raise ModelError(f"eta[{i}] uses {', '.join(sorted(map(str, extra)))}, which "
                                     "is not a declared state or parameter")
            object.__setattr__(self, "eta", eta)
        de = self.dynamic_extension
        if de is not None and de != "auto":
            if not isinstance(de, Mapping):
                raise ModelError("dynamic_extension must be 'auto' or a mapping input -> number "
                                 f"of integrators, got {de!r}")
            by_name = {u.name for u in inputs}
            for k, v in de.items():
                if k not in by_name:
                    raise ModelError(f"dynamic_extension names {k!r}, which is not an input "
                                     f"({', '.join(sorted(by_name))})")
                if isinstance(v, bool) or not isinstance(v, int) or v < 0:
                    raise ModelError(f"dynamic_extension[{k}] must be a number of integrators "
                                     f"≥ 0, got {v!r}")
            object.__setattr__(self, "dynamic_extension", MappingProxyType(dict(de)))

    # -- sizes ---------------------------------------------------------------------------------
    @property
    def n(self) -> int:
        """Number of states."""
        return len(self.states)

    @property
    def m(self) -> int:
        """Number of inputs."""
        return len(self.inputs)

    @property
    def p(self) -> int:
        """Number of outputs."""
        return self.h.shape[0]

    @property
    def state_names(self) -> tuple[str, ...]:
        return tuple(s.name for s in self.states)

    @property
    def input_names(self) -> tuple[str, ...]:
        return tuple(u.name for u in self.inputs)

    def with_parameters(self, values: Mapping[str, float]) -> Model:
        """A copy with some parameter values replaced (names must be declared parameters)."""
        by_name = {p.name: p for p in self.parameters}
        unknown = sorted(set(values) - set(by_name))
        if unknown:
            raise ModelError(f"unknown parameter(s) {', '.join(unknown)} (the model declares "
                             f"{', '.join(sorted(by_name)) or 'none'})")
        params = dict(self.parameters)
        for k, v in values.items():
            if not is_finite_number(v):
                raise ModelError(f"parameter {k} must be a finite number, got {v!r}")
            params[by_name[k]] = float(v)
        return dataclasses.replace(self, parameters=params)

    def numeric(self, expr):
        """``expr`` with the parameter values substituted."""
        return expr.xreplace({k: sympy.Float(v) for k, v in self.parameters.items()})

    def vector_field(self) -> sympy.ImmutableMatrix:
        """``f(x) + g(x) u``, shape (n, 1)."""
        return sympy.ImmutableMatrix(self.f + self.g * sympy.Matrix(self.inputs))


def parse_extension(text: str | None):
    """A dynamic-extension request from text: ``None``/``""`` (none), ``"auto"``, or
    ``"u1=2,u2=0"`` → ``{"u1": 2, "u2": 0}`` (integrators per input). Raises :class:`ModelError`."""
    if text is None or text == "":
        return None
    if text == "auto":
        return "auto"
    out: dict[str, int] = {}
    for part in str(text).split(","):
        name, sep, k = part.partition("=")
        if not sep or not k.strip().isdigit() or not name.strip():
            raise ModelError(f"a dynamic extension is 'auto' or input=count[,input=count], got "
                             f"{text!r}")
        out[name.strip()] = int(k)
    return out


# ------------------------------------------------------------------------------------------------
# YAML model files
# ------------------------------------------------------------------------------------------------
def _names(d: Mapping, key: str, kind: str, required: bool = True) -> list[str]:
    v = d.get(key)
    if v is None:
        if required:
            raise ModelError(f"the model file has no '{key}' (a list of {kind} names)")
        return []
    if isinstance(v, str):
        v = [v]
    if not isinstance(v, Sequence):
        raise ModelError(f"'{key}' must be a list of {kind} names, got {v!r}")
    return [check_name(s, kind) for s in v]


def _list(d: Mapping, key: str, required: bool = True):
    v = d.get(key)
    if v is None:
        if required:
            raise ModelError(f"the model file has no '{key}'")
        return None
    if isinstance(v, (str, int, float)):
        v = [v]
    if not isinstance(v, (list, tuple)):
        raise ModelError(f"'{key}' must be a list, got {type(v).__name__}")
    return list(v)


def model_from_dict(d: Mapping[str, Any], *, source: str = "model") -> Model:
    """Build a :class:`Model` from a parsed model file (module docstring).

    Raises
    ------
    ModelError
        For unknown keys, undeclared symbols, wrong dimensions, unsafe expressions, ...
    """
    if not isinstance(d, Mapping):
        raise ModelError(f"{source} must be a mapping with states, inputs, f, g and h")
    unknown = sorted(set(d) - _KEYS)
    if unknown:
        raise ModelError(f"{source} has unknown keys {', '.join(map(str, unknown))} (allowed: "
                         f"{', '.join(sorted(_KEYS))})")
    states = _names(d, "states", "state")
    inputs = _names(d, "inputs", "input")
    params_raw = d.get("parameters") or {}
    if not isinstance(params_raw, Mapping):
        raise ModelError("'parameters' must be a mapping name: value")
    symbols: dict[str, sympy.Expr] = {}
    x = [sympy.Symbol(s, real=True) for s in states]
    u = [sympy.Symbol(s, real=True) for s in inputs]
    params: dict[sympy.Symbol, float] = {}
    for k, v in params_raw.items():
        check_name(k, "parameter")
        if not is_finite_number(v):
            shown = repr(v) if len(repr(v)) <= 24 else f"{repr(v)[:16]}… ({len(repr(v))} digits)"
            raise ModelError(f"parameter {k} must be a finite number, got {shown}")
        params[sympy.Symbol(k, real=True)] = float(v)
    all_names = states + inputs + [p.name for p in params]
    dup = sorted({s for s in all_names if all_names.count(s) > 1})
    if dup:
        raise ModelError(f"the names {', '.join(dup)} are declared more than once (states, inputs "
                         "and parameters must all differ)")
    symbols.update({s.name: s for s in x})
    symbols.update({p.name: p for p in params})
    # Inputs are visible to the parser only so that "f uses u" gets its own sentence.
    parse_syms = dict(symbols)
    parse_syms.update({s.name: s for s in u})
    defs_raw = d.get("definitions") or {}
    if not isinstance(defs_raw, Mapping):
        raise ModelError("'definitions' must be a mapping name: expression (in order)")
    # what the declared names are, for the message of an unknown one
    groups = {"states": list(states), "inputs": list(inputs),
              "parameters": [p.name for p in params], "definitions": []}

    def parse(text, where):
        return parse_expression(text, parse_syms, where, groups=groups)

    for k, v in defs_raw.items():
        check_name(k, "definition")
        if k in parse_syms:
            raise ModelError(f"definition {k!r} reuses the name of a state, input or parameter")
        parse_syms[k] = parse(v, f"definition {k}")
        groups["definitions"].append(k)

    n, m = len(x), len(u)
    f_raw = _list(d, "f")
    if len(f_raw) != n:
        raise ModelError(f"f has {len(f_raw)} entries but there are {n} states")
    f = [parse(e, f"f[{i}]") for i, e in enumerate(f_raw)]

    g_raw = d.get("g")
    if g_raw is None:
        raise ModelError("the model file has no 'g' (the input vector fields, one column per "
                         "input)")
    if isinstance(g_raw, Mapping):
        missing = [s for s in inputs if s not in g_raw]
        extra = [str(s) for s in g_raw if s not in inputs]
        if missing or extra:
            raise ModelError(f"g as a mapping needs exactly one column per input ({', '.join(inputs)})"
                             + (f"; missing {', '.join(missing)}" if missing else "")
                             + (f"; unknown {', '.join(extra)}" if extra else ""))
        cols = []
        for s in inputs:
            col = g_raw[s] if isinstance(g_raw[s], (list, tuple)) else [g_raw[s]]
            if len(col) != n:
                raise ModelError(f"g[{s}] has {len(col)} entries but there are {n} states")
            cols.append([parse(e, f"g[{s}][{i}]")
                         for i, e in enumerate(col)])
        g = sympy.Matrix(cols).T
    else:
        if not isinstance(g_raw, (list, tuple)):
            raise ModelError("g must be a list (one column per input)")
        rows = list(g_raw)
        if m == 1 and all(not isinstance(r, (list, tuple)) for r in rows):
            rows = [[r] for r in rows]
        if len(rows) != n or any(not isinstance(r, (list, tuple)) or len(r) != m for r in rows):
            shape = (f"{len(rows)} rows" if all(isinstance(r, (list, tuple)) for r in rows)
                     else "a mix of rows and entries")
            raise ModelError(f"g must be {n}×{m} (one row per state, one column per input), got "
                             f"{shape}" + ("" if m == 1 else "; write it as rows of "
                                           f"{m} entries or as {{input: column}}"))
        g = sympy.Matrix([[parse(e, f"g[{i}][{j}]")
                           for j, e in enumerate(r)] for i, r in enumerate(rows)])
    h_raw = _list(d, "h")
    h = [parse(e, f"h[{i}]") for i, e in enumerate(h_raw)]
    outputs = _names(d, "outputs", "output", required=False)
    eq_raw = d.get("equilibrium")
    eq: tuple[float, ...] = ()
    if eq_raw is not None:
        if isinstance(eq_raw, Mapping):
            bad = [str(k) for k in eq_raw if k not in states]
            if bad:
                raise ModelError(f"equilibrium names {', '.join(bad)}, which are not states")
            eq_raw = [eq_raw.get(s, 0.0) for s in states]
        if not isinstance(eq_raw, (list, tuple)) or len(eq_raw) != n:
            raise ModelError(f"equilibrium must list {n} values (one per state)")
        pvals = {k: sympy.Float(v) for k, v in params.items()}
        vals = []
        for i, e in enumerate(eq_raw):
            ex = parse_expression(e, {p.name: p for p in params}, f"equilibrium[{i}]",
                                  groups={"parameters": [p.name for p in params]})
            try:
                vals.append(float(ex.xreplace(pvals)))
            except TypeError:
                raise ModelError(f"equilibrium[{i}] = {e} is not a number") from None
        eq = tuple(vals)
    eta_raw = _list(d, "eta", required=False)
    eta = None
    if eta_raw is not None:
        eta = sympy.ImmutableMatrix([parse(e, f"eta[{i}]")
                                     for i, e in enumerate(eta_raw)])
    return Model(states=tuple(x), inputs=tuple(u), f=sympy.ImmutableMatrix(f),
                 g=sympy.ImmutableMatrix(g), h=sympy.ImmutableMatrix(h), parameters=params,
                 name=str(d.get("name", source)), description=str(d.get("description", "")),
                 output_names=tuple(outputs), equilibrium=eq, eta=eta,
                 dynamic_extension=d.get("dynamic_extension"))


def load_model(path: str | Path) -> Model:
    """Read a YAML model file (module docstring) into a validated :class:`Model`.

    Raises
    ------
    ModelError
        If the file is missing, is not YAML, or describes a bad model.
    """
    import yaml

    p = Path(path)
    try:
        text = p.read_text()
    except OSError as exc:
        raise ModelError(f"cannot read the model file {p}: {exc.strerror or exc}") from None
    try:
        data = yaml.safe_load(text)
    except yaml.YAMLError as exc:
        raise ModelError(f"{p} is not valid YAML: {str(exc).splitlines()[0]}") from None
    return model_from_dict(data, source=p.name)
