"""Is summary.json's quantile MCSE right? ``python -m benchmarks.quantile_mcse``.

Runs ``runs/paper-table1.toml`` (and, with ``--points 50``, a 50-point synthetic set
of :func:`benchmarks.runscale.write_problem`) with ``--seeds`` independent seeds
through ``bayes_tactile.workflows.run.run``, each to convergence. Each run reports,
per parameter, its 5%, 50% and 95% quantiles and the mean, each with a Monte Carlo
standard error (``quantile_mcse`` and ``mcse_mean`` of summary.json). The runs stop
at different lengths, so each estimate is standardised by its own run's MCSE:
``z = (estimate - mean over runs) / MCSE``. If the MCSE is right, ``var(z)`` is about
``1 + 1/R`` and ``var(z) / (1 + 1/R)`` lies in the 99% band of ``chi2(R - 1) / (R - 1)``
(printed). A ratio above the band means the MCSE is too small by about its square
root. ``--cache DIR`` keeps each seed's summary and post-burn-in chain, so a rerun
only analyses (and the alternative estimators below are judged on the same runs).
"""

from __future__ import annotations

import argparse
import json
import tempfile
from pathlib import Path

import numpy as np
from scipy import stats

from bayes_tactile.io.inference_data import quantile_ess_mcse
from bayes_tactile.rundir.posterior_file import QUANTILES, quantile_diagnostics
from bayes_tactile.workflows.config import load_run_config
from bayes_tactile.workflows.run import run
from benchmarks.common import RUN_FILE
from benchmarks.ess_spread import _quantity

PARAMS = ("C1", "C2", "q", "gamma", "mu0", "sigma_F", "sigma_dC")
STATS = ("q05", "q50", "q95", "mean")


def _run_file(points: int, folder: Path) -> Path:
    if points == 5:
        return RUN_FILE
    from benchmarks.runscale import write_problem

    return write_problem(folder, points)


def collect(seeds: int, first_seed: int, points: int, cache: Path) -> list[dict]:
    """Each seed's reported estimates and MCSEs, and its post-burn-in chain (cached)."""
    cache.mkdir(parents=True, exist_ok=True)
    out = []
    for seed in range(first_seed, first_seed + seeds):
        path = cache / f"{points}-{seed}.npz"
        if not path.exists():
            with tempfile.TemporaryDirectory() as d:
                cfg = load_run_config(_run_file(points, Path(d)), {"seed": seed, "progress": False})
                outcome = run(cfg, out=Path(d) / "run", progress=False, command=[])
            result, summary = outcome.sampling, outcome.summary
            burn, thin = result.burn_and_thin()
            chain = np.stack([c.chain[burn:] for c in result.chains]).astype(np.float32)
            np.savez_compressed(
                path,
                summary=json.dumps(summary),
                chain=chain,
                names=np.array([str(n) for n in result.names]),
                thin=thin,
            )
            print(f"{points} points, seed {seed}: {result.steps} steps, thin {thin}", flush=True)
        with np.load(path) as f:
            out.append(
                {
                    "summary": json.loads(str(f["summary"])),
                    "chain": f["chain"],
                    "names": [str(n) for n in f["names"]],
                    "thin": int(f["thin"]),
                }
            )
    return out


def estimates(runs: list[dict]) -> dict[str, dict[str, dict[str, tuple[np.ndarray, np.ndarray]]]]:
    """Per MCSE method, parameter and statistic: (estimates, MCSEs) over the runs.

    ``"ArviZ"``: ArviZ's quantile MCSE of the kept draws, each walker a chain;
    ``"package"``: :func:`~bayes_tactile.rundir.posterior_file.quantile_diagnostics`
    (summary.json's). Both recomputed from each run's post-burn-in chain; the mean
    and its MCSE (``mcse_mean``) are summary.json's.
    """
    out: dict[str, dict[str, dict[str, tuple[np.ndarray, np.ndarray]]]] = {
        "ArviZ": {},
        "package": {},
    }
    for name in PARAMS:
        rows: dict[str, dict[str, list]] = {m: {k: [] for k in STATS} for m in out}
        for r in runs:
            entry = r["summary"]["parameters"][name]
            x = _quantity(r["chain"].astype(float), r["names"], name)
            K, _, W = x.shape
            kept = x[:, :: r["thin"]]
            chains = kept.transpose(0, 2, 1).reshape(K * W, -1)
            arviz = quantile_ess_mcse(chains, QUANTILES)
            package = quantile_diagnostics(x.reshape(K, -1), W, thin=r["thin"])
            for key, p, (_, mcse) in zip(STATS, QUANTILES, arviz, strict=False):
                value = float(np.quantile(kept, p))
                rows["ArviZ"][key].append((value, mcse))
                rows["package"][key].append((value, package[key]["mcse"]))
            for m in out:
                rows[m]["mean"].append((entry["mean"], entry["mcse_mean"]))
        for m in out:
            out[m][name] = {k: tuple(np.array(v).T) for k, v in rows[m].items()}
    return out


def z_ratio(estimates: np.ndarray, mcse: np.ndarray) -> float:
    """var(z) / (1 + 1/R), ``z`` each run's estimate about the mean in its own MCSE."""
    z = (estimates - estimates.mean()) / mcse
    return float(np.var(z, ddof=1) / (1 + 1 / z.size))


def band(runs: int, level: float = 0.99) -> tuple[float, float]:
    """Central ``level`` band of chi2(R - 1) / (R - 1)."""
    tail = (1 - level) / 2
    lo, hi = stats.chi2.ppf([tail, 1 - tail], runs - 1) / (runs - 1)
    return float(lo), float(hi)


def table(figures: dict[str, dict[str, tuple[np.ndarray, np.ndarray]]]) -> list[str]:
    """Markdown rows: one per parameter, var(z)/(1 + 1/R) of each statistic."""
    lines = ["| parameter | " + " | ".join(STATS) + " |", "|---" * (len(STATS) + 1) + "|"]
    for name, by_stat in figures.items():
        cells = [f"{z_ratio(*by_stat[k]):.2f}" for k in STATS]
        lines.append(f"| {name} | " + " | ".join(cells) + " |")
    return lines


def main(argv: list[str] | None = None) -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--seeds", type=int, default=48)
    parser.add_argument("--first-seed", type=int, default=9000)
    parser.add_argument("--points", type=int, default=5, help="5 (the paper's data) or more")
    parser.add_argument("--cache", type=Path, default=Path(tempfile.gettempdir()) / "qmcse")
    args = parser.parse_args(argv)
    runs = collect(args.seeds, args.first_seed, args.points, args.cache)
    lo, hi = band(len(runs))
    steps = [r["summary"]["steps"] for r in runs]
    print(
        f"{len(runs)} runs of {args.points} points, {min(steps)}-{max(steps)} steps; "
        f"var(z)/(1 + 1/R), 99% band of chi2({len(runs) - 1})/{len(runs) - 1}: "
        f"[{lo:.2f}, {hi:.2f}]"
    )
    for method, figures in estimates(runs).items():
        print(f"{method}:")
        print("\n".join(table(figures)))


if __name__ == "__main__":
    main()
