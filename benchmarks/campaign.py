"""g. Campaigns and SBC: replicates per minute on one and two workers (>= 1.9x), a full SBC."""

from __future__ import annotations

import os
import tempfile
import time
from pathlib import Path
from typing import Any

from benchmarks.common import (
    SBC_FILE,
    spread,
    stopwatch,
)


def _sbc_wall(replicates: int, workers: int, out: Path) -> dict[str, Any]:
    """One ``run_sbc`` of runs/sbc-default.toml from nothing: every replicate is fitted.

    Returns the wall time of the whole call and the span of the fits (first start to
    last end, from the members' records: start times to the second, durations to the
    microsecond).
    """
    from bayes_tactile.workflows.sbc.runner import fit_span, run_sbc

    with stopwatch() as t:
        result = run_sbc(
            SBC_FILE,
            replicates=replicates,
            out=out,
            report_dir=out / "report",
            workers=workers,
            progress=False,
        )
    finished = sum(v for k, v in result.counts.items() if k in ("converged", "not_converged"))
    assert finished == replicates, result.counts
    _, _, span = fit_span(sorted((out / "replicates").iterdir()))
    return {"wall_s": t["wall"], "fits_span_s": span, "counts": dict(result.counts)}


def bench_campaign(repeats: int, replicates: int, full: int) -> dict[str, Any]:
    """Replicates per minute with one and two local workers, and a full SBC.

    The same ``replicates`` SBC replicates (same seeds, so the same fits) are run from
    an empty folder with ``workers = 1`` and ``workers = 2``, interleaved. The wall
    time covers the whole ``run_sbc`` (worker start-up, every fit, the rank analysis
    and the report); the fits span covers the fits alone. ``full > 0`` then runs the
    SBC of the default configuration with ``full`` replicates on one worker and then
    on two: the speed-up of a campaign of the size target 4 names, whose serial part
    (the pool's start, the rank analysis, the report's figures: a few seconds) is
    the small share it is in use, not the 15-20% it is of a 24-replicate call.
    """
    runs: dict[int, list[dict[str, Any]]] = {1: [], 2: []}
    with tempfile.TemporaryDirectory() as d:
        for i in range(repeats):
            for workers in (1, 2):
                runs[workers].append(_sbc_wall(replicates, workers, Path(d) / f"w{workers}-{i}"))
        one, two = runs[1], runs[2]

        def pick(rows, key):
            return [row[key] for row in rows]

        out: dict[str, Any] = {
            "replicates": replicates,
            "one_worker_s": spread(pick(one, "wall_s")),
            "two_workers_s": spread(pick(two, "wall_s")),
            "one_worker_fits_span_s": spread(pick(one, "fits_span_s")),
            "two_workers_fits_span_s": spread(pick(two, "fits_span_s")),
            "replicates_per_minute_one": spread([60 * replicates / r["wall_s"] for r in one]),
            "replicates_per_minute_two": spread([60 * replicates / r["wall_s"] for r in two]),
            "speedup_two_over_one": spread(
                [a["wall_s"] / b["wall_s"] for a, b in zip(one, two, strict=True)]
            ),
            "speedup_fits_two_over_one": spread(
                [a["fits_span_s"] / b["fits_span_s"] for a, b in zip(one, two, strict=True)]
            ),
        }
        # Cores one fit keeps busy: CPU seconds of this process (the sampling thread and
        # the tau and checkpoint threads) per second of wall time, for one replicate run
        # here in-process.
        from bayes_tactile.workflows.run import run

        first = sorted((Path(d) / "w1-0" / "replicates").iterdir())[0] / "run.toml"
        busy = []
        for i in range(repeats):
            before, t0 = os.times(), time.perf_counter()
            run(first, out=Path(d) / f"in-process-{i}", progress=False)
            after, wall = os.times(), time.perf_counter() - t0
            busy.append((after.user - before.user + after.system - before.system) / wall)
        out["one_fit_cores_busy"] = spread(busy)
        if full:
            one_full = _sbc_wall(full, 1, Path(d) / "full-1")
            r = _sbc_wall(full, 2, Path(d) / "full")
            out["full"] = {"replicates": full, "workers": 2, **r}
            out["full_one_worker"] = {"replicates": full, "workers": 1, **one_full}
    return out
