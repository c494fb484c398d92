"""``bayes-tactile plan FILE [--out DIR] [--force]``: the next measurements for a sensor.

A thin layer over :func:`bayes_tactile.workflows.plan.core.plan`, imported when the
command runs, not when the parser is built.
"""

from __future__ import annotations

import argparse
from typing import Any

__all__ = ["register"]


def _handler(args: argparse.Namespace) -> int:
    from bayes_tactile.workflows.plan.core import plan

    result = plan(args.config, out=args.out, force=args.force)
    for message in result.messages:
        print(message)
    s = result.summary
    p, even, mc = s["plan"], s["even_plan"], s["monte_carlo"]
    print(f"plan of {s['readings']} readings (N = {mc['outer']}, M = {mc['inner']} draws):")
    for step in s["steps"]:
        flag = "" if step["resolved"] else "  (not resolved)"
        print(
            f"  {step['reading']}. {step['depth_um']:g} um: gain {step['gain']:.3f} "
            f"+/- {step['gain_se']:.3f} nats, plan EIG {step['eig_total']:.3f}{flag}"
        )
    print(
        f"EIG {p['eig']:.3f} +/- {p['se']:.3f} nats; evenly spaced plan "
        f"{even['eig']:.3f} +/- {even['se']:.3f} (difference {even['advantage']:.3f} "
        f"+/- {even['advantage_se']:.3f}); {s['seconds']:.1f} s"
    )
    print(f"report: {result.directory / 'index.html'}")
    return 0


def register(subparsers: Any) -> None:
    """Add the ``plan`` subcommand to ``bayes-tactile``."""
    p = subparsers.add_parser(
        "plan",
        help="choose the next indentation depths by expected information gain",
        description="Given a finished run (its posterior) or a prior and a sensor, candidate "
        "indentation depths and a budget of readings (repeats allowed), choose greedily the "
        "depths whose force and capacitance readings maximise the expected information gain "
        "about (mu0, q*eps_r, gamma), estimated by nested Monte Carlo with its standard error. "
        "Writes eig.csv, plan.csv, steps.csv, plan.json, figures/ and index.html.",
    )
    p.add_argument("config", help="plan file (TOML), e.g. runs/plan-next.toml")
    p.add_argument(
        "--out", default=None, help="output directory (default: beside the file, named after it)"
    )
    p.add_argument("--force", action="store_true", help="move a finished plan aside and run again")
    p.set_defaults(handler=_handler)
