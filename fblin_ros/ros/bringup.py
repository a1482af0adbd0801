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

Before anything starts, every section is validated with the ``-p NODE.PARAM:=VALUE`` overrides
applied (:mod:`fblin_ros.params.validate`): a fault is one sentence per key, nothing starts and
no bag directory is made. The nodes read the file as validated; a run that fails before its first
controlled step removes its bag directory. A run ends with the summary ``fblin demo`` prints.
"""
from __future__ import annotations

import argparse
import difflib
import os
import shutil
import signal
import subprocess
import sys
import tempfile
import threading
import time
from dataclasses import dataclass, field
from datetime import datetime
from pathlib import Path

import yaml

from fblin_ros import paths
from fblin_ros.ros.executables import NODES
from fblin_ros.ros.runner import GC_MARK, GC_REPORT_ENV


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
    sim_time: float = 0.0  # the controlled run's sim time it last reported [s]
    stopping: bool = False  # asked to stop: its last lines are held back, then filtered
    tail: list[str] = field(default_factory=list)
    pump: threading.Thread | None = None  # the thread reading its output


def _watch_marks(child: Child, line: str) -> None:
    from fblin_ros.ros.sim_node import FINISHED_MARK, FIRST_STEP_MARK, PROGRESS_MARK

    if line.startswith(PROGRESS_MARK):
        try:
            child.sim_time = float(line[len(PROGRESS_MARK):])
        except ValueError:
            pass
    elif FIRST_STEP_MARK in line and "wall=" in line:
        try:
            child.first_step_wall = float(line.rsplit("wall=", 1)[1].split()[0])
            child.first_step_node = float(line.split(" s after the node started")[0]
                                          .rsplit(", ", 1)[1])
        except ValueError:
            pass
    elif FINISHED_MARK in line:
        child.finished = True


def shipped_configs() -> list[str]:
    """The names of the params files shipped with the package (``fblin run NAME``)."""
    return sorted(p.stem for p in paths.package_config_dir().glob("*.yaml"))


def resolve_params_file(path: str) -> Path:
    """A path, or the name of a config shipped with the package (``two_link_computed_torque``);
    an unknown name is refused with the nearest shipped one."""
    try:
        return paths.resolve_params_file(path)
    except FileNotFoundError as exc:
        near = difflib.get_close_matches(Path(path).stem, shipped_configs(), n=1, cutoff=0.6)
        hint = (f"; did you mean {near[0]}?" if near else
                "; fblin run --list shows the shipped configs")
        raise BringupError(f"{exc}{hint}") from None


def parse_overrides(items: list[str] | None) -> dict[str, dict[str, object]]:
    """``-p node.param:=value`` arguments as ``{node: {param: value}}`` (the value read as YAML,
    as rcl reads ``-p``); a malformed one raises :class:`BringupError`."""
    out: dict[str, dict[str, object]] = {}
    for item in items or []:
        name, sep, text = item.partition(":=")
        node, dot, param = name.partition(".")
        if not sep or not dot or not node or not param:
            raise BringupError(f"-p {item!r}: write NODE.PARAM:=VALUE, e.g. "
                               "manipulator_sim.mode:=realtime")
        try:
            value = yaml.safe_load(text) if text.strip() else ""
        except yaml.YAMLError as exc:
            raise BringupError(f"-p {item!r}: the value is not YAML: {exc}") from None
        out.setdefault(node, {})[param] = value
    return out


def _set_dotted(section: dict, name: str, value: object) -> None:
    """``reference.type`` into ``{reference: {type: value}}`` (or a dotted key already there)."""
    if name in section or "." not in name:
        section[name] = value
        return
    head, rest = name.split(".", 1)
    sub = section.get(head)
    if not isinstance(sub, dict):
        sub = section[head] = {}
    _set_dotted(sub, rest, value)


def prepare_params(params_file: Path, overrides: dict[str, dict[str, object]] | None = None
                   ) -> tuple[dict, list[str]]:
    """The params file as run: read, the ``-p`` overrides applied, every section validated
    before anything starts (:mod:`fblin_ros.params.validate`); ``(doc, node names in start
    order)`` or :class:`BringupError` with one sentence per fault."""
    from fblin_ros.params.validate import file_faults

    names = node_sections(params_file)
    doc = yaml.safe_load(params_file.read_text())
    faults = []
    for node, values in (overrides or {}).items():
        if node not in doc:
            near = difflib.get_close_matches(node, names, n=1, cutoff=0.6)
            faults.append(f"-p {node}.…: {params_file.name} has no section {node!r}"
                          + (f"; did you mean {near[0]}?" if near else f"; it has {names}"))
            continue
        body = doc[node].setdefault("ros__parameters", {}) or {}
        doc[node]["ros__parameters"] = body
        for param, value in values.items():
            _set_dotted(body, param, value)
    faults += file_faults(doc, NODES)
    if faults:
        raise BringupError(f"{params_file} cannot run (nothing was started):\n  "
                           + "\n  ".join(faults))
    return doc, names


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


def _pump(child: Child, echo: bool, verbose: bool = False, write=None) -> None:
    from fblin_ros.ros.sim_node import PROGRESS_MARK

    write = write or (lambda text: print(text, flush=True))
    for raw in iter(child.proc.stdout.readline, b""):
        line = raw.decode(errors="replace").rstrip()
        if child.name.endswith("_sim"):
            _watch_marks(child, line)
            if line.startswith(PROGRESS_MARK):
                continue  # for the progress bar only
        child.output.append(line)
        if child.stopping:
            child.tail.append(line)  # printed once it has exited, without an interrupt trace
        elif echo and (verbose or GC_MARK not in line):
            write(f"[{child.name}] {line}")


def run_duration(doc: dict, names: list[str]) -> float:
    """The sims' ``duration`` [s] (the longest; 0: a sim that runs until stopped)."""
    from fblin_ros.params.spec import resolve
    from fblin_ros.params.validate import node_specs

    out = 0.0
    for n in names:
        if n.endswith("_sim"):
            d = resolve(node_specs(n), doc[n].get("ros__parameters"))["duration"]
            if d <= 0:
                return 0.0
            out = max(out, d)
    return out


