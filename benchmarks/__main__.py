"""``make bench``: run every benchmark module and print its figures beside their targets.

Each module of this folder exposes ``run() -> list[Row]``. Figures are measured in
this run against baselines measured in the same run; nothing here is a pass/fail test.
"""
from __future__ import annotations

import argparse
import importlib
import json
import pkgutil
import sys
import time

from benchmarks import Row


def add_arguments(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("only", nargs="*", help="benchmark modules to run (default: all)")
    parser.add_argument("--json", metavar="FILE", help="also write the rows as JSON")


def main(args: argparse.Namespace | None = None) -> int:
    if args is None:
        p = argparse.ArgumentParser(prog="python -m benchmarks")
        add_arguments(p)
        args = p.parse_args()
    import benchmarks as pkg

    names = [m.name for m in pkgutil.iter_modules(pkg.__path__) if not m.name.startswith("_")]
    if args.only:
        names = [n for n in names if n in args.only]
    rows: list[Row] = []
    for name in sorted(names):
        t0 = time.perf_counter()
        print(f"## {name}", flush=True)
        try:
            mod_rows = importlib.import_module(f"benchmarks.{name}").run()
        except Exception as exc:  # a broken benchmark is reported, the others still run
            print(f"   failed: {type(exc).__name__}: {exc}", flush=True)
            continue
        for r in mod_rows:
            print("   " + r.line(), flush=True)
        rows.extend(mod_rows)
        print(f"   ({time.perf_counter() - t0:.1f} s)", flush=True)
    print("\n| figure | measured | target | met |\n|---|---|---|---|")
    for r in rows:
        print(r.markdown())
    if args.json:
        with open(args.json, "w") as fh:
            json.dump([r.__dict__ for r in rows], fh, indent=2)
    return 0


if __name__ == "__main__":
    sys.exit(main())
