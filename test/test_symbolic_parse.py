"""Model files: safe parsing (no eval of arbitrary Python), and one clear sentence per bad model,
from the library and from `fblin derive` (exit status 2, no traceback)."""
from __future__ import annotations

import argparse
import subprocess
import sys
import textwrap
from pathlib import Path

import pytest
import sympy
import yaml

from fblin_ros.symbolic import ModelError, derive, load_model, model_from_dict, parse_expression
from fblin_ros.symbolic import report

MODELS = Path(__file__).resolve().parents[1] / "config" / "models"
X1, X2 = sympy.symbols("x1 x2", real=True)
SYMS = {"x1": X1, "x2": X2}

GOOD = {"states": ["x1", "x2"], "inputs": ["u"], "parameters": {"w": 1.0},
        "f": ["x2", "-w**2*x1"], "g": [0, 1], "h": ["x1"]}


def bad(**changes):
    d = dict(GOOD)
    d.update(changes)
    return d


# --------------------------------------------------------------------------------------------
# parsing
# --------------------------------------------------------------------------------------------
@pytest.mark.parametrize("text, expected", [
    ("2*x1 - x2**2", 2 * X1 - X2**2),
    ("x1^2", X1**2),                                   # ^ is power, not xor
    ("atan2(x2, x1) + sqrt(x1)", sympy.atan2(X2, X1) + sympy.sqrt(X1)),
    ("pi*x1 + E", sympy.pi * X1 + sympy.E),
    ("1.5e-3*tanh(x1) + Abs(x2) + abs(x1) + sign(x2)",
     sympy.Float("1.5e-3") * sympy.tanh(X1) + sympy.Abs(X2)
     + sympy.Abs(X1) + sympy.sign(X2)),
    (3, sympy.Integer(3)),
    (0.25, sympy.Float(0.25)),
])
def test_parse_accepts_arithmetic_on_declared_symbols(text, expected):
    assert sympy.simplify(parse_expression(text, SYMS, "e") - expected) == 0


def test_import_os_system_is_rejected_and_nothing_runs(tmp_path):
    marker = tmp_path / "pwned"
    payloads = [
        f"__import__('os').system('touch {marker}')",
        f"x1 + __import__('os').system('touch {marker}')",
        f"(lambda: __import__('os').system('touch {marker}'))()",
        "x1.__class__.__base__.__subclasses__()",
        f"open('{marker}', 'w')",
        f"eval(\"__import__('os').system('touch {marker}')\")",
        "exec('import os')",
        "getattr(x1, 'func')",
    ]
    for text in payloads:
        with pytest.raises(ModelError) as err:
            parse_expression(text, SYMS, "f[0]")
        assert "f[0]" in str(err.value)
    # and through a whole model file
    path = tmp_path / "evil.yaml"
    path.write_text(yaml.safe_dump(bad(f=["x2", f"__import__('os').system('touch {marker}')"])))
    with pytest.raises(ModelError, match="'__'"):
        load_model(path)
    # and a YAML tag that would construct a Python object (yaml.safe_load refuses it)
    tagged = tmp_path / "tagged.yaml"
    tagged.write_text(f"states: [x1]\ninputs: [u]\nf: [!!python/object/apply:os.system "
                      f"['touch {marker}']]\ng: [1]\nh: [x1]\n")
    with pytest.raises(ModelError, match="not valid YAML"):
        load_model(tagged)
    assert not marker.exists()


