"""docs/: the generated parameter tables match the Param specs as they are now (a stale page fails
here: `python -m fblin_ros.params.docs --write` refreshes it), every node has its table, the
tables name the specs their nodes declare, and every relative link of the Markdown resolves."""
from __future__ import annotations

import ast
import re
import unicodedata
from pathlib import Path

import pytest

from conftest import REPO
from fblin_ros.params import docs
from fblin_ros.params.spec import Param
from fblin_ros.ros.executables import NODES

DOCS = REPO / "docs"


def markdown_files() -> list[Path]:
    return [REPO / "README.md", REPO / "CHANGELOG.md", *sorted(DOCS.rglob("*.md"))]


def test_every_generated_block_is_what_the_specs_give_now():
    assert docs.pages(DOCS), "no page of docs/ holds a generated parameter table"
    stale = docs.stale(DOCS)
    assert not stale, ("stale parameter tables (run `python -m fblin_ros.params.docs --write`): "
                       + ", ".join(stale))


def test_every_node_and_common_set_has_its_table_on_a_page():
    shown = {name for page in docs.pages(DOCS) for name, _ in docs.blocks(page.read_text())}
    assert set(NODES) <= set(docs.TABLES), set(NODES) - set(docs.TABLES)
    assert set(docs.TABLES) <= shown, f"tables on no page: {set(docs.TABLES) - shown}"


def _family(module: str, cls_name: str | None = None, depth: int = 0) -> set[str]:
    """The node bases (``ControllerNode``, ``SimNode``) the classes of ``module`` (or its class
    ``cls_name``) derive from, following base classes imported from other fblin_ros modules
    (read as source, without rclpy)."""
    tree = ast.parse(docs._module_path(module).read_text())
    imported = {a.asname or a.name: n.module for n in ast.walk(tree)
                if isinstance(n, ast.ImportFrom) and (n.module or "").startswith("fblin_ros.")
                for a in n.names}
    local = {n.name: n for n in ast.walk(tree) if isinstance(n, ast.ClassDef)}
    todo = [local[cls_name]] if cls_name else list(local.values())
    found: set[str] = set()
    for cls in todo:
        for base in cls.bases:
            name = base.id if isinstance(base, ast.Name) else None
            if name in ("ControllerNode", "SimNode"):
                found.add(name)
            elif name in local and name != cls.name and depth < 10:
                found |= _family(module, name, depth + 1)
            elif name in imported and depth < 10:
                found |= _family(imported[name], name, depth + 1)
    return found


@pytest.mark.parametrize("node", sorted(set(NODES) - {"recorder"}))
def test_a_nodes_table_names_the_specs_its_node_module_declares(node):
    """The node module imports the spec tuples its table shows, and a controller (sim) table
    points at the common controller (sim) parameters exactly when the node is one."""
    module = NODES[node].split(":")[0]
    source = docs._module_path(module).read_text()
    for src in docs.TABLES[node].sources:
        assert src.split(":")[-1] in source, (node, src)
    family = _family(module)
    assert ("controller" in docs.TABLES[node].also) == ("ControllerNode" in family), node
    assert ("sim parameters" in docs.TABLES[node].also) == ("SimNode" in family), node


def test_no_node_declares_a_parameter_the_tables_do_not_read():
    """A ``Param(...)`` written in a ROS module (not in fblin_ros/params) is one the generator
    reads from that module's source (the recorder's): none escapes the tables."""
    read = {s.split(":")[1] for t in docs.TABLES.values() for s in t.sources
            if s.startswith("ast:")}
    for path in sorted((REPO / "fblin_ros" / "ros").glob("*.py")):
        module = "fblin_ros.ros." + path.stem
        if re.search(r"\bParam\(", path.read_text()):
            assert module in read, f"{module} declares a Param inline: add it to docs.TABLES"


