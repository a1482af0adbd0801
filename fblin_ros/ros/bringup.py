"""``fblin run PARAMS.yaml``: sim + controller + recorder from one parameter file; ``fblin demo``.

Every top-level section of the params file that names an fblin_ros executable
(:data:`fblin_ros.ros.executables.NODES`) is started as its own process with
``--ros-args --params-file PARAMS.yaml``, so each node reads its own section — exactly what
``ros2 run fblin_ros <node> --ros-args --params-file PARAMS.yaml`` does by hand. The recorder
starts first, the simulation last. When a simulation finishes (its ``duration``), the others are
stopped with SIGINT (the recorder last, so it keeps the final messages); Ctrl-C or SIGTERM stops all
of them and leaves a complete bag. Discovery is limited to localhost unless the environment says
otherwise. The time from the start of ``fblin run`` to the first controlled step (the sim's first
step under a controller's command) is printed.
"""
from __future__ import annotations

import argparse
import os
import shutil
import signal
import subprocess
import sys
import threading
import time
from dataclasses import dataclass, field
from datetime import datetime
from pathlib import Path

import yaml

from fblin_ros import paths
from fblin_ros.ros.executables import NODES


#: the Fast DDS participant profile the nodes get (faster discovery of a late participant)
DISCOVERY_PROFILE = "fastdds_discovery.xml"
_PROFILE_VARS = ("FASTRTPS_DEFAULT_PROFILES_FILE", "FASTDDS_DEFAULT_PROFILES_FILE")


def discovery_environment(env: dict[str, str]) -> dict[str, str]:
    """``env`` with :data:`DISCOVERY_PROFILE` as Fast DDS's default profile, unless the user
    chose another RMW or a profile of their own."""
    rmw = env.get("RMW_IMPLEMENTATION", "rmw_fastrtps_cpp")
    if rmw.startswith("rmw_fastrtps") and not any(env.get(v) for v in _PROFILE_VARS):
        profile = paths.config_path(DISCOVERY_PROFILE)
        if profile.is_file():
            env = {**env, _PROFILE_VARS[0]: str(profile)}
    return env


class BringupError(ValueError):
    """A params file bringup cannot start, with the reason."""


@dataclass
class Child:
    name: str
    proc: subprocess.Popen
    output: list[str] = field(default_factory=list)
    first_step_wall: float | None = None  # time.time() of the sim's first controlled step
    first_step_node: float | None = None  # ... in seconds after the sim node was up
    finished: bool = False  # the sim logged FINISHED_MARK


def _watch_marks(child: Child, line: str) -> None:
    from fblin_ros.ros.sim_node import FINISHED_MARK, FIRST_STEP_MARK

    if FIRST_STEP_MARK in line and "wall=" in line:
        try:
            child.first_step_wall = float(line.rsplit("wall=", 1)[1].split()[0])
            child.first_step_node = float(line.split(" s after the node started")[0]
                                          .rsplit(", ", 1)[1])
        except ValueError:
            pass
    elif FINISHED_MARK in line:
        child.finished = True


def resolve_params_file(path: str) -> Path:
    """A path, or the name of a config shipped with the package (``two_link_computed_torque``)."""
    try:
        return paths.resolve_params_file(path)
    except FileNotFoundError as exc:
        raise BringupError(str(exc)) from None


def node_sections(params_file: Path) -> list[str]:
    """The executables to start, in start order: recorder, controllers, simulations."""
    try:
        doc = yaml.safe_load(params_file.read_text())
    except yaml.YAMLError as exc:
        raise BringupError(f"{params_file} is not valid YAML: {exc}") from None
    if not isinstance(doc, dict):
        raise BringupError(f"{params_file}: expected node sections at the top level")
    names = []
    for key, body in doc.items():
        if str(key).startswith("/"):
            continue  # wildcard sections (/**) apply to every node
        if not isinstance(body, dict) or "ros__parameters" not in body:
            raise BringupError(f"{params_file}: section {key!r} has no 'ros__parameters'")
        if key not in NODES:
            raise BringupError(f"{params_file}: section {key!r} is not an fblin_ros node; "
                               f"known: {sorted(NODES)}")
        names.append(key)
    if not names:
        raise BringupError(f"{params_file}: no node sections")

    def rank(n):
        return 0 if n == "recorder" else (2 if n.endswith("_sim") else 1)

    return sorted(names, key=rank)


