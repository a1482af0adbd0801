"""A derivation as JSON (``fblin derive --json``) and back, without ``eval``.

Every expression is stored as ``{"text": str(e), "srepr": sympy.srepr(e), "at_point": value}``:
``srepr`` is exact (``Float('0.0833…', precision=53)``, ``Rational(1, 3)``), ``text`` is for people,
``at_point`` the value at the operating point ``x*`` (for the law: ``u(x*, v = 0)``; for ``Φ⁻¹``,
``w`` and the zero dynamics: at ``(z*, η*) = Φ(x*)``), a finite number or null. Numbers are finite
(``json.dumps(allow_nan=False)``). The layout is ``docs/derivation.schema.json``.

Reading (:func:`derivation_from_json`, :func:`load_derivation`) rebuilds every expression from its
``srepr`` with a whitelist reader (:func:`read_srepr`): Python's ``ast`` of the text, calls of known
sympy constructors only, symbols only of the declared names, numeric powers bounded before they
are evaluated, and checked like a model file's expressions (finite numbers): the same canonical
expressions come back (``==``). The rebuilt
:class:`~fblin_ros.symbolic.derive.Derivation` compiles to the same law as the one derived in
process.
"""
from __future__ import annotations

import ast
import hashlib
import json
import math
from collections.abc import Iterable, Mapping
from pathlib import Path
from typing import Any

import numpy as np
import sympy

from fblin_ros.symbolic.derive import Derivation, NormalForm, OutputDegree
from fblin_ros.symbolic.model import Model
from fblin_ros.symbolic.parse import ModelError, _check_exponents, _check_finite

FORMAT = "fblin_ros.derivation"
VERSION = 1
MAX_SREPR = 200_000  # characters per stored expression

_CONSTRUCTORS: dict[str, Any] = {
    "Add": sympy.Add, "Mul": sympy.Mul, "Pow": sympy.Pow,
    "sin": sympy.sin, "cos": sympy.cos, "tan": sympy.tan, "asin": sympy.asin,
    "acos": sympy.acos, "atan": sympy.atan, "atan2": sympy.atan2, "sinh": sympy.sinh,
    "cosh": sympy.cosh, "tanh": sympy.tanh, "exp": sympy.exp, "log": sympy.log,
    "Abs": sympy.Abs, "sign": sympy.sign,
}
_NUMBERS = {"Integer", "Rational", "Float"}
_CONSTANTS = {"pi": sympy.pi, "E": sympy.E, "nan": None, "zoo": None, "oo": None}


