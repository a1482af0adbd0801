"""``fblin derive MODEL.yaml``: a report of the whole derivation, in plain text by default
(Unicode math, sympy's pretty print: what a terminal shows), ``--format markdown`` in Markdown
with the math in LaTeX.

Sections: the model, Lie derivatives, relative degree (generic and at ``x*``), decoupling matrix and
where it is singular, the linearizing law, the normal form, internal and zero dynamics with the
minimum-phase verdict, the dynamic extension when one was needed, warnings, and (``--code``) the
generated Python. ``--format json`` (``--json``) writes the same derivation machine-readable
(:mod:`fblin_ros.symbolic.serialize`, ``docs/derivation.schema.json``: a ``model_controller`` can
load it instead of deriving), ``--format latex`` a LaTeX document; ``-o FILE`` without
``--format`` takes the format of its extension (.md, .tex, .json; else text). A bad model prints
one sentence on stderr and exits with status 2.
"""
from __future__ import annotations

import argparse
import math
import re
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

    def __init__(self, budget_s: float = SIMPLIFY_BUDGET_S, max_nodes: int = SHOW_NODES,
                 text: bool = False):
        self.deadline = time.monotonic() + budget_s
        self.max_nodes = max_nodes
        self.shortened = 0
        self.unsimplified = 0
        #: plain text: each expression is a placeholder (:func:`_mark`) for its pretty form in
        #: :attr:`forms`, laid out by :func:`to_text`, instead of LaTeX
        self.text = text
        self.forms: list = []

    def _shown(self, e, simplify: bool):
        """``e`` simplified (while the budget lasts), or None when it is to be shortened."""
        if tree_size(e, self.max_nodes) > self.max_nodes:
            self.shortened += 1
            return None
        if simplify and isinstance(e, sympy.Expr) and not e.is_Atom:
            if time.monotonic() < self.deadline:
                return display(e)
            self.unsimplified += 1
        return e

    def tex(self, e, simplify: bool = True) -> str:
        if self.text:
            return self.mark(self.pretty(e, simplify))
        if not isinstance(e, sympy.Basic):
            return sympy.latex(e)
        shown = self._shown(e, simplify)
        return self._short(e, self.max_nodes) if shown is None else sympy.latex(shown)

    # -- plain text --------------------------------------------------------------------------
    def mark(self, form) -> str:
        """A placeholder in the report's lines for the pretty form ``form``."""
        self.forms.append(form)
        return f"\x00{len(self.forms) - 1}\x00"

    def pretty(self, e, simplify: bool = True):
        """The pretty form (sympy's Unicode printer) of an expression or a matrix, simplified and
        shortened as :meth:`tex` does."""
        if isinstance(e, sympy.MatrixBase):
            held: dict[str, object] = {}
            cells = []
            for v in e:
                shown = self._shown(v, simplify)
                if shown is None:  # a cell shown in part stands in the matrix as a placeholder
                    name = f"\x01{len(held)}"
                    held[name] = self._short_text(v, self.max_nodes)
                    shown = sympy.Symbol(name)
                cells.append(shown)
            return _Pretty(held).doprint_form(sympy.Matrix(e.shape[0], e.shape[1], cells))
        if not isinstance(e, sympy.Basic):
            return _Pretty().doprint_form(sympy.sympify(e))
        shown = self._shown(e, simplify)
        return (self._short_text(e, self.max_nodes) if shown is None
                else _Pretty().doprint_form(shown))

    def _short_text(self, e, budget: int):
        """:meth:`_short` as a pretty form."""
        return _shortened(e, budget, _TEXT_PARTS)

    def _short(self, e, budget: int) -> str:
        """``e`` shortened to about ``budget`` tree nodes, as LaTeX: a fraction's parts and a
        product's factors shortened each, a sum's leading terms and how many more, and an
        expression that fits nowhere as its head and size."""
        return _shortened(e, budget, _LATEX_PARTS)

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


class _LatexParts:
    """How :func:`_shortened` writes its pieces in LaTeX."""

    @staticmethod
    def whole(e) -> str:
        return sympy.latex(e, order="none")

    @staticmethod
    def fraction(num: str, den: str) -> str:
        return rf"\frac{{{num}}}{{{den}}}"

    @staticmethod
    def factor(t: str, parens: bool) -> str:
        return rf"\left({t}\right)" if parens else t

    @staticmethod
    def product(parts: list) -> str:
        return " ".join(parts)

    @staticmethod
    def more(shown: str, rest: str) -> str:
        return shown + rf" + \cdots\ \text{{({rest})}}"

    @staticmethod
    def opaque(head: str, nodes: int) -> str:
        return rf"\langle\text{{{head}, {nodes} nodes}}\rangle"


