"""The analysis attributes a computed-torque bag's gap from the designed ``expm(A t) z0`` to the
sampling or to the controller's model (fblin_ros.bag.attribution), and summarizes the adaptive
node's estimate ~/xi. Bags of config/two_link_computed_torque.yaml's loop, simulated (sim.py,
sampled at 1 kHz) and written as the ROS loop records them (fblin_ros.bag.runbag), with the
params file beside them, analysed by `fblin analyze`. ROS-free, seconds."""
from __future__ import annotations

import dataclasses
import json

import numpy as np
import pytest
import scipy.linalg
import yaml

from conftest import CONFIG
from fblin_ros.bag import encoders
from fblin_ros.bag.runbag import write_manipulator_run
from fblin_ros.bag.writer import BagWriter
from fblin_ros.cli import main as fblin
from fblin_ros.params.manipulator import (computed_torque_from_params,
                                          manipulator_initial_state,
                                          manipulator_plant_from_params)
from fblin_ros.ros.analyze_cli import run_analysis
from fblin_ros.sim import simulate
from fblin_ros import topics as tp

DURATION = 2.0


def params(name: str, *, mass_scale: float = 1.0, hold: str | None = None) -> dict:
    doc = yaml.safe_load((CONFIG / f"{name}.yaml").read_text())
    for node in ("computed_torque", "manipulator_sim"):
        sec = doc[node]["ros__parameters"]
        sec["urdf"] = str(CONFIG / sec["urdf"])
    doc["manipulator_sim"]["ros__parameters"]["mass_scale"] = [mass_scale]
    if hold is not None:
        doc["computed_torque"]["ros__parameters"]["hold"] = hold
    return doc


def record(tmp_path, doc: dict, name: str = "bag", *, noise: float = 0.0, gap=None):
    """The loop of ``doc`` simulated (the sim's arm, the controller's model) for DURATION and
    written as its bag, ``params.yaml`` beside it; returns ``(bag, run, controller)``.
    ``noise``: the controller measures the positions with that Gaussian noise [rad]; ``gap``:
    ``(t0, t1)`` [s] of samples left out of the bag (a silence of the telemetry)."""
    ctl = computed_torque_from_params(doc["computed_torque"]["ros__parameters"])
    sim = doc["manipulator_sim"]["ros__parameters"]
    plant = manipulator_plant_from_params(sim)
    n = ctl.model.n
    rng = np.random.default_rng(4)

    def measure(t, x):
        return x + np.concatenate([rng.normal(0.0, noise, n), np.zeros(x.size - n)])

    run = simulate(plant=plant, controller=ctl, x0=manipulator_initial_state(sim, plant),
                   t_final=DURATION, dt=1e-3, mode="sampled", control_period=1e-3,
                   measure=measure if noise else None)
    assert run.ok, run.message
    if gap is not None:
        keep = (run.t < gap[0]) | (run.t > gap[1])
        run = dataclasses.replace(run, t=run.t[keep], x=run.x[keep], u=run.u[keep],
                                  xi=run.xi[keep], error=run.error[keep],
                                  flags=[f for f, k in zip(run.flags, keep) if k])
    bag = write_manipulator_run(run, tmp_path / name, joint_names=ctl.model.joint_names,
                                reference=ctl.reference)
    (bag / "params.yaml").write_text(yaml.safe_dump(doc))
    return bag, run, ctl


def designed_gap(run, ctl) -> float:
    """max |e − expm(A t) z0| of the run itself (scipy's expm, every sample)."""
    A, z0, n = ctl.closed_loop_matrix, run.error[0], ctl.model.n
    z = np.array([scipy.linalg.expm(A * t) @ z0 for t in run.t])
    return float(np.abs(run.error[:, :n] - z[:, :n]).max())


