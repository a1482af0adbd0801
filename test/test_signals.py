"""Every node we ship stops cleanly on SIGINT (Ctrl-C) and on SIGTERM, and idles without
busy-spinning (Jazzy's EventsExecutor.spin() would burn a core and ignore both signals)."""
from __future__ import annotations

import os
import signal
import sys
import time

import pytest
import yaml

from conftest import CONFIG, Proc, fresh_domain_id
from fblin_ros.ros.executables import NODES

pytestmark = pytest.mark.ros


def config_for(node: str):
    for path in sorted(CONFIG.glob("*.yaml")):
        try:
            doc = yaml.safe_load(path.read_text())
        except yaml.YAMLError:
            continue
        if isinstance(doc, dict) and node in doc:
            return path
    return None


def cpu_seconds(pid: int) -> float:
    with open(f"/proc/{pid}/stat") as fh:
        fields = fh.read().rsplit(")", 1)[1].split()
    return (int(fields[11]) + int(fields[12])) / os.sysconf("SC_CLK_TCK")


@pytest.mark.slow
@pytest.mark.parametrize("sig", [signal.SIGINT, signal.SIGTERM], ids=["SIGINT", "SIGTERM"])
def test_every_node_stops_on_the_signal_and_idles_quietly(tmp_path, ros_env, sig):
    procs = {}
    try:
        for node, target in NODES.items():
            cfg = config_for(node)
            assert cfg is not None, f"no config/*.yaml has a section for {node}"
            args = [sys.executable, "-m", target.split(":")[0], "--ros-args", "--params-file",
                    str(cfg)]
            if node == "recorder":
                args += ["-p", f"bag_dir:={tmp_path / 'bag'}"]
            if node.endswith("_sim"):
                args += ["-p", "start_timeout:=0.0"]  # wait for peers forever
            # each node on a domain of its own: alone, a sim never starts and a controller never
            # hears a state, so what is measured below is idling (together they would run a loop)
            env = dict(ros_env, ROS_DOMAIN_ID=str(fresh_domain_id()))
            procs[node] = Proc(args, env, tmp_path / f"{node}.log")
        deadline = time.monotonic() + 60
        # up when it has logged its first line (every node logs at start-up)
        for node, p in procs.items():
            while not p.log_path.stat().st_size and time.monotonic() < deadline:
                time.sleep(0.1)
            assert p.p.poll() is None, f"{node} exited early:\n{p.output()}"
        time.sleep(3.0)  # let the discovery among a dozen new participants settle
        before = {n: cpu_seconds(p.p.pid) for n, p in procs.items()}
        time.sleep(2.0)
        for node, p in procs.items():
            used = cpu_seconds(p.p.pid) - before[node]
            # a busy-spinning executor burns a whole core (≥ 1.9 s of 2 s); an idle node here
            # measures ~0.03 s
            assert used < 0.8, f"{node} used {used:.2f} s of CPU in 2 s idle (busy-spin?)"
        for p in procs.values():
            p.signal(sig)
        for node, p in procs.items():
            code = p.wait(10)
            assert code is not None, f"{node} ignored {sig.name}"
            assert code == 0, f"{node} exited {code} on {sig.name}:\n{p.output()[-2000:]}"
    finally:
        for p in procs.values():
            p.stop()