class _TextParts:
    """How :func:`_shortened` writes its pieces as sympy pretty forms (the text report)."""

    @staticmethod
    def whole(e):
        return _Pretty(order="none").doprint_form(e)

    @staticmethod
    def fraction(num, den):
        return num / den

    @staticmethod
    def factor(t, parens: bool):
        from sympy.printing.pretty.stringpict import prettyForm

        return prettyForm(*t.parens()) if parens else t

    @staticmethod
    def product(parts: list):
        from sympy.printing.pretty.stringpict import prettyForm

        return prettyForm.__mul__(*parts)

    @staticmethod
    def more(shown, rest: str):
        from sympy.printing.pretty.stringpict import prettyForm

        return prettyForm(*shown.right(f" + ⋯ ({rest})"))

    @staticmethod
    def opaque(head: str, nodes: int):
        from sympy.printing.pretty.stringpict import prettyForm

        return prettyForm(f"⟨{head}, {nodes} nodes⟩")


_LATEX_PARTS, _TEXT_PARTS = _LatexParts(), _TextParts()


def _shortened(e, budget: int, parts):
    """``e`` within about ``budget`` tree nodes (at least 8), written with ``parts``
    (:class:`_LatexParts` or :class:`_TextParts`)."""
    budget = max(budget, 8)
    if tree_size(e, budget) <= budget:
        return parts.whole(e)
    if e.is_Mul:
        num, den = sympy.fraction(e)
        if den != 1:
            return parts.fraction(_shortened(num, budget // 2, parts),
                                  _shortened(den, budget // 2, parts))
        return parts.product([parts.factor(_shortened(f, budget // len(e.args), parts), f.is_Add)
                              for f in e.args])
    if e.is_Add:
        keep, used = [], 0
        for t in e.args:
            size = tree_size(t, budget)
            if used + size > budget:
                break
            keep.append(t)
            used += size
        shown = (parts.whole(sympy.Add(*keep, evaluate=False)) if keep
                 else _shortened(e.args[0], budget, parts))
        rest = len(e.args) - max(len(keep), 1)
        return parts.more(shown, f"{rest} more term{'s' if rest != 1 else ''}")
    return parts.opaque(e.func.__name__, dag_size(e))


class _Pretty:
    """sympy's Unicode pretty printer, its forms kept as forms (to be laid out beside text);
    ``held`` maps placeholder symbol names to ready forms (cells shown in part)."""

    def __init__(self, held: dict | None = None, order: str | None = None):
        from sympy.printing.pretty.pretty import PrettyPrinter

        held = held or {}

        class _Printer(PrettyPrinter):
            def _print_Symbol(self, e, bold_name=False):
                return held[e.name] if e.name in held else super()._print_Symbol(e, bold_name)

        settings = {"use_unicode": True}
        if order:
            settings["order"] = order
        self.printer = _Printer(settings)

    def doprint_form(self, e):
        return self.printer._print(e)


def _tex(e, sh: Shown | None = None) -> str:
    return (sh or Shown()).tex(e)


def _col(items: Sequence, sh: Shown | None = None, simplify: bool = True) -> str:
    sh = sh or Shown()
    if sh.text:
        return sh.mark(sh.pretty(sympy.Matrix(list(items)), simplify))
    return (r"\begin{bmatrix}" + r" \\ ".join(sh.tex(e, simplify) for e in items)
            + r"\end{bmatrix}")


def _mat(M, sh: Shown | None = None, simplify: bool = True) -> str:
    sh = sh or Shown()
    M = sympy.Matrix(M)
    if sh.text:
        return sh.mark(sh.pretty(M, simplify))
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
           max_nodes: int = SHOW_NODES, shown: Shown | None = None) -> str:
    """The Markdown report of ``d``: expressions simplified for ``budget_s`` seconds in all, and
    those of more than ``max_nodes`` nodes shortened (:class:`Shown`; the report says so).
    ``shown`` in text mode: the same lines with placeholders for :func:`to_text`."""
    sh = shown or Shown(budget_s, max_nodes)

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


#: the LaTeX of the report's own words (not of expressions: those are pretty forms in text) →
#: Unicode, in this order
_PLAIN = (("g(x)\\,u", "g(x)·u"), ("\\dot x", "ẋ"), ("\\dot\\eta", "η̇"), ("\\left(", "("),
          ("\\right)", ")"), ("\\text{zero dynamics: }", "zero dynamics: "), ("\\det ", "det "),
          ("\\det", "det "),
          ("\\operatorname{rank}", "rank"), ("\\operatorname{span}", "span"), ("\\{", "{"),
          ("\\}", "}"), ("g_j", "gⱼ"), ("\\sum", "Σ"), ("\\gamma_i", "γᵢ"), ("\\gamma", "γ"),
          ("\\rho", "ρ"), ("\\eta", "η"), ("\\Delta", "Δ"), ("\\Phi", "Φ"),
          ("\\partial ", "∂"), ("\\partial", "∂"),
          ("\\cdots", "⋯"), ("\\,", " "), ("^*", "*"), ("**", ""), ("`", ""), ("$", ""))
_SUPERSCRIPT = str.maketrans("0123456789-()", "⁰¹²³⁴⁵⁶⁷⁸⁹⁻⁽⁾")
#: a display's equations, each laid out on lines of its own in text
_DISPLAY_SPLIT = re.compile(r",\\q?quad\s*")


def _plain_words(line: str) -> str:
    for tex, text in _PLAIN:
        line = line.replace(tex, text)
    return re.sub(r"\^\{([-0-9()]+)\}", lambda m: m.group(1).translate(_SUPERSCRIPT), line)


def _lay_out(line: str, sh: Shown) -> str:
    """One line of words and placeholders as text: each expression's pretty form beside the
    words, on its baseline."""
    from sympy.printing.pretty.stringpict import prettyForm

    parts = re.split("\x00(\\d+)\x00", line)
    if len(parts) == 1:
        return line
    form = prettyForm(parts[0])
    for k, part in enumerate(parts[1:], 1):
        form = prettyForm(*form.right(sh.forms[int(part)] if k % 2 else prettyForm(part)))
    return "\n".join(ln.rstrip() for ln in form.render(wrap_line=False).splitlines())


def to_text(lines: str, sh: Shown) -> str:
    """The report's lines (:func:`render` with a text-mode :class:`Shown`) as plain text for a
    terminal: headings underlined, displays indented one equation each, tables aligned, the
    expressions in sympy's Unicode pretty print, no Markdown or LaTeX."""
    out: list[str] = []
    table: list[list[str]] = []
    in_code = False

    def flush_table():
        if table:
            widths = [max(len(r[i]) for r in table) for i in range(len(table[0]))]
            out.extend("  " + "  ".join(c.ljust(w) for c, w in zip(r, widths)).rstrip()
                       for r in table)
            table.clear()

    for line in lines.splitlines():
        if line.startswith("```"):
            in_code = not in_code
            continue
        if in_code:
            out.append("    " + line if line else "")
            continue
        if not line.startswith("|"):
            flush_table()
        if line.startswith("|"):
            cells = [_lay_out(_plain_words(c.strip()), sh) for c in line.strip("|").split("|")]
            if not all(set(c) <= {"-"} for c in cells):
                table.append(cells)
        elif line.startswith("#"):
            level, _, title = line.partition(" ")
            title = _plain_words(title)
            out += [title, ("=" if level == "#" else "-") * len(title)]
        elif line.startswith("$$") and line.endswith("$$"):
            for k, eq in enumerate(_DISPLAY_SPLIT.split(line[2:-2])):
                if k:
                    out.append("")
                out.append(_lay_out("    " + _plain_words(eq), sh))
        else:
            out.append(_lay_out(_plain_words(line), sh))
    flush_table()
    return "\n".join(out).rstrip() + "\n"


def render_text(d: Derivation, *, code: bool = False, budget_s: float = SIMPLIFY_BUDGET_S,
                max_nodes: int = SHOW_NODES) -> str:
    """The report of ``d`` as plain text (what a terminal shows): the Markdown report's content
    through :func:`to_text`."""
    sh = Shown(budget_s, max_nodes, text=True)
    return to_text(render(d, code=code, shown=sh), sh)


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


FORMATS = ("text", "markdown", "json", "latex")
#: the format an output file's extension asks for when no --format is given (else text)
_BY_EXTENSION = {".md": "markdown", ".markdown": "markdown", ".tex": "latex", ".json": "json"}


def output_format(fmt: str | None, json_flag, output: str | None) -> str:
    """The report's format: ``--format``, else json for ``--json``, else by the extension of
    ``-o FILE`` (.md markdown, .tex latex, .json json), else text."""
    if fmt:
        return fmt
    if json_flag:
        return "json"
    if output:
        import os.path

        return _BY_EXTENSION.get(os.path.splitext(output)[1].lower(), "text")
    return "text"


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
                        help="text (the default: Unicode math for a terminal), markdown "
                        "(math in LaTeX), json (machine-readable: every expression as text and "
                        "srepr with its value at x*; docs/derivation.schema.json) or latex (a "
                        "document); without it, -o FILE's extension decides (.md, .tex, .json; "
                        "else text)")
    parser.add_argument("--json", nargs="?", const="-", metavar="FILE",
                        help="the same as --format json, to FILE (no FILE or '-': stdout or -o)")
    parser.add_argument("-o", "--output", metavar="FILE", help="write the report to FILE")


def main(args: argparse.Namespace | None = None) -> int:
    if args is None:  # pragma: no cover - used via `fblin derive`
        p = argparse.ArgumentParser(prog="fblin derive")
        add_arguments(p)
        args = p.parse_args()
    fmt = output_format(getattr(args, "format", None), getattr(args, "json", False),
                        getattr(args, "output", None))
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
        elif fmt == "markdown":
            text = render(d, code=args.code)
        else:
            text = render_text(d, code=args.code).rstrip("\n")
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