# ------------------------------------------------------------------------------------------------
# reading srepr safely
# ------------------------------------------------------------------------------------------------
def read_srepr(text: str, symbols: Mapping[str, sympy.Symbol], where: str) -> sympy.Expr:
    """The expression ``sympy.srepr`` wrote, rebuilt from a whitelist (module docstring).

    Raises
    ------
    ModelError
        For anything but known constructors of declared symbols and finite numbers.
    """
    if not isinstance(text, str) or not text:
        raise ModelError(f"{where} must be a non-empty srepr string")
    if len(text) > MAX_SREPR:
        raise ModelError(f"{where} is longer than {MAX_SREPR} characters")
    try:
        tree = ast.parse(text, mode="eval").body
    except SyntaxError as exc:
        raise ModelError(f"{where} is not an srepr expression ({exc.msg} at column "
                         f"{exc.offset})") from None

    def bad(node, why):
        raise ModelError(f"{where}: {why} at column {getattr(node, 'col_offset', 0) + 1} is not "
                         "allowed in a saved derivation")

    def build(node):
        if isinstance(node, ast.Name):
            if node.id in _CONSTANTS and _CONSTANTS[node.id] is not None:
                return _CONSTANTS[node.id]
            bad(node, f"the name {node.id!r}")
        if isinstance(node, ast.UnaryOp) and isinstance(node.op, ast.USub) \
                and isinstance(node.operand, ast.Constant):
            return -node.operand.value
        if isinstance(node, ast.Constant) and isinstance(node.value, (int, str)) \
                and not isinstance(node.value, bool):
            return node.value
        if not isinstance(node, ast.Call) or not isinstance(node.func, ast.Name):
            bad(node, f"a {type(node).__name__}")
        name = node.func.id
        kwargs = {}
        for kw in node.keywords:
            if not isinstance(kw.value, ast.Constant):
                bad(kw, f"the keyword {kw.arg!r}")
            kwargs[kw.arg] = kw.value.value
        if name == "Symbol":
            if len(node.args) != 1 or not isinstance(node.args[0], ast.Constant):
                bad(node, "a Symbol without a name")
            sname = node.args[0].value
            if sname not in symbols:
                raise ModelError(f"{where} uses the symbol {sname!r}, which the derivation does "
                                 f"not declare ({', '.join(symbols)})")
            if set(kwargs) - {"real"}:
                bad(node, "a Symbol assumption other than real")
            return symbols[sname]
        args = [build(a) for a in node.args]
        if name in _NUMBERS:
            if kwargs and (name != "Float" or set(kwargs) != {"precision"}):
                bad(node, f"{name} keywords")
            if name == "Integer" and len(args) == 1 and isinstance(args[0], int):
                if abs(args[0]) > 10**308:
                    raise ModelError(f"{where} has an integer beyond ±1e308")
                return sympy.Integer(args[0])
            if name == "Rational" and len(args) == 2 and all(isinstance(a, int) for a in args):
                if args[1] == 0 or max(abs(a) for a in args) > 10**308:
                    raise ModelError(f"{where} has a rational that is not finite")
                return sympy.Rational(*args)
            if name == "Float" and len(args) == 1 and isinstance(args[0], str):
                prec = int(kwargs.get("precision", 53))
                if not 1 <= prec <= 4096:
                    raise ModelError(f"{where} has a Float precision {prec} out of range")
                try:
                    value = sympy.Float(args[0], precision=prec)
                except ValueError:
                    bad(node, f"the Float {args[0]!r}")
                return value
            bad(node, f"{name}({', '.join(map(repr, args))})")
        if name not in _CONSTRUCTORS:
            bad(node, f"the call of {name!r}")
        if kwargs or not all(isinstance(a, sympy.Basic) for a in args):
            bad(node, f"the arguments of {name}")
        if name == "Pow" and len(args) == 2 and args[1].is_number:
            # bound exact powers before they are evaluated (Pow(Pow(9, 1000), 1000))
            base, e = args
            try:
                mag = abs(float(e))
                size = mag * (math.log10(abs(float(base))) if base.is_number and base != 0
                              else 0.0)
            except (TypeError, ValueError, OverflowError):
                mag = size = math.inf
            if mag > 1000 or size > 400:
                raise ModelError(f"{where} raises to the exponent {e}, beyond the allowed "
                                 "magnitude")
        return _CONSTRUCTORS[name](*args)

    try:
        expr = build(tree)
    except RecursionError:
        raise ModelError(f"{where} is nested too deeply") from None
    if not isinstance(expr, sympy.Expr):
        raise ModelError(f"{where} is not an expression")
    _check_exponents(expr, where)
    _check_finite(expr, where)
    return expr


# ------------------------------------------------------------------------------------------------
# writing
# ------------------------------------------------------------------------------------------------
def _finite(v) -> float | None:
    try:
        c = complex(v)
    except (TypeError, ValueError, OverflowError):
        return None
    if not (math.isfinite(c.real) and math.isfinite(c.imag)) or abs(c.imag) > 1e-9 * max(
            1.0, abs(c.real)):
        return None
    return float(c.real)


class _Evaluator:
    """Values of expressions at the operating point: ``x*``, ``v = 0``, ``(z*, η*) = Φ(x*)``."""

    def __init__(self, d: Derivation):
        m = d.model
        self.subs = {k: sympy.Float(v, 30) for k, v in m.parameters.items()}
        self.subs.update({s: sympy.Float(v, 30) for s, v in zip(m.states, m.equilibrium)})
        self.subs.update({v: sympy.Integer(0) for v in d.v})
        nf = d.normal_form
        for s, e in zip(nf.z_symbols + nf.eta_symbols, nf.phi):
            val = self(e)
            if val is not None:
                self.subs[s] = sympy.Float(val, 30)

    def __call__(self, e) -> float | None:
        try:
            return _finite(sympy.sympify(e).xreplace(self.subs).evalf(30))
        except (TypeError, ValueError, ZeroDivisionError):
            return None


def _expr(e, ev: _Evaluator) -> dict:
    e = sympy.sympify(e)
    return {"text": str(e), "srepr": sympy.srepr(e), "at_point": ev(e)}


