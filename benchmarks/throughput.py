"""a. Log-posterior throughput against the naive per-walker reference (>= 100x at 64 walkers)."""

from __future__ import annotations

import math
from typing import Any

import numpy as np

from benchmarks.common import (
    naive_log_prob_factory,
    paper_problem,
    spread,
    time_call,
)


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
