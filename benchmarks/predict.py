"""i. Batch predictions: the force behind 1,000 readings, against the grid method.

On a calibrated run of runs/paper-table1.toml (``runs/paper-table1/`` if present,
else fitted first in a temporary folder, untimed):

* ``load_run`` of the run directory;
* ``bayes_tactile.rundir.readout.forces_from_capacitances`` of 1,000 readings on
  the loaded run (``bayes_tactile.predict.batch.ForceReadout`` inside; its set-up
  timed alone too). Target: < 2 s;
* the grid method, ``bayes_tactile.predict.core.predict_force_from_dC`` (what
  ``force_from_capacitance`` and a per-reading loop use), on a few of the same
  readings: its time per reading, the time it would take for the 1,000, and the
  ratio; the medians of both methods at those readings, as a check that they agree;
* the batch's Monte Carlo error: the effective sample sizes of the readings and the
  standard error of a median they imply (``1.2533 sd / sqrt(ESS)``, ``sd`` from the
  90% interval), relative to the median;
* one reading from a fresh process, ``bayes-tactile predict RUN_DIR --dC 3``
  (start-up, imports, loading the run). Target: < 3 s.

Each target is judged on wall and on CPU time; the machine is shared, so the load
averages before and after the section are recorded with it.
"""

from __future__ import annotations

import collections
import os
import subprocess
import sys
import tempfile
from pathlib import Path
from typing import Any

import numpy as np

from benchmarks.common import calibrated_run, spread, stopwatch, time_call

Timings = tuple[list[float], list[float]]

#: Readings of the batch, and their range: C0 - C in fF, inside the 1.4-4.7 fF of
#: Table 1's data, so every reading is within the calibrated depths.
READINGS = 1000
LOW_FF, HIGH_FF = 1.5, 4.5
#: Readings the grid method is timed on (about a second each at 6,500 draws).
GRID_READINGS = 3
#: Targets, seconds.
BATCH_TARGET_S = 2.0
COLD_TARGET_S = 3.0


def _timed(fn: Any, repeats: int) -> Timings:
    """Wall and CPU seconds of each of ``repeats`` calls of ``fn`` (already warmed up).

    On a shared machine the CPU time of this process is the steadier figure.
    """
    walls, cpus = [], []
    for _ in range(repeats):
        with stopwatch() as t:
            fn()
        walls.append(t["wall"])
        cpus.append(t["cpu"])
    return walls, cpus


def _grid_method(run: Any, values: list[float], repeats: int) -> dict[str, Any]:
    """Wall and CPU seconds per reading of ``predict_force_from_dC``, its medians (N)."""
    from bayes_tactile.predict.core import predict_force_from_dC
    from bayes_tactile.rundir.readout import reading_to_si

    draws = run.draws()
    medians: list[float] = []

    def grid() -> None:
        medians.clear()
        rng = np.random.default_rng(1)
        for value in values:
            p = predict_force_from_dC(draws, run.design, reading_to_si(value), rng, run.likelihood)
            medians.append(p.median)

    walls, cpus = _timed(grid, repeats)  # the batch before it did the imports
    return {
        "per_reading_s": [t / len(values) for t in walls],
        "per_reading_cpu_s": [t / len(values) for t in cpus],
        "medians": list(medians),
    }


def _cold(run_dir: Path, repeats: int) -> Timings:
    """Wall and CPU seconds of ``bayes-tactile predict RUN_DIR --dC 3`` in a fresh interpreter."""
    command = [sys.executable, "-m", "bayes_tactile.cli", "predict", str(run_dir), "--dC", "3"]
    walls, cpus = [], []
    for _ in range(repeats):
        before = os.times()
        with stopwatch() as t:
            done = subprocess.run(command, check=True, capture_output=True, text=True)
        after = os.times()
        assert done.stdout.strip(), done.stderr
        walls.append(t["wall"])
        cpus.append(
            after.children_user
            - before.children_user
            + after.children_system
            - before.children_system
        )
    return walls, cpus


