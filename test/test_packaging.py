"""The package is pure Python: no compiled source, no extension, a wheel built with no compiler."""
import os
import subprocess
import sys
from pathlib import Path

from conftest import REPO


def test_no_compiled_source_in_the_package():
    tracked = subprocess.run(["git", "ls-files", "fblin_ros"], cwd=REPO, capture_output=True,
                             text=True, check=True).stdout.split()
    compiled = [f for f in tracked if Path(f).suffix in (".c", ".cc", ".cpp", ".h", ".pyx", ".so")]
    assert not compiled, f"hand-written compiled sources in the package: {compiled}"
    text = (REPO / "setup.py").read_text()
    assert "ext_modules" not in text and "Extension" not in text


def test_the_wheel_builds_without_a_compiler_and_is_pure(tmp_path):
    """``pip wheel`` with nothing but the venv's own bin on PATH and CC pointing nowhere: a
    build that needed a C compiler fails here; the wheel is ``py3-none-any``."""
    bindir = os.path.dirname(sys.executable)
    env = {k: v for k, v in os.environ.items() if k not in ("CC", "CXX", "LDSHARED")}
    env.update(PATH=bindir, CC="/nonexistent/cc", CXX="/nonexistent/c++",
               PIP_NO_INDEX="1", PIP_DISABLE_PIP_VERSION_CHECK="1")
    out = subprocess.run([sys.executable, "-m", "pip", "wheel", "--no-deps",
                          "--no-build-isolation", "-q", "-w", str(tmp_path), str(REPO)],
                         env=env, capture_output=True, text=True, timeout=300, cwd=tmp_path)
    assert out.returncode == 0, out.stdout + out.stderr
    wheels = list(tmp_path.glob("fblin_ros-*.whl"))
    assert len(wheels) == 1 and wheels[0].name.endswith("-py3-none-any.whl"), wheels
