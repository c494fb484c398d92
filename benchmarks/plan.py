"""Section ``plan``: the next measurements for the paper's sensor (``runs/plan-next.toml``).

20 candidate depths and a budget of 8 readings on the paper's posterior: the whole
``plan`` (greedy nested-Monte-Carlo EIG, tables, figure, page), timed in this process;
wall and CPU seconds (the CPU time covers every thread). Target: < 30 s.
"""

from __future__ import annotations

import tempfile
from pathlib import Path
from typing import Any

from benchmarks.common import ROOT, calibrated_run, fmt, spread, stopwatch

PLAN_FILE = ROOT / "runs" / "plan-next.toml"


def bench_plan(repeats: int) -> dict[str, Any]:
    from bayes_tactile.workflows.plan.core import plan

    with tempfile.TemporaryDirectory() as d:
        work = Path(d)
        run_dir, fit_s = calibrated_run(work)
        text = PLAN_FILE.read_text(encoding="utf-8")
        assert text.count('run = "paper-table1"') == 1
        config_file = work / "plan-next.toml"
        config_file.write_text(text.replace('run = "paper-table1"', f"run = {str(run_dir)!r}"))
        walls, cpus, last = [], [], None
        for _ in range(repeats):
            with stopwatch() as t:
                last = plan(config_file, out=work / "out", force=True)
            walls.append(t["wall"])
            cpus.append(t["cpu"])
        s = last.summary
        return {
            "config": str(PLAN_FILE.relative_to(ROOT)),
            "candidates": len(s["candidates_um"]),
            "readings": s["readings"],
            "outer": s["monte_carlo"]["outer"],
            "inner": s["monte_carlo"]["inner"],
            "threads": s["monte_carlo"]["threads"],
            "plan_um": s["plan"]["order_um"],
            "eig": s["plan"]["eig"],
            "eig_se": s["plan"]["se"],
            "fit_s": fit_s,
            "plan_wall_s": spread(walls),
            "plan_cpu_s": spread(cpus),
        }


def plan_lines(r: dict[str, Any]) -> list[str]:
    """The section's lines of the Markdown report."""
    return [
        f"## j. measurement plan ({r['config']})",
        "",
        f"{r['candidates']} candidate depths, {r['readings']} readings, N = {r['outer']}, "
        f"M = {r['inner']}, {r['threads']} threads: plan EIG {r['eig']:.3f} +/- "
        f"{r['eig_se']:.3f} nats at {', '.join(f'{u:g}' for u in r['plan_um'])} um",
        f"plan() wall: {fmt(r['plan_wall_s'], ' s')} (target < 30 s); "
        f"CPU: {fmt(r['plan_cpu_s'], ' s')}",
        "",
    ]
