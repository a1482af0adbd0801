"""``realtime_priority``: a node's process runs every thread — the executor's and the DDS threads
rclpy started — at SCHED_FIFO, as a robot's control loop does (the soak's figure);
without the privilege it says why and runs at normal priority. Real processes, real scheduling:
the unprivileged case drops CAP_SYS_NICE with ``setpriv``."""
from __future__ import annotations

import os
import shutil
import signal
import sys
import time

import pytest

from conftest import CONFIG

pytestmark = [pytest.mark.ros, pytest.mark.skipif(not sys.platform.startswith("linux"),
                                                  reason="SCHED_FIFO is Linux's")]

ARGS = [sys.executable, "-m", "fblin_ros.ros.computed_torque_node", "--ros-args", "-p",
        f"urdf:={CONFIG / 'robots/two_link.urdf'}", "-p", "kp:=[25.0]", "-p", "kd:=[10.0]",
        "-p", "reference.type:=setpoint", "-p", "reference.offset:=[0.2, 0.1]"]


def _wait_for(proc, text: str, timeout: float = 30.0) -> str:
    deadline = time.monotonic() + timeout
    while time.monotonic() < deadline:
        out = proc.output()
        if text in out:
            return out
        if proc.p.poll() is not None:
            break
        time.sleep(0.05)
    raise AssertionError(f"{text!r} not in the node's output:\n{proc.output()}")


def _policies(pid: int) -> dict[int, int]:
    out = {}
    for tid in os.listdir(f"/proc/{pid}/task"):
        try:
            out[int(tid)] = os.sched_getscheduler(int(tid))
        except ProcessLookupError:
            pass
    return out


def _can_fifo() -> bool:
    try:
        os.sched_setscheduler(0, os.SCHED_FIFO, os.sched_param(1))
    except OSError:
        return False
    os.sched_setscheduler(0, os.SCHED_OTHER, os.sched_param(0))
    return True


@pytest.mark.skipif(not _can_fifo(), reason="this test process may not use SCHED_FIFO")
def test_every_thread_of_the_node_runs_at_sched_fifo(procs, ros_env):
    p = procs([*ARGS, "-p", "realtime_priority:=20"], ros_env, "ct")
    out = _wait_for(p, "realtime_priority: SCHED_FIFO 20 on")
    n = int(out.split("SCHED_FIFO 20 on ")[1].split(" ")[0])
    pol = _policies(p.p.pid)
    assert n >= 4, "the main thread and rclpy's DDS threads"
    assert sum(v == os.SCHED_FIFO for v in pol.values()) >= n
    assert os.sched_getscheduler(p.p.pid) == os.SCHED_FIFO  # the main thread
    assert os.sched_getparam(p.p.pid).sched_priority == 20
    p.signal(signal.SIGINT)
    assert p.wait(15) == 0, p.output()


def _can_drop_sys_nice() -> bool:
    """setpriv exists and may drop CAP_SYS_NICE here (dropping from the bounding set needs
    CAP_SETPCAP; an unprivileged CI has neither and no need: it cannot use SCHED_FIFO anyway)."""
    import subprocess

    if shutil.which("setpriv") is None:
        return False
    return subprocess.run(["setpriv", "--inh-caps=-sys_nice", "--bounding-set=-sys_nice",
                           "true"], capture_output=True).returncode == 0


@pytest.mark.skipif(not _can_drop_sys_nice(), reason="setpriv cannot drop CAP_SYS_NICE here")
def test_without_the_privilege_it_warns_and_runs_at_normal_priority(procs, ros_env):
    p = procs(["setpriv", "--inh-caps=-sys_nice", "--bounding-set=-sys_nice", *ARGS, "-p",
               "realtime_priority:=20"], ros_env, "ct")
    out = _wait_for(p, "realtime_priority 20 not applied")
    assert "needs CAP_SYS_NICE or an rtprio limit of at least 20" in out
    assert set(_policies(p.p.pid).values()) == {os.SCHED_OTHER}
    time.sleep(0.3)
    assert p.p.poll() is None, "the node runs on"
    p.signal(signal.SIGTERM)
    assert p.wait(15) == 0, p.output()


def test_zero_is_normal_scheduling(procs, ros_env):
    p = procs(ARGS, ros_env, "ct")
    _wait_for(p, "computed torque on")
    time.sleep(0.3)
    assert set(_policies(p.p.pid).values()) == {os.SCHED_OTHER}
    out = p.output()  # neither set nor refused (the timing probe may still suggest it)
    assert "realtime_priority:" not in out and "not applied" not in out, out
    p.signal(signal.SIGINT)
    assert p.wait(15) == 0, p.output()
