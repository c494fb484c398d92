"""a. Log-posterior throughput against the naive per-walker reference (>= 100x at 64 walkers),
and the sampler's overhead per step outside the log-posterior (< 100 us at 4 x 32 walkers)."""

from __future__ import annotations

import dataclasses
import math
import time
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
    out["sampler_overhead"] = bench_sampler_overhead(repeats)
    out["sampler_overhead_de_snooker"] = bench_sampler_overhead(repeats, moves="de-snooker")
    return out


#: Sampler time per step outside the log-posterior, 4 x 32 walkers.
OVERHEAD_TARGET_S = 100e-6


def bench_sampler_overhead(
    repeats: int, steps: int = 500, moves: str | None = None
) -> dict[str, Any]:
    """Time per step (4 ensembles x 32 walkers) outside the log-posterior.

    ``moves``: the run file's (default: ``"adaptive"``, whose timed steps are all of
    its second phase), or another. The walkers start from a ball around the MAP and
    run untimed blocks of ``steps`` steps until they are at least ``steps`` steps
    and one block past the adaptive moves' first phase (so the proposal's fit is
    untimed too), then the driver's ``_Run.sample_block`` advances them ``steps``
    steps per repeat: emcee's sampler with the moves, the Metropolis tests,
    the random draws and the copy of each step into the chain store; the tau
    estimates and checkpoints of a run are not included. The log-posterior is timed
    by a wrapper (its calls and the wrapper's two clock reads are counted as
    log-posterior time); the overhead is the rest. Wall and CPU time of the process.
    """
    import emcee

    from bayes_tactile.inference.sampler.driver import ChainStore, _Run, find_map, initial_ball

    cfg, lp = paper_problem()
    settings = dataclasses.replace(
        cfg.sampler,
        check_every=steps,
        chunk=steps,
        max_steps=(repeats + 2) * steps + cfg.sampler.adapt_steps,
        moves=moves or cfg.sampler.moves,
    )
    K, W, ndim = settings.ensembles, settings.walkers, lp.ndim
    rng = np.random.default_rng(settings.seed)
    prior_draws = lp.to_sampler(lp.pack(lp.prior.sample(rng, 2000)))
    theta_map = find_map(lp.mode_objective, prior_draws)
    spent = {"wall": 0.0, "cpu": 0.0, "calls": 0}

    def timed(u: np.ndarray) -> np.ndarray:
        wall, cpu = time.perf_counter(), time.process_time()
        out = lp(u)
        spent["wall"] += time.perf_counter() - wall
        spent["cpu"] += time.process_time() - cpu
        spent["calls"] += 1
        return out

    coords = np.concatenate([initial_ball(lp, theta_map, 1e-3, W, rng) for _ in range(K)])
    random = np.random.RandomState(np.random.MT19937(np.random.SeedSequence(settings.seed)))
    state = emcee.State(coords, random_state=random.get_state())
    store = ChainStore(K, W, ndim, settings.max_steps)
    run = _Run(timed, settings, lp.sampler_names, store, state)
    while store.steps < steps or store.steps <= run.origin:
        run.sample_block()  # burn-in into the posterior (and phase 1), untimed
    per_step: dict[str, list[float]] = {
        k: [] for k in ("wall", "cpu", "lp_wall", "lp_cpu", "calls")
    }
    for _ in range(repeats):
        spent.update(wall=0.0, cpu=0.0, calls=0)
        before = store.steps
        wall, cpu = time.perf_counter(), time.process_time()
        run.sample_block()
        wall, cpu = time.perf_counter() - wall, time.process_time() - cpu
        done = store.steps - before
        per_step["wall"].append((wall - spent["wall"]) / done)
        per_step["cpu"].append((cpu - spent["cpu"]) / done)
        per_step["lp_wall"].append(spent["wall"] / done)
        per_step["lp_cpu"].append(spent["cpu"] / done)
        per_step["calls"].append(spent["calls"] / done)
    return {
        "ensembles": K,
        "walkers": W,
        "moves": settings.moves,
        "steps_per_repeat": steps,
        "target_s": OVERHEAD_TARGET_S,
        "overhead_wall_s": spread(per_step["wall"]),
        "overhead_cpu_s": spread(per_step["cpu"]),
        "log_posterior_wall_s": spread(per_step["lp_wall"]),
        "log_posterior_cpu_s": spread(per_step["lp_cpu"]),
        "log_posterior_calls_per_step": float(np.mean(per_step["calls"])),
    }
