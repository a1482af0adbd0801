"""`fblin derive` on a terminal: plain text (sympy's Unicode pretty print, headings as underlined
lines, no Markdown or LaTeX), `--format text|markdown|latex|json`, and `-o FILE` without
`--format` choosing by the file's extension."""
from __future__ import annotations

import json

import pytest
import sympy

from fblin_ros.cli import main
from fblin_ros.symbolic.derive import derive, display
from fblin_ros.symbolic.model import load_model
from fblin_ros.symbolic.report import output_format

from conftest import CONFIG

EXAMPLE3 = CONFIG / "models" / "example3.yaml"


def test_the_default_report_is_plain_text_with_the_law_in_unicode(capsys):
    assert main(["derive", str(EXAMPLE3)]) == 0
    out = capsys.readouterr().out
    assert "$" not in out and r"\frac" not in out and "\\" not in out and "**" not in out
    assert not [ln for ln in out.splitlines() if ln.startswith("#")]
    lines = out.splitlines()
    title = lines.index("Linearizing law (errata 3)")
    assert set(lines[title + 1]) == {"-"}  # a heading is an underlined line
    d = derive(load_model(EXAMPLE3))
    law = sympy.pretty(display(d.law[0]), use_unicode=True).splitlines()
    assert len(law) == 2 and "2⋅μ⋅w⋅x₁" in law[1]
    row = next(ln for ln in lines if "u = G⁻¹(x)(v - " in ln)  # the law's baseline
    assert row.rstrip().endswith(f"= ⎣{law[1].strip()}⎦"), row  # a 1x1 matrix of two lines
    assert "- L_f² h = w⋅" in out and "ẋ = f(x) + g(x)·u" in out and "giving y⁽²⁾ = v" in out
    assert "- verdict: minimum phase" in out


@pytest.mark.parametrize("name, fmt", [("r.md", "markdown"), ("r.MD", "markdown"),
                                       ("r.tex", "latex"), ("r.json", "json"), ("r.txt", "text"),
                                       ("report", "text")])
def test_an_output_file_without_format_takes_the_format_of_its_extension(name, fmt):
    assert output_format(None, False, name) == fmt
    assert output_format("text", False, name) == "text"  # --format decides
    assert output_format(None, "-", name) == "json"  # --json decides
    assert output_format(None, False, None) == "text"


def test_derive_writes_each_format_by_extension_or_as_asked(tmp_path):
    for name, check in (("r.md", lambda t: t.startswith("# Feedback linearization of `example3`")
                         and r"\begin{bmatrix}" in t),
                        ("r.tex", lambda t: t.startswith(r"\documentclass")),
                        ("r.json", lambda t: json.loads(t)["format"] == "fblin_ros.derivation"),
                        ("r.txt", lambda t: t.startswith("Feedback linearization of example3\n==")
                         and "$" not in t)):
        assert main(["derive", str(EXAMPLE3), "-o", str(tmp_path / name)]) == 0
        assert check((tmp_path / name).read_text()), name
    out = tmp_path / "asked.md"
    assert main(["derive", str(EXAMPLE3), "--format", "text", "-o", str(out)]) == 0
    assert "$" not in out.read_text() and "##" not in out.read_text()
    assert main(["derive", str(EXAMPLE3), "--format", "markdown", "-o", str(tmp_path / "a")]) == 0
    assert (tmp_path / "a").read_text().startswith("# Feedback")
