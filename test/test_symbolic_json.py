"""Machine-readable derivations (`fblin derive --json` / `--format json|markdown|latex`), read back
without eval, validated against docs/derivation.schema.json; the model controller built from a saved
derivation; operating points of a dynamic extension where G is regular."""
from __future__ import annotations

import argparse
import json
import time
from pathlib import Path

import jsonschema
import numpy as np
import pytest
import yaml

from fblin_ros.laws.symbolic_law import SymbolicController
from fblin_ros.params.model import model_controller_from_params, model_derivation_from
from fblin_ros.references.joint import JointSinusoid
from fblin_ros.symbolic import ModelError, derive, load_model, report
from fblin_ros.symbolic.serialize import (derivation_from_json, derivation_to_json, dumps,
                                          load_derivation, read_srepr)

REPO = Path(__file__).resolve().parents[1]
MODELS = REPO / "config" / "models"
SCHEMA = json.loads((REPO / "docs" / "derivation.schema.json").read_text())
ROUND_TRIP = ["example3", "example4", "mimo", "mimo_coupled", "siso_characteristics",
              "unicycle_singular", "planar_uav", "two_link", "non_involutive"]


def _args(path, **kw):
    ns = argparse.Namespace(model=str(path), extend=None, eta=None, code=False, output=None,
                            at=None, format=None, json=False)
    for k, v in kw.items():
        setattr(ns, k, v)
    return ns


def derive_json(name: str, tmp_path: Path, **kw) -> tuple[Path, dict]:
    out = tmp_path / f"{name}.json"
    assert report.main(_args(MODELS / f"{name}.yaml", json=True, output=str(out), **kw)) == 0
    return out, json.loads(out.read_text())


def test_schema_is_a_valid_draft_2020_12_schema():
    jsonschema.Draft202012Validator.check_schema(SCHEMA)


def test_fblin_derive_json_output_is_valid_and_loads(tmp_path):
    """The command: `fblin derive MODEL --json -o FILE` validates and loads back to the law."""
    path, doc = derive_json("mimo_coupled", tmp_path)
    jsonschema.validate(doc, SCHEMA, cls=jsonschema.Draft202012Validator)
    loaded = load_derivation(path, model_file=MODELS / "mimo_coupled.yaml")
    assert loaded.law == derive(load_model(MODELS / "mimo_coupled.yaml")).law
    assert doc["source"]["path"] == "mimo_coupled.yaml"


@pytest.mark.parametrize("name", ROUND_TRIP)
def test_json_round_trips_and_the_loaded_law_equals_the_in_process_law(name, tmp_path):
    """The JSON `fblin derive --json` writes (its writer, called here on the in-process derivation;
    the command itself in the tests below): valid against the schema; loaded back (no eval) every
    expression is the in-process one and the law, evaluated, agrees to 1e-12."""
    d = derive(load_model(MODELS / f"{name}.yaml"))
    path = tmp_path / f"{name}.json"
    path.write_text(dumps(derivation_to_json(d, source=MODELS / f"{name}.yaml")))
    doc = json.loads(path.read_text())
    jsonschema.validate(doc, SCHEMA, cls=jsonschema.Draft202012Validator)
    loaded = load_derivation(path, model_file=MODELS / f"{name}.yaml")
    assert loaded.law == d.law and loaded.G == d.G and loaded.b == d.b
    assert loaded.det_G == d.det_G and loaded.gamma == d.gamma
    assert loaded.normal_form.phi == d.normal_form.phi
    assert loaded.normal_form.inverse == d.normal_form.inverse
    assert loaded.normal_form.zero_dynamics == d.normal_form.zero_dynamics
    assert loaded.normal_form.verdict == d.normal_form.verdict
    cin, cout = d.compile(), loaded.compile()
    rng = np.random.default_rng(3)
    checked = 0
    for _ in range(20):
        x = (np.array(d.model.equilibrium) + rng.uniform(-1, 1, d.model.n)).tolist()
        v = rng.uniform(-2, 2, len(d.v)).tolist()
        if abs(cin.det_G.fn(x)[0]) < 1e-3:
            continue
        a, b = np.array(cin.law.fn(x, v)), np.array(cout.law.fn(x, v))
        assert np.abs(a - b).max() <= 1e-12 * (1 + np.abs(a).max())
        checked += 1
    assert checked >= 10
    # the values at x*: the law at v = 0 is the generated law there
    if abs(cin.det_G.fn(list(d.model.equilibrium))[0]) > 1e-6:
        u_star = cin.law.fn(list(d.model.equilibrium), [0.0] * len(d.v))
        assert [e["at_point"] for e in doc["law"]] == pytest.approx(u_star, rel=1e-12, abs=1e-12)


