"""d. Design comparison: runs/compare-gaps.toml on the paper posterior (< 2 s, three designs)."""

from __future__ import annotations

import dataclasses
import subprocess
import sys
import tempfile
from pathlib import Path
from typing import Any

import numpy as np

from benchmarks.common import (
    ROOT,
    calibrated_run,
    spread,
    stopwatch,
    time_call,
)

COMPARE_FILE = ROOT / "runs" / "compare-gaps.toml"


def bench_compare(repeats: int, cold: bool) -> dict[str, Any]:
    from bayes_tactile.rundir import load_run
    from bayes_tactile.workflows.compare import core as compare
    from bayes_tactile.workflows.compare.compute import run_draws, subsample_draws
    from bayes_tactile.workflows.compare.metrics import design_metrics

    with tempfile.TemporaryDirectory() as d:
        work = Path(d)
        run_dir, fit_s = calibrated_run(work)
        # The comparison file as shipped, pointed at that posterior.
        text = COMPARE_FILE.read_text(encoding="utf-8")
        assert text.count('run = "paper-table1"') == 1
        config_file = work / "compare-gaps.toml"
        config_file.write_text(text.replace('run = "paper-table1"', f"run = {str(run_dir)!r}"))
        cfg = compare.load_compare_config(config_file)
        assert cfg.mode == "transfer" and len(cfg.designs) == 3

        def core():
            return compare.compute_comparison(cfg)

        def read():
            draws = run_draws(load_run(cfg.calibration_run))
            return subsample_draws(draws, cfg.draws, np.random.default_rng(cfg.seed))

        draws = read()
        no_sweep = dataclasses.replace(cfg, sweep_field=None, sweep_values=())

        def three_designs():
            return [design_metrics(draws, s.design, cfg.metrics, s.label) for s in cfg.designs]

        def whole():
            return compare.compare(cfg, out=work / "out", force=True)

        out: dict[str, Any] = {
            "config": str(COMPARE_FILE.relative_to(ROOT)),
            "posterior": str(run_dir) if fit_s is None else "fitted for the benchmark",
            "fit_s": fit_s,
            "draws": int(next(iter(draws.values())).size),
            "designs": len(cfg.designs),
            "sweep_values": len(cfg.sweep_values),
            "compute_comparison_s": spread(time_call(core, number=1, repeats=repeats)),
            "compute_comparison_without_sweep_s": spread(
                time_call(lambda: compare.compute_comparison(no_sweep), number=1, repeats=repeats)
            ),
            "read_posterior_s": spread(time_call(read, number=1, repeats=repeats)),
            "metrics_three_designs_s": spread(time_call(three_designs, number=1, repeats=repeats)),
            "compare_in_process_s": spread(time_call(whole, number=1, repeats=repeats)),
        }
        if cold:
            # `bayes-tactile compare` from a fresh interpreter, timed from outside:
            # start-up, imports (ArviZ, matplotlib), report and figures included.
            command = [sys.executable, "-m", "bayes_tactile.cli.app", "compare", str(config_file)]
            command += ["--out", str(work / "cold"), "--force"]
            colds = []
            for _ in range(max(1, repeats // 2)):
                with stopwatch() as t:
                    subprocess.run(command, check=True, capture_output=True)
                colds.append(t["wall"])
            out["compare_command_cold_s"] = spread(colds)
    return out
