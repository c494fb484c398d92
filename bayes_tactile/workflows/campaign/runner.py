"""Running a campaign: its members in parallel, then its table, state and report.

Outputs in ``<out>``: ``campaign.csv`` (one row per member: settings, status, wall
time, posterior quantiles, R-hat, ESS, elpd-LOO), ``campaign.json`` (the state of
every member), and ``report/index.html``. They are written after every call, also
one that was interrupted or in which members failed, so they always show where
every member stands.
"""

from __future__ import annotations

import collections
import concurrent.futures
import dataclasses
import os
import time
from collections.abc import Mapping
from pathlib import Path
from typing import Any

from bayes_tactile import __version__
from bayes_tactile.io.files import (
    atomic_write_json,
    marker_kind,
    output_directory,
    staged_outputs,
    written_json_holds,
)
from bayes_tactile.reporting.html import write_table_csv
from bayes_tactile.rundir import display
from bayes_tactile.workflows.campaign.config import Campaign, load_campaign
from bayes_tactile.workflows.campaign.execute import (
    available_cores,
    now,
    require_distributed,
    run_members,
)
from bayes_tactile.workflows.campaign.report import write_campaign_report
from bayes_tactile.workflows.campaign.results import campaign_table


@dataclasses.dataclass(repr=False)
class CampaignResult(display.Headline):
    """What :func:`run_campaign` did and wrote.

    ``statuses``: every member's status after this call, by name; ``records``: this
    call's attempts (members skipped as finished are absent); ``table``:
    ``campaign.csv``; ``report``: ``report/index.html`` (or None).
    """

    campaign: Campaign
    statuses: dict[str, str]
    records: dict[str, dict[str, Any]]
    table: Path
    report: Path | None
    wall_time_s: float

    @property
    def counts(self) -> dict[str, int]:
        """Number of members per status."""
        return dict(collections.Counter(self.statuses.values()))

    def _headline(self) -> tuple[dict[str, Any], list[tuple[str, ...]], tuple[str, ...]]:
        fields: dict[str, Any] = {
            "name": self.campaign.name,
            "members": len(self.statuses),
            "counts": ", ".join(f"{n} {s}" for s, n in self.counts.items()),
            "table": str(self.table),
        }
        rows: list[tuple[str, ...]] = [(name, status) for name, status in self.statuses.items()]
        return fields, rows, ("member", "status")


#: The marker kind of a campaign's folder (its members are run directories, kind "run").
CAMPAIGN_KIND = "campaign"


def holds_run_directory(folder: Path) -> bool:
    """Whether ``folder`` (not a link) holds a run directory of ours."""
    try:
        return (
            folder.is_dir()
            and not folder.is_symlink()
            and any(marker_kind(entry) == "run" for entry in folder.iterdir() if entry.is_dir())
        )
    except OSError:
        return False


def _is_campaign_of_0_7(folder: Path) -> bool:
    """Whether ``folder`` is a campaign folder without a marker, judged by its content.

    A ``campaign.json`` with every key a campaign writes, or a ``members/`` folder
    holding a run directory of ours (a first call interrupted before writing it).
    """
    return written_json_holds(
        folder, "campaign.json", {"name", "source", "version", "members"}
    ) or holds_run_directory(folder / "members")


def _write_state(
    campaign: Campaign,
    details: Mapping[str, Any],
    *,
    started: str,
    wall_time_s: float,
    executor: str,
    folder: Path,
) -> None:
    """Write ``folder / "campaign.json"``: where every member stands."""
    atomic_write_json(
        folder / "campaign.json",
        {
            "name": campaign.name,
            "source": campaign.source,
            "version": __version__,
            "started": started,
            "wall_time_s": wall_time_s,
            "executor": executor,
            "members": [
                {
                    "name": m.name,
                    "directory": os.path.relpath(m.directory, campaign.out),
                    "key": m.key,
                    "settings": dict(m.settings),
                    "status": details[m.name]["status"],
                    "message": details[m.name]["message"],
                }
                for m in campaign.members
            ],
        },
    )


def run_campaign(
    campaign: Campaign | str | Path,
    *,
    out: str | Path | None = None,
    executor: concurrent.futures.Executor | None = None,
    scheduler: str | None = None,
    workers: int | None = None,
    progress: bool = True,
    max_members: int | None = None,
    stop_after_chunks: int | None = None,
    report: bool = True,
    loo: bool = True,
) -> CampaignResult:
    """Run (or resume) a campaign and write its table and report.

    Parameters
    ----------
    campaign : Campaign or path
        A parsed campaign or its TOML file.
    out : path, optional
        Output folder (only with a path; default beside the file, named after the campaign).
    executor, scheduler, workers, progress, max_members, stop_after_chunks
        See :func:`run_members`.
    report : bool
        Write ``report/index.html``.
    loo : bool
        Compute elpd-LOO per member for the table.

    Raises
    ------
    bayes_tactile.io.errors.UserError
        ``scheduler`` given and Dask (the ``dask`` extra) not installed.
    ConfigError
        An invalid campaign file.
    bayes_tactile.io.files.LockedError
        Another process runs the same campaign folder.
    bayes_tactile.io.files.ForeignDirectoryError
        The campaign folder holds files and is not a campaign folder of ours, or is a
        file, the root or the home folder; nothing is written.
    """
    if scheduler:
        require_distributed(scheduler)
    if not isinstance(campaign, Campaign):
        campaign = load_campaign(campaign, out=out)
    t0 = time.perf_counter()
    started = now()
    command = ("bayes-tactile", "campaign", campaign.source)
    records: dict[str, dict[str, Any]] = {}
    with output_directory(
        campaign.out, CAMPAIGN_KIND, what="campaign folder", recognise=_is_campaign_of_0_7
    ):
        try:
            records = run_members(
                campaign.members,
                executor=executor,
                scheduler=scheduler,
                workers=workers,
                progress=progress,
                max_members=max_members,
                stop_after_chunks=stop_after_chunks,
                command=command,
                description=f"campaign {campaign.name}",
            )
        finally:
            # Even after an interruption the table shows where every member stands.
            header, rows, details = campaign_table(
                campaign.members, root=campaign.out, loo=loo, records=records
            )
            table = write_table_csv(rows, header, campaign.out / "campaign.csv")
        description = (
            f"the caller's {type(executor).__name__}"
            if executor is not None
            else f"dask.distributed cluster at {scheduler}"
            if scheduler
            else f"local process pool ({workers or available_cores()} workers)"
        )
        page = None
        # The report and campaign.json are staged and moved into place at the end,
        # campaign.json last: a failure or a kill leaves the previous ones, never half.
        with staged_outputs(campaign.out, last=("campaign.json",)) as stage:
            if report:
                write_campaign_report(campaign, details, stage / "report", executor=description)
                page = campaign.out / "report" / "index.html"
            wall = time.perf_counter() - t0
            _write_state(
                campaign,
                details,
                started=started,
                wall_time_s=wall,
                executor=description,
                folder=stage,
            )
    statuses = {m.name: details[m.name]["status"] for m in campaign.members}
    return CampaignResult(campaign, statuses, records, table, page, wall)