def without_interrupt_traces(lines: list[str]) -> list[str]:
    """``lines`` without the ``Traceback … KeyboardInterrupt`` blocks of a process stopped by
    SIGINT before its handlers were installed (a sibling still importing when another failed)."""
    out: list[str] = []
    block: list[str] | None = None
    for line in lines:
        if block is not None:
            block.append(line)
            if line.startswith("KeyboardInterrupt"):
                block = None  # dropped
            elif line and not line.startswith((" ", "Traceback", "During handling",
                                               "The above exception")):
                out += block  # another error: kept whole
                block = None
            continue
        if line.startswith("Traceback (most recent call last)"):
            block = [line]
        else:
            out.append(line)
    return out + (block or [])


def run_bringup(params_file: str | Path, *, bag_dir: str | None = None, record: bool = True,
                timeout: float | None = None, echo: bool = True,
                extra_args: dict[str, list[str]] | None = None,
                overrides: dict[str, dict[str, object]] | None = None,
                verbose: bool = False, progress=None) -> tuple[int, Path | None]:
    """Start the nodes of ``params_file`` and supervise them; returns ``(exit code, bag dir)``.

    Every section is validated first, with ``overrides`` (``{node: {param: value}}``, what
    ``-p node.param:=value`` gives) applied; a fault raises :class:`BringupError` before
    anything starts or any directory is made. The nodes read the file as validated (every double
    written as a double: rcl refuses ``[100, 50.0]``). A run that fails before its first
    controlled step leaves no bag directory. ``timeout`` [s] stops everything after that long (a
    wall-clock guard for tests and CI). ``extra_args`` adds ``-p name:=value`` style arguments
    per node. ``verbose`` also echoes the nodes' ``[gc]`` lines. ``progress`` (a text stream,
    e.g. ``sys.stderr``) shows a progress bar of the sims' time against their ``duration``.
    """
    from fblin_ros.params.validate import normalized

    params = resolve_params_file(str(params_file))
    doc, names = prepare_params(params, overrides)
    run_doc = normalized(doc)
    recorder = (run_doc.get("recorder") or {}).get("ros__parameters")
    if isinstance(recorder, dict):  # live gain changes in the bag, unless the file says no
        recorder.setdefault("record_parameter_events", True)
    tmp_dir = None
    if overrides or yaml.safe_dump(run_doc) != yaml.safe_dump(yaml.safe_load(params.read_text())):
        # what the nodes read, and what the bag keeps: the file as it runs
        tmp_dir = tempfile.TemporaryDirectory(prefix="fblin_run_")
        params = Path(tmp_dir.name) / params.name
        params.write_text(yaml.safe_dump(run_doc, sort_keys=False))
    if not record:
        names = [n for n in names if n != "recorder"]
    env = dict(os.environ)
    env.setdefault("ROS_AUTOMATIC_DISCOVERY_RANGE", "LOCALHOST")
    env["PYTHONUNBUFFERED"] = "1"
    env = discovery_environment(env)
    from fblin_ros.ros.sim_node import PROGRESS_ENV

    if verbose:
        env[GC_REPORT_ENV] = "1"  # the nodes' [gc] lines, echoed
    total = run_duration(doc, names)
    bar = None
    if progress is not None and total > 0:
        from tqdm import tqdm

        env[PROGRESS_ENV] = "1"
        bar = tqdm(total=total, file=progress, unit="s", desc="sim time", leave=True,
                   bar_format="{desc}: {n:.2f}/{total:.2f} s |{bar}| {elapsed} elapsed")
    bag = None
    if "recorder" in names:
        bag = Path(bag_dir) if bag_dir else Path("bags") / datetime.now().strftime(
            "run_%Y-%m-%d_%H-%M-%S")
        if bag.exists():
            raise BringupError(f"bag directory {bag} exists already; choose another --bag")
        bag.parent.mkdir(parents=True, exist_ok=True)
    children: list[Child] = []
    sims: list[Child] = []
    created_bag = bag is not None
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
            pump = threading.Thread(target=_pump, args=(child, echo, verbose,
                                                        bar.write if bar else None), daemon=True)
            pump.start()
            child.pump = pump
            children.append(child)
        sims = [c for c in children if c.name.endswith("_sim")]
        t_start = time.monotonic()
        reported = False
        while not stop.is_set():
            time.sleep(0.02)
            if bar is not None and sims:
                now = min(c.sim_time for c in sims)
                if now > bar.n:
                    bar.update(now - bar.n)
            if not reported and sims and all(c.first_step_wall for c in sims):
                reported = True
                last = max(sims, key=lambda c: c.first_step_wall)
                say = bar.write if bar is not None else (lambda t: print(t, flush=True))
                say(f"[fblin] first controlled step {last.first_step_wall - wall_start:.3f} s "
                    f"after start ({last.first_step_node:.3f} s after the sim node was up)")
            failed = [c for c in children if c.proc.poll() not in (None, 0)]
            if failed:
                for c in failed:
                    c.pump.join(1.0)  # its last words
                    if not echo:
                        for line in c.output[-20:]:
                            if line.startswith(("[fatal]", "[ERROR]")) or "Error" in line:
                                print(f"[{c.name}] {line}", file=sys.stderr, flush=True)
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
        if bar is not None:
            if code == 0 and all(c.finished or c.proc.poll() == 0 for c in sims):
                bar.update(max(0.0, total - bar.n))
            bar.close()
        for c in children:
            c.stopping = True
        _stop_all(children)
        for s, h in old.items():
            signal.signal(s, h)
        for c in children:
            if c.pump is not None:
                c.pump.join(2.0)
            if echo:
                for line in without_interrupt_traces(c.tail):
                    if verbose or GC_MARK not in line:
                        print(f"[{c.name}] {line}", flush=True)
    failed_stop = [c for c in children if c.proc.returncode not in (0, None) and code == 0]
    for c in failed_stop:
        print(f"[fblin] {c.name} exited with status {c.proc.returncode}", file=sys.stderr)
        code = 1
    started = any(c.first_step_wall for c in children)
    if code != 0 and created_bag and bag is not None and not started:
        # nothing ran: no bag directory is left behind to refuse the rerun
        shutil.rmtree(bag, ignore_errors=True)
        bag = None
    elif bag is not None and bag.is_dir():
        # the bag carries the parameters it was made with: `fblin analyze BAG` finds A there
        shutil.copyfile(params, bag / "params.yaml")
    if tmp_dir is not None:
        tmp_dir.cleanup()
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
    parser.formatter_class = argparse.RawDescriptionHelpFormatter
    parser.epilog = "shipped configs: " + ", ".join(shipped_configs())
    parser.add_argument("params", nargs="?", help="params file (path, or a shipped config's "
                        "name such as two_link_computed_torque; --list shows them)")
    parser.add_argument("-p", "--param", action="append", default=[], metavar="NODE.PARAM:=VALUE",
                        help="override one parameter of one section, e.g. "
                        "manipulator_sim.mode:=realtime (repeatable; checked before the start)")
    parser.add_argument("--list", action="store_true", help="list the shipped configs and exit")
    parser.add_argument("--bag", help="run directory for the bag (default bags/run_<time>)")
    parser.add_argument("--no-record", action="store_true", help="do not start the recorder")
    parser.add_argument("--timeout", type=float, help="stop everything after this many seconds")
    parser.add_argument("-q", "--quiet", action="store_true", help="do not echo node output")
    parser.add_argument("-v", "--verbose", action="store_true",
                        help="echo everything the nodes print ([gc] lines included)")
    parser.add_argument("--no-progress", action="store_true",
                        help="no progress bar (shown on a terminal when the sim has a duration)")


