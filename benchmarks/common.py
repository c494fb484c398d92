"""What every benchmark section shares: measuring, the machine, the paper problem.

``spread`` and ``fmt`` give and print the median of repeats with its min-max spread;
``paper_problem`` is runs/paper-table1.toml as a log-posterior, and
``naive_log_prob_factory`` the per-walker reference of sections a and b.
"""

from __future__ import annotations

import contextlib
import os
import platform
import statistics
import subprocess
import time
from collections.abc import Callable
from importlib import metadata
from pathlib import Path
from typing import Any

import numpy as np

ROOT = Path(__file__).resolve().parent.parent
RUN_FILE = ROOT / "runs" / "paper-table1.toml"
SBC_FILE = ROOT / "runs" / "sbc-default.toml"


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


def host_speed(repeats: int = 5) -> dict[str, float]:
    """Time a fixed workload: the host's own speed, to tell a change of code from the host's.

    The shared hosts these benchmarks run on drift by up to 2x within hours with the
    same code. Two figures, each the median of ``repeats``: a pure-Python loop of
    1,000,000 additions (ms), and one small numpy operation (a 5 x 5 slice times a
    scalar plus a scalar, us): the interpreter and numpy's dispatch, which set most
    of a short run's time.
    """
    loops, ops = [], []
    x = np.ones((200, 200))
    for _ in range(repeats):
        t = time.perf_counter()
        total = 0
        for i in range(1_000_000):
            total += i
        loops.append(1e3 * (time.perf_counter() - t))
        t = time.perf_counter()
        for _ in range(10_000):
            x[:5, :5] * 2.0 + 1.0
        ops.append(1e6 * (time.perf_counter() - t) / 20_000)
    return {"python_loop_ms": float(np.median(loops)), "numpy_op_us": float(np.median(ops))}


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
        "host_speed": host_speed(),
        "versions": versions,
    }


# -- the paper problem ---------------------------------------------------------------


def paper_problem():
    """(run config, LogPosterior) of runs/paper-table1.toml."""
    from bayes_tactile.data.csv_reader import load_dataset
    from bayes_tactile.inference.posterior import LogPosterior
    from bayes_tactile.inference.priors.files import load_prior
    from bayes_tactile.workflows.config import load_run_config

    cfg = load_run_config(RUN_FILE, overrides={"progress": False})
    log_posterior = LogPosterior(
        load_dataset(cfg.dataset), cfg.design, load_prior(cfg.prior), cfg.likelihood
    )
    return cfg, log_posterior


def synthetic_arrays(design, n: int, rng: np.random.Generator):
    """Synthetic data of the paper's sensor: ``(U, F, dC)``, SI, ``n`` points.

    U evenly from 10 to 400 um; F from mu0 = 220 kPa (eq. 10) and dC = C - C0 from
    q = 0.25, gamma = -0.27 (eq. 12), each with 2 % relative Gaussian noise.
    """
    from bayes_tactile.physics import model

    U = np.linspace(10e-6, 400e-6, n)
    F = model.contact_force(U, 2.2e5, design) * (1 + 0.02 * rng.standard_normal(n))
    dC = model.capacitance_change(U, 0.25, -0.27, design) * (1 + 0.02 * rng.standard_normal(n))
    return U, F, dC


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


def min_ess(summary: dict[str, Any]) -> float:
    """Least bulk ESS of mu0, q and gamma in a run's summary."""
    return min(summary["parameters"][n]["ess_bulk"] for n in ("mu0", "q", "gamma"))


def calibrated_run(workdir: Path) -> tuple[Path, float | None]:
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