def test_the_recorders_table_is_read_from_its_node_without_rclpy():
    names = [p.name for p in docs.specs("recorder")]
    assert {"topics", "bag_dir", "types", "custom_data"} <= set(names)
    chunk = next(p for p in docs.specs("recorder") if p.name == "chunk_size")
    assert chunk.default == 1 << 20 and chunk.minimum == 1024


def test_a_changed_spec_makes_its_page_stale_and_write_refreshes_it(tmp_path, monkeypatch):
    page = tmp_path / "docs" / "nodes" / "x.md"
    page.parent.mkdir(parents=True)
    page.write_text("# x\n\n<!-- params:link_faults begin -->\nold\n<!-- params:link_faults end -->\n"
                    "after\n")
    root = tmp_path / "docs"
    assert docs.stale(root) == ["docs/nodes/x.md: params:link_faults"]
    assert docs.write(root) == [page]
    assert docs.stale(root) == [] and page.read_text().endswith("after\n")
    from fblin_ros.params import link_faults

    extra = Param("new_knob", 2.5, "a knob [s]", minimum=0.0, dynamic=True)
    monkeypatch.setattr(link_faults, "LINK_FAULTS_PARAMS",
                        (*link_faults.LINK_FAULTS_PARAMS, extra))
    assert docs.stale(root), "a new parameter did not make the page stale"
    assert "| `new_knob` | double | `2.5` | s | ≥ 0.0 | yes | a knob [s] |" in docs.render(
        "link_faults")
    assert docs.main(["--check", "--docs", str(root)]) == 1
    assert docs.main(["--write", "--docs", str(root)]) == 0
    assert docs.main(["--check", "--docs", str(root)]) == 0


def test_a_spec_tuple_that_went_away_is_named():
    table = docs.Table(("common:NO_SUCH_PARAMS",))
    with pytest.MonkeyPatch.context() as mp:
        mp.setitem(docs.TABLES, "ghost", table)
        with pytest.raises(LookupError, match="NO_SUCH_PARAMS"):
            docs.render("ghost")


def _slug(heading: str) -> str:
    """GitHub's anchor of a heading."""
    text = heading.strip().lower().replace("`", "")
    text = "".join(c for c in text if c in " -_" or unicodedata.category(c)[0] in "LN")
    return text.replace(" ", "-")


def _anchors(path: Path) -> set[str]:
    text = re.sub(r"```.*?```", "", path.read_text(), flags=re.S)
    return {_slug(m.group(1)) for m in re.finditer(r"^#+ (.+)$", text, re.M)}


@pytest.mark.parametrize("path", markdown_files(), ids=lambda p: str(p.relative_to(REPO)))
def test_every_relative_link_resolves(path):
    assert path.is_file(), path
    text = re.sub(r"```.*?```", "", path.read_text(), flags=re.S)
    for target in re.findall(r"\]\(([^)\s]+)\)", text):
        if re.match(r"[a-z]+://", target) or target.startswith("mailto:"):
            continue
        file, _, anchor = target.partition("#")
        dest = (path.parent / file).resolve() if file else path
        assert dest.exists(), f"{path.name}: link to {target} (no {dest})"
        if anchor and dest.suffix == ".md":
            assert anchor in _anchors(dest), f"{path.name}: no heading #{anchor} in {dest.name}"


@pytest.mark.parametrize("path", markdown_files(), ids=lambda p: str(p.relative_to(REPO)))
def test_the_docs_cite_no_internal_issue_numbers(path):
    assert not re.search(r"[Ii]ssues? \d+", path.read_text())


def test_the_package_cites_its_own_docs_and_no_issue_numbers():
    for src in sorted((REPO / "fblin_ros").rglob("*")):
        if src.suffix not in (".py", ".c", ".md", ".yaml") or not src.is_file():
            continue
        text = src.read_text(errors="replace")
        assert "DESIGN.md" not in text, f"{src}: cite docs/architecture.md"
        assert not re.search(r"[Ii]ssues? \d+", text), f"{src}: an internal issue number"
