"""``bayes-tactile report RUN_DIR [--out DIR]``: the HTML report of a finished run.

A thin layer over :func:`bayes_tactile.reporting.report.build_report`, imported when
the command runs (it brings matplotlib and ArviZ), not when the parser is built.
"""

from __future__ import annotations

import argparse
import json
from pathlib import Path
from typing import Any

from bayes_tactile.cli.output import add_json_argument, add_out_argument


def _handler(args: argparse.Namespace) -> int:
    from bayes_tactile.cli.output import note, print_json
    from bayes_tactile.reporting.report import build_report

    path = build_report(args.run_dir, args.out)
    run_converged = json.loads((Path(args.run_dir) / "summary.json").read_text()).get(
        "converged", False
    )
    warning = "WARNING: the run did NOT converge; the report says so at the top"
    if args.json:
        print_json({"report": path, "run_dir": args.run_dir, "converged": bool(run_converged)})
        if not run_converged:
            note(warning)
        return 0
    if not run_converged:
        print(warning)
    print(f"report: {path}")
    return 0


def register(subparsers: Any) -> None:
    """Add the ``report`` subcommand to ``bayes-tactile``."""
    parser = subparsers.add_parser(
        "report",
        help="HTML report of a run (figures as PNG/PDF, tables as CSV)",
        description="Write a self-contained HTML report of a finished run directory: the "
        "calibrated parameters beside the paper's and the least-squares baseline, the dC-F "
        "calibration curve and the F-U and dC-U curves with posterior predictive bands, the "
        "corner plot and prior-vs-posterior marginals, what the data determine, sampler "
        "diagnostics, model checks (PSIS-LOO) and what is needed to reproduce the run. Every "
        "figure is also written as PNG (those of the sensor and the posterior also as PDF), "
        "every table as CSV.",
    )
    parser.add_argument("run_dir", metavar="RUN_DIR", help="run directory (holds summary.json)")
    add_out_argument(
        parser, "output folder (default: reports/<run name>/ under the current directory)"
    )
    add_json_argument(parser, "where the report went and whether the run converged")
    parser.set_defaults(handler=_handler)
