"""The parameter tables of ``docs/``, generated from the :class:`~fblin_ros.params.spec.Param` specs.

A page holds a generated table between two markers::

    <!-- params:computed_torque begin -->
    ... (rewritten by the generator; do not edit by hand) ...
    <!-- params:computed_torque end -->

``python -m fblin_ros.params.docs --write`` rewrites every such block under ``docs/`` from the
specs as they are now; ``--check`` exits 1 naming the stale blocks (``test/test_docs.py`` does the
same, so a page that no longer matches the code fails the suite); ``NAME`` prints one table.

ROS-free: the specs are read from :mod:`fblin_ros.params` (the recorder's, which its node module
declares inline, from that module's source with :mod:`ast`, without importing rclpy).
"""
from __future__ import annotations

import argparse
import ast
import importlib
import math
import operator
import re
import sys
from collections.abc import Iterable, Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Any

from fblin_ros.params.spec import Param

PACKAGE = Path(__file__).resolve().parents[1]
#: the repository's docs/ (a source checkout; an installed package has none)
DOCS = PACKAGE.parent / "docs"


@dataclass(frozen=True)
class Table:
    """What one generated block shows: the specs ``sources`` name (``module:TUPLE`` under
    :mod:`fblin_ros.params`, or ``ast:module:Class`` for a node that declares its own), and a
    line on which common parameters the node has besides (``also``, Markdown; may be empty)."""

    sources: tuple[str, ...]
    also: str = ""


_CONTROLLER = ("Every controller node also has the [common controller parameters]"
               "(common.md#every-controller-node) (watchdog, telemetry, delay, priority).")
_SIM = ("Every sim node also has the [common sim parameters](common.md#every-sim-node) "
        "(mode, step, duration, watchdog, start-up).")

#: block name → what it shows. A node's name is its executable's (fblin_ros.ros.executables);
#: controllers declare ``[*CONTROLLER_NODE_PARAMS, *extra]`` and sims ``[*SIM_NODE_PARAMS,
#: *extra]`` (ros/controller_node.py, ros/sim_node.py), so a node's block shows its ``extra``.
TABLES: dict[str, Table] = {
    "controller_node": Table(("common:CONTROLLER_NODE_PARAMS",)),
    "sim_node": Table(("common:SIM_NODE_PARAMS",)),
    "computed_torque": Table(("manipulator:COMPUTED_TORQUE_PARAMS",), _CONTROLLER),
    "pfl_controller": Table(("manipulator:PFL_PARAMS",), _CONTROLLER),
    "swingup_controller": Table(("swingup:SWINGUP_PARAMS",), _CONTROLLER),
    "unicycle_controller": Table(("unicycle:UNICYCLE_CONTROLLER_PARAMS",), _CONTROLLER),
    "planar_uav_controller": Table(("planar_uav:PLANAR_UAV_CONTROLLER_PARAMS",), _CONTROLLER),
    "quadrotor_controller": Table(("quadrotor:QUADROTOR_CONTROLLER_PARAMS",), _CONTROLLER),
    "model_controller": Table(("model:MODEL_CONTROLLER_PARAMS",), _CONTROLLER),
    "manipulator_sim": Table(("manipulator:MANIPULATOR_SIM_PARAMS",), _SIM),
    "unicycle_sim": Table(("unicycle:UNICYCLE_SIM_PARAMS",), _SIM),
    "planar_uav_sim": Table(("planar_uav:PLANAR_UAV_SIM_PARAMS",), _SIM),
    "quadrotor_sim": Table(("quadrotor:QUADROTOR_SIM_PARAMS",), _SIM),
    "model_sim": Table(("model:MODEL_SIM_PARAMS",), _SIM),
    "recorder": Table(("ast:fblin_ros.ros.recorder_node:RecorderNode",)),
    "link_faults": Table(("link_faults:LINK_FAULTS_PARAMS",)),
}

_BLOCK = re.compile(r"(<!-- params:(?P<name>[\w-]+) begin -->\n)(?P<body>.*?)"
                    r"(<!-- params:(?P=name) end -->)", re.S)