@pytest.mark.parametrize("text, fragment", [
    ("x1.real", "attribute access"),
    ("lambda: 1", "keyword"),
    ("x1 if x2 else 0", "keyword"),
    ("[x1, x2]", "'['"),
    ("{'a': 1}", "'{'"),
    ("'x1'", "string"),
    ("1j*x1", "imaginary"),
    ("x1; x2", "';'"),
    ("x1 == x2", "'=='"),
    ("x1 @ x2", "'@'"),
    ("x3 + x1", "unknown name 'x3' at column 1, which is not a declared"),
    ("foo(x1)", "'foo'"),
    ("x1(2)", "calls 'x1'"),
    ("x1, x2", "comma at column 3 is outside a function call"),
    ("9**9**9**9", "exponent"),
    ("1/0", "infinite or undefined"),
    ("sqrt(-1)*x1", "complex"),
    ("x1 +", "ends after '+' at column 4"),
    ("1e400", "'1e400' at column 1 is not a finite number"),
    ("10**400*x1", "not a finite number"),
    ("exp(1000)*x1", "exp(1000)"),
    ("", "empty"),
    (True, "boolean"),
    ("(" * 100 + "x1" + ")" * 100, "deeper than 50"),
    ("-" * 100 + "x1", "consecutive signs"),
    ("x1" + "+x1" * 5000, "too long or nested too deeply"),
    ("x1" * 10001, "longer than"),
    ([1, 2], "must be an expression string"),
])
def test_parse_rejects_everything_else_with_a_reason(text, fragment):
    with pytest.raises(ModelError) as err:
        parse_expression(text, SYMS, "f[1]")
    assert fragment in str(err.value)


#: (field text, the message's problem): five malformed expressions of the issue and more
MALFORMED = [
    ("-sin(x1", "unbalanced parenthesis: the '(' at column 5 is never closed"),
    ("-sin(x1))", "unbalanced parenthesis: the ')' at column 9 has no matching '('"),
    ("x7 + x1", "unknown name 'x7' at column 1, which is not a declared state, input, parameter "
                "or definition (declared: states x1, x2; inputs u; parameters w)"),
    ("x1 x2", "'x2' at column 4 follows 'x1' with no operator between them (expected an "
              "operator such as * or +)"),
    ("x1 * * x2", "'*' at column 6 stands where an operand was expected (a number, a name or "
                  "'(')"),
    ("2*x1 +", "the expression ends after '+' at column 6 (expected a number, a name or '(')"),
    ("sin x1", "the function 'sin' at column 1 is not called (expected '(' after 'sin'"),
    ("atan2(x1)", "the function 'atan2' at column 1 takes 2 arguments, got 1"),
    ("x1 + ()", "the parentheses at column 6 are empty"),
    ("x1 $ x2", "the character '$' at column 4 is not allowed"),
]


@pytest.mark.parametrize("text, problem", MALFORMED, ids=[t for t, _ in MALFORMED])
def test_malformed_expression_names_field_entry_column_and_problem(text, problem):
    """The message says which field (f[1]), quotes the text, gives the column and what was
    expected — one sentence, through a whole model file as a user writes it."""
    with pytest.raises(ModelError) as err:
        model_from_dict(bad(f=["x2", text]))
    msg = str(err.value)
    assert msg.startswith(f"f[1] = {text!r}: "), msg
    assert problem in msg, msg
    assert "\n" not in msg and "Traceback" not in msg


def test_fblin_derive_points_at_the_malformed_entry(tmp_path, capsys):
    path = tmp_path / "model.yaml"
    path.write_text('states: [x1, x2]\ninputs: [u]\nf: ["x2", "-sin(x1"]\ng: [0, 1]\nh: [x1]\n')
    assert report.main(_args(path)) == 2
    err = capsys.readouterr().err
    assert err == ("fblin derive: f[1] = '-sin(x1': unbalanced parenthesis: the '(' at column 5 "
                   "is never closed (expected a ')' before the end)\n")


def test_parser_has_no_builtins_even_for_whitelisted_looking_names():
    # names that are builtins in Python are simply undeclared here
    for name in ("print", "len", "globals", "vars", "compile", "input"):
        with pytest.raises(ModelError, match="not"):
            parse_expression(f"{name}(x1)", SYMS, "e")