def _pump(child: Child, echo: bool) -> None:
    for raw in iter(child.proc.stdout.readline, b""):
        line = raw.decode(errors="replace").rstrip()
        child.output.append(line)
        if child.name.endswith("_sim"):
            _watch_marks(child, line)
        if echo:
            print(f"[{child.name}] {line}", flush=True)


def run_bringup(params_file: str | Path, *, bag_dir: str | None = None, record: bool = True,
                timeout: float | None = None, echo: bool = True,
                extra_args: dict[str, list[str]] | None = None) -> tuple[int, Path | None]:
    """Start the nodes of ``params_file`` and supervise them; returns ``(exit code, bag dir)``.

    ``timeout`` [s] stops everything after that long (a wall-clock guard for tests and CI).
    ``extra_args`` adds ``-p name:=value`` style arguments per node.
    """
    params = resolve_params_file(str(params_file))
    names = node_sections(params)
    if not record:
        names = [n for n in names if n != "recorder"]
    env = dict(os.environ)
    env.setdefault("ROS_AUTOMATIC_DISCOVERY_RANGE", "LOCALHOST")
    env["PYTHONUNBUFFERED"] = "1"
    env = discovery_environment(env)
    bag = None
    if "recorder" in names:
        bag = Path(bag_dir) if bag_dir else Path("bags") / datetime.now().strftime(
            "run_%Y-%m-%d_%H-%M-%S")
        if bag.exists():
            raise BringupError(f"bag directory {bag} exists already; choose another --bag")
        bag.parent.mkdir(parents=True, exist_ok=True)
    children: list[Child] = []
    wall_start = time.time()
    stop = threading.Event()
    old = {s: signal.signal(s, lambda *_: stop.set()) for s in (signal.SIGINT, signal.SIGTERM)}
    code = 0
    try:
        for name in names:
            module = NODES[name].split(":")[0]
            args = [sys.executable, "-m", module, "--ros-args", "--params-file", str(params)]
            if name == "recorder" and bag is not None:
                args += ["-p", f"bag_dir:={bag}"]
            if name.endswith("_sim") and "recorder" not in names:
                args += ["-p", "wait_for_recorder:=''"]  # no recorder in this run to wait for
            for a in (extra_args or {}).get(name, []):
                args += ["-p", a]
            proc = subprocess.Popen(args, env=env, stdout=subprocess.PIPE,
                                    stderr=subprocess.STDOUT, start_new_session=True)
            child = Child(name, proc)
            threading.Thread(target=_pump, args=(child, echo), daemon=True).start()
            children.append(child)
        sims = [c for c in children if c.name.endswith("_sim")]
        t_start = time.monotonic()
        reported = False
        while not stop.is_set():
            time.sleep(0.02)
            if not reported and sims and all(c.first_step_wall for c in sims):
                reported = True
                last = max(sims, key=lambda c: c.first_step_wall)
                print(f"[fblin] first controlled step {last.first_step_wall - wall_start:.3f} s "
                      f"after start ({last.first_step_node:.3f} s after the sim node was up)",
                      flush=True)
            failed = [c for c in children if c.proc.poll() not in (None, 0)]
            if failed:
                for c in failed:
                    print(f"[fblin] {c.name} exited with status {c.proc.returncode}",
                          file=sys.stderr, flush=True)
                code = 1
                break
            if sims and all(c.proc.poll() == 0 or c.finished for c in sims):
                break  # the simulation ran its duration (its last state answered)
            if not sims and all(c.proc.poll() is not None for c in children):
                break
            if timeout is not None and time.monotonic() - t_start > timeout:
                print(f"[fblin] timeout after {timeout:.0f} s, stopping", file=sys.stderr,
                      flush=True)
                code = 1
                break
    finally:
        _stop_all(children)
        for s, h in old.items():
            signal.signal(s, h)
    failed_stop = [c for c in children if c.proc.returncode not in (0, None) and code == 0]
    for c in failed_stop:
        print(f"[fblin] {c.name} exited with status {c.proc.returncode}", file=sys.stderr)
        code = 1
    if bag is not None and bag.is_dir():
        # the bag carries the parameters it was made with: `fblin analyze BAG` finds A there
        shutil.copyfile(params, bag / "params.yaml")
    return code, bag


