"""``fblin derive MODEL.yaml``: a Markdown report (math in LaTeX) of the whole derivation.

Sections: the model, Lie derivatives, relative degree (generic and at ``x*``), decoupling matrix and
where it is singular, the linearizing law, the normal form, internal and zero dynamics with the
minimum-phase verdict, the dynamic extension when one was needed, warnings, and (``--code``) the
generated Python. ``--format json`` (``--json``) writes the same derivation machine-readable
(:mod:`fblin_ros.symbolic.serialize`, ``docs/derivation.schema.json``: a ``model_controller`` can
load it instead of deriving), ``--format latex`` a LaTeX document. A bad model prints one
sentence on stderr and exits with status 2.
"""
from __future__ import annotations

import argparse
import math
import sys
import time
from collections.abc import Sequence

import numpy as np
import sympy

from fblin_ros.symbolic.derive import Derivation, derive, display
from fblin_ros.symbolic.model import Model, load_model, parse_extension
from fblin_ros.symbolic.numeric import dag_size, tree_size
from fblin_ros.symbolic.parse import ModelError, parse_expression


#: an expression of more nodes than this (as printed: :func:`numeric.tree_size`) is shown shortened
SHOW_NODES = 160
#: seconds the report may spend simplifying what it shows (:func:`derive.display`); past them the
#: remaining expressions are shown as derived
SIMPLIFY_BUDGET_S = 2.0


