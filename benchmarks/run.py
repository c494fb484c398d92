"""Benchmarks with targets: ``python -m benchmarks.run`` (``make bench``).

Measured in one run, side by side, each figure the median of several repeats with
its spread (min-max):

a. log-posterior throughput (walker-evaluations per second) at 32, 64 and 256
   walkers, against a naive reference written the way a typical user would: a scalar
   ``log_prob(theta)`` per walker that recomputes the forward model
   (``model.contact_force``, ``model.capacitance_change``) and ``scipy.stats``
   densities at every call. Target: >= 100x at 64 walkers.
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
   local workers: replicates per minute and the speed-up (target >= 1.8); then the
   full SBC (``--sbc-replicates``, 200) once on two workers. Target: < 10 minutes.
h. stopping rules (section ``stopping``): the paper's data and five SBC datasets,
   each sampled for 12,000 steps with the stopping rule off; the step at which the
   50-tau length holds, and at which the 1% tau-stability rule fires judged on each
   ensemble's tau (0.1.0) and on the pooled tau (default), replayed on the same chain.
i. measurement planning (section ``plan``): ``runs/plan-next.toml``, 20 candidate
   depths and a budget of 8 readings on the paper's posterior, the whole ``plan``
   with its report. Target: < 30 s on two cores.

Wall-clock and CPU time are both reported for the long runs: on a shared machine
the CPU time of this process is the steadier figure.
"""

from __future__ import annotations

import argparse
import contextlib
import dataclasses
import json
import math
import os
import platform
import statistics
import subprocess
import sys
import tempfile
import time
from collections.abc import Callable
from importlib import metadata
from pathlib import Path
from typing import Any

import numpy as np

ROOT = Path(__file__).resolve().parent.parent
RUN_FILE = ROOT / "runs" / "paper-table1.toml"


# -- measurement helpers --------------------------------------------------------------


def spread(values: list[float]) -> dict[str, Any]:
    """Median, min, max and the number of repeats."""
    return {
        "median": statistics.median(values),
        "min": min(values),
        "max": max(values),
        "n": len(values),
    }


def fmt(s: dict[str, Any], unit: str = "", digits: int = 3) -> str:
    return (
        f"{s['median']:.{digits}g}{unit} [{s['min']:.{digits}g}-{s['max']:.{digits}g}, n={s['n']}]"
    )


def time_call(fn: Callable[[], Any], *, number: int, repeats: int) -> list[float]:
    """Seconds per call of ``fn`` for each of ``repeats`` batches of ``number`` calls."""
    fn()
    out = []
    for _ in range(repeats):
        t = time.perf_counter()
        for _ in range(number):
            fn()
        out.append((time.perf_counter() - t) / number)
    return out


@contextlib.contextmanager
def stopwatch():
    """Wall and CPU seconds of the block, in a dict filled on exit."""
    result: dict[str, float] = {}
    wall, cpu = time.perf_counter(), time.process_time()
    try:
        yield result
    finally:
        result["wall"] = time.perf_counter() - wall
        result["cpu"] = time.process_time() - cpu


def machine() -> dict[str, Any]:
    def run(cmd: list[str]) -> str:
        try:
            return subprocess.run(cmd, capture_output=True, text=True, check=False).stdout.strip()
        except OSError:
            return ""

    versions = {"python": platform.python_version()}
    for name in ("numpy", "scipy", "emcee", "arviz", "h5py"):
        try:
            versions[name] = metadata.version(name)
        except metadata.PackageNotFoundError:
            versions[name] = "not installed"
    return {
        "nproc": run(["nproc"]),
        "lscpu": "\n".join(run(["lscpu"]).splitlines()[:10]),
        "load_average": os.getloadavg(),
        "versions": versions,
    }


# -- the paper problem ---------------------------------------------------------------


def paper_problem():
    """(run config, LogPosterior) of runs/paper-table1.toml."""
    from bayes_tactile.data.dataset import load_dataset
    from bayes_tactile.inference.posterior import LogPosterior
    from bayes_tactile.inference.priors import load_prior
    from bayes_tactile.workflows.config import load_run_config

    cfg = load_run_config(RUN_FILE, overrides={"progress": False})
    log_posterior = LogPosterior(
        load_dataset(cfg.dataset), cfg.design, load_prior(cfg.prior), cfg.likelihood
    )
    return cfg, log_posterior


