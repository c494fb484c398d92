"""h. Stopping rules replayed on fixed long chains: the paper's data and SBC datasets."""

from __future__ import annotations

import dataclasses
import sys
import tempfile
from pathlib import Path
from typing import Any

import numpy as np

from benchmarks.common import (
    RUN_FILE,
    SBC_FILE,
    spread,
    stopwatch,
)

#: The tau-stability rules' largest change of tau between two checks, relative.
TAU_RTOL = 0.01


def _first_stop(chain: np.ndarray, settings: Any) -> dict[str, int | None]:
    """Steps at which each stopping rule first fires, checks every ``check_every`` steps.

    ``chain``: (ensembles, steps, walkers, ndim). ``fifty``: every ensemble longer
    than ``tau_factor`` of its own tau (the package's rule without its ESS condition);
    ``each``: that, and every ensemble's tau of every parameter moved < ``TAU_RTOL``
    since the previous check (0.1.0's rule); ``pooled``: that, judged on the tau of
    all ensembles' walkers pooled (the rule of 0.2-0.6).
    """
    from bayes_tactile.inference.autocorr import integrated_time, integrated_time_ensembles

    first: dict[str, int | None] = {"fifty": None, "each": None, "pooled": None}
    previous = None
    K, _, W, ndim = chain.shape
    for n in range(settings.check_every, chain.shape[1] + 1, settings.check_every):
        each = integrated_time_ensembles(chain[:, :n])
        pooled = integrated_time(chain[:, :n].transpose(1, 0, 2, 3).reshape(n, K * W, ndim))
        long_enough = bool(np.all(n > settings.tau_factor * each))
        if long_enough and first["fifty"] is None:
            first["fifty"] = n
        if previous is not None and long_enough:
            for name, now, before in (("each", each, previous[0]), ("pooled", pooled, previous[1])):
                if first[name] is None and np.all(np.abs(now - before) / now < TAU_RTOL):
                    first[name] = n
        previous = (each, pooled)
    return first


def bench_stopping(datasets: int, steps: int) -> dict[str, Any]:
    """The stopping rules on fixed long chains: the paper's data and SBC datasets.

    Each problem is sampled for ``steps`` steps with the default settings of its run
    file (the stopping rule switched off), then every rule is replayed on the same
    chain, so the rules are compared on identical draws.
    """
    from bayes_tactile.data.csv_reader import load_dataset
    from bayes_tactile.inference.posterior import LogPosterior
    from bayes_tactile.inference.priors.files import load_prior
    from bayes_tactile.inference.sampler import run_ensembles
    from bayes_tactile.workflows.config import load_run_config
    from bayes_tactile.workflows.sbc.config import load_sbc_config
    from bayes_tactile.workflows.sbc.simulate import plan_replicates

    rows = []
    with tempfile.TemporaryDirectory() as d:
        configs = [("paper-table1", load_run_config(RUN_FILE))]
        # An SBC configuration needs at least one replicate: none planned for 0 datasets.
        planned = []
        if datasets:
            sbc = load_sbc_config(SBC_FILE, replicates=datasets, out=Path(d) / "sbc")
            planned = plan_replicates(sbc)
        for r in planned:
            r.member.directory.mkdir(parents=True)
            for name, data in r.member.files:
                (r.member.directory / name).write_bytes(data)
            configs.append((f"SBC replicate {r.index}", r.member.config))
        for label, cfg in configs:
            dataset, prior = load_dataset(cfg.dataset), load_prior(cfg.prior)
            lp = LogPosterior(dataset, cfg.design, prior, cfg.likelihood)
            settings = dataclasses.replace(
                cfg.sampler,
                max_steps=steps,
                chunk=steps,
                check_every=steps,
                tau_factor=1e12,  # never stops: the rules are replayed afterwards
                progress=False,
            )
            with stopwatch() as t:
                result = run_ensembles(
                    lp,
                    lp.sampler_names,
                    lambda rng, n, lp=lp, prior=prior: lp.to_sampler(lp.pack(prior.sample(rng, n))),
                    settings,
                    mode_objective=lp.mode_objective,
                )
            chain = np.stack([c.chain for c in result.chains])
            row = {"problem": label, **_first_stop(chain, cfg.sampler)}
            row["ms_per_step"] = 1e3 * t["cpu"] / steps
            rows.append(row)
            print(row, file=sys.stderr, flush=True)
    summary = {}
    for name in ("fifty", "each", "pooled"):
        values = [row[name] for row in rows if row[name] is not None]
        summary[name] = spread([float(v) for v in values]) if values else None
    return {"steps": steps, "rows": rows, "summary": summary}