def _exprs(es: Iterable, ev) -> list[dict]:
    return [_expr(e, ev) for e in es]


def _matrix(M, ev) -> list[list[dict]]:
    M = sympy.Matrix(M)
    return [[_expr(M[i, j], ev) for j in range(M.shape[1])] for i in range(M.shape[0])]


def _numbers(a) -> list:
    a = np.asarray(a)
    if a.ndim == 0:
        return _finite(a)
    return [_numbers(r) for r in a]


def _model_dict(m: Model, ev) -> dict:
    return {"name": m.name, "description": m.description, "states": list(m.state_names),
            "inputs": list(m.input_names),
            "parameters": {p.name: float(v) for p, v in m.parameters.items()},
            "f": _exprs(m.f, ev), "g": _matrix(m.g, ev), "h": _exprs(m.h, ev),
            "outputs": list(m.output_names), "equilibrium": [float(v) for v in m.equilibrium]}


def derivation_to_json(d: Derivation, *, source: str | Path | None = None) -> dict:
    """The JSON document of ``d`` (``docs/derivation.schema.json``). ``source``: the model file,
    whose SHA-256 is recorded so a loader can tell a stale derivation."""
    ev = _Evaluator(d)
    nf = d.normal_form
    eig = None if nf.eigenvalues is None else [
        {"re": _finite(np.real(z)), "im": _finite(np.imag(z))} for z in nf.eigenvalues]
    doc = {
        "format": FORMAT, "version": VERSION,
        "source": None if source is None else {
            "path": Path(source).name,
            "sha256": hashlib.sha256(Path(source).read_bytes()).hexdigest()},
        "model": _model_dict(d.original, ev),
        "extension": dict(d.extension) if d.extension else None,
        "linearized_model": _model_dict(d.model, ev) if d.model is not d.original else None,
        "original_gamma": list(d.original_gamma) if d.original_gamma else None,
        "original_singular": bool(d.original_singular),
        "operating_point": {"x": [float(v) for v in d.model.equilibrium],
                            "states": list(d.model.state_names), "how": d.operating_point},
        "relative_degree": {"gamma": list(d.gamma), "rho": d.rho,
                            "defined_at_point": d.strict_at_point},
        "outputs": [{"name": o.name, "gamma": o.gamma, "lf": _exprs(o.lf, ev),
                     "lglf": [_exprs(row, ev) for row in o.lglf],
                     "at_point": _numbers(np.real_if_close(o.at_point))} for o in d.outputs],
        "v": [s.name for s in d.v],
        "decoupling_matrix": _matrix(d.G, ev),
        "decoupling_matrix_at_point": _numbers(np.real_if_close(d.G_at_point)),
        "det_G": _expr(d.det_G, ev),
        "singular_set": d.singular_where,
        "lf_gamma_h": _exprs(d.b, ev),
        "law": _exprs(d.law, ev),
        "equilibrium_input": {"u": _numbers(d.equilibrium_input),
                              "residual": _finite(d.equilibrium_residual)},
        "normal_form": {
            "z": _exprs(nf.z, ev), "z_symbols": [s.name for s in nf.z_symbols],
            "eta": None if nf.eta is None else _exprs(nf.eta, ev),
            "eta_symbols": [s.name for s in nf.eta_symbols],
            "eta_source": nf.eta_source, "problem": nf.problem,
            "distribution": nf.distribution, "involutive": nf.involutive,
            "rank_generic": nf.rank_generic, "rank_at_point": nf.rank_at_point,
            "phi": _exprs(nf.phi, ev),
            "inverse": None if nf.inverse is None else _exprs(nf.inverse, ev),
            "internal": None if nf.internal is None else _exprs(nf.internal, ev),
            "zero_dynamics": None if nf.zero_dynamics is None else _exprs(nf.zero_dynamics, ev),
            "linearization": None if nf.linearization is None else _numbers(
                np.real_if_close(nf.linearization)),
            "eigenvalues": eig, "verdict": nf.verdict, "minimum_phase": nf.minimum_phase},
        "warnings": list(d.warnings),
    }
    return doc


def dumps(doc: Mapping) -> str:
    """JSON text of a document; refuses NaN and infinities (numbers must be finite)."""
    return json.dumps(doc, indent=1, ensure_ascii=False, allow_nan=False)


