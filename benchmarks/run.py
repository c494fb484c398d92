"""Benchmarks with targets: ``python -m benchmarks.run`` (``make bench``).

Measured in one run, side by side, each figure the median of several repeats with
its spread (min-max):

a. log-posterior throughput (walker-evaluations per second) at 32, 64 and 256
   walkers, against a naive reference written the way a typical user would: a scalar
   ``log_prob(theta)`` per walker that recomputes the forward model
   (``model.contact_force``, ``model.capacitance_change``) and ``scipy.stats``
   densities at every call. Target: >= 100x at 64 walkers. Then (a2) the sampler's
   time per step outside the log-posterior, 4 ensembles x 32 walkers, beside the
   log-posterior's and that of emcee's random draws alone. Target: < 100 us.
b. time to a converged posterior for ``runs/paper-table1.toml``, from the call of
   ``bayes_tactile.workflows.run.run`` until ``summary.json`` is written, and the minimum
   bulk ESS per second over mu0, q and gamma; the same for emcee driven naively
   (scalar log_prob, one ensemble, default stretch move, a fixed long chain, ESS
   from ArviZ). Targets: < 10 s; >= 20x the ESS per second.
c. checkpoint cost: ``run_ensembles`` with and without its HDF5 checkpoint.
   Target: < 5 %.
d. predictive bands: 4,000 draws x 500 force-grid points with
   ``predict.dC_bands_at_fixed_force``. Target: < 0.5 s.
   Design comparison (section ``compare``): ``runs/compare-gaps.toml`` (transfer mode,
   three gaps and an eight-value sweep, 4,000 draws) on the posterior of
   ``runs/paper-table1.toml`` (``runs/paper-table1/`` if present, else one fitted
   first, untimed): ``compare.compute_comparison`` (read the posterior, the metrics,
   the summary; no files) and its parts, then the whole ``compare`` with its report
   and figures, in this process and as ``bayes-tactile compare`` from a fresh
   interpreter. Target: < 2 s for the comparison over three designs.
e. scaling: log-posterior time against the number of data points (5 to 5,000) and
   walkers; the cost per walker and data point must stay flat.
f. sampler options on the paper data: walkers x moves (de-snooker, stretch), each
   run with several seeds: steps to convergence, tau, ESS and ESS per second.
g. campaigns and SBC (section ``campaign``): ``runs/sbc-default.toml`` with a few
   replicates (``--campaign-replicates``, 24) run from nothing on one and on two
   local workers: replicates per minute and the speed-up; then the full SBC
   (``--sbc-replicates``, 200) on one worker and on two. Targets: the
   200-replicate SBC on two workers under 3 minutes, and two workers at least 1.9x
   one (judged on the full SBC's whole call when it runs).
h. stopping rules (section ``stopping``): the paper's data and five SBC datasets,
   each sampled for 12,000 steps with the stopping rule off; the step at which the
   50-tau length holds, and at which the 1% tau-stability rule fires judged on each
   ensemble's tau (0.1.0) and on the pooled tau (default), replayed on the same chain.
i. batch predictions (section ``predict``): ``rundir.readout.forces_from_capacitances``
   of 1,000 readings on a loaded paper run against the grid method
   (``predict.core.predict_force_from_dC``, per reading), and one reading of
   ``bayes-tactile predict RUN_DIR --dC 3`` from a fresh process. Targets: < 2 s; < 3 s.
j. measurement planning (section ``plan``): ``runs/plan-next.toml``, 20 candidate
   depths and a budget of 8 readings on the paper's posterior. Target: < 30 s.
k. the whole run against data points (section ``runscale``): ``bayes-tactile run`` on
   synthetic data of the paper's sensor at 5, 50 and 500 points, fresh interpreter,
   CPU time, and in this process split into sampling, conversion, write and summary
   with the size of ``posterior.nc``. Target: 500 points <= 1.5x five points.
l. peers (section ``peers``, ``benchmarks/peers.py``): time-to-quality (min bulk ESS
   >= 400 over the data-informed parameters, R-hat < 1.01) from a fresh process of
   ``bayes-tactile run`` against NumPyro and PyMC NUTS on the same posterior (log
   densities checked equal), on the paper data and 50 and 500 synthetic points.
   "peer not installed" without the ``bench`` extra. Target: >= 5x each.
m. fresh processes (section ``startup``, ``benchmarks/startup.py``): ``bayes-tactile
   --help``, ``bayes-tactile fit`` and ``bayes-tactile run runs/paper-table1.toml``,
   each in a new interpreter, wall and CPU, and where the run's time goes
   (``benchmarks/phases.py``). Targets: < 0.5 s, < 0.5 s, < 1.5 s.
n. finite-element reference (section ``fe``, ``benchmarks/fe.py``): one bonded-punch
   solve of the paper's sensor to 150 um on the model-check's mesh, and the three-mesh
   study. Target: <= 10 s. "fe extra not installed" without scikit-fem.
o. baselines (section ``baseline``, ``benchmarks/baseline.py``): a run of absolute C
   with three baselines C0 (each a parameter, integrated out) against the same data
   given as dC, CPU time of the whole run in this process and the log-posterior per
   call. Target: <= 1.5x.
p. the report (section ``report``, ``benchmarks/report_time.py``): ``bayes-tactile
   report`` of the paper run and of a 500-point run, fresh interpreter, this tree and
   the commit before the report's redesign in the same session, with the CPU of each
   report section. Target: the paper run's report <= 5 s.
q. this checkout against others (``python -m benchmarks.versions --other
   NAME=PATH``, not run by this driver: it needs the other checkouts): the paper run
   from a fresh interpreter, and the warm-process time to quality (min bulk ESS per
   CPU second) on the paper data and 50 and 500 points. Targets: fresh < 3 s; warm
   >= 0.75x the last release at each size.

One module per section (``benchmarks/<section>.py``, its ``bench_<section>``), the
shared helpers in ``benchmarks/common.py`` and the text report in
``benchmarks/reporting.py``; this module is the driver.

Wall-clock and CPU time are both reported for the long runs: on a shared machine
the CPU time of this process is the steadier figure.
"""

