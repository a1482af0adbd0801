"""How every fblin_ros node is spun: EventsExecutor, our own SIGINT/SIGTERM, clean shutdown.

Jazzy's EventsExecutor (rclpy 7.1.6) busy-spins and ignores signals inside ``spin()``; a loop of
``spin_once(timeout_sec=0.1)`` with our own handlers setting a stop flag measured ~200 µs sim ↔
controller round trips at ~0 % idle CPU and stops on Ctrl-C and SIGTERM. A full garbage collection
stalls 20+ ms, so objects made at start-up are frozen out of the collector.
"""
from __future__ import annotations

import gc
import os
import signal
import sys
import threading
import time
from collections.abc import Callable, Sequence

import rclpy
from rclpy.executors import ExternalShutdownException
from rclpy.node import Node
from rclpy.signals import SignalHandlerOptions


class StopFlag:
    """Set by SIGINT/SIGTERM, or by a node that has finished (``request_stop``)."""

    def __init__(self) -> None:
        self.stop = False
        self.signal: int | None = None

    def __call__(self, signum, _frame) -> None:
        self.stop = True
        self.signal = signum


def make_executor(kind: str = "events"):
    """``events`` (default, lowest latency here) or ``single``."""
    if kind == "events":
        from rclpy.experimental.events_executor import EventsExecutor

        return EventsExecutor()
    if kind == "single":
        from rclpy.executors import SingleThreadedExecutor

        return SingleThreadedExecutor()
    raise ValueError(f"executor must be 'events' or 'single', got {kind!r}")


def _flush(node: Node, timeout: float = 1.0) -> None:
    """Give reliable subscribers (a recorder) the node's last messages before its writers go."""
    from rclpy.duration import Duration

    end = time.monotonic() + timeout
    for pub in list(node.publishers):
        left = end - time.monotonic()
        if left <= 0:
            break
        try:
            pub.wait_for_all_acked(Duration(seconds=left))
        except Exception:  # a publisher already destroyed, or a best-effort one
            pass


def set_realtime_priority(priority: int, skip: Sequence[int] = ()) -> tuple[int, str | None]:
    """``SCHED_FIFO`` at ``priority`` (1–99) for every thread of this process but the native ids
    in ``skip``: the executor's and the DDS threads rclpy started. Returns ``(threads set, why
    not)`` — ``why`` is None when every thread got it (Linux with CAP_SYS_NICE or an rtprio
    limit ≥ ``priority``), else the reason, and every thread keeps (or is given back) normal
    scheduling."""
    if not hasattr(os, "sched_setscheduler"):
        return 0, "SCHED_FIFO is not available on this OS"
    param = os.sched_param(int(priority))
    n = 0
    for tid in sorted(int(t) for t in os.listdir("/proc/self/task")):
        if tid in skip:
            continue
        try:
            os.sched_setscheduler(tid, os.SCHED_FIFO, param)
            n += 1
        except ProcessLookupError:  # a thread that has just ended
            continue
        except OSError as exc:
            if n:
                normal_scheduling()  # all or nothing
            return 0, (f"{exc.strerror}: SCHED_FIFO {priority} needs CAP_SYS_NICE or an rtprio "
                       f"limit of at least {priority} (ulimit -r)")
    return n, None


def _apply_realtime_priority(node: Node, skip: Sequence[int]) -> None:
    """The node's ``realtime_priority`` parameter (0 or undeclared: nothing), logged."""
    if not node.has_parameter("realtime_priority"):
        return
    prio = int(node.get_parameter("realtime_priority").value or 0)
    if prio <= 0:
        return
    n, why = set_realtime_priority(prio, skip)
    if why is None:
        node.get_logger().info(f"realtime_priority: SCHED_FIFO {prio} on {n} thread(s)")
    else:
        node.get_logger().warning(f"realtime_priority {prio} not applied ({why}); running at "
                                  "normal priority")


def normal_scheduling() -> None:
    """Every thread of this process back to SCHED_OTHER (after a partial SCHED_FIFO)."""
    for tid in (int(t) for t in os.listdir("/proc/self/task")):
        try:
            os.sched_setscheduler(tid, os.SCHED_OTHER, os.sched_param(0))
        except OSError:
            pass


def _warm(modules: Sequence[str]) -> threading.Thread | None:
    """Import ``modules`` in a daemon thread: what a node needs only on a rare message (scipy's
    spline for a received trajectory) loads while it waits for its first state, off the
    start-up's path; a callback that needs it first waits on the import lock, never imports
    twice."""
    if not modules:
        return None
    import importlib

    def load():
        # an import makes tens of thousands of objects that live as long as the process: no
        # collection for them in the loop (the gc is paused while it runs — the loop allocates
        # no cycles), then frozen with the start-up's
        gc.disable()
        try:
            for name in modules:
                try:
                    importlib.import_module(name)
                except ImportError:  # the callback that needs it will say so
                    pass
        finally:
            gc.freeze()
            gc.enable()
    thread = threading.Thread(target=load, name="warm-imports", daemon=True)
    thread.start()
    return thread


