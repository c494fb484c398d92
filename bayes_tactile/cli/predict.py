"""``bayes-tactile predict``: the force behind a capacitance reading, or the reading at a force.

::

    bayes-tactile predict RUN_DIR --dC 3.0            # capacitance fell by 3 fF
    bayes-tactile predict RUN_DIR --dC -3.0 --signed  # the same, as C - C0
    bayes-tactile predict RUN_DIR --force 2.5 --json  # C0 - C expected at 2.5 N
    bayes-tactile predict RUN_DIR --dC-file readings.csv > forces.csv   # many readings

A thin layer over :mod:`bayes_tactile.rundir.readout`; see there for the sign
convention (``--dC`` is the decrease ``C0 - C`` unless ``--signed``).
"""

from __future__ import annotations

import argparse
import csv
import json
import sys
import warnings
from typing import Any

from bayes_tactile.io.errors import UserError
from bayes_tactile.physics.units import CAPACITANCE as CAPACITANCE_UNITS
from bayes_tactile.physics.units import FORCE as FORCE_UNITS


class UsageError(UserError, ValueError):
    """Arguments that each parse but do not go together (``--unit fF`` with ``--force``)."""


def _number(text: str) -> float:
    """A number argument, read as a data file reads one (no ``1_0``, ``0x10``, NaN or inf)."""
    from bayes_tactile.data.csv_reader import read_number

    try:
        return read_number(text.strip())
    except ValueError as err:
        raise argparse.ArgumentTypeError(f"{text!r} {err}") from None


def _seed(text: str) -> int:
    """A seed: a non-negative integer in ASCII digits (numpy refuses negative seeds)."""
    if not text.strip().isascii() or not text.strip().isdigit():
        raise argparse.ArgumentTypeError(f"{text!r}: a seed is a non-negative integer")
    return int(text)


def _batch(args: argparse.Namespace) -> int:
    from bayes_tactile.rundir import readout

    path = args.dC_file or args.force_file
    quantity, unit, values = readout.iter_values_csv(path)
    wanted = "dC" if args.dC_file else "F"
    if quantity != wanted:
        option = "--dC-file" if args.dC_file else "--force-file"
        raise readout.ReadoutError(
            f"{path}: header names {quantity!r}, but {option} expects {wanted!r}"
        )
    for _ in values:  # every line checked before any row is printed
        pass
    quantity, unit, values = readout.iter_values_csv(path)
    if wanted == "dC":
        rows = readout.iter_forces_from_capacitances(
            args.run_dir, values, unit=unit, signed=args.signed, level=args.level, seed=args.seed
        )
    else:
        rows = readout.iter_capacitances_from_forces(
            args.run_dir, values, unit=unit, level=args.level, seed=args.seed
        )
    # Streamed (bounded memory); the counts are told at the end.
    total = outside = refused = 0
    writer = None
    for row in rows:
        if args.json:
            item = json.dumps(row, indent=2).replace("\n", "\n  ")
            sys.stdout.write(("[\n  " if total == 0 else ",\n  ") + item)
        else:
            if writer is None:
                writer = csv.DictWriter(
                    sys.stdout, fieldnames=readout.COLUMNS, extrasaction="ignore"
                )
                writer.writeheader()
            writer.writerow(row)
        total += 1
        outside += bool(row.get("extrapolated"))
        refused += row["status"] != "ok"
    if args.json:
        sys.stdout.write("\n]\n")
    if outside:
        print(
            f"WARNING: {outside} of {total} predictions lie outside the calibration data's "
            "depths (column 'extrapolated'): the model is extrapolated there",
            file=sys.stderr,
        )
    if refused:
        print(f"WARNING: {refused} of {total} values refused (column 'reason')", file=sys.stderr)
    return 0


def _handler(args: argparse.Namespace) -> int:
    from bayes_tactile.rundir import readout

    if args.dC_file or args.force_file:
        return _batch(args)
    with warnings.catch_warnings(record=True) as caught:
        warnings.simplefilter("always", readout.ExtrapolationWarning)
        status = _single(args)
    for warning in caught:
        print(f"WARNING: {warning.message}", file=sys.stderr)
    return status