def test_loaded_derivation_drives_the_same_controller(tmp_path):
    """A SymbolicController on the loaded derivation and on the in-process one: equal commands and
    errors (1e-12) along states and times of a tracking run."""
    path, _ = derive_json("mimo_coupled", tmp_path)
    d = derive(load_model(MODELS / "mimo_coupled.yaml"))
    ref = JointSinusoid(offset=[0.1, 0.0], amplitude=[0.3, 0.2], frequency=[0.2, 0.3], order=2)
    a, b = SymbolicController(d, ref), SymbolicController(load_derivation(path), ref)
    rng = np.random.default_rng(1)
    x0 = np.array([0.2, 0.0, 0.1, 0.3])
    a.reset(0.0, x0)
    b.reset(0.0, x0)
    for k in range(1, 30):
        x = x0 + rng.normal(scale=0.5, size=4)
        ea, eb = a.update(0.01 * k, x), b.update(0.01 * k, x)
        np.testing.assert_allclose(ea.u, eb.u, rtol=0, atol=1e-12)
        np.testing.assert_allclose(ea.error, eb.error, rtol=0, atol=1e-12)


def test_json_numbers_are_finite_and_values_at_x_star(tmp_path):
    _, doc = derive_json("example4", tmp_path)
    text = json.dumps(doc)
    assert "NaN" not in text and "Infinity" not in text
    nf = doc["normal_form"]
    assert nf["verdict"] == "minimum phase" and nf["minimum_phase"] is True
    assert nf["eigenvalues"] == [{"re": -1.0, "im": 0.0}]
    assert nf["zero_dynamics"][0]["text"] == "-eta" and nf["zero_dynamics"][0]["at_point"] == 0.0
    assert nf["inverse"] is not None and [e["at_point"] for e in nf["inverse"]] == [0.0, 0.0, 0.0]
    assert doc["relative_degree"] == {"gamma": [2], "rho": 2, "defined_at_point": True}
    assert doc["det_G"]["text"] == "3*x2**2 + 1" and doc["det_G"]["at_point"] == 1.0
    assert doc["singular_set"].startswith("nowhere")


def test_markdown_latex_and_json_formats(tmp_path, capsys):
    path = MODELS / "mimo_coupled.yaml"
    assert report.main(_args(path, format="latex")) == 0
    tex = capsys.readouterr().out
    assert tex.startswith(r"\documentclass") and tex.rstrip().endswith(r"\end{document}")
    assert tex.count(r"\begin{itemize}") == tex.count(r"\end{itemize}") > 3
    assert r"\subsection*{Normal form (3.3, Definition 2)}" in tex
    assert r"\textbf{verdict: minimum phase}" in tex
    assert report.main(_args(path, format="markdown")) == 0
    md = capsys.readouterr().out
    assert "## Normal form" in md and "method of characteristics" in md
    assert "input distribution" in md and "involutive (rank 2)" in md
    assert report.main(_args(path, format="json")) == 0
    assert json.loads(capsys.readouterr().out)["format"] == "fblin_ros.derivation"
    assert report.main(_args(path, format="latex", json=True)) == 2
    assert "contradict" in capsys.readouterr().err


@pytest.mark.parametrize("srepr, fragment", [
    ("__import__('os').system('true')", "not allowed"),
    ("Symbol('x9', real=True)", "does not declare"),
    ("Pow(Integer(9), Pow(Integer(9), Integer(9)))", "exponent"),
    ("Pow(Integer(10), Integer(400))", "not a finite number"),
    ("Add(Symbol('x1', real=True), lambda_)", "not allowed"),
    ("Function('f')(Symbol('x1', real=True))", "not allowed"),
    ("Float('inf', precision=53)", "not a finite number"),
    ("Symbol('x1', real=True).func", "not allowed"),
])
def test_the_srepr_reader_refuses_everything_but_known_constructors(srepr, fragment):
    import sympy
    x1 = sympy.Symbol("x1", real=True)
    with pytest.raises(ModelError) as err:
        read_srepr(srepr, {"x1": x1}, "law[0]")
    assert fragment in str(err.value) and "law[0]" in str(err.value)


def test_a_stale_or_foreign_saved_derivation_is_refused(tmp_path):
    path, doc = derive_json("example3", tmp_path)
    changed = tmp_path / "example3.yaml"
    changed.write_text((MODELS / "example3.yaml").read_text().replace("mu: 0.5", "mu: 0.6"))
    with pytest.raises(ModelError, match="not made from this version of example3.yaml"):
        load_derivation(path, model_file=changed)
    bad = tmp_path / "bad.json"
    bad.write_text(json.dumps({**doc, "version": 99}))
    with pytest.raises(ModelError, match="version 99"):
        load_derivation(bad)
    bad.write_text("{not json")
    with pytest.raises(ModelError, match="is not JSON"):
        load_derivation(bad)
    with pytest.raises(ModelError, match="not a saved derivation"):
        derivation_from_json({"format": "other"})


