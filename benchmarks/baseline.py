"""o. Absolute capacitance with a baseline C0 per test against the same data as dC.

One data set of the sensor of ``sensors/example-50um.toml``: three tests (three
baselines C0) of two loading cycles, 0-150 um in 15 um steps, a zero-displacement
reading at the start of each cycle (60 loading points, 6 zero readings), Gaussian
noise. Written twice: as absolute ``C [pF]`` (each test's C0 a parameter,
integrated out of the likelihood, and drawn per draw into posterior.nc) and as
``dC [fF]`` = C minus the mean of the test's zero readings (no baseline). Both
fitted by ``bayes_tactile.workflows.run.run`` in this process with the example's
run settings; measured: the CPU time of the whole run (sampling, conversion,
posterior.nc, summary), the steps, and the log-posterior's time per call at 32
walkers (the run's lengths differ with the posteriors; the per-call ratio does not).

Target: the absolute-C run costs at most 1.5x the dC run, CPU time.
"""

from __future__ import annotations

import tempfile
import time
from pathlib import Path
from typing import Any

import numpy as np

from benchmarks.common import ROOT, fmt, spread, time_call

TARGET_RATIO = 1.5
SENSOR = ROOT / "sensors" / "example-50um.toml"
TRUTH = {"mu0": 210e3, "q": 0.30, "gamma": -0.15, "sigma_F": 0.03, "sigma_dC": 0.02e-15}


def write_problem(folder: Path, seed: int = 26) -> dict[str, Path]:
    """The two data files and their run files; ``{"C": run file, "dC": run file}``."""
    from bayes_tactile.physics import model
    from bayes_tactile.physics.design import load_sensor

    design = load_sensor(SENSOR).design
    rng = np.random.default_rng(seed)
    depths = np.arange(15, 151, 15)
    U = depths * 1e-6
    F = model.contact_force(U, TRUTH["mu0"], design)
    dC = model.capacitance_change(U, TRUTH["q"], TRUTH["gamma"], design)
    absolute = ["# name: baselines-C", "test,repeat,U [um],F [N],C [pF]"]
    change = ["# name: baselines-dC", "# dC_convention: C - C0", "test,repeat,U [um],F [N],dC [fF]"]
    for test in (1, 2, 3):
        c0 = 1.8e-12 + rng.normal(0.0, 0.02e-12)
        rows = []
        for repeat in (1, 2):
            zero = c0 + rng.normal(0.0, TRUTH["sigma_dC"])
            absolute.append(f"{test},{repeat},0,0,{float(zero) * 1e12!r}")
            f_obs = np.maximum(F + rng.normal(0.0, TRUTH["sigma_F"], U.size), 0.0)
            c_obs = c0 + dC + rng.normal(0.0, TRUTH["sigma_dC"], U.size)
            rows.append((repeat, zero, f_obs, c_obs))
        mean_zero = float(np.mean([r[1] for r in rows]))
        for repeat, _, f_obs, c_obs in rows:
            for u, f, c in zip(depths, f_obs, c_obs, strict=True):
                absolute.append(f"{test},{repeat},{u},{float(f)!r},{float(c) * 1e12!r}")
                change.append(f"{test},{repeat},{u},{float(f)!r},{(float(c) - mean_zero) * 1e15!r}")
    runs = {}
    for kind, lines in (("C", absolute), ("dC", change)):
        data = folder / f"baselines-{kind}.csv"
        data.write_text("\n".join(lines) + "\n")
        run_file = folder / f"baselines-{kind}.toml"
        run_file.write_text(
            f'name = "baselines-{kind}"\n[data]\ndataset = "{data.name}"\n'
            f'[sensor]\nfile = "{SENSOR.as_posix()}"\n[prior]\nfile = "weakly-informative"\n'
            '[likelihood.F]\nfamily = "normal"\n[likelihood.dC]\nfamily = "normal"\n'
            "[sampler]\nensembles = 4\nwalkers = 32\nchunk = 1000\nseed = 2018\nprogress = false\n"
        )
        runs[kind] = run_file
    return runs


def _one_run(run_file: Path, out: Path) -> tuple[float, int]:
    from bayes_tactile.workflows.config import load_run_config
    from bayes_tactile.workflows.run import run

    cfg = load_run_config(run_file)
    t = time.process_time()
    outcome = run(cfg, out=out, progress=False, on_message=lambda _m: None)
    cpu = time.process_time() - t
    if not outcome.summary["converged"]:
        raise RuntimeError(f"{run_file}: did not converge")
    return cpu, int(outcome.summary["steps"])


def _per_call(run_file: Path, repeats: int) -> list[float]:
    from bayes_tactile.workflows.config import load_run_config
    from bayes_tactile.workflows.run import _inputs

    _, prior, log_posterior = _inputs(load_run_config(run_file))
    u = log_posterior.to_sampler(log_posterior.pack(prior.sample(np.random.default_rng(1), 32)))
    return time_call(lambda: log_posterior(u), number=2000, repeats=repeats)


def bench_baseline(repeats: int) -> dict[str, Any]:
    """Both runs ``repeats`` times, alternated; the per-call times; the ratios."""
    with tempfile.TemporaryDirectory() as tmp:
        folder = Path(tmp)
        runs = write_problem(folder)
        cpu: dict[str, list[float]] = {"C": [], "dC": []}
        steps: dict[str, list[int]] = {"C": [], "dC": []}
        for i in range(repeats):
            for kind, run_file in runs.items():
                seconds, n = _one_run(run_file, folder / f"out-{kind}-{i}")
                cpu[kind].append(seconds)
                steps[kind].append(n)
        call = {kind: _per_call(run_file, repeats) for kind, run_file in runs.items()}
    ratio = float(np.median(cpu["C"]) / np.median(cpu["dC"]))
    return {
        "cpu": {k: spread(v) for k, v in cpu.items()},
        "steps": steps,
        "call_us": {k: spread([x * 1e6 for x in v]) for k, v in call.items()},
        "ratio_cpu": ratio,
        "ratio_call": float(np.median(call["C"]) / np.median(call["dC"])),
        "target_ratio": TARGET_RATIO,
    }


def baseline_lines(r: dict[str, Any]) -> list[str]:
    """The section's lines of the Markdown report."""
    verdict = "met" if r["ratio_cpu"] <= r["target_ratio"] else "MISSED"
    lines = [
        "## o. absolute C with three baselines C0 against the same data as dC",
        "",
        "| data | whole run CPU | steps | log-posterior per call, 32 walkers |",
        "|---|---|---|---|",
    ]
    for kind, label in (("C", "absolute C, 3 baselines"), ("dC", "dC (no baseline)")):
        lines.append(
            f"| {label} | {fmt(r['cpu'][kind], ' s')} | {sorted(set(r['steps'][kind]))} "
            f"| {fmt(r['call_us'][kind], ' us')} |"
        )
    lines += [
        "",
        f"absolute C over dC: whole run CPU {r['ratio_cpu']:.2f}x (target <= "
        f"{r['target_ratio']:g}x: {verdict}); per log-posterior call {r['ratio_call']:.2f}x",
        "",
    ]
    return lines