# -- reading the specs ----------------------------------------------------------------------
def specs(name: str) -> list[Param]:
    """The specs of block ``name`` (:data:`TABLES`), in declaration order, each name once."""
    if name not in TABLES:
        raise KeyError(f"no parameter table {name!r}; one of {sorted(TABLES)}")
    out: dict[str, Param] = {}
    for source in TABLES[name].sources:
        for p in _load(source):
            out.setdefault(p.name, p)
    return list(out.values())


def _load(source: str) -> Sequence[Param]:
    if source.startswith("ast:"):
        _, module, cls = source.split(":")
        return declared_in_source(_module_path(module), cls)
    module, attr = source.split(":")
    mod = importlib.import_module(f"fblin_ros.params.{module}")
    if not hasattr(mod, attr):
        raise LookupError(f"fblin_ros.params.{module} has no {attr} any more: update "
                          f"fblin_ros.params.docs.TABLES")
    return getattr(mod, attr)


def _module_path(module: str) -> Path:
    parts = module.split(".")
    if parts[0] != "fblin_ros":
        raise ValueError(f"{module}: not a fblin_ros module")
    return PACKAGE.joinpath(*parts[1:]).with_suffix(".py")


_BINOPS = {ast.Add: operator.add, ast.Sub: operator.sub, ast.Mult: operator.mul,
           ast.Div: operator.truediv, ast.Pow: operator.pow, ast.LShift: operator.lshift}


def _value(node: ast.AST) -> Any:
    """A constant expression of a ``Param(...)`` call (literals, ``1 << 20``, ``-1.0``)."""
    if isinstance(node, ast.BinOp) and type(node.op) in _BINOPS:
        return _BINOPS[type(node.op)](_value(node.left), _value(node.right))
    if isinstance(node, ast.UnaryOp) and isinstance(node.op, ast.USub):
        return -_value(node.operand)
    if isinstance(node, ast.JoinedStr):
        raise ValueError("an f-string")
    return ast.literal_eval(node)


def declared_in_source(path: Path, cls: str) -> list[Param]:
    """The ``Param(...)`` calls inside class ``cls`` of the module at ``path`` (a node that
    declares its parameters inline), as specs; a ``check=`` is left out (its allowed values are
    in the description)."""
    tree = ast.parse(path.read_text(), str(path))
    klass = next((n for n in ast.walk(tree) if isinstance(n, ast.ClassDef) and n.name == cls),
                 None)
    if klass is None:
        raise LookupError(f"{path}: no class {cls}: update fblin_ros.params.docs.TABLES")
    out = []
    for call in ast.walk(klass):
        if not (isinstance(call, ast.Call) and isinstance(call.func, ast.Name)
                and call.func.id == "Param"):
            continue
        args = [_value(a) for a in call.args]
        kwargs = {k.arg: _value(k.value) for k in call.keywords if k.arg != "check"}
        out.append(Param(*args, **kwargs))
    if not out:
        raise LookupError(f"{path}: class {cls} declares no Param(...)")
    return out


# -- rendering -------------------------------------------------------------------------------
def _fmt_number(v: Any) -> str:
    if isinstance(v, bool):
        return str(v).lower()
    if isinstance(v, float):
        if math.isinf(v):
            return "∞" if v > 0 else "−∞"
        return repr(v) if (v == 0 or 1e-4 <= abs(v) < 1e6) else f"{v:.3g}"
    return str(v)


def _fmt_default(p: Param) -> str:
    v = p.default
    if v is None:
        return "(unset)"
    if isinstance(v, str):
        return f"`{v}`" if v else "`\"\"`"
    if isinstance(v, (list, tuple)):
        return "`[" + ", ".join(_fmt_number(x) if not isinstance(x, str) else x
                                for x in v) + "]`"
    return f"`{_fmt_number(v)}`"


def allowed_values(p: Param) -> tuple[str, ...] | None:
    """The strings a ``one_of(...)`` check accepts, else None."""
    check = p.check
    if check is None or not getattr(check, "__qualname__", "").startswith("one_of."):
        return None
    for cell in check.__closure__ or ():
        value = cell.cell_contents
        if isinstance(value, tuple) and all(isinstance(s, str) for s in value):
            return value
    return None


