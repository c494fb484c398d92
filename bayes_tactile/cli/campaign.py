"""``bayes-tactile campaign``: a grid of runs in parallel; the executor options sbc shares."""

from __future__ import annotations

import argparse
import sys
from typing import Any

from bayes_tactile.cli.output import add_json_argument, add_out_argument


def positive_int(text: str) -> int:
    """An argparse type: a positive integer, else an error naming the value."""
    value = int(text)
    if value < 1:
        raise argparse.ArgumentTypeError(f"{text}: must be a positive integer")
    return value


def add_executor_arguments(parser: argparse.ArgumentParser, max_members: str) -> None:
    """Add ``--scheduler``, ``--workers``, ``--no-progress``, ``--max-members`` (its help)."""
    parser.add_argument(
        "--scheduler",
        default=None,
        metavar="ADDRESS",
        help="run on this dask.distributed scheduler (e.g. tcp://10.0.0.5:8786); every "
        "worker must see the output folder at the same path. Default: a local process pool",
    )
    parser.add_argument(
        "--workers",
        type=positive_int,
        default=None,
        metavar="N",
        help="local worker processes (default: the number of CPUs); with --scheduler, "
        "the most members in flight at once",
    )
    parser.add_argument("--no-progress", action="store_true", help="no progress bar")
    parser.add_argument(
        "--max-members", type=positive_int, default=None, metavar="N", help=max_members
    )


def _cmd_campaign(args: argparse.Namespace) -> int:
    """Run the campaign; exit status 1 if a member failed."""
    from bayes_tactile.cli.output import print_json
    from bayes_tactile.workflows.campaign.execute import member_status
    from bayes_tactile.workflows.campaign.runner import run_campaign

    result = run_campaign(
        args.config,
        out=args.out,
        scheduler=args.scheduler,
        workers=args.workers,
        progress=not (args.no_progress or args.quiet),
        max_members=args.max_members,
    )
    counts = result.counts
    failed = {
        name: result.records.get(name, {}).get("message")
        or member_status(next(m for m in result.campaign.members if m.name == name))[1]
        for name, status in result.statuses.items()
        if status == "failed"
    }
    for name, message in failed.items():
        print(f"FAILED {name}: {message}", file=sys.stderr)
    if args.json:
        print_json(
            {
                "campaign": result.campaign.name,
                "members": len(result.statuses),
                "counts": counts,
                "statuses": result.statuses,
                "failed": failed,
                "wall_time_s": result.wall_time_s,
                "table": result.table,
                "report": result.report,
            }
        )
        return 1 if counts.get("failed") else 0
    print(
        f"campaign {result.campaign.name}: {len(result.statuses)} members: "
        + ", ".join(f"{n} {s}" for s, n in counts.items())
        + f" ({result.wall_time_s:.1f} s)"
    )
    print(f"table: {result.table}")
    if result.report is not None:
        print(f"report: {result.report}")
    return 1 if counts.get("failed") else 0


def register(subparsers: Any) -> None:
    """Add the ``campaign`` subcommand."""
    parser = subparsers.add_parser(
        "campaign",
        help="a grid of runs (datasets x designs x priors x likelihoods x seeds), in parallel",
        description="Run every member of a campaign file (TOML, see runs/campaign-priors.toml) "
        "as an ordinary run, on a local process pool or a dask.distributed cluster. Running it "
        "again skips finished members, resumes interrupted ones and retries failed ones. Writes "
        "campaign.csv, campaign.json and report/index.html into the output folder. Exit status 1 "
        "if a member failed.",
    )
    parser.add_argument("config", help="campaign file (TOML)")
    add_out_argument(
        parser,
        "output folder (default: beside the campaign file, named after the campaign)",
        metavar="DIR",
    )
    add_executor_arguments(
        parser, "start at most N unfinished members now (the rest wait for the next call)"
    )
    add_json_argument(parser, "every member's status and the paths of the table and report")
    parser.set_defaults(handler=_cmd_campaign)
