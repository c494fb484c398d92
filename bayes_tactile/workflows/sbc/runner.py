"""Running an SBC: its replicates as campaign members, then the ranks and their tests.

The replicates run through :func:`bayes_tactile.workflows.campaign.execute.run_members`: in
parallel, on a local pool or a Dask cluster, resumable, a failing replicate recorded
and the others finished. Each finished replicate's posterior draws are thinned to
``L`` evenly spaced ones, and the rank of each true value among them is recorded
(:mod:`.ranks`); the ranks are tested for uniformity (:mod:`.uniformity`).
"""

from __future__ import annotations

import concurrent.futures
import dataclasses
import datetime as _dt
import os
import time
from collections.abc import Sequence
from pathlib import Path
from typing import Any

import numpy as np

from bayes_tactile.io.files import (
    check_output_directory,
    output_directory,
    staged_outputs,
    written_json_holds,
)
from bayes_tactile.rundir import display
from bayes_tactile.workflows.campaign.execute import (
    member_status,
    now,
    recorded_attempts,
    require_distributed,
    run_members,
)
from bayes_tactile.workflows.campaign.members import FINISHED
from bayes_tactile.workflows.campaign.runner import holds_run_directory
from bayes_tactile.workflows.sbc.config import SBCConfig, load_sbc_config
from bayes_tactile.workflows.sbc.outputs import write_sbc_outputs
from bayes_tactile.workflows.sbc.ranks import replicate_ranks
from bayes_tactile.workflows.sbc.simulate import Replicate, plan_replicates
from bayes_tactile.workflows.sbc.uniformity import uniformity_report

#: The marker kinds of an SBC's folder (its replicates are run directories) and of
#: its results folder (``ranks.csv``, ``sbc.json``, the page; default ``<out>/report``).
SBC_KIND = "sbc"
RESULTS_KIND = "sbc-results"
_WHAT = "simulation-based calibration folder"
_WHAT_RESULTS = "simulation-based calibration results folder"
_SUMMARY_KEYS = {"name", "source", "replicates", "draws_L", "counts", "uniformity"}


def _is_sbc_results_of_0_7(folder: Path) -> bool:
    """Whether ``folder`` holds SBC results without a marker: an ``sbc.json`` with every key."""
    return written_json_holds(folder, "sbc.json", _SUMMARY_KEYS)


def _is_sbc_of_0_7(folder: Path) -> bool:
    """Whether ``folder`` is an SBC folder without a marker: replicates or results of ours."""
    return holds_run_directory(folder / "replicates") or _is_sbc_results_of_0_7(folder / "report")


@dataclasses.dataclass(repr=False)
class SBCResult(display.Headline):
    """What :func:`run_sbc` found.

    ``rows``: per replicate, its index, status, wall time, draws available, truth and
    rank per parameter; ``ranks``: those of the finished replicates per parameter;
    ``report``: :func:`uniformity_report` (None before any replicate has finished);
    ``wall_time_s``: this call; ``counts``: replicates per status; ``outputs``: files.
    """

    config: SBCConfig
    rows: list[dict[str, Any]]
    ranks: dict[str, np.ndarray]
    report: dict[str, Any] | None
    wall_time_s: float
    counts: dict[str, int]
    outputs: dict[str, Path]

    @property
    def complete(self) -> bool:
        """Every replicate has a finished fit."""
        return sum(self.counts.get(s, 0) for s in FINISHED) == self.config.replicates

    #: The columns of the headline table (one row per tested parameter).
    HEADER = ("parameter", "chi2", "df", "Holm p", "decision")

    def _headline(self) -> tuple[dict[str, Any], list[tuple[str, ...]], tuple[str, ...]]:
        u = self.report
        fields: dict[str, Any] = {
            "name": self.config.name,
            "replicates": self.config.replicates,
            "counts": ", ".join(f"{n} {s}" for s, n in self.counts.items()),
            "verdict": None if u is None else u["verdict"],
        }
        rows: list[tuple[str, ...]] = [
            (
                str(name),
                f"{v['chi2']:.3g}",
                str(v["df"]),
                f"{v['p_holm']:.3g}",
                "rejected" if v["rejected"] else str(v["decision"]),
            )
            for name, v in ({} if u is None else u["parameters"]).items()
        ]
        return fields, rows, self.HEADER


def _analyse(cfg: SBCConfig, plan: Sequence[Replicate]):
    """Rows, ranks per parameter, counts per status and the fits' total wall time."""
    rows = []
    ranks: dict[str, list[int]] = {p: [] for p in cfg.parameters}
    counts: dict[str, int] = {}
    replicate_wall = 0.0
    for r in plan:
        status, message, wall, attempts = member_status(r.member)
        replicate_wall += wall
        row: dict[str, Any] = {
            "replicate": r.index,
            "status": status,
            "wall_time_s": wall,
            "attempts": attempts,
            "draws_available": None,
            "message": message,
            "directory": os.path.relpath(r.member.directory, cfg.out),
        }
        for p in cfg.parameters:
            row[f"truth_{p}"] = r.truth[p]
            row[f"rank_{p}"] = None
        if status in FINISHED:
            tie_rng = np.random.default_rng(np.random.SeedSequence([cfg.seed, r.index, 2]))
            try:
                found, available = replicate_ranks(
                    r.member.directory, r.truth, cfg.parameters, cfg.draws, tie_rng
                )
            except (OSError, ValueError, KeyError) as err:
                status = row["status"] = "failed"
                row["message"] = f"ranks: {type(err).__name__}: {err}"
            else:
                row["draws_available"] = available
                for p, rank in found.items():
                    row[f"rank_{p}"] = rank
                    ranks[p].append(rank)
        counts[status] = counts.get(status, 0) + 1
        rows.append(row)
    rank_arrays = {p: np.asarray(v, dtype=int) for p, v in ranks.items()}
    return rows, rank_arrays, counts, replicate_wall