def naive_log_prob_factory(dataset, design, prior_file: str = "weakly-informative"):
    """The log-posterior as a typical user writes it: one walker per call.

    The parameters are those the package samples, u = (C1, C2, log q, gamma,
    log sigma_F, log sigma_dC); the prior is the weakly-informative file written
    out with scipy.stats; the force likelihood is Student-t (nu = 4), the capacitance
    one Gaussian; the forward model is recomputed at every call.
    """
    from scipy import stats

    from bayes_tactile.physics import model

    assert prior_file == "weakly-informative"
    U, F_obs, dC_obs = dataset.U, dataset.F, dataset.dC

    def log_prob(u):
        C1, C2, log_q, gamma, log_sigma_F, log_sigma_dC = u
        q, sigma_F, sigma_dC = np.exp(log_q), np.exp(log_sigma_F), np.exp(log_sigma_dC)
        if not C1 - C2 > 0:
            return -np.inf
        lp = (
            stats.norm.logpdf(C1, 0.0, 1e6)
            + stats.norm.logpdf(C2, 0.0, 1e6)
            + stats.lognorm.logpdf(q, 1.5, scale=1.0)
            + stats.norm.logpdf(gamma, 0.0, 1.0)
            + stats.halfnorm.logpdf(sigma_F, scale=0.5)
            + stats.halfnorm.logpdf(sigma_dC, scale=0.5e-15)
            + log_q
            + log_sigma_F
            + log_sigma_dC  # Jacobian of the log transform
        )
        if not np.isfinite(lp):
            return -np.inf
        F = model.contact_force(U, C1 - C2, design)
        dC = model.capacitance_change(U, q, gamma, design)
        ll = stats.t.logpdf(F_obs, 4.0, loc=F, scale=sigma_F).sum()
        ll += stats.norm.logpdf(dC_obs, loc=dC, scale=sigma_dC).sum()
        return lp + ll if np.isfinite(ll) else -np.inf

    return log_prob


# -- a. throughput --------------------------------------------------------------------


