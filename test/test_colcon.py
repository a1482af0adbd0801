"""The package builds as an ament_python package with colcon, and `ros2 run` would find it."""
from __future__ import annotations

import os
import shutil
import subprocess
import sys
from pathlib import Path

import pytest

from conftest import BIN, REPO


@pytest.mark.slow
def test_colcon_build_installs_nodes_config_and_package_xml(tmp_path):
    colcon = BIN / "colcon"
    if not colcon.exists():
        pytest.fail("colcon is not installed: pip install -e '.[test]'")
    src = tmp_path / "ws" / "src" / "fblin_ros"
    files = subprocess.run(["git", "ls-files", "--cached", "--others", "--exclude-standard"],
                           cwd=REPO, capture_output=True, text=True, check=True).stdout.split()
    for f in files:
        if (REPO / f).is_file():
            (src / f).parent.mkdir(parents=True, exist_ok=True)
            shutil.copy2(REPO / f, src / f)
    ws = tmp_path / "ws"
    proc = subprocess.run([str(colcon), "build", "--base-paths", "src"], cwd=ws,
                          capture_output=True, text=True, timeout=300)
    assert proc.returncode == 0, proc.stdout + proc.stderr
    prefix = ws / "install" / "fblin_ros"
    share = prefix / "share" / "fblin_ros"
    assert (share / "package.xml").is_file()
    assert (share / "config" / "two_link_computed_torque.yaml").is_file()
    assert (share / "config" / "robots" / "two_link.urdf").is_file()
    assert (prefix / "share" / "ament_index" / "resource_index" / "packages" / "fblin_ros").is_file()
    exe = prefix / "lib" / "fblin_ros" / "computed_torque"
    assert exe.is_file() and os.access(exe, os.X_OK)  # what `ros2 run fblin_ros ...` runs
    site = next((prefix / "lib").glob("python3*/site-packages"))
    env = dict(os.environ, PYTHONPATH=str(site), AMENT_PREFIX_PATH=str(prefix))
    run = subprocess.run([str(exe), "--help"], env=env, capture_output=True, text=True,
                         timeout=60)
    assert run.returncode == 0, run.stderr
    assert "joint_states" in run.stdout and "usage:" in run.stdout
    # the installed copy is the one imported, and it finds its config through the ament index
    probe = subprocess.run([sys.executable, "-c", "import fblin_ros.paths as c; "
                            "print(c.__file__); print(c.package_config_dir())"], env=env,
                           capture_output=True, text=True, timeout=60, cwd=tmp_path)
    assert probe.returncode == 0, probe.stderr
    module_file, config_dir = probe.stdout.split()
    assert Path(module_file).is_relative_to(prefix)
    assert Path(config_dir) == share / "config"
    # a pure-Python package: nothing compiled in the install
    assert not [f for f in prefix.rglob("*") if f.suffix in (".so", ".c", ".pyd")]
