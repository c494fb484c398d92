"""f. Sampler options on the paper data: walkers x moves, several seeds each."""

from __future__ import annotations

import tempfile
from pathlib import Path
from typing import Any

from benchmarks.common import (
    RUN_FILE,
    min_ess,
    spread,
    stopwatch,
)

OPTIONS = (
    ("de-snooker", 16),
    ("de-snooker", 32),
    ("de-snooker", 64),
    ("stretch", 16),
    ("stretch", 32),
    ("stretch", 64),
    ("stretch", 128),
)


def bench_options(seeds: int) -> dict[str, Any]:
    """Each option run once per seed: the spread covers the chain, not only the clock."""
    from bayes_tactile.workflows.config import load_run_config
    from bayes_tactile.workflows.run import run

    rows = []
    for moves, walkers in OPTIONS:
        walls, ess, steps, taus, converged = [], [], [], [], []
        for seed in range(1430, 1430 + seeds):
            overrides = {"walkers": walkers, "moves": moves, "seed": seed, "progress": False}
            cfg = load_run_config(RUN_FILE, overrides=overrides)
            with tempfile.TemporaryDirectory() as d:
                with stopwatch() as t:
                    outcome = run(cfg, out=Path(d) / "run", progress=False)
            walls.append(t["wall"])
            ess.append(min_ess(outcome.summary))
            steps.append(outcome.summary["steps"])
            taus.append(outcome.summary["tau_max"])
            converged.append(outcome.summary["converged"])
        rows.append(
            {
                "moves": moves,
                "walkers": walkers,
                "seeds": seeds,
                "converged": converged,
                "steps": spread(steps),
                "tau_max": spread(taus),
                "wall_s": spread(walls),
                "min_ess_bulk": spread(ess),
                "min_ess_per_s": spread([e / w for e, w in zip(ess, walls, strict=True)]),
            }
        )
    return {"rows": rows}