#: the line the runner prints at the end of the loop with its garbage collections, when the
#: environment sets GC_REPORT_ENV (``fblin run --verbose``, ``make soak``)
GC_MARK, GC_REPORT_ENV = "[gc]", "FBLIN_GC_REPORT"


def params_file_fault(message: str) -> str | None:
    """rcl's refusal of a params file (``Couldn't parse params file: '--params-file F'. Error:
    Sequence should be of same type ... at line_num 21``) as one sentence naming the file, the
    line and its parameter, or None for another error."""
    import re

    file_ = re.search(r"--params-file ([^']+)'", message)
    line = re.search(r"line_num (\d+)", message)
    if not (file_ and line):
        return None
    path, n = file_.group(1), int(line.group(1))
    try:
        text = open(path, encoding="utf-8").read().splitlines()[n - 1]
    except (OSError, IndexError):
        return None
    key = re.match(r"\s*([\w.]+)\s*:\s*(.*?)\s*(#.*)?$", text)
    name, value = (key.group(1), key.group(2)) if key else ("?", text.strip())
    if "should be of same type" in message:
        return (f"{path} line {n}: parameter '{name}' mixes integers and decimals ({value}); rcl "
                "reads a list as one type: write every number with a decimal point (8.0, not "
                "8), or start the nodes with `fblin run`, which does")
    return f"{path} line {n}: rcl cannot read parameter '{name}' ({value})"


def run(node_factory: Callable[[], Node], args: Sequence[str] | None = None,
        executor: str = "events") -> int:
    """Create the node, spin it until SIGINT/SIGTERM or ``node.finished``, shut down cleanly.

    At the end each publisher waits for its reliable subscribers' acknowledgements, at most
    ``node.flush_timeout`` seconds in all (default 1 s). ``node_factory`` may raise
    ``ValueError`` (a bad parameter file, a missing URDF): the message is logged and the process exits with status 2 instead of a traceback. A node sets
    ``self.finished = True`` to end its own run (a lockstep sim at its duration).
    """
    argv = list(sys.argv if args is None else args)
    if any(a in ("-h", "--help") for a in argv[1:]) and "--ros-args" not in argv:
        module = sys.modules.get(getattr(node_factory, "__module__", ""), None)
        doc = (getattr(module, "__doc__", None) or getattr(node_factory, "__doc__", None) or "")
        print(f"usage: {argv[0]} [--ros-args [-p name:=value] [--params-file FILE] [-r from:=to]]")
        print()
        print(doc.strip())
        return 0
    flag = StopFlag()  # installed before anything slow, so an early Ctrl-C is honoured too
    old = {s: signal.signal(s, flag) for s in (signal.SIGINT, signal.SIGTERM)}
    try:
        rclpy.init(args=argv, signal_handler_options=SignalHandlerOptions.NO)
    except Exception as exc:  # rcl's own errors: an unreadable params file, bad --ros-args
        for s, h in old.items():
            signal.signal(s, h)
        print(f"[fatal] cannot start: {params_file_fault(str(exc)) or exc}", file=sys.stderr,
              flush=True)
        return 2
    node = None
    code = 0
    try:
        try:
            node = node_factory()
        except (ValueError, FileNotFoundError, KeyError) as exc:
            print(f"[fatal] {exc}", file=sys.stderr, flush=True)
            return 2
        except Exception as exc:  # rclpy's parameter exceptions (a wrong type in the file)
            if type(exc).__module__.startswith("rclpy"):
                print(f"[fatal] {type(exc).__name__}: {exc}", file=sys.stderr, flush=True)
                return 2
            raise
        warm = _warm(getattr(node, "warm_imports", ()))
        ex = make_executor(executor)
        ex.add_node(node)
        # the loop's threads at SCHED_FIFO, if asked; not the background imports
        _apply_realtime_priority(node, () if warm is None else (warm.native_id,))
        gc.collect()
        gc.freeze()  # start-up objects never scanned again: a full collection stays short
        gc_start = [g["collections"] for g in gc.get_stats()]
        while not flag.stop and not getattr(node, "finished", False) and rclpy.ok():
            ex.spin_once(timeout_sec=0.1)
        counts = [g["collections"] - c for g, c in zip(gc.get_stats(), gc_start)]
        # one line a supervisor can read (make soak counts the loop's full collections)
        if os.environ.get(GC_REPORT_ENV):
            print(f"{GC_MARK} {node.get_name()}: collections in the loop, generation 0/1/2: "
                  f"{counts[0]}/{counts[1]}/{counts[2]}", file=sys.stderr, flush=True)
        if getattr(node, "failed", False):
            code = 1
    except (KeyboardInterrupt, ExternalShutdownException):
        pass
    finally:
        if node is not None:
            close = getattr(node, "close", None)
            if close is not None:
                close()
            _flush(node, getattr(node, "flush_timeout", 1.0))
            node.destroy_node()
        rclpy.try_shutdown()
        for s, h in old.items():
            signal.signal(s, h)
    return code
