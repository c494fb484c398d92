"""``bayes-tactile sbc``: simulation-based calibration (see :mod:`bayes_tactile.workflows.sbc`)."""

from __future__ import annotations

import argparse
from typing import Any

from bayes_tactile.cli.campaign import add_executor_arguments, positive_int
from bayes_tactile.cli.output import add_json_argument, add_out_argument


def _cmd_sbc(args: argparse.Namespace) -> int:
    """Run the SBC; exit status 0 only when complete and calibrated."""
    from bayes_tactile.cli.output import print_json
    from bayes_tactile.workflows.sbc.outputs import verdict_text
    from bayes_tactile.workflows.sbc.runner import run_sbc

    command = ["bayes-tactile", "sbc", args.config]
    for flag, value in (
        ("--replicates", args.replicates),
        ("--out", args.out),
        ("--report", args.report),
        ("--scheduler", args.scheduler),
        ("--workers", args.workers),
    ):
        if value is not None:
            command += [flag, str(value)]
    result = run_sbc(
        args.config,
        replicates=args.replicates,
        out=args.out,
        report_dir=args.report,
        scheduler=args.scheduler,
        workers=args.workers,
        progress=not (args.no_progress or args.quiet),
        max_members=args.max_members,
        run=not args.no_run,
        command=command,
    )
    u = result.report
    status = 0 if (u is not None and u["calibrated"] and result.complete) else 1
    if args.json:
        print_json(
            {
                "sbc": result.config.name,
                "replicates": result.config.replicates,
                "counts": result.counts,
                "complete": result.complete,
                "wall_time_s": result.wall_time_s,
                "verdict": None if u is None else u["verdict"],
                "calibrated": bool(u is not None and u["calibrated"]),
                "uniformity": u,
                "results": result.outputs["readme"].parent,
                "outputs": result.outputs,
            }
        )
        return status
    print(
        f"sbc {result.config.name}: {result.config.replicates} replicates: "
        + ", ".join(f"{n} {s}" for s, n in result.counts.items())
        + f" ({result.wall_time_s:.0f} s)"
    )
    if u is not None:
        for p, v in u["parameters"].items():
            print(
                f"  {p:10s} chi2 = {v['chi2']:7.2f} (df {v['df']}), p = {v['p']:.3g}, Holm p = "
                f"{v['p_holm']:.3g}"
                f"  {'REJECTED' if v['rejected'] else v['decision']}"
            )
        headline = {"calibrated": "calibrated", "miscalibrated": "MISCALIBRATED"}
        too_few = verdict_text(u).replace(
            "too few replicates to test", "TOO FEW REPLICATES TO TEST"
        )
        print(
            headline.get(u["verdict"], too_few),
            f"(level {u['alpha']:g}, Holm-corrected)",
        )
    print(f"results: {result.outputs['readme'].parent}")
    return status


def register(subparsers: Any) -> None:
    """Add the ``sbc`` subcommand."""
    parser = subparsers.add_parser(
        "sbc",
        help="simulation-based calibration of the whole pipeline (Talts et al. 2018)",
        description="Draw parameters from the prior of a run file, simulate datasets with its "
        "likelihood, fit each with the full sampler and test the ranks of the true values for "
        "uniformity (chi-square with Holm's correction; ECDF bands of Säilynoja et al. 2022). "
        "Replicates run as a resumable campaign. Exit status 0 when every replicate finished, "
        "there are enough of them to test and no parameter is rejected, else 1.",
    )
    parser.add_argument("config", help="SBC file (TOML, see runs/sbc-default.toml)")
    parser.add_argument(
        "--replicates",
        type=positive_int,
        default=None,
        metavar="N",
        help="number of replicates (default: the file's)",
    )
    add_out_argument(
        parser,
        "folder of the replicate runs (default: beside the SBC file, named after it)",
        metavar="DIR",
    )
    parser.add_argument(
        "--report",
        default=None,
        metavar="DIR",
        help="folder of the result files (default: OUT/report), e.g. reports/sbc",
    )
    add_executor_arguments(parser, "start at most N unfinished replicates now")
    parser.add_argument(
        "--no-run",
        action="store_true",
        help="only analyse the finished replicates (also while another process runs the rest)",
    )
    add_json_argument(parser, "the replicates' counts, the uniformity tests and the verdict")
    parser.set_defaults(handler=_cmd_sbc)