def save_derivation(d: Derivation, path: str | Path, *, source: str | Path | None = None) -> None:
    """Write ``d`` to ``path`` as JSON (:func:`derivation_to_json`)."""
    Path(path).write_text(dumps(derivation_to_json(d, source=source)) + "\n")


# ------------------------------------------------------------------------------------------------
# reading
# ------------------------------------------------------------------------------------------------
def _need(doc: Mapping, key: str, kind, where: str):
    if key not in doc:
        raise ModelError(f"{where} has no '{key}'")
    v = doc[key]
    if kind is not None and not isinstance(v, kind):
        raise ModelError(f"{where}['{key}'] must be a JSON {'array' if kind is list else 'object'}")
    return v


def _read_list(items, symbols, where) -> list[sympy.Expr]:
    if not isinstance(items, list):
        raise ModelError(f"{where} must be a list of expressions")
    out = []
    for i, it in enumerate(items):
        if not isinstance(it, Mapping) or "srepr" not in it:
            raise ModelError(f"{where}[{i}] must be an object with 'srepr'")
        out.append(read_srepr(it["srepr"], symbols, f"{where}[{i}]"))
    return out


def _model_from(doc: Mapping, where: str) -> tuple[Model, dict]:
    states = [sympy.Symbol(s, real=True) for s in _need(doc, "states", list, where)]
    inputs = [sympy.Symbol(s, real=True) for s in _need(doc, "inputs", list, where)]
    params_raw = _need(doc, "parameters", dict, where)
    params = {sympy.Symbol(k, real=True): float(v) for k, v in params_raw.items()}
    symbols = {s.name: s for s in (*states, *params)}
    f = _read_list(_need(doc, "f", list, where), symbols, f"{where}.f")
    g_rows = _need(doc, "g", list, where)
    g = [_read_list(r, symbols, f"{where}.g[{i}]") for i, r in enumerate(g_rows)]
    h = _read_list(_need(doc, "h", list, where), symbols, f"{where}.h")
    m = Model(states=tuple(states), inputs=tuple(inputs), f=sympy.ImmutableMatrix(f),
              g=sympy.ImmutableMatrix(g), h=sympy.ImmutableMatrix(h), parameters=params,
              name=str(doc.get("name", "model")), description=str(doc.get("description", "")),
              output_names=tuple(doc.get("outputs") or ()),
              equilibrium=tuple(_need(doc, "equilibrium", list, where)))
    symbols.update({u.name: u for u in inputs})
    return m, symbols


