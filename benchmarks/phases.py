"""Where the time of one fresh ``run`` goes: ``python -m benchmarks.phases RUN_FILE OUT``.

Run in a fresh interpreter by section ``startup`` (``benchmarks/startup.py``); prints
one JSON object: the seconds (wall and CPU) of the imports of
:mod:`bayes_tactile.workflows.run`, then of each phase of
:func:`bayes_tactile.workflows.run.run` (the MAP search, the sampling, the post-burn-in
values, the groups of posterior.nc, its write, the summary) and of the run as a whole;
the sampling and the convergence checks are the driver's ``_Run`` methods;
"other" is the run less its phases (reading the inputs, the lock, chain.h5's last
write, summary.json).
Each phase is timed by wrapping its function wherever a module of the package holds
it (a method, ``Class.name``, on its class); a phase whose function does not exist is
left out.
"""

from __future__ import annotations

import json
import sys
import time
from collections.abc import Callable
from typing import Any

#: (module, function, phase), in the order a run calls them.
PHASES = (
    ("bayes_tactile.inference.sampler.driver", "find_map", "MAP search"),
    ("bayes_tactile.inference.sampler.driver", "_Run.sample_block", "sampling"),
    ("bayes_tactile.inference.sampler.driver", "_Run.check", "convergence checks"),
    ("bayes_tactile.rundir.posterior_file", "post_burn_values", "post-burn-in values"),
    ("bayes_tactile.rundir.posterior_file", "build_inference_data", "posterior.nc groups"),
    ("bayes_tactile.rundir.posterior_file", "write_posterior_file", "posterior.nc write"),
    ("bayes_tactile.rundir.posterior_file", "summarise", "summary"),
)


def _timed(function: Callable[..., Any], phase: str, times: dict[str, list[float]]):
    def timed(*args: Any, **kwargs: Any) -> Any:
        wall, cpu = time.perf_counter(), time.process_time()
        try:
            return function(*args, **kwargs)
        finally:
            spent = times.setdefault(phase, [0.0, 0.0])
            spent[0] += time.perf_counter() - wall
            spent[1] += time.process_time() - cpu

    return timed


def _wrap(times: dict[str, list[float]]) -> None:
    """Replace each phase's function by a timed one, wherever the package binds it."""
    for module_name, name, phase in PHASES:
        module = sys.modules.get(module_name)
        if "." in name:
            owner, method = name.split(".")
            cls = getattr(module, owner, None)
            function = getattr(cls, method, None)
            if function is not None:
                setattr(cls, method, _timed(function, phase, times))
            continue
        function = getattr(module, name, None)
        if function is None:
            continue
        timed = _timed(function, phase, times)
        for holder in list(sys.modules.values()):
            if getattr(holder, "__name__", "").startswith("bayes_tactile"):
                if vars(holder).get(name) is function:
                    setattr(holder, name, timed)


def main(argv: list[str] | None = None) -> int:
    run_file, out = argv if argv is not None else sys.argv[1:]
    wall, cpu = time.perf_counter(), time.process_time()
    from bayes_tactile.inference.sampler import driver  # noqa: F401
    from bayes_tactile.workflows.run import run

    times: dict[str, list[float]] = {
        "imports": [time.perf_counter() - wall, time.process_time() - cpu]
    }
    _wrap(times)
    wall, cpu = time.perf_counter(), time.process_time()
    run(run_file, out=out, progress=False)
    total = [time.perf_counter() - wall, time.process_time() - cpu]
    phases = [phase for _, _, phase in PHASES if phase in times]
    times["other"] = [t - sum(times[p][i] for p in phases) for i, t in enumerate(total)]
    times["run"] = total
    print(json.dumps({k: {"wall": v[0], "cpu": v[1]} for k, v in times.items()}))
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
