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


#: Issue 16, target 5: sampler time per step outside the log-posterior, 4 x 32 walkers.
OVERHEAD_TARGET_S = 100e-6


def bench_sampler_overhead(
    repeats: int, steps: int = 500, moves: str | None = None
) -> dict[str, Any]:
    """Time per lockstep step (4 ensembles x 32 walkers) outside the log-posterior.

    ``moves``: the run file's (default: ``"adaptive"``, whose timed steps are all of
    its second phase, after the untimed first block), or another. The walkers start
    from the paper posterior (a ball around the MAP, run for
    ``steps`` untimed steps), then ``Lockstep.sample_block`` advances them ``steps``
    steps per repeat: the moves, the Metropolis tests, the random draws and the copy
    of each step into the chain store; the tau estimates and checkpoints of a run
    happen in other threads and are not included. The log-posterior is timed by a
    wrapper (its calls and the wrapper's two clock reads are counted as log-posterior
    time); the overhead is the rest. Wall and CPU time of the process.
    """
    from bayes_tactile.inference.sampler.driver import find_map, initial_ball
    from bayes_tactile.inference.sampler.lockstep import ChainStore, Lockstep
    from bayes_tactile.inference.sampler.moves import Ensemble, evaluate, make_moves

    cfg, lp = paper_problem()
    settings = dataclasses.replace(
        cfg.sampler,
        check_every=steps,
        max_steps=(repeats + 2) * steps,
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

    coords = np.stack([initial_ball(lp, theta_map, 1e-3, W, rng) for _ in range(K)])
    log_prob = evaluate(lp, coords.reshape(K * W, ndim)).reshape(K, W)
    seqs = np.random.SeedSequence(settings.seed).spawn(K)
    ensembles = [
        Ensemble(
            make_moves(settings.moves),
            np.random.RandomState(np.random.MT19937(seqs[k])),
            coords[k],
            log_prob[k],
        )
        for k in range(K)
    ]
    store = ChainStore(K, W, ndim, settings.max_steps)
    lockstep = Lockstep(
        timed, settings, lp.sampler_names, store, coords, log_prob, ensembles, None, ""
    )
    lockstep.sample_block()  # burn-in into the posterior, untimed
    per_step: dict[str, list[float]] = {k: [] for k in ("wall", "cpu", "lp_wall", "lp_cpu")}
    for _ in range(repeats):
        spent.update(wall=0.0, cpu=0.0, calls=0)
        wall, cpu = time.perf_counter(), time.process_time()
        done = lockstep.sample_block()
        wall, cpu = time.perf_counter() - wall, time.process_time() - cpu
        per_step["wall"].append((wall - spent["wall"]) / done)
        per_step["cpu"].append((cpu - spent["cpu"]) / done)
        per_step["lp_wall"].append(spent["wall"] / done)
        per_step["lp_cpu"].append(spent["cpu"] / done)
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
        "log_posterior_calls_per_step": spent["calls"] / steps,
        "random_draws_cpu_s": spread(
            [_draws_only(K, W, settings.seed, steps) for _ in range(repeats)]
        )
        if settings.moves == "de-snooker"
        else None,
    }


def _draws_only(K: int, W: int, seed: int, steps: int) -> float:
    """CPU seconds per step of the random draws alone of an exact emcee step, K x W.

    Per ensemble, as emcee 3.1.6 makes them (moves.py): the move choice, the split
    shuffle, then per sub-ensemble the proposal's draws (DE: ``randint`` of the pairs
    and ``randn``; snooker: its bounded draws) and one uniform per walker. Each is a
    call on that ensemble's own RandomState; none depends on the walkers, but the
    calls of one stream must come in this order, which is why they are not batched.
    """
    from bayes_tactile.inference.sampler.moves import (
        Ensemble,
        draw_planned,
        make_moves,
        snooker_plan,
    )

    walkers = np.zeros((W, 1))
    ensembles = [
        Ensemble(
            make_moves("de-snooker"),
            np.random.RandomState(np.random.MT19937(seed + k)),
            walkers,
            walkers[:, 0],
        )
        for k in range(K)
    ]
    half, quarter = W // 2, W // 4
    npairs = half * (half - 1)
    plan = snooker_plan((quarter,) * 3, quarter)[0]
    cpu = time.process_time()
    for _ in range(steps):
        for e in ensembles:
            move = e.choose_move()
            inds = e.all_inds % move.nsplits
            e.random.shuffle(inds)
            if move.nsplits == 2:
                for _ in range(2):
                    e.random.randint(0, npairs, size=half)
                    e.random.randn(half, 1)
                    e.random.rand(half)
            else:
                for _ in range(4):
                    draw_planned(e.random, plan)
                    e.random.rand(quarter)
    return (time.process_time() - cpu) / steps