def bench_predict(repeats: int, cold: bool) -> dict[str, Any]:
    """The batch read-out against the grid method, in the same run; see the module docstring."""
    from bayes_tactile.predict.batch import ForceReadout
    from bayes_tactile.rundir.read import load_run
    from bayes_tactile.rundir.readout import forces_from_capacitances

    load_before = os.getloadavg()
    with tempfile.TemporaryDirectory() as d:
        run_dir, fit_s = calibrated_run(Path(d))
        load_s = time_call(lambda: load_run(run_dir), number=1, repeats=repeats)
        run = load_run(run_dir)
        draws = run.draws()
        values = [float(v) for v in np.linspace(LOW_FF, HIGH_FF, READINGS)]

        def batch() -> Any:  # a pandas.DataFrame, one row per reading
            return forces_from_capacitances(run, values)

        def setup() -> ForceReadout:
            return ForceReadout(draws, run.design, run.likelihood, np.random.default_rng(0))

        rows = batch().to_dict("records")
        refused = [row for row in rows if row["status"] != "ok"]
        assert not refused, refused[0]
        batch_s, batch_cpu = _timed(batch, repeats)  # after the warm-up call above
        setup_s = time_call(setup, number=1, repeats=repeats)
        # The grid method on readings spread over the same range (its cost hardly
        # depends on the reading), medians compared with the batch's at the same values.
        picks = np.linspace(0, READINGS - 1, GRID_READINGS).round().astype(int)
        grid = _grid_method(run, [values[i] for i in picks], repeats)
        batch_medians = np.array([rows[i]["median"] for i in picks])
        grid_medians = np.array(grid["medians"])
        ratio = [READINGS * g / b for g, b in zip(grid["per_reading_s"], batch_s, strict=True)]
        out: dict[str, Any] = {
            "posterior": str(run_dir) if fit_s is None else "fitted for the benchmark",
            "fit_s": fit_s,
            "draws": int(next(iter(draws.values())).size),
            "readings": READINGS,
            "readings_fF": [LOW_FF, HIGH_FF],
            "load_run_s": spread(load_s),
            "batch_s": spread(batch_s),
            "batch_cpu_s": spread(batch_cpu),
            "batch_target_s": BATCH_TARGET_S,
            "force_readout_setup_s": spread(setup_s),
            "batch_methods": dict(collections.Counter(row["method"] for row in rows)),
            "grid_readings": GRID_READINGS,
            "grid_per_reading_s": spread(grid["per_reading_s"]),
            "grid_per_reading_cpu_s": spread(grid["per_reading_cpu_s"]),
            "grid_for_all_readings_s": spread([READINGS * g for g in grid["per_reading_s"]]),
            "ratio_grid_over_batch": spread(ratio),
            "ratio_grid_over_batch_cpu": spread(
                [
                    READINGS * g / b
                    for g, b in zip(grid["per_reading_cpu_s"], batch_cpu, strict=True)
                ]
            ),
            "median_max_rel_difference": float(
                np.max(np.abs(batch_medians - grid_medians) / np.abs(grid_medians))
            ),
            **_monte_carlo_error(rows),
        }
        if cold:
            walls, cpus = _cold(run_dir, repeats)
            out["cold_command_s"] = spread(walls)
            out["cold_command_cpu_s"] = spread(cpus)
            out["cold_target_s"] = COLD_TARGET_S
    out["load_average"] = [list(load_before), list(os.getloadavg())]
    return out


def _monte_carlo_error(rows: list[dict[str, Any]]) -> dict[str, Any]:
    """Effective sample sizes of the importance rows and the median's standard error.

    The standard error of a median from ``n`` effective samples of a near-normal
    predictive is ``1.2533 sd / sqrt(n)``, ``sd`` = the 90% interval's width / 3.29.
    """
    used = [row for row in rows if row["method"] == "importance"]
    if not used:
        return {}
    ess = np.array([row["ess"] for row in used])
    sd = np.array([(row["upper"] - row["lower"]) / 3.29 for row in used])
    relative = 1.2533 * sd / np.sqrt(ess) / np.array([row["median"] for row in used])
    return {
        "batch_ess": spread(ess.tolist()),
        "batch_median_se_relative": spread(relative.tolist()),
    }