@pytest.mark.parametrize("hold", ["predictive", "zoh"])
def test_a_bag_on_the_exact_model_is_attributed_to_sampling(tmp_path, capsys, hold):
    """The sim's arm is the URDF: the gap from expm(A t) z0 is all the sampling's (the replay
    on the controller's own model reproduces the bag), and the report says so."""
    bag, run, ctl = record(tmp_path, params("two_link_computed_torque", hold=hold))
    analysis, _ = run_analysis(bag)
    gap = analysis.model_gap
    assert gap is not None, analysis.notes
    assert gap.verdict == "sampling" and not gap.model_error
    assert gap.hold == hold and gap.period == pytest.approx(1e-3)
    assert gap.window == pytest.approx(DURATION)
    assert gap.gap == pytest.approx(designed_gap(run, ctl), rel=1e-6)
    assert gap.sampling == pytest.approx(gap.gap, rel=1e-6)
    assert gap.remainder < 1e-9
    # the sampling error itself: O(T²) predictive, O(T) zoh, on this loop
    assert (gap.gap < 1e-5) if hold == "predictive" else (1e-5 < gap.gap < 1e-3)
    assert fblin(["analyze", str(bag), "--no-progress"]) == 0
    out = capsys.readouterr().out
    assert "sampling or model:" in out and "the error is the sampling's" in out
    assert "model is off" not in out


def test_a_bag_with_links_30_percent_heavier_is_attributed_to_the_model(tmp_path, capsys):
    """The sim's links 30 % heavier than the URDF: the remainder beyond the sampling is the
    model's, and the report says to identify it; the JSON carries the figures."""
    bag, run, ctl = record(tmp_path, params("two_link_computed_torque", mass_scale=1.3))
    exact_bag, exact_run, _ = record(tmp_path, params("two_link_computed_torque"), "exact")
    analysis, _ = run_analysis(bag)
    gap = analysis.model_gap
    assert gap is not None, analysis.notes
    assert gap.verdict == "model"
    assert gap.gap == pytest.approx(designed_gap(run, ctl), rel=1e-6)
    # what sampling explains is the exact-model loop's own gap
    assert gap.sampling == pytest.approx(designed_gap(exact_run, ctl), rel=1e-6)
    n = ctl.model.n
    assert gap.remainder == pytest.approx(
        float(np.abs(run.error[:, :n] - exact_run.error[:, :n]).max()), rel=1e-6)
    assert gap.remainder > 1e3 * gap.sampling and gap.remainder > 0.05
    assert fblin(["analyze", str(bag), "--no-progress", "--json", str(tmp_path / "a.json")]) == 0
    out = capsys.readouterr().out
    assert "the controller's model is off" in out and "fblin identify" in out
    d = json.loads((tmp_path / "a.json").read_text())["model_gap"]
    assert d["verdict"] == "model" and d["remainder"] == pytest.approx(gap.remainder)
    assert d["sampling"] == pytest.approx(gap.sampling)


def test_measurement_noise_is_not_taken_for_a_wrong_model(tmp_path, capsys):
    """The controller measures the positions with 1e-5 rad of noise: on the exact model the
    remainder (the noise, far above the predictive hold's 1.7e-6) is said to be the noise's,
    with σ estimated within 30 %; with links 30 % heavier the model is still blamed."""
    bag, _, _ = record(tmp_path, params("two_link_computed_torque"), noise=1e-5)
    gap = run_analysis(bag)[0].model_gap
    assert gap.remainder > 10 * gap.sampling  # beyond what sampling explains
    assert gap.verdict == "noise" and not gap.model_error
    assert gap.noise == pytest.approx(1e-5, rel=0.3)
    assert fblin(["analyze", str(bag), "--no-progress"]) == 0
    out = capsys.readouterr().out
    assert "the remainder is the measurement noise's" in out and "model is off" not in out
    bag, _, _ = record(tmp_path, params("two_link_computed_torque", mass_scale=1.3), "heavy",
                       noise=1e-5)
    assert run_analysis(bag)[0].model_gap.verdict == "model"


def test_a_bag_with_an_outage_is_not_attributed(tmp_path):
    """The error telemetry silent for 0.3 s (an outage the replay does not have): no verdict,
    a note says why."""
    bag, _, _ = record(tmp_path, params("two_link_computed_torque", mass_scale=1.3),
                       gap=(0.8, 1.1))
    analysis, _ = run_analysis(bag)
    assert analysis.outages
    assert analysis.model_gap is None
    assert any("no attribution" in n and "outages" in n for n in analysis.notes), analysis.notes