class Shown:
    """What one report shows: each expression simplified while :data:`SIMPLIFY_BUDGET_S` lasts,
    and shortened beyond :data:`SHOW_NODES` nodes (leading terms, then ``⋯ (k more terms)``);
    ``shortened`` counts the expressions shown in part, so the report can say so."""

    def __init__(self, budget_s: float = SIMPLIFY_BUDGET_S, max_nodes: int = SHOW_NODES):
        self.deadline = time.monotonic() + budget_s
        self.max_nodes = max_nodes
        self.shortened = 0
        self.unsimplified = 0

    def tex(self, e, simplify: bool = True) -> str:
        if not isinstance(e, sympy.Basic):
            return sympy.latex(e)
        if tree_size(e, self.max_nodes) > self.max_nodes:
            self.shortened += 1
            return self._short(e, self.max_nodes)
        if simplify and isinstance(e, sympy.Expr) and not e.is_Atom:
            if time.monotonic() < self.deadline:
                e = display(e)
            else:
                self.unsimplified += 1
        return sympy.latex(e)

    def _short(self, e, budget: int) -> str:
        budget = max(budget, 8)
        if tree_size(e, budget) <= budget:
            return sympy.latex(e, order="none")
        if e.is_Mul:
            num, den = sympy.fraction(e)
            if den != 1:
                return rf"\frac{{{self._short(num, budget // 2)}}}{{{self._short(den, budget // 2)}}}"
            parts = []
            for f in e.args:
                t = self._short(f, budget // len(e.args))
                parts.append(rf"\left({t}\right)" if f.is_Add else t)
            return " ".join(parts)
        if e.is_Add:
            keep, used = [], 0
            for t in e.args:
                size = tree_size(t, budget)
                if used + size > budget:
                    break
                keep.append(t)
                used += size
            shown = (sympy.latex(sympy.Add(*keep, evaluate=False), order="none") if keep
                     else self._short(e.args[0], budget))
            rest = len(e.args) - max(len(keep), 1)
            return shown + rf" + \cdots\ \text{{({rest} more term{'s' if rest != 1 else ''})}}"
        return rf"\langle\text{{{e.func.__name__}, {dag_size(e)} nodes}}\rangle"

    def note(self) -> list[str]:
        """The report's line on what it shortened or left unsimplified ([] when nothing)."""
        out = []
        if self.shortened:
            out.append(f"- shortened: {self.shortened} expression(s) of more than "
                       f"{self.max_nodes} nodes are shown in part (leading terms, then "
                       "$\\cdots$); `fblin derive --json` has them in full and `--code` as "
                       "generated code")
        if self.unsimplified:
            out.append(f"- {self.unsimplified} expression(s) are shown as derived, not "
                       f"simplified (the report's {SIMPLIFY_BUDGET_S:g} s simplification budget "
                       "ran out)")
        return out + [""] if out else []


def _tex(e, sh: Shown | None = None) -> str:
    return (sh or Shown()).tex(e)


def _col(items: Sequence, sh: Shown | None = None, simplify: bool = True) -> str:
    sh = sh or Shown()
    return (r"\begin{bmatrix}" + r" \\ ".join(sh.tex(e, simplify) for e in items)
            + r"\end{bmatrix}")


def _mat(M, sh: Shown | None = None, simplify: bool = True) -> str:
    sh = sh or Shown()
    M = sympy.Matrix(M)
    rows = [" & ".join(sh.tex(M[i, j], simplify) for j in range(M.shape[1]))
            for i in range(M.shape[0])]
    return r"\begin{bmatrix}" + r" \\ ".join(rows) + r"\end{bmatrix}"


def _num(a) -> str:
    a = np.asarray(a)
    if np.iscomplexobj(a) and np.all(np.abs(a.imag) < 1e-12):
        a = a.real
    if a.ndim == 2:  # a matrix: rows separated by semicolons
        return "; ".join(_num(row) for row in a)
    if np.iscomplexobj(a):
        return ", ".join(f"{z.real:.6g}{z.imag:+.6g}i" for z in a.ravel())
    return ", ".join(f"{v:.6g}" for v in a.ravel())


def model_section(m: Model, sh: Shown | None = None) -> list[str]:
    """The model as given (expressions as written, not simplified; large ones shortened)."""
    sh = sh or Shown()

    def _tex(e):
        return sh.tex(e, simplify=False)

    def _col(items):
        return globals()["_col"](items, sh, simplify=False)

    def _mat(M):
        return globals()["_mat"](M, sh, simplify=False)

    out = [f"- states $x = ({', '.join(_tex(s) for s in m.states)})$, inputs "
           f"$u = ({', '.join(_tex(u) for u in m.inputs)})$, outputs "
           f"$y = ({', '.join(m.output_names)})$",
           "",
           rf"$$\dot x = f(x) + g(x)\,u,\quad f(x) = {_col(m.f)},\quad g(x) = {_mat(m.g)},"
           rf"\quad y = h(x) = {_col(m.h)}$$", ""]
    if m.parameters:
        out += ["| parameter | value |", "|---|---|"]
        out += [f"| ${_tex(k)}$ | {v:g} |" for k, v in m.parameters.items()]
        out.append("")
    out.append(f"- equilibrium $x^* = ({_num(m.equilibrium)})$")
    return out


def render(d: Derivation, *, code: bool = False, budget_s: float = SIMPLIFY_BUDGET_S,
           max_nodes: int = SHOW_NODES) -> str:
    """The Markdown report of ``d``: expressions simplified for ``budget_s`` seconds in all, and
    those of more than ``max_nodes`` nodes shortened (:class:`Shown`; the report says so)."""
    sh = Shown(budget_s, max_nodes)

    def _tex(e):
        return sh.tex(e)

    def _col(items):
        return globals()["_col"](items, sh)

    def _mat(M):
        return globals()["_mat"](M, sh)

    def model_section(model):
        return globals()["model_section"](model, sh)

    m, orig = d.model, d.original
    L: list[str] = [f"# Feedback linearization of `{orig.name}`", ""]
    if orig.description:
        L += [orig.description, ""]
    L += ["## Model", ""] + model_section(orig) + [""]
    if d.extension:
        ext = ", ".join(f"{'one integrator' if k == 1 else f'{k} integrators'} on "
                        f"${_tex(sympy.Symbol(u))}$" for u, k in d.extension.items())
        gam = tuple(d.original_gamma) if d.original_gamma else "?"
        why = (f"The decoupling matrix of the model as given (relative degree {gam}) is singular "
               "everywhere, so no static feedback linearizes it; the inputs are delayed by "
               "integrators" if d.original_singular else
               f"The model as given has relative degree {gam}; as requested, the inputs are "
               "delayed by integrators")
        L += ["## Dynamic extension", "",
              f"{why} (lecture 2.2): {ext}. The compensator states "
              f"${', '.join(_tex(s) for s in m.states[orig.n:])}$ join the state and the new "
              f"inputs are ${', '.join(_tex(u) for u in m.inputs)}$; the controller integrates "
              "them (dynamic feedback).", ""] + model_section(m) + [""]
    L += ["## Lie derivatives (3.1)", ""]
    for o in d.outputs:
        L.append(f"Output ${o.name} = {_tex(o.lf[0])}$:")
        L.append("")
        for k in range(o.gamma + 1):
            L.append(f"- $L_f^{{{k}}} h = {_tex(o.lf[k])}$")
        for k, row in enumerate(o.lglf):
            L.append(f"- $L_g L_f^{{{k}}} h = {_mat(row)}$")
        L.append("")
    L += ["## Relative degree (Definition 1, 3.2)", "",
          f"- generic: $\\gamma = {tuple(d.gamma) if len(d.gamma) > 1 else d.gamma[0]}$, "
          f"$\\rho = \\sum\\gamma_i = {d.rho}$ of $n = {m.n}$ states"]
    strict = d.strict_at_point
    L.append(f"- at $x^*$: {'well defined' if strict else 'not defined'} "
             f"($G(x^*) = [{_num(d.G_at_point)}]$"
             f"{'' if strict else ', singular'})")
    if d.operating_point:
        L.append(f"- operating point $x^* = ({_num(m.equilibrium)})$: {d.operating_point}")
    L += ["", "## Decoupling matrix", "",
          f"$$G(x) = {_mat(d.G)},\\qquad \\det G = {_tex(d.det_G)}$$", "",
          f"- singular {d.singular_where}", "",
          "## Linearizing law (errata 3)", "",
          f"$$u = G^{{-1}}(x)\\left(v - {_col(d.b)}\\right) = {_col(d.law)}$$", "",
          "giving " + ", ".join(f"${o.name}^{{({o.gamma})}} = {_tex(v)}$"
                                for o, v in zip(d.outputs, d.v)), ""]
    nf = d.normal_form
    L += ["## Normal form (3.3, Definition 2)", ""]
    L.append(f"$$z = {_col(nf.z)}$$")
    L.append("")
    L.append(f"- $\\eta$: {nf.eta_source}"
             + (f" — $\\eta = {_col(nf.eta)}$" if nf.eta else ""))
    if nf.distribution:
        L.append(f"- input distribution $\\Delta = \\operatorname{{span}}\\{{g_j\\}}$: {nf.distribution}")
    if nf.problem:
        L.append(f"- problem: {nf.problem}")
    L.append(f"- $\\operatorname{{rank}}\\,\\partial\\Phi = {nf.rank_generic}$ generically, "
             f"{nf.rank_at_point} at $x^*$ (need {m.n})")
    if m.n <= 4 and nf.eta:
        try:
            det_j = sympy.simplify(nf.jacobian.det())
            L.append(f"- $\\det\\partial\\Phi = {_tex(det_j)}$")
        except (ValueError, TypeError):  # pragma: no cover
            pass
    if nf.inverse is not None:
        L.append(f"- inverse $x = \\Phi^{{-1}}({', '.join(_tex(s) for s in nf.z_symbols + nf.eta_symbols)})"
                 f" = {_col(nf.inverse)}$")
    else:
        L.append("- inverse: not found in closed form by elimination" if nf.eta is not None
                 or not nf.eta_symbols else "- inverse: none (no η)")
    L += ["", "## Internal and zero dynamics (Definition 3)", ""]
    if nf.eta is not None and nf.eta:
        if nf.internal is not None:
            L.append(f"$$\\dot\\eta = w(z, \\eta) = {_col(nf.internal)}$$")
            L.append("")
        else:
            L.append("- $w(z, \\eta)$: not written in closed form (no elimination found)")
        if nf.zero_dynamics is not None:
            L.append(f"$$\\text{{zero dynamics: }}\\dot\\eta = w(z^*, \\eta) = "
                     f"{_col(nf.zero_dynamics)}$$")
            L.append("")
        if nf.linearization is not None:
            L.append(f"- linearization at $\\eta^*$: $\\partial w/\\partial\\eta = "
                     f"[{_num(nf.linearization)}]$, eigenvalues {_num(nf.eigenvalues)}")
    L.append(f"- **verdict: {nf.verdict}**")
    L.append("")
    if d.warnings:
        L += ["## Warnings", ""] + [f"- {w}" for w in d.warnings] + [""]
    note = sh.note()
    if note:
        L += ["## Shown in part", ""] + note
    if code:
        c = d.compile()
        L += ["## Generated code", "", "```python", c.law.source.rstrip(), "", c.outputs.source.rstrip()]
        if c.phi is not None:
            L += ["", c.phi.source.rstrip()]
        if c.phi_inverse is not None:
            L += ["", c.phi_inverse.source.rstrip()]
        L += ["```", ""]
    return "\n".join(L)


def _parse_point(entries) -> dict[str, float]:
    """``--at state=value ...`` → ``{state: value}`` (finite numbers; names checked by derive)."""
    point: dict[str, float] = {}
    for entry in entries:
        name, sep, value = entry.partition("=")
        name = name.strip()
        if not sep or not name:
            raise ModelError(f"--at takes state=value (a state, or a compensator state of the "
                             f"dynamic extension such as u1), got {entry!r}")
        try:
            val = float(value)
        except ValueError:
            raise ModelError(f"--at {entry!r}: {value!r} is not a number") from None
        if not math.isfinite(val):
            raise ModelError(f"--at {entry!r}: {value!r} is not a finite number")
        point[name] = val
    return point


_LATEX_ESCAPES = {"\\": r"\textbackslash{}", "&": r"\&", "%": r"\%", "#": r"\#", "_": r"\_",
                  "{": r"\{", "}": r"\}", "~": r"\textasciitilde{}", "^": r"\^{}"}


def _latex_text(text: str) -> str:
    """Markdown inline text → LaTeX: ``$…$`` kept, `code` → \\texttt, **bold** → \\textbf."""
    out = []
    for k, part in enumerate(text.split("$")):
        if k % 2:  # inside $…$
            out.append(f"${part}$")
            continue
        esc = "".join(_LATEX_ESCAPES.get(ch, ch) for ch in part)
        bits = esc.split("`")
        esc = "".join(f"\\texttt{{{b}}}" if j % 2 else b for j, b in enumerate(bits))
        bits = esc.split("**")
        esc = "".join(f"\\textbf{{{b}}}" if j % 2 else b for j, b in enumerate(bits))
        out.append(esc)
    return "".join(out)


def render_latex(d: Derivation, *, code: bool = False) -> str:
    """The report of ``d`` as a LaTeX document (the Markdown report's content; Unicode text, so
    compile it with lualatex or xelatex)."""
    md = render(d, code=code).splitlines()
    L = [r"\documentclass[a4paper]{article}", r"\usepackage{amsmath,amssymb}",
         r"\usepackage{fontspec}", r"\usepackage[margin=2cm]{geometry}",
         r"\allowdisplaybreaks", r"\begin{document}"]
    in_list = in_code = False
    table: list[list[str]] = []

    def flush_table():
        if table:
            L.append(r"\begin{tabular}{" + "l" * len(table[0]) + "}")
            L.extend(" & ".join(_latex_text(c) for c in row) + r" \\" for row in table)
            L.append(r"\end{tabular}")
            table.clear()

    for line in md:
        if in_code:
            if line.startswith("```"):
                L.append(r"\end{verbatim}")
                in_code = False
            else:
                L.append(line)
            continue
        if not line.startswith("- ") and in_list:
            L.append(r"\end{itemize}")
            in_list = False
        if not line.startswith("|"):
            flush_table()
        if line.startswith("```"):
            L.append(r"\begin{verbatim}")
            in_code = True
        elif line.startswith("# "):
            L.append(rf"\section*{{{_latex_text(line[2:])}}}")
        elif line.startswith("## "):
            L.append(rf"\subsection*{{{_latex_text(line[3:])}}}")
        elif line.startswith("$$") and line.endswith("$$"):
            L.append(r"\[" + line[2:-2] + r"\]")
        elif line.startswith("- "):
            if not in_list:
                L.append(r"\begin{itemize}")
                in_list = True
            L.append(r"\item " + _latex_text(line[2:]))
        elif line.startswith("|"):
            cells = [c.strip() for c in line.strip("|").split("|")]
            if not all(set(c) <= {"-"} for c in cells):
                table.append(cells)
        elif line.strip():
            L.append(_latex_text(line))
        else:
            L.append("")
    if in_list:
        L.append(r"\end{itemize}")
    flush_table()
    L.append(r"\end{document}")
    return "\n".join(L)


FORMATS = ("markdown", "json", "latex")


def add_arguments(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("model", help="model file (YAML: states, inputs, parameters, f, g, h)")
    parser.add_argument("--extend", metavar="auto|u=k,...",
                        help="dynamic extension: 'auto' when G is singular, or integrators per input")
    parser.add_argument("--eta", nargs="+", metavar="EXPR",
                        help="internal coordinates η(x) to check instead of searching")
    parser.add_argument("--at", nargs="+", metavar="STATE=VALUE",
                        help="the point x* (default the model's equilibrium; with a dynamic "
                        "extension also its compensator states, e.g. u1=2): relative degree, "
                        "G(x*) and zero dynamics there; unnamed states keep their x* value")
    parser.add_argument("--code", action="store_true", help="append the generated Python code")
    parser.add_argument("--format", choices=FORMATS, default=None,
                        help="markdown (default), json (machine-readable: every expression as "
                        "text and srepr with its value at x*; docs/derivation.schema.json) or "
                        "latex (a document)")
    parser.add_argument("--json", nargs="?", const="-", metavar="FILE",
                        help="the same as --format json, to FILE (no FILE or '-': stdout or -o)")
    parser.add_argument("-o", "--output", metavar="FILE", help="write the report to FILE")


def main(args: argparse.Namespace | None = None) -> int:
    if args is None:  # pragma: no cover - used via `fblin derive`
        p = argparse.ArgumentParser(prog="fblin derive")
        add_arguments(p)
        args = p.parse_args()
    fmt = getattr(args, "format", None) or ("json" if getattr(args, "json", False)
                                             else "markdown")
    if getattr(args, "json", False) and fmt != "json":
        print(f"fblin derive: --json and --format {fmt} contradict each other", file=sys.stderr)
        return 2
    try:
        model = load_model(args.model)
        extend = parse_extension(args.extend)  # None: as the model file says
        at = _parse_point(args.at) if getattr(args, "at", None) else None
        eta = None
        if args.eta:
            syms = {s.name: s for s in model.states}
            syms.update({p.name: p for p in model.parameters})
            eta = [parse_expression(e, syms, f"--eta[{i}]",
                                    groups={"states": list(model.state_names),
                                            "parameters": [p.name for p in model.parameters]})
                   for i, e in enumerate(args.eta)]
        d = derive(model, extend=extend, eta=eta, at=at)
        if fmt == "json":
            from fblin_ros.symbolic.serialize import derivation_to_json, dumps

            text = dumps(derivation_to_json(d, source=args.model))
        elif fmt == "latex":
            text = render_latex(d, code=args.code)
        else:
            text = render(d, code=args.code)
    except ModelError as exc:
        print(f"fblin derive: {exc}", file=sys.stderr)
        return 2
    json_file = getattr(args, "json", None)
    output = args.output or (json_file if json_file not in (None, False, "-") else None)
    if output:
        with open(output, "w") as fh:
            fh.write(text + "\n")
    else:
        print(text)
    return 0
