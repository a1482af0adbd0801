"""Shared fixtures: ROS isolation (own domain id, localhost discovery) and process helpers."""
from __future__ import annotations

import math
import os
import random
import signal
import subprocess
import sys
import time
from pathlib import Path

import pytest

REPO = Path(__file__).resolve().parents[1]
CONFIG = REPO / "config"
BIN = Path(sys.executable).parent


def _example_robot_data_missing() -> bool:
    from fblin_ros.paths import example_robot_data_dir

    return example_robot_data_dir() is None


#: tests on example-robot-data's URDFs (the test extra installs it)
needs_erd = pytest.mark.skipif(_example_robot_data_missing(),
                               reason="example-robot-data is not installed (the test extra has it)")

_used_domains: set[int] = set()


def _domain_range() -> tuple[int, int]:
    """``FBLIN_TEST_DOMAINS=LO-HI`` keeps this session's domain ids in a range of their own (two
    checkouts testing at once on one machine); default 1-200."""
    spec = os.environ.get("FBLIN_TEST_DOMAINS", "1-200")
    lo, _, hi = spec.partition("-")
    lo, hi = int(lo), int(hi or lo)
    if not 0 <= lo <= hi <= 232:
        raise ValueError(f"FBLIN_TEST_DOMAINS={spec!r}: need LO-HI within 0-232")
    return lo, hi


def fresh_domain_id() -> int:
    """A ROS_DOMAIN_ID no other test of this session (or a parallel session) is likely to use."""
    rng = random.Random(os.getpid() * 7919 + time.time_ns())
    lo, hi = _domain_range()
    if len(_used_domains) > hi - lo:
        _used_domains.clear()  # every id of the range used once: reuse them
    while True:
        d = rng.randint(lo, hi)
        if d not in _used_domains:
            _used_domains.add(d)
            return d


@pytest.fixture
def ros_env(monkeypatch) -> dict[str, str]:
    """Environment for ROS processes and in-process rclpy: own domain, localhost only."""
    dom = str(fresh_domain_id())
    monkeypatch.setenv("ROS_DOMAIN_ID", dom)
    monkeypatch.setenv("ROS_AUTOMATIC_DISCOVERY_RANGE", "LOCALHOST")
    monkeypatch.setenv("RMW_IMPLEMENTATION", "rmw_fastrtps_cpp")
    env = dict(os.environ)
    env["PYTHONUNBUFFERED"] = "1"
    return env


def script(name: str) -> str:
    """Path of one of our console scripts in the venv running the tests."""
    path = BIN / name
    if not path.exists():
        pytest.fail(f"console script {name} not installed in {BIN}: pip install -e '.[ros,test]'")
    return str(path)


class Proc:
    """A child process whose output is captured to a file; always stopped at teardown."""

    def __init__(self, args: list[str], env: dict[str, str], log: Path):
        self.log_path = log
        self._log = open(log, "wb")
        self.p = subprocess.Popen(args, env=env, stdout=self._log, stderr=subprocess.STDOUT,
                                  start_new_session=True)

    def signal(self, sig=signal.SIGINT) -> None:
        if self.p.poll() is None:
            self.p.send_signal(sig)

    def wait(self, timeout: float) -> int | None:
        try:
            return self.p.wait(timeout)
        except subprocess.TimeoutExpired:
            return None

    def stop(self) -> None:
        if self.p.poll() is None:
            self.p.send_signal(signal.SIGINT)
            if self.wait(5) is None:
                os.killpg(self.p.pid, signal.SIGKILL)
                self.p.wait(5)
        self._log.close()

    def output(self) -> str:
        self._log.flush()
        return self.log_path.read_text(errors="replace")


@pytest.fixture
def procs(tmp_path):
    """Start processes with ``procs(args, env, name)``; all are stopped when the test ends."""
    started: list[Proc] = []

    def start(args, env, name="proc"):
        p = Proc([str(a) for a in args], env, tmp_path / f"{name}-{len(started)}.log")
        started.append(p)
        return p

    yield start
    for p in started:
        p.stop()


@pytest.fixture
def peer(ros_env):
    """An in-process node on the test's own domain (see rosutil.Peer)."""
    from rosutil import Peer

    p = Peer()
    yield p
    p.close()


@pytest.fixture
def harness():
    """Like ``peer``, on a fresh domain id without the ``ros_env`` fixture."""
    from rosutil import Peer

    p = Peer("probe", domain_id=fresh_domain_id())
    yield p
    p.close()


@pytest.fixture
def params_context():
    """``make(params_file)`` → a fresh rclpy Context on its own domain whose global arguments
    load ``params_file`` (as ``--ros-args --params-file``): build nodes in-process with
    ``Node(context=...)``, each reading its own section."""
    import rclpy
    from rclpy.context import Context

    ctxs = []

    def make(params_file):
        ctx = Context()
        rclpy.init(context=ctx, domain_id=fresh_domain_id(),
                   args=["test", "--ros-args", "--params-file", str(params_file)])
        ctxs.append(ctx)
        return ctx

    yield make
    for ctx in ctxs:
        ctx.try_shutdown()


class VerticalBob:
    """``z = 3 + sin(4 t)``: ``z̈`` reaches −16 m/s², below −g — needs negative thrust upright.

    A reference of ``dim`` outputs, world ``z`` in column ``z`` (the planar UAV's ``(y, z)``:
    2 and 1, the quadrotor's ``(x, y, z, ψ)``: 4 and 2), the others 0, derivatives to the 4th.
    """

    order = 4

    def __init__(self, dim: int = 2, z: int = 1) -> None:
        self.dim, self.z = dim, z

    def derivatives(self, t: float):
        import numpy as np

        out = np.zeros((5, self.dim))
        for k in range(5):
            out[k, self.z] = 4.0**k * (math.sin(4 * t), math.cos(4 * t), -math.sin(4 * t),
                                       -math.cos(4 * t))[k % 4]
        out[0, self.z] += 3.0
        return out
