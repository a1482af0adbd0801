"""The README's examples run as shown: its Python examples, every shell block (or the block says
on the line before its fence, in an HTML comment ``<!-- not run: REASON -->``, why not), the
tuning example beside a running node, and its shell commands and tables name real things."""
from __future__ import annotations

import os
import re
import runpy
import signal
import subprocess
import sys
from pathlib import Path

import pytest

from conftest import CONFIG, REPO, script
from fblin_ros.cli import COMMANDS
from fblin_ros.ros.executables import NODES

SHELLS = ("bash", "sh", "shell", "console")
#: a fenced block, with the HTML comment on the line before its fence if there is one
FENCE = re.compile(r"(?:^<!--(?P<marker>[^\n]*?)-->\n)?^```(?P<lang>[\w-]*)\n(?P<body>.*?)^```",
                   re.M | re.S)


def readme() -> str:
    return (REPO / "README.md").read_text()


def fenced(lang: tuple[str, ...] | str) -> list[tuple[str, str, int]]:
    """``(marker, body, line)`` of every fenced block in one of ``lang``, in order."""
    langs = (lang,) if isinstance(lang, str) else lang
    text = readme()
    return [((m.group("marker") or "").strip(), m.group("body"),
             text.count("\n", 0, m.start("body")) + 1)
            for m in FENCE.finditer(text) if m.group("lang") in langs]


def python_blocks() -> list[tuple[str, str, int]]:
    return fenced("python")


def shell_blocks_to_run() -> list[tuple[str, int]]:
    return [(body, line) for marker, body, line in fenced(SHELLS) if not marker]


def commands(body: str, lang_console: bool) -> str:
    """The script of a shell block: a console block's ``$ `` lines, a bash block as written."""
    if not lang_console:
        return body
    return "\n".join(line[2:] for line in body.splitlines() if line.startswith("$ "))


# -- Python ------------------------------------------------------------------------------------
def test_the_python_example_runs_and_matches_the_designed_loop(tmp_path, monkeypatch, capsys):
    blocks = python_blocks()
    assert blocks, "the README has no Python example"
    marker, body, _ = blocks[0]
    assert not marker, "the first Python example must run on its own"
    monkeypatch.chdir(REPO)
    example = tmp_path / "example.py"
    example.write_text(body)
    runpy.run_path(str(example))
    deviation = float(capsys.readouterr().out.split()[-1])
    assert deviation < 1e-9


def test_every_other_python_example_runs(tmp_path, monkeypatch):
    """The builder example gives the controller the two-link params file configures
    (natural_frequency 8, damping 1: every closed-loop eigenvalue at −8). Blocks marked
    ``run beside: NODE`` run in test_the_tuning_example_sets_a_gain_of_a_running_node."""
    import numpy as np

    blocks = [(m, b) for m, b, _ in python_blocks()[1:] if not m.startswith("run beside:")]
    assert blocks, "the README shows how to build a node's controller in Python"
    monkeypatch.chdir(REPO)
    for k, (marker, body) in enumerate(blocks):
        assert not marker, f"unknown marker {marker!r} before a Python block"
        example = tmp_path / f"example{k}.py"
        example.write_text(body)
        names = runpy.run_path(str(example))
        if "ctl" in names:
            eig = np.linalg.eigvals(names["ctl"].closed_loop_matrix)
            np.testing.assert_allclose(eig, -8.0, atol=1e-6)


@pytest.mark.ros
@pytest.mark.slow
def test_the_tuning_example_sets_a_gain_of_a_running_node(ros_env, procs, tmp_path):
    """The ``run beside: computed_torque`` block, as its own process, against a computed_torque
    node on the test's own domain: the node accepts the new natural frequency. (A request sent
    just after the service appears can lose its answer in DDS; the example is run again then.)"""
    beside = [(m, b) for m, b, _ in python_blocks() if m.startswith("run beside:")]
    assert len(beside) == 1, "the README shows live tuning from Python once"
    marker, body = beside[0]
    node = marker.partition(":")[2].strip()
    assert node in NODES, marker
    procs([script(node), "--ros-args", "--params-file",
           str(CONFIG / "two_link_computed_torque.yaml")], ros_env, node)
    example = tmp_path / "tune.py"
    example.write_text(body)
    out = ""
    for _ in range(3):
        res = subprocess.run([sys.executable, str(example)], env=ros_env, cwd=tmp_path,
                             capture_output=True, text=True, timeout=60)
        out = res.stdout + res.stderr
        if res.returncode == 0 and "successful=True" in res.stdout:
            return
    pytest.fail(f"the tuning example did not set the gain:\n{out[-3000:]}")