def test_a_bag_whose_reference_is_not_the_params_files_is_not_attributed(tmp_path):
    """The params file beside the bag names another reference than the one recorded: no replay
    to compare with, said in a note, no verdict."""
    doc = params("two_link_computed_torque", mass_scale=1.3)
    bag, _, _ = record(tmp_path, doc)
    doc["computed_torque"]["ros__parameters"]["reference"]["amplitude"] = [0.1, 0.1]
    (bag / "params.yaml").write_text(yaml.safe_dump(doc))
    analysis, _ = run_analysis(bag)
    assert analysis.model_gap is None
    assert any("no attribution" in n and "recorded reference is not the params file's" in n
               for n in analysis.notes), analysis.notes
    assert "model is off" not in analysis.markdown()


def test_the_adaptive_estimate_is_summarized_first_and_last(tmp_path, capsys):
    """A bag with the adaptive node's ~/xi (the estimate π̂ by parameter name, as the node
    publishes it): the report gives its first and last values, the JSON all of them; no
    attribution (no fixed model)."""
    doc = yaml.safe_load((CONFIG / "two_link_adaptive.yaml").read_text())
    for node in ("computed_torque", "manipulator_sim"):
        sec = doc[node]["ros__parameters"]
        sec["urdf"] = str(CONFIG / sec["urdf"])
    ctl = computed_torque_from_params(doc["computed_torque"]["ros__parameters"])
    sim = doc["manipulator_sim"]["ros__parameters"]
    plant = manipulator_plant_from_params(sim)
    run = simulate(plant=plant, controller=ctl, x0=manipulator_initial_state(sim, plant),
                   t_final=1.0, dt=1e-3, mode="sampled", control_period=1e-3)
    assert run.ok, run.message
    names = list(ctl.regressor.names)
    assert run.xi.shape[1] == len(names)
    bag = tmp_path / "adaptive"
    n = ctl.model.n
    with BagWriter(bag) as w:
        w.add_topic("/computed_torque/error", tp.JOINT_STATE_TYPE)
        w.add_topic("/computed_torque/xi", tp.JOINT_STATE_TYPE)
        for k, t in enumerate(run.t):
            ns = int(round(t * 1e9))
            w.write("/computed_torque/error", encoders.encode_joint_state(
                ns, ctl.model.joint_names, run.error[k, :n], run.error[k, n:2 * n]), ns)
            w.write("/computed_torque/xi", encoders.encode_joint_state(ns, names, run.xi[k]), ns)
    (bag / "params.yaml").write_text(yaml.safe_dump(doc))
    analysis, _ = run_analysis(bag)
    est = analysis.estimate
    assert est is not None and est.topic == "/computed_torque/xi"
    assert est.names == names and est.messages == len(run.t)
    assert np.allclose(est.first, run.xi[0]) and np.allclose(est.last, run.xi[-1])
    assert est.duration == pytest.approx(run.t[-1])
    assert not np.allclose(est.first, est.last)  # it adapted
    assert analysis.model_gap is None
    assert any("adaptive computed torque: no fixed model" in n for n in analysis.notes)
    assert fblin(["analyze", str(bag), "--no-progress", "--json", str(tmp_path / "a.json")]) == 0
    out = capsys.readouterr().out
    top = est.largest_changes(1)[0]
    assert "adaptive estimate /computed_torque/xi" in out and f"| {top[0]} |" in out
    d = json.loads((tmp_path / "a.json").read_text())["adaptive_estimate"]
    assert d["names"] == names and np.allclose(d["last"], run.xi[-1])


def test_the_estimates_largest_changes_are_relative_to_the_values():
    """A doubling outranks a 0.5 % move; a change far below every value (from 0 to 1e-9, with
    values of 100 about) is not a move."""
    from fblin_ros.bag.attribution import EstimateSummary

    est = EstimateSummary("/computed_torque/xi", 2, 1.0, ["a", "b", "c"], [0.0, 1.0, 100.0],
                          [1e-9, 2.0, 100.5])
    assert [name for name, _, _ in est.largest_changes()] == ["b", "c", "a"]
    assert est.largest_changes(1) == [("b", 1.0, 2.0)]
