"""One convention for every `fblin` subcommand: JSON is `--json [FILE]` (no FILE: stdout), the
output file is `-o FILE, --output FILE`; `fblin` alone prints its help and exits 2; `fblin run
--help` lists the shipped configs."""
from __future__ import annotations

import re
import subprocess
import sys

import pytest

from fblin_ros.cli import COMMANDS, build_parser, main


def _subparsers(parser):
    """``{name: parser}`` of a parser's subcommands (none: {})."""
    import argparse

    return next((a.choices for a in parser._actions
                 if isinstance(a, argparse._SubParsersAction)), {})


def _help(name: str) -> str:
    return _subparsers(build_parser())[name].format_help()


def _all_helps():
    """``(name, help text)`` of every subcommand and of every verb under one (``bag info``)."""
    for name, parser in _subparsers(build_parser()).items():
        yield name, parser.format_help()
        for verb, sub in _subparsers(parser).items():
            yield f"{name} {verb}", sub.format_help()


def test_every_subcommand_is_covered():
    assert {n for n, _ in _all_helps()} >= set(COMMANDS) | {"bag info", "bag reindex"}


@pytest.mark.parametrize("name, text", list(_all_helps()), ids=lambda v: v if " " not in v
                         or len(v) < 20 else "")
def test_every_subcommand_follows_the_shared_options(name, text):
    options = re.findall(r"^\s{2}(-[^\n]*?)(?:\s{2,}|$)", text, re.M)
    for line in options:
        if "--json" in line:
            assert line.startswith("--json [FILE]"), f"fblin {name}: {line!r}"
        if "--output" in line or re.match(r"-o\b", line):
            assert line.startswith("-o FILE, --output FILE"), f"fblin {name}: {line!r}"
        assert not re.search(r"--out\b", line), f"fblin {name}: {line!r} (write -o/--output)"
    assert text.startswith("usage: fblin " + name)


def test_json_without_a_file_goes_to_stdout_and_with_one_to_the_file(tmp_path, capsys):
    out = tmp_path / "zd.json"
    assert main(["zero-dynamics", "acrobot_collocated", "--json", str(out)]) == 0
    assert out.read_text().lstrip().startswith("[")
    capsys.readouterr()
    assert main(["zero-dynamics", "acrobot_collocated", "--json"]) == 0
    assert capsys.readouterr().out.lstrip().startswith("[")


def test_fblin_alone_prints_help_and_exits_2():
    proc = subprocess.run([sys.executable, "-m", "fblin_ros.cli"], capture_output=True,
                          text=True, timeout=60)
    assert proc.returncode == 2
    assert "usage: fblin" in proc.stderr and "COMMAND" in proc.stderr


def test_run_help_lists_the_shipped_configs():
    text = _help("run")
    assert "shipped configs:" in text
    for name in ("two_link_computed_torque", "unicycle", "quadrotor", "model_example3"):
        assert name in text
    assert "NODE.PARAM:=VALUE" in text and "--list" in text and "--verbose" in text


def test_derive_json_takes_a_file_too(tmp_path, capsys):
    import json

    from conftest import CONFIG

    out = tmp_path / "d.json"
    assert main(["derive", str(CONFIG / "models" / "example3.yaml"), "--json", str(out)]) == 0
    assert json.loads(out.read_text())
    capsys.readouterr()
    assert main(["derive", str(CONFIG / "models" / "example3.yaml"), "--json"]) == 0
    assert json.loads(capsys.readouterr().out)