# -- shell ---------------------------------------------------------------------------------------
def test_every_shell_block_runs_or_says_why_not():
    """A shell block is run by test_the_readme_shell_block_runs, or the line before its fence is
    ``<!-- not run: REASON -->`` with a reason."""
    blocks = fenced(SHELLS)
    assert blocks, "the README shows no shell commands"
    for marker, body, line in blocks:
        if marker:
            kind, _, reason = marker.partition(":")
            assert kind.strip() == "not run" and reason.strip(), (
                f"README line {line}: a shell block's marker must read "
                f"'<!-- not run: REASON -->', not {marker!r}")
    assert shell_blocks_to_run(), "no README shell block is run by the tests"


def _block_id(block: tuple[str, int]) -> str:
    body, line = block
    first = next((ln for ln in body.splitlines() if ln.strip()), "")
    return f"line{line}-" + re.sub(r"\W+", "-", first.split("#")[0]).strip("-")[:40]


@pytest.mark.ros
@pytest.mark.slow
@pytest.mark.parametrize("block", shell_blocks_to_run(), ids=_block_id)
def test_the_readme_shell_block_runs(block, ros_env, tmp_path):
    """The block as written, in bash with ``-e`` and ``pipefail``, in a fresh directory holding
    the checkout's ``config/`` (so ``bags/`` and generated files stay out of the checkout), with
    the venv's ``bin`` first on PATH and the test's own ROS domain; exit status 0."""
    body, line = block
    lang = re.search(r"```(\w+)\n\Z", readme()[:readme().index(body)]).group(1)
    (tmp_path / "config").symlink_to(CONFIG, target_is_directory=True)
    env = dict(ros_env)
    env["PATH"] = f"{Path(sys.executable).parent}{os.pathsep}{env.get('PATH', '')}"
    log = tmp_path / "block.log"
    with open(log, "wb") as out:
        p = subprocess.Popen(["bash", "-e", "-o", "pipefail", "-c",
                              commands(body, lang == "console")], cwd=tmp_path, env=env,
                             stdin=subprocess.DEVNULL, stdout=out, stderr=subprocess.STDOUT,
                             start_new_session=True)
        try:
            rc = p.wait(timeout=300)
        except subprocess.TimeoutExpired:
            os.killpg(p.pid, signal.SIGKILL)
            p.wait()
            rc = "timeout (300 s)"
        try:  # nothing the block started outlives it
            os.killpg(p.pid, signal.SIGKILL)
        except ProcessLookupError:
            pass
    assert rc == 0, f"README line {line}: exit status {rc}\n{log.read_text()[-4000:]}"


# -- names and tables ----------------------------------------------------------------------------
def test_every_executable_and_fblin_command_in_the_readme_exists():
    text = readme()
    for name in re.findall(r"ros2 run fblin_ros (\w+)", text):
        assert name in NODES, name
    for cmd in re.findall(r"fblin (\w[\w-]*) ", text):
        if cmd in ("run", "demo") or cmd in COMMANDS:
            continue
        pytest.fail(f"README mentions `fblin {cmd}`, which does not exist")
    # a config name (`fblin run unicycle`), not a file the block wrote (`fblin run params.yaml`)
    for cfg in re.findall(r"fblin run (\w+)(?![\w.])", text):
        assert (REPO / "config" / f"{cfg}.yaml").is_file() or cfg.isupper(), cfg
    for cfg in re.findall(r"`(\w+)`", text[text.index("have demos:"):][:200]):
        assert (REPO / "config" / f"{cfg}.yaml").is_file(), cfg


def test_the_live_tuning_table_lists_exactly_the_dynamic_parameters():
    from fblin_ros.params import docs

    section = readme().split("## Live tuning", 1)[1].split("\n## ", 1)[0]
    rows = dict(re.findall(r"^\| `(\w+)` \| (.+?) \|$", section, re.M))
    shown = {node: re.findall(r"`([\w.]+)`", cell) for node, cell in rows.items()}
    dynamic = {node: [p.name for p in docs.specs(node) if p.dynamic] for node in NODES}
    dynamic = {node: names for node, names in dynamic.items() if names}
    assert not [p.name for p in docs.specs("controller_node") if p.dynamic]
    assert {n: sorted(v) for n, v in shown.items()} == {n: sorted(v) for n, v in dynamic.items()}
