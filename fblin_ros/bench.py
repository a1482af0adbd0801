"""``fblin bench``: run the benchmarks of a source checkout (``make bench``).

The benchmarks are not part of the installed package: they live in the repository's top-level
``benchmarks/`` folder. From a checkout this runs them (``python -m benchmarks`` there); from an
installed copy it says where to find them.
"""
from __future__ import annotations

import argparse
import subprocess
import sys
from pathlib import Path

#: the checkout this package was imported from, if it is one
CHECKOUT = Path(__file__).resolve().parents[1]


def add_arguments(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("only", nargs="*", help="benchmark modules to run (default: all)")
    parser.add_argument("--json", nargs="?", const="-", metavar="FILE",
                        help="also write the rows as JSON to FILE (no FILE or '-': stdout)")


def main(args: argparse.Namespace) -> int:
    if not (CHECKOUT / "benchmarks" / "__main__.py").is_file():
        print("fblin bench: the benchmarks ship with the source repository (its benchmarks/ "
              "folder), not with an installed package: run `make bench` in a checkout",
              file=sys.stderr)
        return 2
    cmd = [sys.executable, "-m", "benchmarks", *args.only]
    if args.json:
        cmd += ["--json", "/dev/stdout" if args.json == "-" else str(Path(args.json).resolve())]
    return subprocess.run(cmd, cwd=CHECKOUT).returncode
