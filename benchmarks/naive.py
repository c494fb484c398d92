"""emcee driven naively (scalar log_prob, one ensemble, stretch move): section b's baseline."""

from __future__ import annotations

import math
from typing import Any

import numpy as np

from benchmarks.common import (
    naive_log_prob_factory,
    paper_problem,
    stopwatch,
)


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
