"""``bayes-tactile compare FILE [--out DIR] [--force]``: sensor designs under posterior uncertainty.

A thin layer over :func:`bayes_tactile.workflows.compare.core.compare`, imported when
the command runs, not when the parser is built.
"""

from __future__ import annotations

import argparse
import itertools
from typing import Any

from bayes_tactile.cli.output import add_json_argument, add_out_argument


def _handler(args: argparse.Namespace) -> int:
    from bayes_tactile.cli.output import notes, print_folder_result
    from bayes_tactile.workflows.compare.core import compare

    # "This is what I understood" on stderr once the inputs are verified, before
    # anything is computed.
    result = compare(args.config, out=args.out, force=args.force, on_message=notes(args))
    ranking = (
        f"  {row['rank']}. {row['design']}: "
        f"median {row['sensitivity_mean_q50_fF_per_N']:.3f} fF/N, "
        f"P(best) = {row['P_best']:.3f}"
        for row in result.summary["ranking"]
    )
    heading = [f"mode: {result.mode}", "ranking by mean sensitivity over the force range:"]
    lines = itertools.chain(result.messages, heading, ranking)
    # With --json: comparison.json's content (ranking, metrics, pairwise, messages).
    return print_folder_result(args, result.directory, result.summary, lines)


def register(subparsers: Any) -> None:
    """Add the ``compare`` subcommand to ``bayes-tactile``."""
    p = subparsers.add_parser(
        "compare",
        help="compare sensor designs under posterior uncertainty",
        description="Propagate calibrated posteriors through several SensorDesigns (e.g. electrode "
        "gaps D_e = 20, 50, 100 um) or a sweep over one field, and report dC-F bands, sensitivity, "
        "dynamic range, dC at a force, force resolution, pairwise P(A more sensitive than B) and "
        "a ranking. Modes: transfer (q, gamma carried over: an assumption), separate (one run per "
        "design), joint (one fit with shared C1, C2).",
    )
    p.add_argument("config", help="comparison file (TOML), e.g. runs/compare-gaps.toml")
    add_out_argument(
        p,
        "output directory (default: beside the file, named after it)",
        force="move a finished comparison aside and run again",
    )
    add_json_argument(p, "comparison.json (ranking, metrics, messages) and the report's path")
    p.set_defaults(handler=_handler)
