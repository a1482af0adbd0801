"""The ``fblin`` dispatcher: an absent optional dependency is reported as such, a bug of ours is not."""
from __future__ import annotations

import pytest

from fblin_ros import cli


def test_every_subcommand_is_available_in_this_installation():
    parser = cli.build_parser()
    sub = next(a for a in parser._actions if a.dest == "command")
    for name, p in sub.choices.items():
        assert p.get_default("_missing") is None, f"fblin {name} is not available"


def test_an_absent_optional_dependency_is_named(monkeypatch, capsys):
    monkeypatch.setitem(cli.COMMANDS, "needs-foo", ("fblin_test_absent_pkg.sub", "needs foo"))
    assert cli.main(["needs-foo"]) == 2
    err = capsys.readouterr().err
    assert "not available" in err and "'fblin_test_absent_pkg'" in err


def test_a_broken_module_of_ours_is_not_hidden(monkeypatch):
    monkeypatch.setitem(cli.COMMANDS, "broken", ("fblin_ros.no_such_module", "a bug"))
    with pytest.raises(ModuleNotFoundError, match="fblin_ros.no_such_module"):
        cli.build_parser()