# --------------------------------------------------------------------------------------------
# bad models: one sentence each
# --------------------------------------------------------------------------------------------
BAD_MODELS = {
    "undeclared symbol": (bad(f=["x2", "-w**2*x1 + k*x2"]), "unknown name 'k' at column 12"),
    "infinite number": (bad(f=["x2", "1e400*x1"]), "'1e400' at column 1 is not a finite number"),
    "huge parameter": (bad(parameters={"w": 10**400}), "must be a finite number"),
    "f wrong length": (bad(f=["x2"]), "f has 1 entries but there are 2 states"),
    "g wrong shape": (bad(g=[0, 1, 0]), "g must be 2×1"),
    "g rows wrong": (bad(inputs=["u1", "u2"], g=[[0, 1], [1]], h=["x1", "x2"]), "g must be 2×2"),
    "g mapping misses an input": (bad(inputs=["u1", "u2"], g={"u1": [0, 1]}, h=["x1", "x2"]),
                                  "missing u2"),
    "h constant": (bad(h=["3"]), "is not a function of the state"),
    "h parameter only": (bad(h=["w"]), "is not a function of the state"),
    "h uses the input": (bad(h=["x1 + u"]), "depends on the input"),
    "f uses the input": (bad(f=["x2*u", "-x1"]), "must be control-affine"),
    "duplicate names": (bad(parameters={"x1": 2.0}), "declared more than once"),
    "unknown key": (bad(outputz=["y"]), "unknown keys outputz"),
    "keyword name": (bad(parameters={"lambda": 1.0}), "Python keyword"),
    "reserved name": (bad(states=["x1", "pi"], f=["pi", "-x1"]), "reserved"),
    "bad parameter value": (bad(parameters={"w": "fast"}), "must be a finite number"),
    "more outputs than inputs": (bad(h=["x1", "x2"]), "2 outputs but only 1 inputs"),
    "no states": (bad(states=None), "no 'states'"),
    "wrong equilibrium": (bad(equilibrium=[0]), "equilibrium must list 2 values"),
}
DERIVE_ERRORS = {
    "no finite relative degree": (
        bad(states=["x1", "x2", "x3"], f=["x2", "-x1", "-x3"], g=[0, 1, 0], h=["x3"]),
        "no finite relative degree"),
    "G singular everywhere": (
        bad(states=["x1", "x2", "x3"], inputs=["u1", "u2"], f=[0, 0, 0],
            g={"u1": ["cos(x3)", "sin(x3)", 0], "u2": [0, 0, 1]}, h=["x1", "x2"]),
        "singular everywhere"),
    "fewer outputs than inputs": (bad(inputs=["u1", "u2"], g={"u1": [0, 1], "u2": [1, 0]}),
                                  "give one output per input"),
}


@pytest.mark.parametrize("case", sorted(BAD_MODELS))
def test_bad_model_file_gets_one_sentence(case):
    d, fragment = BAD_MODELS[case]
    d = {k: v for k, v in d.items() if v is not None}
    with pytest.raises(ModelError) as err:
        model_from_dict(d)
    msg = str(err.value)
    assert fragment in msg
    assert "\n" not in msg and "Traceback" not in msg


@pytest.mark.parametrize("case", sorted(DERIVE_ERRORS))
def test_underivable_model_gets_one_sentence(case):
    d, fragment = DERIVE_ERRORS[case]
    with pytest.raises(ModelError) as err:
        derive(model_from_dict(d))
    assert fragment in str(err.value) and "\n" not in str(err.value)


def _args(path, **kw):
    ns = argparse.Namespace(model=str(path), extend=None, eta=None, code=False, output=None,
                            at=None)
    for k, v in kw.items():
        setattr(ns, k, v)
    return ns


