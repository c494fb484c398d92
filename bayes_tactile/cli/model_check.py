"""``bayes-tactile model-check SENSOR [--run RUN | --C1 KPA --C2 KPA]``: eq. 10 against FE.

A thin layer over :func:`bayes_tactile.workflows.model_check.model_check` (needs the
``fe`` extra), imported when the command runs, not when the parser is built.
"""

from __future__ import annotations

import argparse
from typing import Any

from bayes_tactile.cli.output import add_json_argument, add_out_argument


def _depths(text: str) -> list[float]:
    try:
        return [float(t) for t in text.split(",") if t.strip()]
    except ValueError:
        raise argparse.ArgumentTypeError(
            f"{text!r}: give depths in um separated by commas, e.g. 30,60,90"
        ) from None


def _handler(args: argparse.Namespace) -> int:
    from bayes_tactile.cli.output import notes, print_folder_result
    from bayes_tactile.workflows.model_check import model_check

    result = model_check(
        args.sensor,
        run=args.run,
        C1=None if args.C1 is None else args.C1 * 1e3,
        C2=None if args.C2 is None else args.C2 * 1e3,
        depths_um=args.depths,
        out=args.out,
        force=args.force,
        on_message=notes(args),
    )
    document = {
        "summary": result.summary,
        "C1_Pa": result.C1,
        "C2_Pa": result.C2,
        "material": result.source,
        "rows": result.rows,
    }
    lines = [result.summary, f"table: {result.directory / 'model_check.csv'}"]
    return print_folder_result(args, result.directory, document, lines)


def register(subparsers: Any) -> None:
    """Add the ``model-check`` subcommand to ``bayes-tactile``."""
    p = subparsers.add_parser(
        "model-check",
        help="the analytical model against a finite-element reference (needs the fe extra)",
        description="Solve the sensor's indentation by finite elements (bonded and "
        "frictionless rigid punch, the two bounds of the contact; plane strain, two-term "
        "Mooney-Rivlin, three meshes for the bonded punch and two for the frictionless) "
        "and compare eq. 10's force and "
        "eqs. 13-14's electrode thickness and gap with it at each depth: a CSV (one row per "
        "depth) and a page with a figure and the table. Needs pip install 'bayes_tactile[fe]'.",
    )
    p.add_argument("sensor", help="sensor file (TOML), e.g. sensors/paper-20um.toml")
    p.add_argument("--run", default=None, help="finished run: its posterior medians of C1, C2")
    p.add_argument("--C1", type=float, default=None, help="Mooney-Rivlin C1, kPa")
    p.add_argument("--C2", type=float, default=None, help="Mooney-Rivlin C2, kPa")
    p.add_argument(
        "--depths",
        type=_depths,
        default=None,
        help="depths in um, comma-separated (default 0.03 H to 0.15 H, 5 steps)",
    )
    add_out_argument(
        p,
        "output folder (default: reports/model-check-<sensor name>)",
        force="replace a finished check in --out",
    )
    add_json_argument(p, "the summary, the material, the rows and the paths")
    p.set_defaults(handler=_handler)
