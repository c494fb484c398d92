"""``bayes-tactile plan FILE [--out DIR] [--force]``: the next measurements for a sensor.

A thin layer over :func:`bayes_tactile.workflows.plan.core.plan`, imported when the
command runs, not when the parser is built.
"""

from __future__ import annotations

import argparse
import itertools
from collections.abc import Iterator
from typing import Any

from bayes_tactile.cli.output import add_json_argument, add_out_argument


def _handler(args: argparse.Namespace) -> int:
    from bayes_tactile.cli.output import print_folder_result
    from bayes_tactile.workflows.plan.core import plan

    result = plan(args.config, out=args.out, force=args.force)
    s = result.summary
    lines = itertools.chain(
        result.messages,
        _plan_lines(s) if "plan" in s else (),
        _design_lines(s["designs"]) if "designs" in s else (),
    )
    # With --json: plan.json's content (steps, plan, designs, messages).
    return print_folder_result(args, result.directory, s, lines)


def _plan_lines(s: dict[str, Any]) -> Iterator[str]:
    from bayes_tactile.workflows.plan.outputs import beyond_data

    p, even, mc = s["plan"], s["even_plan"], s["monte_carlo"]
    u = s.get("utility", {"kind": "eig", "unit": "nats", "label": "EIG"})
    unit, label = u["unit"], u["label"]
    yield f"plan of {s['readings']} readings (N = {mc['outer']}, M = {mc['inner']} draws):"
    if u["kind"] != "eig":
        yield f"target: {u['what']}"
    for step in s["steps"]:
        flag = "" if step["resolved"] else "  (not resolved)"
        # The page's word for a depth beyond the calibration data.
        flag += "  (extrapolated)" if beyond_data(s, step["depth_um"]) else ""
        yield (
            f"  {step['reading']}. {step['depth_um']:g} um: gain {step['gain']:.3g} "
            f"+/- {step['gain_se']:.2g} {unit}, plan {label} {step['total']:.3g}{flag}"
        )
    yield (
        f"{label} {p['value']:.3g} +/- {p['se']:.2g} {unit}; evenly spaced plan "
        f"{even['value']:.3g} +/- {even['se']:.2g} (difference {even['advantage']:.3g} "
        f"+/- {even['advantage_se']:.2g}); {s['seconds']:.1f} s"
    )
    if u["kind"] != "eig":
        yield (
            f"read-back width {u['width_before']:.3g} N today, {p['width']:.3g} +/- "
            f"{p['width_se']:.2g} N after the plan (median ESS {p['ess_median']:.0f})"
        )


def _design_lines(d: dict[str, Any]) -> Iterator[str]:
    for assumption in d["assumptions"]:
        yield f"designs under '{assumption}' (P(meets spec) +/- SE; calibration EIG, nats):"
        for r in (r for r in d["rows"] if r["assumption"] == assumption):
            se = "n/a" if r["P_se"] is None else f"{r['P_se']:.3f}"
            # The report's word for an EIG beyond what the inner draws can measure.
            eig = (
                f"EIG saturated (at least {r['eig_lower']:.3g})"
                if r.get("eig_saturated")
                else f"EIG {r['eig']:.3f} +/- {r['eig_se']:.3f}"
            )
            yield f"  {r['rank']}. {r['label']}: P {r['P_meets']:.3f} +/- {se}, {eig}"
    changes = d["ranking"]["changes"]
    yield "the ranking " + ("changes" if changes else "is the same") + " between assumptions"
    from bayes_tactile.workflows.echo import GEOMETRY_ORDER

    base = d.get("base_sensor")
    yield "geometry of every design" + (f" (changes of sensor {base['name']}):" if base else ":")
    for label, g in (d.get("geometry") or {}).items():
        lengths = ", ".join(f"{f} {g[f + '_um']:.6g}" for f in GEOMETRY_ORDER)
        yield f"  {label}: {lengths} um; eps_r {g['eps_r']:.6g}"


def register(subparsers: Any) -> None:
    """Add the ``plan`` subcommand to ``bayes-tactile``."""
    p = subparsers.add_parser(
        "plan",
        help="choose the next indentation depths (and sensor design) by expected information gain",
        description="Given a finished run (its posterior) or a prior and a sensor, candidate "
        "indentation depths and a budget of readings (repeats allowed), choose greedily the "
        "depths whose force and capacitance readings maximise the expected information gain "
        "about (mu0, q*eps_r, gamma), estimated by nested Monte Carlo with its standard error, "
        "or (with [target] force_interval) the expected reduction of the width of the force "
        "read back from a capacitance reading over a force range. "
        "With [designs] and [spec], ranks candidate sensor designs by the posterior "
        "probability of meeting the specification and by the EIG of their own calibration, "
        "under each assumption on how q and gamma carry over. Writes eig.csv (or width.csv), "
        "plan.csv, steps.csv, designs.csv, plan.json, figures/ and index.html.",
    )
    p.add_argument("config", help="plan file (TOML), e.g. runs/plan-next.toml")
    add_out_argument(
        p,
        "output directory (default: beside the file, named after it)",
        force="move a finished plan aside and run again",
    )
    add_json_argument(p, "plan.json (steps, plan, designs, messages) and the report's path")
    p.set_defaults(handler=_handler)