from __future__ import annotations

import argparse
import dataclasses
import json
import os
import sys
import time
from pathlib import Path
from typing import Any

import numpy as np

from benchmarks.bands import bench_bands
from benchmarks.baseline import bench_baseline
from benchmarks.campaign import bench_campaign
from benchmarks.checkpoint import bench_checkpoint
from benchmarks.common import host_speed, machine
from benchmarks.compare import bench_compare
from benchmarks.converged import bench_converged
from benchmarks.fe import bench_fe
from benchmarks.options import bench_options
from benchmarks.peers import SIZES as PEER_SIZES
from benchmarks.peers import bench_peers
from benchmarks.plan import bench_plan
from benchmarks.predict import bench_predict
from benchmarks.report_time import bench_report_time
from benchmarks.reporting import report
from benchmarks.runscale import bench_runscale
from benchmarks.scaling import bench_scaling
from benchmarks.startup import bench_startup
from benchmarks.stopping import bench_stopping
from benchmarks.throughput import bench_throughput

SECTIONS = (
    "throughput",
    "converged",
    "checkpoint",
    "bands",
    "compare",
    "scaling",
    "options",
    "campaign",
    "stopping",
    "predict",
    "plan",
    "runscale",
    "report",
    "peers",
    "startup",
    "fe",
    "baseline",
)


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(
        prog="python -m benchmarks.run", description=__doc__.splitlines()[0]
    )
    parser.add_argument("--repeats", type=int, default=5, help="repeats per figure (default 5)")
    parser.add_argument(
        "--only", default=",".join(SECTIONS), help=f"comma-separated subset of {SECTIONS}"
    )
    parser.add_argument(
        "--naive-steps", type=int, default=3000, help="steps of the naive emcee chain (0: skip)"
    )
    parser.add_argument("--no-cold", action="store_true", help="skip the fresh-interpreter timings")
    parser.add_argument("--seeds", type=int, default=3, help="seeds per sampler option (default 3)")
    parser.add_argument(
        "--campaign-replicates",
        type=int,
        default=24,
        help="SBC replicates per one- and two-worker timing (default 24)",
    )
    parser.add_argument(
        "--sbc-replicates",
        type=int,
        default=200,
        help="replicates of the full SBC timing on two workers (default 200; 0: skip)",
    )
    parser.add_argument(
        "--stopping-datasets",
        type=int,
        default=5,
        help="SBC datasets (besides the paper's) for the stopping-rule section (default 5)",
    )
    parser.add_argument(
        "--peer-sizes",
        default=",".join(str(s) for s in PEER_SIZES),
        help="data sizes of the peers section: 'paper' and/or numbers of points",
    )
    parser.add_argument(
        "--peer-rounds", type=int, default=3, help="timed rounds per size in the peers section"
    )
    parser.add_argument("--json", type=Path, help="also write the results as JSON here")
    args = parser.parse_args(argv)
    only = [s.strip() for s in args.only.split(",") if s.strip()]
    unknown = sorted(set(only) - set(SECTIONS))
    if unknown:
        parser.error(f"unknown section(s) {unknown}; allowed: {list(SECTIONS)}")
    r = max(3, args.repeats)
    results: dict[str, Any] = {"machine": machine(), "repeats": r}
    runners = {
        "throughput": lambda: bench_throughput(r),
        "converged": lambda: bench_converged(r, args.naive_steps, not args.no_cold),
        "checkpoint": lambda: bench_checkpoint(r),
        "bands": lambda: bench_bands(r),
        "compare": lambda: bench_compare(r, not args.no_cold),
        "scaling": lambda: bench_scaling(r),
        "options": lambda: bench_options(args.seeds),
        "stopping": lambda: bench_stopping(args.stopping_datasets, 12_000),
        "predict": lambda: bench_predict(r, not args.no_cold),
        "plan": lambda: bench_plan(min(r, 3)),
        "runscale": lambda: bench_runscale(min(r, 3)),
        "report": lambda: bench_report_time(min(r, 3)),
        "peers": lambda: bench_peers(args.peer_rounds, _peer_sizes(args.peer_sizes)),
        "startup": lambda: bench_startup(r),
        "fe": lambda: bench_fe(r),
        "baseline": lambda: bench_baseline(min(r, 3)),
        "campaign": lambda: bench_campaign(
            min(r, 3), args.campaign_replicates, args.sbc_replicates
        ),
    }
    for name in SECTIONS:
        if name in only:
            t = time.perf_counter()
            results[name] = runners[name]()
            print(f"[{name} done in {time.perf_counter() - t:.0f} s]", file=sys.stderr, flush=True)
            if args.json:  # partial results survive a failure in a later section
                args.json.write_text(json.dumps(results, indent=1, default=_jsonable))
    results["load_average_end"] = os.getloadavg()
    results["host_speed_end"] = host_speed()
    print(report(results))
    if args.json:
        args.json.write_text(json.dumps(results, indent=1, default=_jsonable))
    return 0


def _peer_sizes(text: str) -> tuple:
    return tuple(s if s == "paper" else int(s) for s in (t.strip() for t in text.split(",")) if s)


def _jsonable(value: Any) -> Any:
    if isinstance(value, (np.integer, np.floating)):
        return value.item()
    if dataclasses.is_dataclass(value):
        return dataclasses.asdict(value)
    return str(value)


if __name__ == "__main__":
    raise SystemExit(main())
