"""``bayes-tactile example NAME DEST``: copy a worked example into a folder of one's own."""

from __future__ import annotations

import argparse
from pathlib import Path
from typing import Any

from bayes_tactile.cli.output import add_json_argument, print_json
from bayes_tactile.io.shipped import EXAMPLES, copy_example


def _files(folder: str) -> set[str]:
    return {str(p) for p in Path(folder).rglob("*") if p.is_file()}


def _handler(args: argparse.Namespace) -> int:
    before = _files(args.dest)
    run_file = copy_example(args.name, args.dest)
    run_dir = run_file.with_suffix("")
    report = f"{args.dest}/reports/{args.name}"
    if args.json:
        print_json(
            {
                "example": args.name,
                "dest": args.dest,
                "run_file": run_file,
                "copied": sorted(_files(args.dest) - before),
                "commands": [
                    ["bayes-tactile", "run", str(run_file)],
                    ["bayes-tactile", "report", str(run_dir), "--out", report],
                ],
            }
        )
        return 0
    print(f"copied the example {args.name!r} into {args.dest}; run it with")
    print(f"  bayes-tactile run {run_file}")
    print(f"  bayes-tactile report {run_dir} --out {report}")
    return 0


def register(subparsers: Any) -> None:
    """Add the ``example`` subcommand to ``bayes-tactile``."""
    parser = subparsers.add_parser(
        "example",
        help="copy a worked example (run file, sensor file, data) into a folder",
        description="Copy a worked example into DEST: DEST/runs/NAME.toml and the sensor "
        "and data files it names, in the layout its relative paths expect. Nothing in DEST "
        "is overwritten. The examples: paper-table1 (the paper's Table 1, D_e = 20 um) and "
        "example-own-sensor (a 50 um sensor of one's own, absolute capacitance, repeats).",
    )
    parser.add_argument("name", choices=EXAMPLES, metavar="NAME", help=", ".join(EXAMPLES))
    parser.add_argument("dest", metavar="DEST", help="folder to copy into (created if absent)")
    add_json_argument(parser, "the files copied and the commands that run the example")
    parser.set_defaults(handler=_handler)
