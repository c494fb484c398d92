"""e. Scaling: log-posterior time against data points and walkers (flat per walker x point)."""

from __future__ import annotations

import math
from typing import Any

import numpy as np

from benchmarks.common import (
    paper_problem,
    spread,
    synthetic_arrays,
    time_call,
)


def bench_scaling(repeats: int) -> dict[str, Any]:
    from bayes_tactile.data.measurements import dataset_from_arrays
    from bayes_tactile.inference.posterior import LogPosterior
    from bayes_tactile.inference.priors.files import load_prior

    cfg, _ = paper_problem()
    prior = load_prior(cfg.prior)
    rng = np.random.default_rng(6)
    rows = []
    for n in (5, 50, 500, 5000):
        U, F, dC = synthetic_arrays(cfg.design, n, rng)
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