def test_model_controller_loads_a_saved_derivation_and_starts_faster(tmp_path):
    """``derivation: FILE`` in a model_controller section: no derivation at start-up, the same
    controller (1e-12), a faster start (both times printed)."""
    path, _ = derive_json("planar_uav", tmp_path)
    section = {"model": str(MODELS / "planar_uav.yaml"), "reference.amplitude": [0.5, 0.3],
               "reference.frequency": [0.1, 0.1], "xi0": [9.81, 0.0]}
    t0 = time.perf_counter()
    derived = model_controller_from_params(section)
    t_derive = time.perf_counter() - t0
    t0 = time.perf_counter()
    loaded = model_controller_from_params({**section, "derivation": str(path)})
    t_load = time.perf_counter() - t0
    print(f"\nmodel_controller start-up (planar UAV): derive {t_derive:.2f} s, load {t_load:.2f} s")
    x0 = np.array([0.1, -0.1, 0.05, 0.0, 0.1, 0.0])
    derived.reset(0.0, x0)
    loaded.reset(0.0, x0)
    rng = np.random.default_rng(2)
    for k in range(1, 10):
        x = x0 + rng.normal(scale=0.1, size=6)
        a, b = derived.update(0.01 * k, x), loaded.update(0.01 * k, x)
        np.testing.assert_allclose(a.u, b.u, rtol=0, atol=1e-12)
        np.testing.assert_allclose(a.xi_dot, b.xi_dot, rtol=0, atol=1e-12)
    # model_parameters apply to a loaded law too; extend must match it
    heavier = model_derivation_from({**section, "derivation": str(path),
                                     "model_parameters": ["m=2.0"]})
    assert {p.name: v for p, v in heavier.model.parameters.items()}["m"] == 2.0
    with pytest.raises(ValueError, match="asks for"):
        model_derivation_from({**section, "derivation": str(path), "extend": "u1=1"})


def test_model_controller_params_file_with_a_derivation_runs_offline(tmp_path):
    """The node itself (cut off from the graph) built from a params file naming a derivation."""
    from fblin_ros.ros.replay import offline_node

    path, _ = derive_json("example3", tmp_path)
    params = tmp_path / "params.yaml"
    params.write_text(yaml.safe_dump({"model_controller": {"ros__parameters": {
        "derivation": str(path), "poles": [-3.0, -4.0]}}}))
    with offline_node(params) as (_section, node):
        assert node.derivation.gamma == (2,)
        ref = model_controller_from_params({"model": str(MODELS / "example3.yaml"),
                                            "poles": [-3.0, -4.0]})
        x = np.array([0.5, 0.1])
        node.controller.reset(0.0, x)
        ref.reset(0.0, x)
        np.testing.assert_allclose(node.controller.update(0.1, x).u, ref.update(0.1, x).u,
                                   rtol=0, atol=1e-12)


# --------------------------------------------------------------------------------------------
# operating points of a dynamic extension
# --------------------------------------------------------------------------------------------
def test_unicycle_extension_operating_point_is_regular():
    """The equilibrium input u1* = 0 makes G singular (det G = ξ): the derivation moves ξ* to
    where G is regular, says so, and the relative degree at x* is then defined."""
    d = derive(load_model(MODELS / "unicycle_singular.yaml"))
    assert dict(d.extension) == {"u1": 1}
    xi_star = d.model.equilibrium[3]
    assert xi_star != 0 and abs(np.linalg.det(d.G_at_point)) > 0.5
    assert d.strict_at_point
    assert "chosen where G is regular" in d.operating_point
    assert "u1 = 0) makes G singular" in d.operating_point
    assert not any("G(x*) is singular" in w for w in d.warnings)


def test_extension_operating_point_given_by_the_user_and_a_singular_one_is_reported(capsys):
    path = MODELS / "unicycle_singular.yaml"
    d = derive(load_model(path), at={"u1": 2.0})
    assert d.model.equilibrium[3] == 2.0 and d.operating_point.endswith("given")
    assert abs(np.linalg.det(d.G_at_point) - 2.0) < 1e-12
    d0 = derive(load_model(path), at={"u1": 0.0})
    assert not d0.strict_at_point and "G is singular there" in d0.operating_point
    assert any("G(x*) is singular" in w and "u1 = 0" in w for w in d0.warnings)
    assert report.main(_args(path, at=["u1=0"], format="markdown")) == 0
    out = capsys.readouterr().out
    assert "at $x^*$: not defined" in out and "G is singular there" in out
    assert report.main(_args(path, at=["speed=1"])) == 2
    assert "neither a state" in capsys.readouterr().err
    assert report.main(_args(path, at=["u1=nan"])) == 2
    assert "not a finite number" in capsys.readouterr().err


def test_planar_uav_extension_keeps_its_regular_hover_input():
    d = derive(load_model(MODELS / "planar_uav.yaml"))
    assert d.model.equilibrium[6:] == pytest.approx((9.81, 0.0))
    assert "the equilibrium input (G is regular there)" in d.operating_point
