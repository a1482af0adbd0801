"""``fblin derive MODEL.yaml``: a Markdown report (math in LaTeX) of the whole derivation.

Sections: the model, Lie derivatives, relative degree (generic and at ``x*``), decoupling matrix and
where it is singular, the linearizing law, the normal form, internal and zero dynamics with the
minimum-phase verdict, the dynamic extension when one was needed, warnings, and (``--code``) the
generated Python. A bad model prints one sentence on stderr and exits with status 2.
"""
from __future__ import annotations

import argparse
import dataclasses
import sys
from collections.abc import Sequence

import numpy as np
import sympy

from fblin_ros.symbolic.derive import Derivation, derive, display
from fblin_ros.symbolic.model import Model, load_model, parse_extension
from fblin_ros.symbolic.parse import ModelError, parse_expression


def _tex(e) -> str:
    return sympy.latex(display(e) if isinstance(e, sympy.Expr) else e)


def _col(items: Sequence) -> str:
    return r"\begin{bmatrix}" + r" \\ ".join(_tex(e) for e in items) + r"\end{bmatrix}"


def _mat(M) -> str:
    M = sympy.Matrix(M)
    rows = [" & ".join(_tex(M[i, j]) for j in range(M.shape[1])) for i in range(M.shape[0])]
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


def model_section(m: Model) -> list[str]:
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


def render(d: Derivation, *, code: bool = False) -> str:
    """The Markdown report of ``d``."""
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
        L.append("- inverse: not found in closed form by elimination")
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
    if code:
        c = d.compile()
        L += ["## Generated code", "", "```python", c.law.source.rstrip(), "", c.outputs.source.rstrip()]
        if c.phi is not None:
            L += ["", c.phi.source.rstrip()]
        if c.phi_inverse is not None:
            L += ["", c.phi_inverse.source.rstrip()]
        L += ["```", ""]
    return "\n".join(L)


def _parse_point(entries, model: Model) -> tuple[float, ...]:
    point = dict(zip(model.state_names, model.equilibrium))
    for entry in entries:
        name, sep, value = entry.partition("=")
        name = name.strip()
        if not sep or name not in point:
            raise ModelError(f"--at takes state=value with a state of {', '.join(point)}, got "
                             f"{entry!r}")
        try:
            point[name] = float(value)
        except ValueError:
            raise ModelError(f"--at {entry!r}: {value!r} is not a number") from None
    return tuple(point[n] for n in model.state_names)


def add_arguments(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("model", help="model file (YAML: states, inputs, parameters, f, g, h)")
    parser.add_argument("--extend", metavar="auto|u=k,...",
                        help="dynamic extension: 'auto' when G is singular, or integrators per input")
    parser.add_argument("--eta", nargs="+", metavar="EXPR",
                        help="internal coordinates η(x) to check instead of searching")
    parser.add_argument("--at", nargs="+", metavar="STATE=VALUE",
                        help="the point x* (default the model's equilibrium): relative degree, "
                        "G(x*) and zero dynamics there; unnamed states keep their x* value")
    parser.add_argument("--code", action="store_true", help="append the generated Python code")
    parser.add_argument("-o", "--output", metavar="FILE", help="write the report to FILE")


def main(args: argparse.Namespace | None = None) -> int:
    if args is None:  # pragma: no cover - used via `fblin derive`
        p = argparse.ArgumentParser(prog="fblin derive")
        add_arguments(p)
        args = p.parse_args()
    try:
        model = load_model(args.model)
        extend = parse_extension(args.extend)  # None: as the model file says
        if getattr(args, "at", None):
            model = dataclasses.replace(model, equilibrium=_parse_point(args.at, model))
        eta = None
        if args.eta:
            syms = {s.name: s for s in model.states}
            syms.update({p.name: p for p in model.parameters})
            eta = [parse_expression(e, syms, f"--eta[{i}]") for i, e in enumerate(args.eta)]
        d = derive(model, extend=extend, eta=eta)
        text = render(d, code=args.code)
    except ModelError as exc:
        print(f"fblin derive: {exc}", file=sys.stderr)
        return 2
    if args.output:
        with open(args.output, "w") as fh:
            fh.write(text + "\n")
    else:
        print(text)
    return 0
