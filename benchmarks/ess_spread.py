"""Is the reported ESS right on the paper's posterior? ``python -m benchmarks.ess_spread``.

Runs ``runs/paper-table1.toml`` with ``--seeds`` independent seeds (48 by default,
about 4 min on two idle cores), each with its 4 ensembles. The ensembles are
independent, so the variance of their posterior means over all of them is the truth
against which the reported ESS of the mean is judged: ``ESS/draws = var(draws) /
var(ensemble means) / draws per ensemble``, with a relative standard error of
``sqrt(2 / (ensembles - 1))`` (about 10% for 192 ensembles).

Printed per quantity (mu0, q, gamma, sigma_dC): that figure, the package's estimate
(:func:`bayes_tactile.inference.convergence.ensemble_ess` on every post-burn-in step,
read at the thinning), 0.3.0's (the walker average of the kept steps only, split
twice) and ArviZ's on the stored layout, each with its ratio to the truth.
"""

from __future__ import annotations

import argparse
import tempfile
from pathlib import Path

import numpy as np

from bayes_tactile.inference.convergence import ensemble_ess
from bayes_tactile.workflows.config import load_run_config
from bayes_tactile.workflows.run import run

RUN_FILE = Path(__file__).resolve().parent.parent / "runs" / "paper-table1.toml"
QUANTITIES = ("mu0", "q", "gamma", "sigma_dC")


def _quantity(chain: np.ndarray, names: list[str], name: str) -> np.ndarray:
    """One reported quantity from sampler coordinates (..., ndim)."""
    col = {n: i for i, n in enumerate(names)}
    if name == "mu0":
        return chain[..., col["C1"]] - chain[..., col["C2"]]
    if f"log_{name}" in col:
        return np.exp(chain[..., col[f"log_{name}"]])
    return chain[..., col[name]]


def _ess_0_3_0(kept: np.ndarray) -> float:
    import arviz as az

    g = kept.mean(axis=2)
    half = g.shape[1] // 2
    split = np.concatenate([g[:, :half], g[:, half : 2 * half]])
    return float(az.ess(split, method="mean")) * kept.var() / g.var()


def collect(seeds: int, first_seed: int = 5000) -> list[tuple[np.ndarray, int, int, list[str]]]:
    """Every seed's chains (ensembles, steps, walkers, ndim), burn-in, thinning, names."""
    out = []
    for s in range(seeds):
        cfg = load_run_config(RUN_FILE, {"seed": first_seed + s, "progress": False})
        with tempfile.TemporaryDirectory() as d:
            outcome = run(cfg, out=Path(d) / "run", progress=False, command=[])
        result = outcome.sampling
        burn, thin = result.burn_and_thin()
        chains = np.stack([c.chain for c in result.chains])
        out.append((chains, burn, thin, [str(n) for n in result.names]))
        print(f"seed {first_seed + s}: {result.steps} steps, burn {burn}, thin {thin}", flush=True)
    return out


def table(runs) -> list[str]:
    """One line per quantity: the spread's ESS/draws and each estimator's ratio to it."""
    import arviz as az

    lines = []
    for name in QUANTITIES:
        means, var, draws, est = [], [], [], {"package": [], "0.3.0": [], "ArviZ": []}
        for chains, burn, thin, names in runs:
            K, _, W, _ = chains.shape
            full = _quantity(chains[:, burn:], names, name)
            kept = full[:, ::thin]
            n = kept[0].size
            means.append(kept.mean(axis=(1, 2)))
            var.append(kept.var())
            draws.append(n)
            est["package"].append(ensemble_ess(full.reshape(K, -1), W, "mean", thin=thin) / K / n)
            est["0.3.0"].append(_ess_0_3_0(kept) / K / n)
            est["ArviZ"].append(float(az.ess(kept.reshape(K, -1), method="mean")) / K / n)
        means = np.concatenate(means)
        truth = np.mean(var) / means.var(ddof=1) / np.mean(draws)
        se = 100 * np.sqrt(2 / (means.size - 1))
        parts = [f"{k} {np.mean(v):.2f} ({np.mean(v) / truth:.2f}x)" for k, v in est.items()]
        lines.append(f"{name:9s} spread {truth:.2f} (+-{se:.0f}%); " + ", ".join(parts))
    return lines


def standardised_spread(runs, name: str) -> tuple[float, int]:
    """Mean square of each ensemble's mean about the grand mean, in reported MCSEs.

    An ensemble's MCSE is ``sd / sqrt(ESS / K)``, with ``ESS`` the reported ESS of the
    mean of its run (:func:`~bayes_tactile.inference.convergence.ensemble_ess`, shared
    evenly by the run's K ensembles) and ``sd`` that of its run's kept draws. If the
    reported ESS is right, the value is ``chi2(n - 1) / (n - 1)`` distributed (n
    ensembles; mean 1), and it is the factor by which the reported ESS overstates
    the true one. Returns the value and n.
    """
    means, mcse = [], []
    for chains, burn, thin, names in runs:
        K, _, W, _ = chains.shape
        full = _quantity(chains[:, burn:], names, name)
        kept = full[:, ::thin]
        ess = ensemble_ess(full.reshape(K, -1), W, "mean", thin=thin)
        means.extend(kept.mean(axis=(1, 2)))
        mcse.extend([kept.std() / np.sqrt(ess / K)] * K)
    means, mcse = np.array(means), np.array(mcse)
    z = (means - means.mean()) / mcse
    return float(np.sum(z**2) / (z.size - 1)), int(z.size)


def main(argv: list[str] | None = None) -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--seeds", type=int, default=48)
    args = parser.parse_args(argv)
    runs = collect(args.seeds)
    print("ESS of the mean per kept draw:")
    print("\n".join(table(runs)))
    print("Mean square of the ensemble means about their mean, in reported MCSEs (1 if right):")
    for name in QUANTITIES:
        value, n = standardised_spread(runs, name)
        print(f"{name:9s} {value:.2f} over {n} ensembles")


if __name__ == "__main__":
    main()