def _single(args: argparse.Namespace) -> int:
    from bayes_tactile.rundir import readout

    if args.dC is not None:
        if args.unit is not None and args.unit not in CAPACITANCE_UNITS:
            raise UsageError(f"--unit {args.unit} for --dC; allowed: {list(CAPACITANCE_UNITS)}")
        prediction = readout.force_from_capacitance(
            args.run_dir,
            args.dC,
            unit=args.unit or "fF",
            signed=args.signed,
            level=args.level,
            seed=args.seed,
        )
    else:
        if args.signed:
            raise UsageError(
                "--signed describes a capacitance reading; it goes with --dC, not --force"
            )
        if args.unit is not None and args.unit not in FORCE_UNITS:
            raise UsageError(f"--unit {args.unit} for --force; allowed: {list(FORCE_UNITS)}")
        prediction = readout.capacitance_from_force(
            args.run_dir, args.force, unit=args.unit or "N", level=args.level, seed=args.seed
        )
    if not prediction.converged:
        print(
            f"WARNING: run {prediction.run_name} did NOT converge; this prediction is not "
            "trustworthy",
            file=sys.stderr,
        )
    if args.json:
        print(json.dumps(prediction.to_dict(), indent=2))
        return 0
    print(_text(prediction))
    return 0


def _text(p: Any) -> str:
    g = p.given
    pct = f"{100 * p.level:g}%"
    if p.quantity == "force":
        what = (
            f"applied force for a capacitance change {g['convention']} = {g['value']:g} {g['unit']}"
        )
    else:
        what = f"capacitance decrease C0 - C of a new reading at F = {g['value']:g} {g['unit']}"
    lines = [
        f"{what} (run {p.run_name}):",
        f"  median {p.median:.4g} {p.unit}, {pct} interval [{p.lower:.4g}, {p.upper:.4g}] {p.unit}",
        f"  posterior predictive over {p.predictive.n_draws} posterior draws: parameter "
        "uncertainty and measurement noise",
    ]
    if p.predictive.n_draws_reaching < p.predictive.n_draws:
        lines.append(
            f"  note: {p.predictive.n_draws_reaching} of {p.predictive.n_draws} draws' curves "
            "reach this value within U <= 0.5 H"
        )
    return "\n".join(lines)


def register(subparsers: Any) -> None:
    """Add the ``predict`` subcommand to ``bayes-tactile``."""
    parser = subparsers.add_parser(
        "predict",
        help="force from a capacitance reading, or the reading at a force",
        description="Posterior predictive of the applied force behind a measured capacitance "
        "change (--dC), or of the capacitance change at a known force (--force), with parameter "
        "and measurement-noise uncertainty, from a finished run directory. This sensor loses "
        "capacitance under load: --dC is the decrease C0 - C, a positive number as Table 1 lists "
        "it; with --signed it is C - C0 (negative). A value whose sign would mean a capacitance "
        "increase is refused. Capacitance outputs are the decrease C0 - C in fF.",
    )
    parser.add_argument("run_dir", metavar="RUN_DIR", help="run directory (holds summary.json)")
    given = parser.add_mutually_exclusive_group(required=True)
    given.add_argument(
        "--dC",
        type=_number,
        metavar="VALUE",
        help="measured capacitance change: the decrease C0 - C (default unit fF)",
    )
    given.add_argument(
        "--force", type=_number, metavar="VALUE", help="applied force (default unit N)"
    )
    given.add_argument(
        "--dC-file",
        metavar="CSV",
        help="many readings: a file with one column headed 'dC [fF]' (or pF, aF, F); one "
        "output row each (CSV on stdout, or --json)",
    )
    given.add_argument(
        "--force-file", metavar="CSV", help="many forces: one column headed 'F [N]' (or mN)"
    )
    parser.add_argument(
        "--unit",
        default=None,
        help=f"unit of the value: {', '.join(CAPACITANCE_UNITS)} for --dC (default "
        f"fF); {', '.join(FORCE_UNITS)} for --force (default N)",
    )
    parser.add_argument(
        "--signed",
        action="store_true",
        help="--dC is the signed change C - C0 (negative for this sensor)",
    )
    parser.add_argument(
        "--level",
        type=_number,
        default=0.90,
        help="probability of the central interval (default 0.90)",
    )
    parser.add_argument("--seed", type=_seed, default=None, help="random seed (default: the run's)")
    parser.add_argument("--json", action="store_true", help="print one JSON object")
    parser.set_defaults(handler=_handler)