def run_main(args: argparse.Namespace) -> int:
    if args.list:
        for name in shipped_configs():
            print(name)
        return 0
    if not args.params:
        raise BringupError("give a params file or a shipped config's name (fblin run --list)")
    code, bag = run_bringup(args.params, bag_dir=args.bag, record=not args.no_record,
                            timeout=args.timeout, echo=not args.quiet,
                            overrides=parse_overrides(args.param), verbose=args.verbose,
                            progress=None if args.no_progress or not sys.stderr.isatty()
                            else sys.stderr)
    if bag is not None and code == 0:
        print_run_summary(bag)
    if bag is not None:
        print(f"[fblin] bag: {bag}")
    return code


def print_run_summary(bag: Path) -> None:
    """What ``fblin demo`` prints, for any loop: the manipulator's joint table when the bag has
    one, and per output the error figures and the fit to ``expm(A t) z0``."""
    from fblin_ros.ros.analyze_cli import run_analysis
    from fblin_ros.ros.summary import print_tracking_summary

    try:
        print_tracking_summary(bag)
        table = True
    except ValueError:
        table = False
    try:
        analysis, _ = run_analysis(bag)
    except (ValueError, FileNotFoundError) as exc:
        print(f"[fblin] no summary: {exc}")
        return
    if not table and analysis.outputs:
        print("\n| output | RMS error | max error | final error |\n|---|---|---|---|")
        for out in analysis.outputs:
            print(f"| {out.name} | {out.rms_error:.3e} | {out.max_error:.3e} | "
                  f"{out.final_error:.3e} |")
    from fblin_ros.bag.report import no_transient

    for out in analysis.outputs:
        if no_transient(out):
            print(f"{out.name}: no transient (its error started inside its settling band)")
        elif out.prediction_fit is not None:
            print(f"{out.name}: the measured error follows the designed expm(A t) z0 with fit "
                  f"{out.prediction_fit:.6f} (1 = exactly the designed linear loop)")
    print(f"\nmore: fblin analyze {bag} --plots {bag}/plots")


DEMO_CONFIG = "two_link_computed_torque"


def add_demo_arguments(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("--config", default=DEMO_CONFIG, help="params file of the demo")
    parser.add_argument("--bag", help="run directory for the bag (default bags/demo_<time>)")
    parser.add_argument("--timeout", type=float, default=300.0, help="wall-clock guard [s]")
    parser.add_argument("-v", "--verbose", action="store_true", help="echo node output")


def demo_main(args: argparse.Namespace) -> int:
    bag = args.bag or str(Path("bags") / datetime.now().strftime("demo_%Y-%m-%d_%H-%M-%S"))
    print(f"[fblin] demo: {args.config} (sim + controller + recorder as separate processes, "
          "lockstep)", flush=True)
    code, bag_path = run_bringup(args.config, bag_dir=bag, timeout=args.timeout,
                                 echo=args.verbose, verbose=args.verbose)
    if code != 0:
        print("[fblin] the demo did not complete", file=sys.stderr)
        return code
    print_run_summary(bag_path)
    return 0
