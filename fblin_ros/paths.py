"""Where the package's files are: ``config/`` (params files, ``robots/*.urdf``, ``models/*.yaml``).

One home for the lookup every part uses — nodes, bringup, reports, benchmarks, tests: the installed
package's ``share/fblin_ros/config`` when an ament index knows it (a colcon workspace), else the
source tree's ``config/`` (a venv with an editable install). No ROS import is needed for it.
"""
from __future__ import annotations

from pathlib import Path

#: ``config/`` of the source tree (beside the ``fblin_ros`` package)
SOURCE_CONFIG_DIR = Path(__file__).resolve().parents[1] / "config"


def package_config_dir() -> Path:
    """``share/fblin_ros/config`` of the installed package, else the source tree's ``config/``."""
    try:
        from ament_index_python.packages import get_package_share_directory

        share = Path(get_package_share_directory("fblin_ros")) / "config"
        if share.is_dir():
            return share
    except Exception:  # not in an ament index (plain venv, editable install), or no ament at all
        pass
    return SOURCE_CONFIG_DIR


def config_path(relative: str | Path) -> Path:
    """A file under the package's ``config/`` (``robots/two_link.urdf``), whether it exists or not."""
    return package_config_dir() / relative


def resolve_path(path: str | Path, *, what: str = "file") -> Path:
    """An absolute path, a path relative to the working directory, or one relative to the
    package's ``config/`` directory (``robots/two_link.urdf``). Missing → ``FileNotFoundError``
    naming ``what`` and where it was looked for."""
    p = Path(path).expanduser()
    candidates = [p] if p.is_absolute() else [Path.cwd() / p, package_config_dir() / p]
    for c in candidates:
        if c.is_file():
            return c.resolve()
    raise FileNotFoundError(f"{what} not found: {path} (looked in "
                            f"{', '.join(str(c.parent) for c in candidates)})")


def resolve_params_file(path: str | Path) -> Path:
    """A params file: a path, or the name of a config shipped with the package
    (``two_link_computed_torque`` or ``two_link_computed_torque.yaml``)."""
    p = Path(path).expanduser()
    base = package_config_dir()
    for c in (p, base / p, base / f"{path}.yaml"):
        if c.is_file():
            return c.resolve()
    raise FileNotFoundError(f"params file not found: {path} (also looked in {base})")


# -- example-robot-data (a test dependency: real robots' URDFs) --------------------------------
#: the fixed-base arms of example-robot-data, by a short name: their URDF under ``robots/``
EXAMPLE_ARMS = {
    "ur3": "ur_description/urdf/ur3_robot.urdf",
    "ur5": "ur_description/urdf/ur5_robot.urdf",
    "ur10": "ur_description/urdf/ur10_robot.urdf",
    "panda": "panda_description/urdf/panda.urdf",          # with its fingers (a mimic joint)
    "xarm7": "xarm_description/urdf/xarm7.urdf",
    "z1": "z1_description/urdf/z1.urdf",
    "so100": "so_arm_description/urdf/so100.urdf",
    "so101": "so_arm_description/urdf/so101.urdf",
    "kinova": "kinova_description/robots/kinova.urdf",     # Jaco 2 (j2s6s200): continuous joints
    "double_pendulum": "double_pendulum_description/urdf/double_pendulum.urdf",
    "double_pendulum_continuous":
        "double_pendulum_description/urdf/double_pendulum_continuous.urdf",
}


def example_robot_data_dir() -> Path | None:
    """``share/example-robot-data/robots`` of the installed ``example-robot-data`` package (a
    cmeel wheel: under ``cmeel.prefix`` in site-packages), or ``$EXAMPLE_ROBOT_DATA_MODEL_DIR``;
    ``None`` when it is not installed."""
    import os
    import site
    import sys

    env = os.environ.get("EXAMPLE_ROBOT_DATA_MODEL_DIR")
    roots = [Path(env)] if env else []
    bases = [*sys.path, *site.getsitepackages()]
    roots += [Path(b) / "cmeel.prefix/share/example-robot-data/robots" for b in bases if b]
    for r in roots:
        if r.is_dir():
            return r
    return None


def example_arm(name: str) -> Path:
    """The URDF of one of :data:`EXAMPLE_ARMS`; ``FileNotFoundError`` saying what to install."""
    if name not in EXAMPLE_ARMS:
        raise ValueError(f"unknown example arm {name!r}; one of {sorted(EXAMPLE_ARMS)}")
    root = example_robot_data_dir()
    if root is None:
        raise FileNotFoundError("example-robot-data is not installed: pip install "
                                "example-robot-data (the 'test' extra has it)")
    return root / EXAMPLE_ARMS[name]
