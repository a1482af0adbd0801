"""``fblin bag info BAG`` and ``fblin bag reindex BAG`` — ``ros2 bag info`` and ``ros2 bag
reindex`` for MCAP bags (:mod:`fblin_ros.bag.info`, :mod:`fblin_ros.bag.reindex`)."""
from __future__ import annotations

import argparse
import json
import sys
from pathlib import Path


def add_arguments(parser: argparse.ArgumentParser) -> None:
    verbs = parser.add_subparsers(dest="verb", metavar="VERB")
    info = verbs.add_parser("info", help="files, size, duration, compression, topics (type, "
                            "count, serialization format, QoS)",
                            description="What a bag holds, from its MCAP files (like ros2 bag "
                            "info); notes where metadata.yaml disagrees or a file is cut off.")
    info.add_argument("bag", help="bag directory or .mcap file")
    info.add_argument("--json", nargs="?", const="-", metavar="FILE",
                      help="write JSON instead to FILE (no FILE or '-': stdout)")
    reindex = verbs.add_parser("reindex", help="rebuild metadata.yaml from the MCAP files "
                               "(after a crash, or for a folder of bare .mcap files)",
                               description="Rebuild BAG/metadata.yaml from the .mcap files of "
                               "the directory (like ros2 bag reindex). A file cut off by a crash "
                               "is repaired in place: the bytes after its last complete chunk "
                               "are cut and a summary and footer appended.")
    reindex.add_argument("bag", help="bag directory")
    reindex.add_argument("--no-repair", action="store_true",
                         help="only write metadata.yaml; leave files cut off as they are")
    reindex.add_argument("--dry-run", action="store_true", help="say what would be done")


def main(args: argparse.Namespace) -> int:
    from fblin_ros.bag.records import BagError

    verb = getattr(args, "verb", None)
    if verb is None:
        print("fblin bag: say info or reindex (fblin bag info BAG, fblin bag reindex BAG)",
              file=sys.stderr)
        return 2
    try:
        if verb == "info":
            from fblin_ros.bag.info import bag_info

            info = bag_info(args.bag)
            if args.json and args.json != "-":
                Path(args.json).write_text(json.dumps(info.to_dict(), indent=2) + "\n")
            else:
                print(json.dumps(info.to_dict(), indent=2) if args.json else info.text(),
                      end="\n" if args.json else "")
            return 0
        from fblin_ros.bag.reindex import reindex

        report = reindex(args.bag, repair=not args.no_repair, dry_run=args.dry_run)
        print(report.text(), end="")
        return 0
    except BagError as exc:
        print(f"fblin bag {verb}: {exc}", file=sys.stderr)
        return 2
