"""The README's "Your own robot" section, end to end, on an example-robot-data arm in place of
the URDF it shows: `fblin config` → `fblin run` → `fblin analyze`, as written, and what the
section then says holds (the params file in the bag, the figures the config promised)."""
from __future__ import annotations

import os
import re
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

from conftest import CONFIG, needs_erd
from fblin_ros.paths import example_arm
from rosutil import read_bag, stamps

README = Path(__file__).resolve().parents[1] / "README.md"
SHOWN_URDF = "config/robots/panda_arm.urdf"


def own_robot_block() -> str:
    """The first bash block of the section "## Your own robot"."""
    text = README.read_text()
    section = text[text.index("## Your own robot"):]
    section = section[:section.index("\n## ", 3)]
    return re.search(r"```bash\n(.*?)```", section, re.S).group(1)


@needs_erd
@pytest.mark.ros
@pytest.mark.slow
def test_the_own_robot_section_runs_on_an_example_robot_data_arm(tmp_path, ros_env):
    block = own_robot_block()
    assert SHOWN_URDF in block, "the section no longer shows the URDF this test replaces"
    script = block.replace(SHOWN_URDF, str(example_arm("z1")))
    (tmp_path / "config").symlink_to(CONFIG, target_is_directory=True)
    env = dict(ros_env)
    env["PATH"] = f"{Path(sys.executable).parent}{os.pathsep}{env.get('PATH', '')}"
    proc = subprocess.run(["bash", "-e", "-o", "pipefail", "-c", script], cwd=tmp_path, env=env,
                          capture_output=True, text=True, timeout=400)
    out = proc.stdout + proc.stderr
    assert proc.returncode == 0, out[-4000:]
    params, bag = tmp_path / "params.yaml", tmp_path / "bags" / "my_robot"
    # what the section says: the file has the three sections and says what it checked; the bag
    # carries the params file; the analysis finds the gains by itself (a prediction fit)
    text = params.read_text()
    for section in ("manipulator_sim:", "computed_torque:", "recorder:"):
        assert f"\n{section}" in text
    assert (bag / "params.yaml").is_file()
    # fblin analyze's row (11 columns with the unit; the run's summary table before it has 5)
    row = next(ln for ln in proc.stdout.splitlines()
               if ln.startswith("| joint1 |") and ln.count("|") == 12)
    fit = row.strip("| ").split(" | ")[-1]
    assert float(fit) > 0.99, row  # A found in the bag's params.yaml: the designed loop
    promised = float(re.search(r"max \|e\| over the last second ([0-9.e+-]+);", text).group(1))
    msgs, _, _ = read_bag(bag)
    errs = msgs["/computed_torque/error"]
    t, e = stamps(errs), np.array([m.position for m in errs])
    assert float(np.max(np.abs(e[t >= t[-1] - 1.0]))) == pytest.approx(promised, rel=6e-3)
    assert "Traceback" not in out and "[gc]" not in out
