"""The package's layers hold: imports point down, only ``fblin_ros.ros`` talks to ROS, no cycles.

The contracts are the repository's ``.importlinter`` (docs/architecture.md, "Layers"), run with the
venv's ``lint-imports``; a new import that breaks one fails here with the offending import chains.
The cycle check uses grimp (what import-linter builds its graph with): no two subpackages or
modules of the same package import each other, directly or through others.
"""
from __future__ import annotations

import itertools
import os
import re
import subprocess
import sys
from pathlib import Path

import grimp
import pytest

REPO = Path(__file__).resolve().parents[1]
PACKAGE = "fblin_ros"
#: the one package that may import rclpy and the ROS interface packages
ROS_LAYER = f"{PACKAGE}.ros"
#: names of ROS client libraries, typesupport and interface packages, wherever they come from
ROS_NAME = re.compile(r"^(rcl|rosidl|rmw|rosbag2|launch_ros)|_(msgs|srvs|interfaces)$")


@pytest.fixture(scope="module")
def graph() -> grimp.ImportGraph:
    import fblin_ros

    assert Path(fblin_ros.__file__).resolve().parent == REPO / PACKAGE, (
        f"{PACKAGE} is imported from {fblin_ros.__file__}, not this checkout")
    return grimp.build_graph(PACKAGE, include_external_packages=True, cache_dir=None)


def test_every_import_linter_contract_is_kept():
    lint = Path(sys.executable).parent / "lint-imports"
    assert lint.is_file(), f"{lint} missing: pip install -e '.[test]' (import-linter)"
    env = {**os.environ, "PYTHONPATH": os.pathsep.join(
        p for p in (str(REPO), os.environ.get("PYTHONPATH", "")) if p)}
    run = subprocess.run([str(lint), "--config", str(REPO / ".importlinter"), "--no-cache"],
                         cwd=REPO, env=env, capture_output=True, text=True, timeout=120)
    report = run.stdout + run.stderr
    assert run.returncode == 0, f"import-linter: a contract is broken\n{report}"
    kept = re.search(r"Contracts: (\d+) kept, (\d+) broken", report)
    assert kept and int(kept.group(1)) == 3 and kept.group(2) == "0", report


def test_no_ros_import_outside_the_ros_package(graph):
    """Beyond the contract's list: any ``*_msgs``, ``*_srvs``, ``*_interfaces``, ``rcl*``,
    ``rosidl*`` import outside :mod:`fblin_ros.ros`, however deep or lazy."""
    found = []
    for module in sorted(graph.find_descendants(PACKAGE) | {PACKAGE}):
        if module == ROS_LAYER or module.startswith(ROS_LAYER + "."):
            continue
        for imported in graph.find_modules_directly_imported_by(module):
            if imported.split(".")[0] != PACKAGE and ROS_NAME.search(imported.split(".")[0]):
                lines = [d["line_number"] for d in graph.get_import_details(importer=module,
                                                                            imported=imported)]
                found.append(f"{module} -> {imported} (l.{', '.join(map(str, lines))})")
    assert not found, "ROS imports outside fblin_ros.ros:\n" + "\n".join(found)


def sibling_cycles(graph: grimp.ImportGraph, root: str) -> list[str]:
    """Pairs of children of one package of ``root`` (``root`` itself or any subpackage) that
    import each other, directly or indirectly, each with the two shortest chains."""
    packages = sorted(m for m in graph.find_descendants(root) | {root} if graph.find_children(m))
    cycles = []
    for package in packages:
        for a, b in itertools.combinations(sorted(graph.find_children(package)), 2):
            there = graph.find_shortest_chain(a, b, as_packages=True)
            back = graph.find_shortest_chain(b, a, as_packages=True)
            if there and back:
                cycles.append(f"{a} <-> {b}: {' -> '.join(there)}; {' -> '.join(back)}")
    return cycles


def test_no_import_cycle_between_siblings(graph):
    """For every package of fblin_ros (the top one and each subpackage): no two of its children
    import each other, directly or indirectly — so the layers are a true order."""
    assert {f"{PACKAGE}.laws", f"{PACKAGE}.bag"} <= graph.find_children(PACKAGE)
    cycles = sibling_cycles(graph, PACKAGE)
    assert not cycles, "import cycles:\n" + "\n".join(cycles)


def test_the_cycle_check_sees_a_planted_cycle():
    """sim -> laws is fine; laws.hold -> sim beside it is a cycle between laws and sim, and one
    through a third package (laws -> bag -> sim -> laws) is found too."""
    g = grimp.ImportGraph()
    for m in ("pkg", "pkg.laws", "pkg.laws.hold", "pkg.sim", "pkg.bag"):
        g.add_module(m)
    g.add_import(importer="pkg.sim", imported="pkg.laws.hold")
    assert sibling_cycles(g, "pkg") == []
    g.add_import(importer="pkg.laws.hold", imported="pkg.bag")
    g.add_import(importer="pkg.bag", imported="pkg.sim")
    assert sibling_cycles(g, "pkg") == [
        "pkg.bag <-> pkg.laws: pkg.bag -> pkg.sim -> pkg.laws.hold; pkg.laws.hold -> pkg.bag",
        "pkg.bag <-> pkg.sim: pkg.bag -> pkg.sim; pkg.sim -> pkg.laws.hold -> pkg.bag",
        "pkg.laws <-> pkg.sim: pkg.laws.hold -> pkg.bag -> pkg.sim; pkg.sim -> pkg.laws.hold"]