@pytest.mark.parametrize("case", sorted(BAD_MODELS) + sorted(DERIVE_ERRORS))
def test_fblin_derive_prints_the_sentence_and_exits_2(case, tmp_path, capsys):
    d, fragment = {**BAD_MODELS, **DERIVE_ERRORS}[case]
    path = tmp_path / "model.yaml"
    path.write_text(yaml.safe_dump({k: v for k, v in d.items() if v is not None}))
    assert report.main(_args(path)) == 2
    out = capsys.readouterr()
    assert out.out == ""
    assert out.err.startswith("fblin derive: ") and fragment in out.err
    assert out.err.count("\n") == 1


def test_fblin_derive_subprocess_bad_model_no_traceback(tmp_path):
    path = tmp_path / "evil.yaml"
    path.write_text(yaml.safe_dump(bad(h=["__import__('os').getcwd()"])))
    missing = tmp_path / "missing.yaml"
    broken = tmp_path / "broken.yaml"
    broken.write_text("states: [x1\n")
    for p, fragment in ((path, "'__'"), (missing, "cannot read the model file"),
                        (broken, "not valid YAML")):
        r = subprocess.run([sys.executable, "-m", "fblin_ros.cli", "derive", str(p)],
                           capture_output=True, text=True, timeout=60)
        assert r.returncode == 2, r.stderr
        assert "Traceback" not in r.stderr and fragment in r.stderr
        assert r.stdout == ""


def test_fblin_derive_singular_model_suggests_the_extension_and_extend_auto_works(tmp_path,
                                                                                 capsys):
    src = yaml.safe_load((MODELS / "unicycle_singular.yaml").read_text())
    src.pop("dynamic_extension")
    path = tmp_path / "unicycle.yaml"
    path.write_text(yaml.safe_dump(src))
    assert report.main(_args(path)) == 2
    err = capsys.readouterr().err
    assert "singular everywhere" in err and "one integrator on u1" in err and "--extend" in err
    assert report.main(_args(path, extend="auto", format="markdown")) == 0
    out = capsys.readouterr().out
    assert "## Dynamic extension" in out and r"\gamma = (2, 2)" in out
    assert report.main(_args(path, extend="u1=1")) == 0
    assert report.main(_args(path, extend="u1=one")) == 2


# --------------------------------------------------------------------------------------------
# the report
# --------------------------------------------------------------------------------------------
def test_fblin_derive_report_example4(tmp_path):
    out = tmp_path / "report.md"
    r = subprocess.run([sys.executable, "-m", "fblin_ros.cli", "derive",
                        str(MODELS / "example4.yaml"), "--code", "-o", str(out)],
                       capture_output=True, text=True, timeout=120)
    assert r.returncode == 0, r.stderr
    text = out.read_text()
    for section in ("## Model", "## Lie derivatives", "## Relative degree", "## Decoupling matrix",
                    "## Linearizing law", "## Normal form", "## Internal and zero dynamics",
                    "## Generated code"):
        assert section in text
    assert r"\gamma = 2" in text
    assert r"\eta = \begin{bmatrix}x_{2} + x_{3}\end{bmatrix}" in text
    assert "**verdict: minimum phase**" in text
    assert "3 x_{2}^{2} + 1" in text                      # L_g L_f h


def test_fblin_derive_eta_option_checks_the_given_eta(capsys):
    assert report.main(_args(MODELS / "example4.yaml", eta=["x2"])) == 0
    out = capsys.readouterr().out
    assert "problem: L_g η1 ≢ 0" in out and "not computed" in out
    assert report.main(_args(MODELS / "example4.yaml", eta=["__import__('os')"])) == 2


@pytest.mark.parametrize("path", sorted(p for p in MODELS.glob("*.yaml")
                                         if p.stem != "quadrotor"),  # test_quadrotor_symbolic.py
                         ids=lambda p: p.stem)
def test_every_shipped_model_file_derives(path, capsys):
    """... to the plain-text report a terminal shows (fblin derive's default): no Markdown or
    LaTeX left in it."""
    assert report.main(_args(path)) == 0
    out = capsys.readouterr().out
    assert "\n- verdict: " in out and "Linearizing law" in out
    assert "$" not in out and "\\" not in out and "**" not in out
    assert not [ln for ln in out.splitlines() if ln.startswith("#")]