def run_sbc(
    config: SBCConfig | str | Path,
    *,
    replicates: int | None = None,
    out: str | Path | None = None,
    report_dir: str | Path | None = None,
    executor: concurrent.futures.Executor | None = None,
    scheduler: str | None = None,
    workers: int | None = None,
    progress: bool = True,
    max_members: int | None = None,
    command: Sequence[str] | None = None,
    run: bool = True,
) -> SBCResult:
    """Run (or resume) an SBC and write its results.

    Parameters
    ----------
    config : SBCConfig or path
    replicates : int, optional
        Override the file's number of replicates (only with a path).
    out : path, optional
        Output folder (only with a path).
    report_dir : path, optional
        Where the result files go (default ``<out>/report``).
    executor, scheduler, workers, progress, max_members
        See :func:`bayes_tactile.workflows.campaign.execute.run_members`.
    command : sequence of str, optional
        The command line to record in the summary.
    run : bool
        Run the unfinished replicates; False only analyses the finished ones (also
        while another process runs the rest).

    Raises
    ------
    bayes_tactile.io.errors.UserError
        ``scheduler`` given and Dask (the ``dask`` extra) not installed.
    ConfigError
        An invalid SBC or run file.
    bayes_tactile.io.files.LockedError
        Another process runs the same SBC folder, or writes the same results folder.
    bayes_tactile.io.files.ForeignDirectoryError
        The SBC folder or the results folder holds files and is not such a folder of
        ours, or is a file, the root or the home folder; nothing is written.
    """
    if scheduler:
        require_distributed(scheduler)
    cfg = (
        config
        if isinstance(config, SBCConfig)
        else load_sbc_config(config, replicates=replicates, out=out)
    )
    t0 = time.perf_counter()
    started = now()
    folder = Path(report_dir) if report_dir is not None else cfg.out / "report"
    # Both folders are judged before anything is written (a results folder of the
    # user's is refused now, not after the replicates have run).
    state = check_output_directory(cfg.out, SBC_KIND, what=_WHAT, recognise=_is_sbc_of_0_7)
    check_output_directory(
        folder, RESULTS_KIND, what=_WHAT_RESULTS, recognise=_is_sbc_results_of_0_7
    )
    plan = plan_replicates(cfg)
    if run:
        with output_directory(cfg.out, SBC_KIND, what=_WHAT, recognise=_is_sbc_of_0_7):
            run_members(
                [r.member for r in plan],
                executor=executor,
                scheduler=scheduler,
                workers=workers,
                progress=progress,
                max_members=max_members,
                command=("bayes-tactile", "sbc", cfg.source),
                keep_checkpoint=cfg.keep_checkpoints,
                description=f"sbc {cfg.name}",
            )
    elif state != "ours" and (state != "new" or report_dir is None):
        # Only analysed: the folder is marked (under its lock, released at once), as it
        # holds the default results folder or replicates of an SBC without a marker.
        with output_directory(cfg.out, SBC_KIND, what=_WHAT, recognise=_is_sbc_of_0_7):
            pass
    # The analysis reads finished replicates only (their files are written atomically),
    # so it needs no lock and may run while another process works on the rest.
    rows, rank_arrays, counts, replicate_wall = _analyse(cfg, plan)
    report = None
    if rows and any(len(v) for v in rank_arrays.values()):
        report = uniformity_report(
            rank_arrays,
            cfg.draws,
            alpha=cfg.alpha,
            bins=cfg.bins,
            rng=np.random.default_rng(np.random.SeedSequence([cfg.seed, 2**31])),
        )
    wall = time.perf_counter() - t0
    result = SBCResult(cfg, rows, rank_arrays, report, wall, counts, {})
    with output_directory(
        folder, RESULTS_KIND, what=_WHAT_RESULTS, recognise=_is_sbc_results_of_0_7
    ):
        # Staged and moved into place at the end, sbc.json last: no partial results.
        with staged_outputs(folder, last=("sbc.json",)) as stage:
            staged = write_sbc_outputs(
                result,
                stage,
                started=started,
                replicate_wall_time_s=replicate_wall,
                span=fit_span([r.member.directory for r in plan]),
                command=list(command)
                if command is not None
                else ["bayes-tactile", "sbc", cfg.source],
            )
        result.outputs = {
            key: folder / Path(path).relative_to(stage) if isinstance(path, Path) else path
            for key, path in staged.items()
        }
    return result


def fit_span(directories: Sequence[Path]) -> tuple[str | None, str | None, float]:
    """First start, last end and elapsed seconds of the fits (all calls), from ``member.json``."""
    starts, ends = [], []
    for directory in directories:
        for a in recorded_attempts(directory):
            start = _dt.datetime.fromisoformat(a["started"])
            starts.append(start)
            ends.append(start + _dt.timedelta(seconds=float(a.get("wall_time_s", 0.0))))
    if not starts:
        return None, None, 0.0
    first, last = min(starts), max(ends)
    iso = "seconds"
    return (
        first.isoformat(timespec=iso),
        last.isoformat(timespec=iso),
        (last - first).total_seconds(),
    )
