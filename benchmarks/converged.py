"""b. Time to a converged posterior for runs/paper-table1.toml (< 10 s; >= 20x ESS/s)."""

from __future__ import annotations

import subprocess
import sys
import tempfile
from pathlib import Path
from typing import Any

from benchmarks.common import (
    RUN_FILE,
    min_ess,
    spread,
    stopwatch,
)
from benchmarks.naive import bench_naive_emcee


def bench_converged(repeats: int, naive_steps: int, cold: bool) -> dict[str, Any]:
    """Time to summary.json for the paper run; ``naive_steps = 0`` skips the naive emcee."""
    from bayes_tactile.workflows.run import run

    # Warm-up: imports (ArviZ, h5netcdf) and first-call caches are not what is measured.
    with tempfile.TemporaryDirectory() as d:
        run(RUN_FILE, out=Path(d) / "warm", progress=False)
    walls, cpus, ess, ess_rate, steps = [], [], [], [], []
    for _ in range(repeats):
        with tempfile.TemporaryDirectory() as d:
            with stopwatch() as t:
                outcome = run(RUN_FILE, out=Path(d) / "run", progress=False)
            assert (Path(d) / "run" / "summary.json").exists()
        summary = outcome.summary
        walls.append(t["wall"])
        cpus.append(t["cpu"])
        ess.append(min_ess(summary))
        ess_rate.append(min_ess(summary) / t["wall"])
        steps.append(summary["steps"])
    out: dict[str, Any] = {
        "ours": {
            "wall_s": spread(walls),
            "cpu_s": spread(cpus),
            "min_ess_bulk": spread(ess),
            "min_ess_per_s": spread(ess_rate),
            "steps": steps,
            "converged": outcome.summary["converged"],
            "tau_max": outcome.summary["tau_max"],
        }
    }
    if cold:
        # A fresh interpreter, timed from outside: start-up and the imports of numpy,
        # scipy, emcee and ArviZ included.
        code = (
            "import tempfile\n"
            "from bayes_tactile.workflows.run import run\n"
            "with tempfile.TemporaryDirectory() as d:\n"
            f"    run({str(RUN_FILE)!r}, out=d + '/run', progress=False)\n"
        )
        colds = []
        for _ in range(max(1, repeats // 2)):
            with stopwatch() as t:
                subprocess.run([sys.executable, "-c", code], check=True, capture_output=True)
            colds.append(t["wall"])
        out["ours"]["cold_process_wall_s"] = spread(colds)
    if naive_steps:
        out["naive"] = bench_naive_emcee(naive_steps)
        naive_rate = out["naive"]["min_ess_per_s"]
        out["ess_per_s_ratio"] = out["ours"]["min_ess_per_s"]["median"] / naive_rate
    return out