def test_model_file_definitions_and_mapping_equilibrium(tmp_path):
    text = textwrap.dedent("""
        states: [p, q]
        inputs: [u]
        parameters: {k: 2}
        definitions: {spring: "-k*p", damper: "-q"}
        f: [q, "spring + damper"]
        g: {u: [0, 1]}
        h: [p]
        equilibrium: {p: 0}
    """)
    path = tmp_path / "msd.yaml"
    path.write_text(text)
    m = load_model(path)
    p, q = m.states
    k = next(iter(m.parameters))
    assert sympy.simplify(m.f[1] - (-k * p - q)) == 0
    assert m.equilibrium == (0.0, 0.0)
    with pytest.raises(ModelError, match="unknown parameter"):
        m.with_parameters({"kk": 1.0})
    assert m.with_parameters({"k": 3}).parameters[k] == 3.0


def test_singular_set_solver_gives_up_after_its_time_limit(monkeypatch):
    import importlib

    derive_mod = importlib.import_module("fblin_ros.symbolic.derive")  # the module, not derive()

    import time

    real_solve = derive_mod.sympy.solve

    def slow_solve(*a, **k):      # stands for a det G = 0 that sympy grinds on
        time.sleep(0.5)
        return real_solve(*a, **k)

    monkeypatch.setattr(derive_mod, "SOLVE_TIMEOUT", 0.05)
    monkeypatch.setattr(derive_mod.sympy, "solve", slow_solve)
    d = derive(load_model(MODELS / "unicycle_compensator.yaml"))
    assert d.singular_where == "where det G = 0 (not solved within 0.05 s)"
    time.sleep(0.5)               # let the abandoned solver thread finish before unpatching


def test_derive_can_skip_the_singular_set_solve_and_then_starts_no_thread(monkeypatch):
    """``derive(solve_singular=False)``: what a controller calls — the same law, no sympy.solve,
    no thread (``fblin derive`` keeps solving, with its time limit)."""
    import importlib
    import threading

    derive_mod = importlib.import_module("fblin_ros.symbolic.derive")  # the module, not derive()
    model = load_model(MODELS / "unicycle_compensator.yaml")
    solved = derive(model)
    assert "u1 = 0" in solved.singular_where or "xi = 0" in solved.singular_where

    def no_solve(*a, **k):
        raise AssertionError("sympy.solve called")

    monkeypatch.setattr(derive_mod.sympy, "solve", no_solve)
    before = set(threading.enumerate())
    d = derive(model, solve_singular=False)
    assert set(threading.enumerate()) == before
    assert d.singular_where == derive_mod.SINGULAR_NOT_SOLVED
    assert d.law == solved.law and d.det_G == solved.det_G and d.gamma == solved.gamma
    constant = derive(load_model(MODELS / "example3.yaml"), solve_singular=False)
    assert constant.singular_where.startswith("nowhere")   # det G free of x: no solve needed


def test_fblin_derive_at_a_point_reports_where_the_relative_degree_is_not_defined(capsys):
    path = MODELS / "unicycle_compensator.yaml"
    assert report.main(_args(path, at=["xi=2.0"], format="markdown")) == 0
    out = capsys.readouterr().out
    assert "at $x^*$: well defined" in out
    assert report.main(_args(path, at=["xi=0"])) == 0  # the text report
    out = capsys.readouterr().out
    assert "at x*: not defined" in out and "G(x*) is singular" in out
    assert report.main(_args(path, at=["speed=1"])) == 2
    assert "the operating point names speed, which is not a state (x1, x2, x3, xi)" in \
        capsys.readouterr().err
    assert report.main(_args(path, at=["xi"])) == 2
    assert "--at takes state=value" in capsys.readouterr().err