def derivation_from_json(doc: Mapping) -> Derivation:
    """Rebuild the :class:`Derivation` of a document :func:`derivation_to_json` wrote.

    Raises
    ------
    ModelError
        A document of another format or version, or anything the whitelist reader refuses.
    """
    if not isinstance(doc, Mapping) or doc.get("format") != FORMAT:
        raise ModelError(f"not a saved derivation (expected \"format\": \"{FORMAT}\")")
    if doc.get("version") != VERSION:
        raise ModelError(f"a saved derivation of version {doc.get('version')!r}; this fblin_ros "
                         f"reads version {VERSION} (derive the model again)")
    original, _ = _model_from(_need(doc, "model", dict, "the derivation"), "model")
    lin = doc.get("linearized_model")
    model, symbols = (_model_from(lin, "linearized_model") if lin else
                      _model_from(doc["model"], "model"))
    if not lin:
        model = original
    v = tuple(sympy.Symbol(s, real=True) for s in _need(doc, "v", list, "the derivation"))
    symbols.update({s.name: s for s in v})
    outs = []
    for i, o in enumerate(_need(doc, "outputs", list, "the derivation")):
        where = f"outputs[{i}]"
        outs.append(OutputDegree(
            name=str(o["name"]), gamma=int(o["gamma"]),
            lf=tuple(_read_list(o["lf"], symbols, f"{where}.lf")),
            lglf=tuple(sympy.ImmutableMatrix([_read_list(r, symbols, f"{where}.lglf[{k}]")])
                       for k, r in enumerate(o["lglf"])),
            at_point=np.array([np.nan if a is None else a for a in o["at_point"]], float)))
    G_rows = _need(doc, "decoupling_matrix", list, "the derivation")
    G = sympy.ImmutableMatrix([_read_list(r, symbols, f"decoupling_matrix[{i}]")
                               for i, r in enumerate(G_rows)])
    b = sympy.ImmutableMatrix(_read_list(doc["lf_gamma_h"], symbols, "lf_gamma_h"))
    det = read_srepr(_need(doc, "det_G", dict, "the derivation")["srepr"], symbols, "det_G")
    law = sympy.ImmutableMatrix(_read_list(doc["law"], symbols, "law"))
    nfd = _need(doc, "normal_form", dict, "the derivation")
    z_syms = tuple(sympy.Symbol(s, real=True) for s in nfd["z_symbols"])
    eta_syms = tuple(sympy.Symbol(s, real=True) for s in nfd["eta_symbols"])
    new_syms = dict(symbols)
    new_syms.update({s.name: s for s in (*z_syms, *eta_syms)})
    z = tuple(_read_list(nfd["z"], symbols, "normal_form.z"))
    eta = None if nfd.get("eta") is None else tuple(_read_list(nfd["eta"], symbols,
                                                               "normal_form.eta"))
    phi = list(z) + list(eta or ())
    opt = {k: (None if nfd.get(k) is None else tuple(_read_list(nfd[k], new_syms,
                                                                f"normal_form.{k}")))
           for k in ("inverse", "internal", "zero_dynamics")}
    lin_m = nfd.get("linearization")
    eig = nfd.get("eigenvalues")
    nf = NormalForm(
        z=z, eta=eta, eta_source=str(nfd.get("eta_source", "")),
        problem=str(nfd.get("problem", "")),
        jacobian=sympy.ImmutableMatrix(sympy.Matrix(phi).jacobian(sympy.Matrix(model.states))),
        rank_generic=int(nfd.get("rank_generic", 0)),
        rank_at_point=int(nfd.get("rank_at_point", 0)),
        z_symbols=z_syms, eta_symbols=eta_syms, inverse=opt["inverse"], internal=opt["internal"],
        zero_dynamics=opt["zero_dynamics"],
        linearization=None if lin_m is None else np.array(lin_m, float).reshape(len(eta_syms), -1),
        eigenvalues=None if eig is None else np.array([complex(e["re"], e["im"]) for e in eig]),
        verdict=str(nfd.get("verdict", "")), distribution=str(nfd.get("distribution", "")),
        involutive=nfd.get("involutive"))
    ext = doc.get("extension")
    Gp = doc.get("decoupling_matrix_at_point")
    eqi = doc.get("equilibrium_input") or {}
    return Derivation(
        model=model, original=original,
        extension=None if not ext else {str(k): int(n) for k, n in ext.items()},
        original_gamma=None if doc.get("original_gamma") is None else tuple(doc["original_gamma"]),
        outputs=tuple(outs), G=G, b=b, det_G=det, singular_where=str(doc.get("singular_set", "")),
        v=v, law=law,
        G_at_point=np.array([[np.nan if a is None else a for a in r] for r in Gp], float),
        equilibrium_input=np.array([np.nan if a is None else a for a in eqi.get("u", [])], float),
        equilibrium_residual=float(eqi.get("residual") or 0.0), normal_form=nf,
        warnings=tuple(doc.get("warnings", ())),
        original_singular=bool(doc.get("original_singular", False)),
        operating_point=str((doc.get("operating_point") or {}).get("how", "")))


def load_derivation(path: str | Path, *, model_file: str | Path | None = None) -> Derivation:
    """Read a saved derivation (``fblin derive MODEL --json -o FILE``).

    ``model_file``: the model it must have been derived from — refused if the file's SHA-256
    differs from the one recorded (the model changed since: derive it again).

    Raises
    ------
    ModelError
        Missing, not JSON, another format, stale, or refused by the reader.
    """
    p = Path(path)
    try:
        doc = json.loads(p.read_text())
    except OSError as exc:
        raise ModelError(f"cannot read the saved derivation {p}: {exc.strerror or exc}") from None
    except json.JSONDecodeError as exc:
        raise ModelError(f"{p} is not JSON ({exc.msg} at line {exc.lineno} column "
                         f"{exc.colno})") from None
    if model_file is not None:
        src = doc.get("source") if isinstance(doc, Mapping) else None
        digest = hashlib.sha256(Path(model_file).read_bytes()).hexdigest()
        if not src or src.get("sha256") != digest:
            raise ModelError(f"the saved derivation {p.name} was not made from this version of "
                             f"{Path(model_file).name} (its SHA-256 differs): run fblin derive "
                             f"{Path(model_file).name} --json -o {p.name} again")
    return derivation_from_json(doc)