def bench_throughput(repeats: int) -> dict[str, Any]:
    cfg, lp = paper_problem()
    naive = naive_log_prob_factory(lp.dataset, lp.design)
    rng = np.random.default_rng(1)
    draws = lp.to_sampler(lp.pack(lp.prior.sample(rng, 256)))
    # Near the posterior, where a sampler spends its time (prior draws are mostly
    # rejected by the force data, which would flatter neither implementation).
    centre = np.array([1.4e5, -0.8e5, math.log(0.25), -0.27, math.log(0.3), math.log(0.2e-15)])
    near = centre + rng.normal(size=(256, lp.ndim)) * np.array([2e3, 2e3, 0.05, 0.02, 0.3, 0.3])
    ours_values = lp(near)
    naive_values = np.array([naive(row) for row in near])
    agree = float(
        np.max(np.abs(ours_values - naive_values) / np.maximum(1.0, np.abs(naive_values)))
    )
    out: dict[str, Any] = {"agreement_max_rel": agree, "walkers": {}}
    for walkers in (32, 64, 256):
        u = near[:walkers]
        ours = time_call(lambda u=u: lp(u), number=max(200, 20000 // walkers), repeats=repeats)
        reference = time_call(lambda u=u: [naive(row) for row in u], number=3, repeats=repeats)
        ours_rate = [walkers / t for t in ours]
        naive_rate = [walkers / t for t in reference]
        out["walkers"][walkers] = {
            "ours_per_call_s": spread(ours),
            "naive_per_call_s": spread(reference),
            "ours_walker_evals_per_s": spread(ours_rate),
            "naive_walker_evals_per_s": spread(naive_rate),
            "speedup": spread([n / o for n, o in zip(reference, ours, strict=True)]),
        }
    out["prior_draws_per_call_s_64"] = spread(
        time_call(lambda: lp(draws[:64]), number=500, repeats=repeats)
    )
    return out


# -- b. time to a converged posterior ---------------------------------------------------


def _min_ess(summary: dict[str, Any]) -> float:
    return min(summary["parameters"][n]["ess_bulk"] for n in ("mu0", "q", "gamma"))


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
        ess.append(_min_ess(summary))
        ess_rate.append(_min_ess(summary) / t["wall"])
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


def bench_naive_emcee(steps: int, walkers: int = 32) -> dict[str, Any]:
    """emcee as a typical user drives it: scalar log_prob, one ensemble, stretch move."""
    import arviz as az
    import emcee

    _, lp = paper_problem()
    naive = naive_log_prob_factory(lp.dataset, lp.design)
    rng = np.random.default_rng(2)
    # A start near the paper's values (mu0 = 219.56 kPa split as eq. 18, q, gamma of
    # section 5.2), the usual "small ball around a least-squares guess".
    guess = np.array(
        [140.5e3, -79.06e3, math.log(0.2469), -0.272, math.log(0.5), math.log(0.3e-15)]
    )
    p0 = guess + 1e-3 * np.abs(guess) * rng.standard_normal((walkers, guess.size))
    s = emcee.EnsembleSampler(walkers, guess.size, naive)
    s.random_state = np.random.RandomState(3).get_state()
    with stopwatch() as t:
        s.run_mcmc(p0, steps, progress=False)
    chain = s.get_chain()  # (steps, walkers, ndim)
    burn = steps // 4
    kept = chain[burn:]
    posterior = {
        "mu0": (kept[..., 0] - kept[..., 1]).T,
        "q": np.exp(kept[..., 2]).T,
        "gamma": kept[..., 3].T,
    }
    ess = az.ess(az.from_dict(posterior=posterior), method="bulk")
    min_ess = float(min(ess[n].values for n in posterior))
    try:
        tau = float(np.max(s.get_autocorr_time(discard=burn, quiet=True)))
    except emcee.autocorr.AutocorrError:  # pragma: no cover - quiet=True warns instead
        tau = math.nan
    return {
        "steps": steps,
        "walkers": walkers,
        "wall_s": t["wall"],
        "cpu_s": t["cpu"],
        "min_ess_bulk": min_ess,
        "min_ess_per_s": min_ess / t["wall"],
        "tau_max": tau,
        "acceptance": float(np.mean(s.acceptance_fraction)),
        "steps_per_tau_max": steps / tau if tau == tau else None,
    }


# -- c. checkpoint cost ----------------------------------------------------------------


def bench_checkpoint(repeats: int) -> dict[str, Any]:
    from bayes_tactile.inference.sampler import checkpoint as sampler_checkpoint
    from bayes_tactile.inference.sampler import run_ensembles

    cfg, lp = paper_problem()
    # Time inside the checkpoint writer itself (it runs in the bookkeeping thread,
    # overlapped with sampling, so the end-to-end difference can hide it).
    writer = sampler_checkpoint.write_checkpoint
    writes: list[float] = []

    def timed_writer(*args, **kwargs):
        t = time.perf_counter()
        try:
            return writer(*args, **kwargs)
        finally:
            writes.append(time.perf_counter() - t)

    def prior_sampler(rng, n):
        return lp.to_sampler(lp.pack(lp.prior.sample(rng, n)))

    def one(with_checkpoint: bool) -> tuple[float, float]:
        with tempfile.TemporaryDirectory() as d:
            path = Path(d) / "chain.h5" if with_checkpoint else None
            with stopwatch() as t:
                run_ensembles(
                    lp, lp.sampler_names, prior_sampler, cfg.sampler,
                    mode_objective=lp.mode_objective, checkpoint=path, fingerprint="bench",
                )  # fmt: skip
        return t["wall"], t["cpu"]

    one(True)
    with_ckpt, without, with_cpu, without_cpu, write_s = [], [], [], [], []
    for _ in range(repeats):  # interleaved, so drifts in machine load hit both
        writes.clear()
        sampler_checkpoint.write_checkpoint = timed_writer
        try:
            w, c = one(True)
        finally:
            sampler_checkpoint.write_checkpoint = writer
        write_s.append(sum(writes))
        with_ckpt.append(w)
        with_cpu.append(c)
        w, c = one(False)
        without.append(w)
        without_cpu.append(c)
    overhead = [a / b - 1 for a, b in zip(with_ckpt, without, strict=True)]
    return {
        "with_checkpoint_s": spread(with_ckpt),
        "without_checkpoint_s": spread(without),
        "with_checkpoint_cpu_s": spread(with_cpu),
        "without_checkpoint_cpu_s": spread(without_cpu),
        "overhead_pairwise": spread(overhead),
        "overhead_of_medians": statistics.median(with_ckpt) / statistics.median(without) - 1,
        "writes_per_run": len(writes),
        "write_seconds_per_run": spread(write_s),
        "write_share_of_run": spread([w / t for w, t in zip(write_s, with_ckpt, strict=True)]),
    }


# -- d. predictive bands ----------------------------------------------------------------


def bench_bands(repeats: int) -> dict[str, Any]:
    from bayes_tactile.inference.likelihood import DEFAULT_LIKELIHOOD
    from bayes_tactile.predict import core as predict

    cfg, _ = paper_problem()
    rng = np.random.default_rng(4)
    n = 4000
    # Draws spread like the paper posterior (mu0 ~ 4 %, q ~ 10 %, gamma ~ 0.05).
    mu0 = 2.2e5 * (1 + 0.04 * rng.standard_normal(n))
    C2 = -0.8e5 + 1e4 * rng.standard_normal(n)
    draws = {
        "C1": mu0 + C2,
        "C2": C2,
        "q": 0.25 * np.exp(0.1 * rng.standard_normal(n)),
        "gamma": -0.27 + 0.05 * rng.standard_normal(n),
        "sigma_F": np.exp(np.log(0.3) + 0.3 * rng.standard_normal(n)),
        "sigma_dC": np.exp(np.log(0.2e-15) + 0.3 * rng.standard_normal(n)),
    }
    F_grid = np.linspace(0.2, 4.0, 500)

    def with_noise():
        return predict.dC_bands_at_fixed_force(
            draws, cfg.design, F_grid, np.random.default_rng(5), likelihood=DEFAULT_LIKELIHOOD
        )

    def mean_band():
        F, dC = predict.curves(draws, cfg.design, predict.default_U_grid(cfg.design, n=400))
        return predict.bands_at_fixed_force(F, dC, F_grid)

    wall = time_call(with_noise, number=1, repeats=repeats)  # after a warm-up call
    cpu = []
    for _ in range(repeats):  # CPU time of this process: steadier on a shared machine
        with stopwatch() as t:
            with_noise()
        cpu.append(t["cpu"])
    return {
        "draws": n,
        "force_grid": F_grid.size,
        "dC_bands_at_fixed_force_s": spread(wall),
        "dC_bands_at_fixed_force_cpu_s": spread(cpu),
        "bands_at_fixed_force_s": spread(time_call(mean_band, number=1, repeats=repeats)),
    }


# -- d. design comparison ---------------------------------------------------------------

COMPARE_FILE = ROOT / "runs" / "compare-gaps.toml"


def _calibrated_run(workdir: Path) -> tuple[Path, float | None]:
    """A finished run of runs/paper-table1.toml: its directory, and the seconds to fit it.

    ``runs/paper-table1/`` (``make run``) when it holds one, else fitted in ``workdir``.
    """
    from bayes_tactile.workflows.run import run

    existing = ROOT / "runs" / "paper-table1"
    if (existing / "summary.json").exists() and (existing / "posterior.nc").exists():
        return existing, None
    with stopwatch() as t:
        run(RUN_FILE, out=workdir / "paper-table1", progress=False)
    return workdir / "paper-table1", t["wall"]


def bench_compare(repeats: int, cold: bool) -> dict[str, Any]:
    from bayes_tactile.rundir import load_run
    from bayes_tactile.workflows.compare import core as compare
    from bayes_tactile.workflows.compare.compute import run_draws, subsample_draws
    from bayes_tactile.workflows.compare.metrics import design_metrics

    with tempfile.TemporaryDirectory() as d:
        work = Path(d)
        run_dir, fit_s = _calibrated_run(work)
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


# -- i. measurement planning ----------------------------------------------------------

PLAN_FILE = ROOT / "runs" / "plan-next.toml"


def bench_plan(repeats: int) -> dict[str, Any]:
    """``runs/plan-next.toml`` (20 candidate depths, 8 readings) on the paper's posterior.

    The whole ``plan`` (greedy nested-MC EIG, tables, figure, page), timed in this
    process; wall and CPU seconds (the CPU time covers both threads).
    """
    from bayes_tactile.workflows.plan.core import plan

    with tempfile.TemporaryDirectory() as d:
        work = Path(d)
        run_dir, fit_s = _calibrated_run(work)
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


# -- g. campaigns and SBC ---------------------------------------------------------------

SBC_FILE = ROOT / "runs" / "sbc-default.toml"


def _sbc_wall(replicates: int, workers: int, out: Path) -> dict[str, Any]:
    """One ``run_sbc`` of runs/sbc-default.toml from nothing: every replicate is fitted.

    Returns the wall time of the whole call, the span of the fits (first start to
    last end, from the members' records, 1 s resolution) and the CPU seconds of the
    worker processes.
    """
    from bayes_tactile.workflows.sbc import fit_span, run_sbc

    before = os.times()
    with stopwatch() as t:
        result = run_sbc(
            SBC_FILE,
            replicates=replicates,
            out=out,
            report_dir=out / "report",
            workers=workers,
            progress=False,
        )
    after = os.times()
    finished = sum(v for k, v in result.counts.items() if k in ("converged", "not_converged"))
    assert finished == replicates, result.counts
    _, _, span = fit_span(sorted((out / "replicates").iterdir()))
    children_cpu = (after.children_user - before.children_user) + (
        after.children_system - before.children_system
    )
    return {
        "wall_s": t["wall"],
        "fits_span_s": span,
        "workers_cpu_s": children_cpu,
        "counts": dict(result.counts),
    }


def bench_campaign(repeats: int, replicates: int, full: int) -> dict[str, Any]:
    """Replicates per minute with one and two local workers, and a full SBC.

    The same ``replicates`` SBC replicates (same seeds, so the same fits) are run from
    an empty folder with ``workers = 1`` and ``workers = 2``, interleaved. The wall
    time covers the whole ``run_sbc`` (worker start-up, every fit, the rank analysis
    and the report); the fits span covers the fits alone. ``full > 0`` then runs the
    SBC of the default configuration with ``full`` replicates once on two workers.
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
            r = _sbc_wall(full, 2, Path(d) / "full")
            out["full"] = {"replicates": full, "workers": 2, **r}
    return out


# -- h. stopping rules ---------------------------------------------------------------------


def _first_stop(chain: np.ndarray, settings: Any) -> dict[str, int | None]:
    """Steps at which each stopping rule first fires, checks every ``check_every`` steps.

    ``chain``: (ensembles, steps, walkers, ndim). ``fifty``: every ensemble longer
    than ``tau_factor`` of its own tau; ``each``: that, and every ensemble's tau of
    every parameter moved < ``tau_rtol`` since the previous check (0.1.0's rule);
    ``pooled``: that, judged on the pooled tau (the default rule).
    """
    from bayes_tactile.inference.autocorr import integrated_time_ensembles_and_pooled

    first: dict[str, int | None] = {"fifty": None, "each": None, "pooled": None}
    previous = None
    for n in range(settings.check_every, chain.shape[1] + 1, settings.check_every):
        each, pooled = integrated_time_ensembles_and_pooled(chain[:, :n])
        long_enough = bool(np.all(n > settings.tau_factor * each))
        if long_enough and first["fifty"] is None:
            first["fifty"] = n
        if previous is not None and long_enough:
            for name, now, before in (("each", each, previous[0]), ("pooled", pooled, previous[1])):
                if first[name] is None and np.all(np.abs(now - before) / now < settings.tau_rtol):
                    first[name] = n
        previous = (each, pooled)
    return first


def bench_stopping(datasets: int, steps: int) -> dict[str, Any]:
    """The stopping rules on fixed long chains: the paper's data and SBC datasets.

    Each problem is sampled for ``steps`` steps with the default settings of its run
    file (the stopping rule switched off), then every rule is replayed on the same
    chain, so the rules are compared on identical draws.
    """
    from bayes_tactile.data.dataset import load_dataset
    from bayes_tactile.inference.posterior import LogPosterior
    from bayes_tactile.inference.priors import load_prior
    from bayes_tactile.inference.sampler import run_ensembles
    from bayes_tactile.workflows.config import load_run_config
    from bayes_tactile.workflows.sbc import load_sbc_config, plan_replicates

    rows = []
    with tempfile.TemporaryDirectory() as d:
        configs = [("paper-table1", load_run_config(RUN_FILE))]
        sbc = load_sbc_config(SBC_FILE, replicates=datasets, out=Path(d) / "sbc")
        for r in plan_replicates(sbc):
            r.member.directory.mkdir(parents=True)
            for name, data in r.member.files:
                (r.member.directory / name).write_bytes(data)
            configs.append((f"SBC replicate {r.index}", r.member.config))
        for label, cfg in configs:
            dataset, prior = load_dataset(cfg.dataset), load_prior(cfg.prior)
            lp = LogPosterior(dataset, cfg.design, prior, cfg.likelihood)
            settings = dataclasses.replace(
                cfg.sampler,
                max_steps=steps,
                chunk=steps,
                check_every=steps,
                tau_factor=1e12,  # never stops: the rules are replayed afterwards
                progress=False,
            )
            with stopwatch() as t:
                result = run_ensembles(
                    lp,
                    lp.sampler_names,
                    lambda rng, n, lp=lp, prior=prior: lp.to_sampler(lp.pack(prior.sample(rng, n))),
                    settings,
                    mode_objective=lp.mode_objective,
                )
            chain = np.stack([c.chain for c in result.chains])
            row = {"problem": label, **_first_stop(chain, cfg.sampler)}
            row["ms_per_step"] = 1e3 * t["cpu"] / steps
            rows.append(row)
            print(row, file=sys.stderr, flush=True)
    summary = {}
    for name in ("fifty", "each", "pooled"):
        values = [row[name] for row in rows if row[name] is not None]
        summary[name] = spread([float(v) for v in values]) if values else None
    return {"steps": steps, "rows": rows, "summary": summary}


# -- e. scaling -----------------------------------------------------------------------------


def bench_scaling(repeats: int) -> dict[str, Any]:
    from bayes_tactile.data.dataset import dataset_from_arrays
    from bayes_tactile.inference.posterior import LogPosterior
    from bayes_tactile.inference.priors import load_prior
    from bayes_tactile.physics import model

    cfg, _ = paper_problem()
    prior = load_prior(cfg.prior)
    rng = np.random.default_rng(6)
    rows = []
    for n in (5, 50, 500, 5000):
        U = np.linspace(10e-6, 400e-6, n)
        F = model.contact_force(U, 2.2e5, cfg.design) * (1 + 0.02 * rng.standard_normal(n))
        dC = model.capacitance_change(U, 0.25, -0.27, cfg.design) * (
            1 + 0.02 * rng.standard_normal(n)
        )
        lp = LogPosterior(dataset_from_arrays(U, F, dC), cfg.design, prior, cfg.likelihood)
        centre = np.array(
            [1.4e5, -0.8e5, math.log(0.25), -0.27, math.log(0.05), math.log(0.02e-15)]
        )
        for walkers in (32, 64, 256):
            u = centre + rng.normal(size=(walkers, lp.ndim)) * np.array(
                [2e3, 2e3, 0.02, 0.01, 0.1, 0.1]
            )
            number = max(20, int(2e6 / (walkers * n + 2e4)))
            per_call = time_call(lambda u=u, lp=lp: lp(u), number=number, repeats=repeats)
            rows.append(
                {
                    "data_points": n,
                    "walkers": walkers,
                    "per_call_s": spread(per_call),
                    "ns_per_walker_point": spread([1e9 * t / (walkers * n) for t in per_call]),
                }
            )
    return {"rows": rows}


# -- f. sampler options --------------------------------------------------------------------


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
            ess.append(_min_ess(outcome.summary))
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


# -- report -------------------------------------------------------------------------------


def report(results: dict[str, Any]) -> str:
    lines = ["# bayes_tactile benchmarks", ""]
    m = results["machine"]
    lines += [
        f"nproc {m['nproc']}; load average at start {m['load_average']}",
        "```",
        m["lscpu"],
        "```",
    ]
    lines += ["versions: " + ", ".join(f"{k} {v}" for k, v in m["versions"].items()), ""]
    if "throughput" in results:
        r = results["throughput"]
        lines += ["## a. log-posterior throughput (walker-evaluations/s)", ""]
        lines += [
            f"agreement with the naive reference: max rel. difference {r['agreement_max_rel']:.2g}",
            "",
        ]
        lines += ["| walkers | ours | naive | speed-up |", "|---|---|---|---|"]
        for w, row in r["walkers"].items():
            ours, naive = row["ours_walker_evals_per_s"], row["naive_walker_evals_per_s"]
            lines.append(f"| {w} | {fmt(ours)} | {fmt(naive)} | {fmt(row['speedup'], 'x')} |")
        lines.append("")
    if "converged" in results:
        r = results["converged"]
        o = r["ours"]
        lines += ["## b. time to a converged posterior (runs/paper-table1.toml)", ""]
        lines.append(
            f"ours: wall {fmt(o['wall_s'], ' s')}, CPU {fmt(o['cpu_s'], ' s')}, steps {o['steps']}"
        )
        if "cold_process_wall_s" in o:
            lines.append(
                f"ours, fresh interpreter incl. imports: {fmt(o['cold_process_wall_s'], ' s')}"
            )
        lines.append(
            f"ours: min bulk ESS {fmt(o['min_ess_bulk'])}, ESS/s {fmt(o['min_ess_per_s'])}"
        )
        if "naive" in r:
            n = r["naive"]
            lines.append(
                f"naive emcee: {n['walkers']} walkers x {n['steps']} steps in {n['wall_s']:.1f} s, "
                f"min bulk ESS {n['min_ess_bulk']:.0f}, ESS/s {n['min_ess_per_s']:.1f}, "
                f"tau {n['tau_max']:.0f}"
            )
            lines.append(f"ESS/s ratio: {r['ess_per_s_ratio']:.1f}x")
        lines.append("")
    if "checkpoint" in results:
        r = results["checkpoint"]
        lines += ["## c. checkpoint cost", ""]
        with_, without = fmt(r["with_checkpoint_s"], " s"), fmt(r["without_checkpoint_s"], " s")
        lines.append(f"with {with_}, without {without}")
        lines += [
            f"overhead (pairwise) {fmt(r['overhead_pairwise'])}; "
            f"of medians {r['overhead_of_medians']:.3f}",
        ]
        if "write_seconds_per_run" in r:
            lines.append(
                f"{r['writes_per_run']} writes per run take "
                f"{fmt(r['write_seconds_per_run'], ' s')} = {fmt(r['write_share_of_run'])} "
                "of the run (in the bookkeeping thread)"
            )
        lines.append("")
    if "bands" in results:
        r = results["bands"]
        lines += [
            "## d. predictive bands",
            "",
            f"{r['draws']} draws x {r['force_grid']} forces, dC_bands_at_fixed_force: "
            f"{fmt(r['dC_bands_at_fixed_force_s'], ' s')}"
            + (
                f", CPU {fmt(r['dC_bands_at_fixed_force_cpu_s'], ' s')}"
                if "dC_bands_at_fixed_force_cpu_s" in r
                else ""
            ),
            "curves + bands_at_fixed_force (mean band only): "
            f"{fmt(r['bands_at_fixed_force_s'], ' s')}",
            "",
        ]
    if "compare" in results:
        r = results["compare"]
        lines += [
            f"## d. design comparison ({r['config']}, transfer)",
            "",
            f"posterior: {r['posterior']}"
            + (f" ({r['fit_s']:.1f} s)" if r["fit_s"] is not None else ""),
            f"{r['draws']} draws, {r['designs']} designs + a sweep of {r['sweep_values']}",
            f"compute_comparison: {fmt(r['compute_comparison_s'], ' s')}",
            f"compute_comparison without the sweep: "
            f"{fmt(r['compute_comparison_without_sweep_s'], ' s')}",
            f"  read + subsample the posterior: {fmt(r['read_posterior_s'], ' s')}",
            f"  design_metrics of the three designs: {fmt(r['metrics_three_designs_s'], ' s')}",
            f"compare() with report and figures: {fmt(r['compare_in_process_s'], ' s')}",
        ]
        if "compare_command_cold_s" in r:
            cold = fmt(r["compare_command_cold_s"], " s")
            lines.append(f"bayes-tactile compare, fresh interpreter: {cold}")
        lines.append("")
    if "plan" in results:
        r = results["plan"]
        lines += [
            f"## i. measurement plan ({r['config']})",
            "",
            f"{r['candidates']} candidate depths, {r['readings']} readings, N = {r['outer']}, "
            f"M = {r['inner']}, {r['threads']} threads: plan EIG {r['eig']:.3f} +/- "
            f"{r['eig_se']:.3f} nats at {', '.join(f'{u:g}' for u in r['plan_um'])} um",
            f"plan() wall: {fmt(r['plan_wall_s'], ' s')} (target < 30 s); "
            f"CPU: {fmt(r['plan_cpu_s'], ' s')}",
            "",
        ]
    if "scaling" in results:
        lines += [
            "## e. scaling",
            "",
            "| data points | walkers | per call | ns per walker x point |",
            "|---|---|---|---|",
        ]
        for row in results["scaling"]["rows"]:
            lines.append(
                f"| {row['data_points']} | {row['walkers']} | {fmt(row['per_call_s'], ' s')} "
                f"| {fmt(row['ns_per_walker_point'])} |"
            )
        lines.append("")
    if "options" in results:
        lines += [
            "## f. sampler options",
            "",
            "| moves | walkers | steps | tau max | time to summary | min ESS | ESS/s |",
            "|---|---|---|---|---|---|---|",
        ]
        for row in results["options"]["rows"]:
            cells = [row["moves"], row["walkers"], fmt(row["steps"]), fmt(row["tau_max"])]
            cells += [fmt(row["wall_s"], " s"), fmt(row["min_ess_bulk"]), fmt(row["min_ess_per_s"])]
            lines.append("| " + " | ".join(str(c) for c in cells) + " |")
        lines.append("")
    if "campaign" in results:
        r = results["campaign"]
        lines += [
            f"## g. campaigns and SBC (runs/sbc-default.toml, {r['replicates']} replicates)",
            "",
            f"one worker: {fmt(r['one_worker_s'], ' s')}, "
            f"{fmt(r['replicates_per_minute_one'])} replicates/min",
            f"two workers: {fmt(r['two_workers_s'], ' s')}, "
            f"{fmt(r['replicates_per_minute_two'])} replicates/min",
            f"speed-up of two workers over one: {fmt(r['speedup_two_over_one'], 'x')} (whole call)",
            f"fits alone: one worker {fmt(r['one_worker_fits_span_s'], ' s')}, two "
            f"{fmt(r['two_workers_fits_span_s'], ' s')}, speed-up "
            f"{fmt(r['speedup_fits_two_over_one'], 'x')}",
            f"cores one fit keeps busy (CPU s per wall s): {fmt(r['one_fit_cores_busy'])}",
        ]
        if "full" in r:
            f = r["full"]
            lines.append(
                f"full SBC, {f['replicates']} replicates on {f['workers']} workers: "
                f"{f['wall_s']:.0f} s ({f['wall_s'] / 60:.1f} min), {f['counts']}"
            )
        lines.append("")
    if "stopping" in results:
        r = results["stopping"]
        lines += [
            f"## h. stopping rules on fixed {r['steps']}-step chains",
            "",
            "| problem | 50 tau holds | + 1% rule, each ensemble (0.1.0) "
            "| + 1% rule, pooled (default) | ms per step |",
            "|---|---|---|---|---|",
        ]
        for row in r["rows"]:
            cells = [row["problem"], row["fifty"], row["each"], row["pooled"]]
            cells.append(f"{row['ms_per_step']:.2f}")
            lines.append("| " + " | ".join(str(c) for c in cells) + " |")
        s = r["summary"]

        def steps(k):
            x = s[k]
            return f"{x['median']:,.0f} [{x['min']:,.0f}-{x['max']:,.0f}]" if x else "-"

        lines.append(
            "| median [range] | "
            + " | ".join(steps(k) for k in ("fifty", "each", "pooled"))
            + " | |"
        )
        lines.append("")
    lines.append(f"load average at end {results.get('load_average_end')}")
    return "\n".join(lines)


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
    "plan",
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
        "plan": lambda: bench_plan(min(r, 3)),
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
    print(report(results))
    if args.json:
        args.json.write_text(json.dumps(results, indent=1, default=_jsonable))
    return 0


def _jsonable(value: Any) -> Any:
    if isinstance(value, (np.integer, np.floating)):
        return value.item()
    if dataclasses.is_dataclass(value):
        return dataclasses.asdict(value)
    return str(value)


if __name__ == "__main__":
    raise SystemExit(main())
