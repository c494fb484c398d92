"""d. Predictive bands: 4,000 draws x 500 forces, ``dC_bands_at_fixed_force`` (< 0.5 s)."""

from __future__ import annotations

from typing import Any

import numpy as np

from benchmarks.common import (
    paper_problem,
    spread,
    stopwatch,
    time_call,
)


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
