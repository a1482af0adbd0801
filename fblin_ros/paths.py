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
