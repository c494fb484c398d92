"""c. Checkpoint cost: ``run_ensembles`` with and without its HDF5 checkpoint (< 5 %)."""

from __future__ import annotations

import statistics
import tempfile
import time
from pathlib import Path
from typing import Any

from benchmarks.common import (
    paper_problem,
    spread,
    stopwatch,
)


def bench_checkpoint(repeats: int) -> dict[str, Any]:
    from bayes_tactile.inference.sampler import checkpoint as sampler_checkpoint
    from bayes_tactile.inference.sampler import run_ensembles

    cfg, lp = paper_problem()
    # Time inside the checkpoint writer itself, beside the end-to-end difference (which
    # the machine's load can hide).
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