def _stop_all(children: list[Child]) -> None:
    """SIGINT the nodes (recorder last, after the others are gone); SIGKILL after 10 s."""
    others = [c for c in children if c.name != "recorder"]
    rec = [c for c in children if c.name == "recorder"]
    for group in (others, rec):
        if group is rec and rec:
            time.sleep(0.3)  # let the last messages reach the recorder
        for c in group:
            # a sim that has logged its end exits by itself: a SIGINT during its teardown (the
            # runner has restored Python's handler) aborted it inside a pybind11 destructor
            if c.proc.poll() is None and not c.finished:
                c.proc.send_signal(signal.SIGINT)
        deadline = time.monotonic() + 10.0
        for c in group:
            try:
                c.proc.wait(max(0.1, deadline - time.monotonic()))
            except subprocess.TimeoutExpired:
                os.killpg(c.proc.pid, signal.SIGKILL)
                c.proc.wait(5)


# -- CLI --------------------------------------------------------------------------------------
def add_run_arguments(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("params", help="params file (path, or a config name such as "
                        "two_link_computed_torque)")
    parser.add_argument("--bag", help="run directory for the bag (default bags/run_<time>)")
    parser.add_argument("--no-record", action="store_true", help="do not start the recorder")
    parser.add_argument("--timeout", type=float, help="stop everything after this many seconds")
    parser.add_argument("-q", "--quiet", action="store_true", help="do not echo node output")


def run_main(args: argparse.Namespace) -> int:
    code, bag = run_bringup(args.params, bag_dir=args.bag, record=not args.no_record,
                            timeout=args.timeout, echo=not args.quiet)
    if bag is not None:
        print(f"[fblin] bag: {bag}")
    return code


DEMO_CONFIG = "two_link_computed_torque"


def add_demo_arguments(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("--config", default=DEMO_CONFIG, help="params file of the demo")
    parser.add_argument("--bag", help="run directory for the bag (default bags/demo_<time>)")
    parser.add_argument("--timeout", type=float, default=300.0, help="wall-clock guard [s]")
    parser.add_argument("-v", "--verbose", action="store_true", help="echo node output")


def demo_main(args: argparse.Namespace) -> int:
    from fblin_ros.ros.summary import print_tracking_summary

    bag = args.bag or str(Path("bags") / datetime.now().strftime("demo_%Y-%m-%d_%H-%M-%S"))
    print(f"[fblin] demo: {args.config} (sim + controller + recorder as separate processes, "
          "lockstep)", flush=True)
    code, bag_path = run_bringup(args.config, bag_dir=bag, timeout=args.timeout,
                                 echo=args.verbose)
    if code != 0:
        print("[fblin] the demo did not complete", file=sys.stderr)
        return code
    print_tracking_summary(bag_path)
    from fblin_ros.ros.analyze_cli import run_analysis

    analysis, _ = run_analysis(bag_path)
    for out in analysis.outputs:
        if out.prediction_fit is not None:
            print(f"{out.name}: the measured error follows the designed expm(A t) z0 with fit "
                  f"{out.prediction_fit:.6f} (1 = exactly the designed linear loop)")
    print(f"\nmore: fblin analyze {bag_path} --plots {bag_path}/plots")
    return 0
