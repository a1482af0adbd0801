"""How every fblin_ros node is spun: EventsExecutor, our own SIGINT/SIGTERM, clean shutdown.

Jazzy's EventsExecutor (rclpy 7.1.6) busy-spins and ignores signals inside ``spin()``; a loop of
``spin_once(timeout_sec=0.1)`` with our own handlers setting a stop flag measured ~200 µs sim ↔
controller round trips at ~0 % idle CPU and stops on Ctrl-C and SIGTERM. A full garbage collection
stalls 20+ ms, so objects made at start-up are frozen out of the collector.
"""
from __future__ import annotations

import gc
import signal
import sys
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


def _warm(modules: Sequence[str]) -> None:
    """Import ``modules`` in a daemon thread: what a node needs only on a rare message (scipy's
    spline for a received trajectory) loads while it waits for its first state, off the
    start-up's path; a callback that needs it first waits on the import lock, never imports
    twice."""
    if not modules:
        return
    import importlib
    import threading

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
    threading.Thread(target=load, name="warm-imports", daemon=True).start()


#: the line the runner prints at the end of the loop with its garbage collections
GC_MARK = "[gc]"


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
        print(f"[fatal] cannot start: {exc}", file=sys.stderr, flush=True)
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
        _warm(getattr(node, "warm_imports", ()))
        ex = make_executor(executor)
        ex.add_node(node)
        gc.collect()
        gc.freeze()  # start-up objects never scanned again: a full collection stays short
        gc_start = [g["collections"] for g in gc.get_stats()]
        while not flag.stop and not getattr(node, "finished", False) and rclpy.ok():
            ex.spin_once(timeout_sec=0.1)
        counts = [g["collections"] - c for g, c in zip(gc.get_stats(), gc_start)]
        # one line a supervisor can read (make soak counts the loop's full collections)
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
