"""The README's Python example runs as shown, and its shell commands name real things."""
import re
import runpy

import pytest

from conftest import REPO
from fblin_ros.cli import COMMANDS
from fblin_ros.ros.executables import NODES


def readme() -> str:
    return (REPO / "README.md").read_text()


def test_the_python_example_runs_and_matches_the_designed_loop(tmp_path, monkeypatch, capsys):
    blocks = re.findall(r"```python\n(.*?)```", readme(), re.S)
    assert blocks, "the README has no Python example"
    monkeypatch.chdir(REPO)
    script = tmp_path / "example.py"
    script.write_text(blocks[0])
    runpy.run_path(str(script))
    deviation = float(capsys.readouterr().out.split()[-1])
    assert deviation < 1e-9


def test_every_executable_and_fblin_command_in_the_readme_exists():
    text = readme()
    for name in re.findall(r"ros2 run fblin_ros (\w+)", text):
        assert name in NODES, name
    for cmd in re.findall(r"fblin (\w[\w-]*) ", text):
        if cmd in ("run", "demo") or cmd in COMMANDS:
            continue
        pytest.fail(f"README mentions `fblin {cmd}`, which does not exist")
    for cfg in re.findall(r"fblin run (\w+)", text):
        assert (REPO / "config" / f"{cfg}.yaml").is_file() or cfg.isupper(), cfg


def test_every_other_python_example_runs(tmp_path, monkeypatch):
    """The builder example gives the controller the two-link params file configures
    (natural_frequency 8, damping 1: every closed-loop eigenvalue at −8)."""
    import numpy as np

    blocks = re.findall(r"```python\n(.*?)```", readme(), re.S)[1:]
    assert blocks, "the README shows how to build a node's controller in Python"
    monkeypatch.chdir(REPO)
    for k, block in enumerate(blocks):
        script = tmp_path / f"example{k}.py"
        script.write_text(block)
        names = runpy.run_path(str(script))
        if "ctl" in names:
            eig = np.linalg.eigvals(names["ctl"].closed_loop_matrix)
            np.testing.assert_allclose(eig, -8.0, atol=1e-6)