def _fmt_range(p: Param) -> str:
    allowed = allowed_values(p)
    if allowed:
        return " \\| ".join(f"`{a}`" for a in allowed)
    lo, hi = p.minimum, p.maximum
    if lo is not None and hi is not None:
        return f"{_fmt_number(lo)} … {_fmt_number(hi)}"
    if lo is not None:
        return f"≥ {_fmt_number(lo)}"
    if hi is not None:
        return f"≤ {_fmt_number(hi)}"
    return ""


_UNIT = re.compile(r"\[([^\[\],]{1,16})\]")
_NUMBER = re.compile(r"^[\d.\s+-]*$")


def unit(p: Param) -> str:
    """The unit a description gives in brackets (``[s]``, ``[N·m]``, ``[rad/s]``), if any."""
    found = list(dict.fromkeys(m.group(1).strip() for m in _UNIT.finditer(p.description)
                               if not _NUMBER.match(m.group(1))))
    return ", ".join(found)


def _cell(text: str) -> str:
    return text.replace("|", "\\|").replace("\n", " ")


def render(name: str) -> str:
    """The Markdown of block ``name``: a line on the common parameters, then the table."""
    table = TABLES.get(name)
    if table is None:
        raise KeyError(f"no parameter table {name!r}; one of {sorted(TABLES)}")
    lines = ["<!-- generated by `python -m fblin_ros.params.docs --write` from the Param "
             "specs; do not edit by hand -->"]
    if table.also:
        lines += [table.also, ""]
    lines += ["| parameter | kind | default | unit | range | dynamic | description |",
              "|---|---|---|---|---|---|---|"]
    for p in specs(name):
        lines.append("| " + " | ".join([
            f"`{p.name}`", p.kind.replace("_", " "), _cell(_fmt_default(p)), _cell(unit(p)),
            _fmt_range(p), "yes" if p.dynamic else "", _cell(p.description)]) + " |")
    return "\n".join(lines) + "\n"


# -- pages -----------------------------------------------------------------------------------
def pages(root: Path = DOCS) -> list[Path]:
    """The Markdown pages under ``root`` that hold a generated block."""
    return [p for p in sorted(root.rglob("*.md")) if _BLOCK.search(p.read_text())]


def blocks(text: str) -> list[tuple[str, str]]:
    """``(name, body)`` of every generated block of a page's text."""
    return [(m.group("name"), m.group("body")) for m in _BLOCK.finditer(text)]


def regenerate(text: str) -> str:
    """The page's text with every generated block rendered anew."""
    return _BLOCK.sub(lambda m: m.group(1) + render(m.group("name")) + m.group(4), text)


def stale(root: Path = DOCS) -> list[str]:
    """``page: block`` for every generated block that differs from what :func:`render` gives."""
    out = []
    for page in pages(root):
        for name, body in blocks(page.read_text()):
            if body != render(name):
                out.append(f"{page.relative_to(root.parent)}: params:{name}")
    return out


def write(root: Path = DOCS) -> list[Path]:
    """Rewrite every generated block under ``root``; returns the pages that changed."""
    changed = []
    for page in pages(root):
        text = page.read_text()
        new = regenerate(text)
        if new != text:
            page.write_text(new)
            changed.append(page)
    return changed


def main(argv: Iterable[str] | None = None) -> int:
    ap = argparse.ArgumentParser(prog="python -m fblin_ros.params.docs",
                                 description="generated parameter tables of docs/")
    ap.add_argument("name", nargs="?", help="print one table (one of: %s)" % ", ".join(TABLES))
    ap.add_argument("--write", action="store_true", help="rewrite every block under docs/")
    ap.add_argument("--check", action="store_true", help="exit 1 if a block is stale")
    ap.add_argument("--docs", type=Path, default=DOCS, help="the docs directory")
    args = ap.parse_args(list(argv) if argv is not None else None)
    if args.name:
        sys.stdout.write(render(args.name))
        return 0
    if args.write:
        for page in write(args.docs):
            print(f"rewrote {page}")
        return 0
    if args.check:
        bad = stale(args.docs)
        for line in bad:
            print(f"stale: {line} (python -m fblin_ros.params.docs --write)")
        return 1 if bad else 0
    ap.print_help()
    return 2


if __name__ == "__main__":
    sys.exit(main())
