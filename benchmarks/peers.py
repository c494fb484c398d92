"""l. Peers: time-to-quality against NumPyro and PyMC (target: >= 5x each).

Time-to-quality is the wall and CPU time of one fresh process (interpreter start,
imports, compilation, sampling and the ESS / R-hat of the result), from nothing
to a posterior with min bulk ESS >= 400 over the data-informed parameters
(``peer_models.QUALITY_PARAMETERS``) and max R-hat < 1.01:

* bayes_tactile: ``bayes-tactile run RUN.toml --out TMP`` (``python -m
  bayes_tactile.cli``); the quality is read from its summary.json (the ensemble ESS).
* each peer: ``python -m benchmarks.peer_models`` with 4 NUTS chains, ESS and R-hat
  from ArviZ. Its warm-up and draws per chain are the first rung of :data:`LADDER`
  that reaches the quality (seed 0); the timed repeats use that setting with other
  seeds, and the report says how many of them reached it.

Sizes: the paper's five points (runs/paper-table1.toml) and 50 and 500 points of
synthetic data of the paper's sensor (``common.synthetic_arrays``, as the scaling
section, in the files of ``runscale.write_problem``), with the same prior and
likelihood. Every peer gets the package's data-only factors (``model.force_per_mu0``,
``model.capacitance_basis``), and before timing its log density is checked against
:class:`LogPosterior` at :data:`CHECK_POINTS` random points, in the coordinates NUTS
samples with the stated Jacobian (``peer_models.unconstrained_from_package``): equal
up to a constant to :data:`CHECK_RTOL` relative, or the section fails.

A peer that does not import says "peer not installed" (the optional ``bench``
extra; ``make bench-peers-venv`` builds a venv with it, beside the main one, and
``make bench-peers`` runs this section there). Rounds are interleaved (ours, then
each peer) so that the machine's load, shared with other work, hits all alike.
"""

from __future__ import annotations

import contextlib
import importlib.util
import json
import math
import resource
import subprocess
import sys
import tempfile
from pathlib import Path
from typing import Any

import numpy as np

from benchmarks.common import ROOT, RUN_FILE, fmt, spread, stopwatch
from benchmarks.peer_models import PRIOR_FAMILIES, QUALITY_PARAMETERS
from benchmarks.runscale import write_problem

TARGET_RATIO = 5.0
MIN_ESS, MAX_RHAT = 400.0, 1.01
#: (warm-up, draws) per chain, tried in order until a run reaches the quality. The
#: user's model is tried at half and at PyMC's default (1000, 1000) only: where it
#: fails, it fails by far (R-hat > 1.05), and each try costs a minute.
LADDER = {
    "expert": ((300, 200), (400, 300), (500, 500), (1000, 1000), (1000, 2500)),
    "user": ((500, 500), (1000, 1000)),
}
CHECK_POINTS = 300
CHECK_RTOL = 1e-9
#: The peers and the modules each needs.
PEERS = {"numpyro": ("numpyro", "jax"), "pymc": ("pymc",)}
VARIANTS = ("user", "expert")
SIZES = ("paper", 50, 500)


def installed(peer: str) -> bool:
    """Whether every module ``peer`` needs can be found (without importing it)."""
    return all(importlib.util.find_spec(m) is not None for m in PEERS[peer])


def timed_process(cmd: list[str]) -> dict[str, float]:
    """Run ``cmd``; its wall time and the CPU time (user + system) of it and its children."""
    before = resource.getrusage(resource.RUSAGE_CHILDREN)
    with stopwatch() as t:
        done = subprocess.run(cmd, capture_output=True, text=True, check=False, cwd=ROOT)
    after = resource.getrusage(resource.RUSAGE_CHILDREN)
    if done.returncode != 0:
        raise RuntimeError(f"{cmd[:4]} failed:\n{done.stderr[-3000:]}")
    cpu = (after.ru_utime - before.ru_utime) + (after.ru_stime - before.ru_stime)
    return {"wall": t["wall"], "cpu": cpu}


# -- the problem ------------------------------------------------------------------------------


def build_problem(size: Any, workdir: Path) -> tuple[Path, Any, dict[str, Any]]:
    """(run file for bayes_tactile, its LogPosterior, the peers' problem dict) at ``size``."""
    from bayes_tactile.data.csv_reader import load_dataset
    from bayes_tactile.inference.posterior import LogPosterior
    from bayes_tactile.inference.priors.files import load_prior
    from bayes_tactile.physics import model
    from bayes_tactile.workflows.config import load_run_config

    run_file = RUN_FILE if size == "paper" else write_problem(workdir, size)
    cfg = load_run_config(run_file, overrides={"progress": False})
    dataset, prior = load_dataset(cfg.dataset), load_prior(cfg.prior)
    lp = LogPosterior(dataset, cfg.design, prior, cfg.likelihood)
    if lp.names != tuple(PRIOR_FAMILIES) or set(lp.fixed) != {"nu_F"}:
        raise ValueError(f"the peer models are written for {tuple(PRIOR_FAMILIES)}, not {lp.names}")
    numbers = {}
    for name, family in PRIOR_FAMILIES.items():
        entry = prior.entries[name]
        if entry.distribution != family:
            raise ValueError(f"{prior.source}: {name} is {entry.distribution}, peers need {family}")
        numbers[name] = dict(entry.parameters_si)
    plate, log_ratio = model.capacitance_basis(dataset.U, cfg.design)
    problem = {
        "K": model.force_per_mu0(dataset.U, cfg.design).tolist(),
        "plate": plate.tolist(),
        "log_ratio": log_ratio.tolist(),
        "F": np.asarray(dataset.F, dtype=float).tolist(),
        "dC": np.asarray(dataset.dC, dtype=float).tolist(),
        "eps_r": float(cfg.design.eps_r),
        "nu_F": float(lp.fixed["nu_F"]),
        "prior": numbers,
    }
    return run_file, lp, problem


def check_points(rng: np.random.Generator, m: int) -> np.ndarray:
    """``m`` random points in the package's sampler coordinates, around the posterior, mu0 > 0."""
    mu0 = 2.2e5 * np.exp(0.3 * rng.standard_normal(m))
    C1 = 1.4e6 * rng.standard_normal(m)
    return np.column_stack(
        [
            C1,
            C1 - mu0,
            math.log(0.25) + 0.3 * rng.standard_normal(m),
            -0.27 + 0.1 * rng.standard_normal(m),
            math.log(0.2) + 0.7 * rng.standard_normal(m),
            math.log(0.1e-15) + 0.7 * rng.standard_normal(m),
        ]
    )


def _worker(problem: dict[str, Any], workdir: Path, tag: str) -> tuple[dict[str, float], dict]:
    src, dst = workdir / f"{tag}.json", workdir / f"{tag}-result.json"
    src.write_text(json.dumps(problem))
    t = timed_process([sys.executable, "-m", "benchmarks.peer_models", str(src), str(dst)])
    return t, json.loads(dst.read_text())


def density_check(peer, variant, lp, problem, workdir: Path) -> dict[str, Any]:
    """Max relative difference of the peer's log density from ours, up to a constant."""
    from benchmarks.peer_models import constants, unconstrained_from_package

    u = check_points(np.random.default_rng(16), CHECK_POINTS)
    ours = lp(u)
    job = problem | {"peer": peer, "variant": variant, "mode": "density", "u": u.tolist()}
    _, result = _worker(job, workdir, f"density-{peer}-{variant}")
    _, jacobian = unconstrained_from_package(variant, u, constants(problem))
    theirs = np.asarray(result["log_density"]) - jacobian
    if not (np.isfinite(ours).all() and np.isfinite(theirs).all()):
        raise RuntimeError(f"{peer} {variant}: non-finite log density at a check point")
    offset = float(np.median(theirs - ours))
    rel = float(np.max(np.abs(theirs - ours - offset) / np.maximum(np.abs(ours), 1.0)))
    if rel > CHECK_RTOL:
        raise RuntimeError(f"{peer} {variant}: log density differs from ours by {rel:.2g} relative")
    return {"max_rel": rel, "constant": offset, "points": CHECK_POINTS}


# -- the runs ---------------------------------------------------------------------------------


def ours_once(run_file: Path, workdir: Path, tag: str) -> dict[str, Any]:
    out = workdir / f"ours-{tag}"
    cmd = [sys.executable, "-m", "bayes_tactile.cli", "run", str(run_file), "--out", str(out)]
    t = timed_process(cmd)
    summary = json.loads((out / "summary.json").read_text())
    p = summary["parameters"]
    q = {
        "min_ess": min(p[n]["ess_bulk"] for n in QUALITY_PARAMETERS),
        "max_rhat": max(p[n]["r_hat"] for n in QUALITY_PARAMETERS),
    }
    return t | q | {"reached": _reached(q)}


def peer_once(peer, variant, problem, setting, seed, workdir: Path, **options) -> dict[str, Any]:
    tune, draws = setting
    job = problem | {"peer": peer, "variant": variant, "tune": tune, "draws": draws, "seed": seed}
    job["options"] = options
    t, q = _worker(job, workdir, f"{peer}-{variant}-{tune}-{draws}-{seed}")
    return t | q | {"reached": _reached(q)}


def _reached(q: dict[str, Any]) -> bool:
    return q["min_ess"] >= MIN_ESS and q["max_rhat"] < MAX_RHAT


def _search(peer, variant, problem, workdir: Path) -> tuple[tuple | None, list[dict]]:
    """The first rung of the ladder whose seed-0 run reaches the quality, and every try."""
    tries = []
    for setting in LADDER[variant]:
        r = peer_once(peer, variant, problem, setting, 0, workdir)
        tries.append({"setting": setting} | {k: r[k] for k in ("min_ess", "max_rhat", "wall")})
        print(
            f"  {peer} {variant} {setting}: ESS {r['min_ess']:.0f}, R-hat {r['max_rhat']:.3f}, "
            f"{r['wall']:.1f} s",
            file=sys.stderr,
            flush=True,
        )
        if r["reached"]:
            return setting, tries
    return None, tries


def _summary(runs: list[dict[str, Any]]) -> dict[str, Any]:
    return {
        "wall_s": spread([r["wall"] for r in runs]),
        "cpu_s": spread([r["cpu"] for r in runs]),
        "min_ess": spread([r["min_ess"] for r in runs]),
        "max_rhat": spread([r["max_rhat"] for r in runs]),
        "reached": sum(r["reached"] for r in runs),
        "runs": len(runs),
        "divergences": [r.get("divergences") for r in runs],
    }


def bench_size(size: Any, rounds: int, peers: list[str], workdir: Path) -> dict[str, Any]:
    run_file, lp, problem = build_problem(size, workdir)
    out: dict[str, Any] = {"data_points": len(problem["F"]), "peers": {}}
    chosen = {}
    for peer in PEERS:
        if peer not in peers or not installed(peer):
            out["peers"][peer] = {"status": "peer not installed"}
            continue
        for variant in VARIANTS:
            check = density_check(peer, variant, lp, problem, workdir)
            setting, tries = _search(peer, variant, problem, workdir)
            out["peers"][f"{peer} {variant}"] = {
                "density_check": check,
                "setting": setting,
                "tries": tries,
            }
            if setting is not None:
                chosen[f"{peer} {variant}"] = (peer, variant, setting)
    ours, theirs = [], {key: [] for key in chosen}
    if not any(installed(peer) for peer in peers):
        return out  # nothing to compare against: no run of ours either
    for i in range(rounds):  # interleaved: the load hits every tool alike
        ours.append(ours_once(run_file, workdir, f"{size}-{i}"))
        for key, (peer, variant, setting) in chosen.items():
            theirs[key].append(peer_once(peer, variant, problem, setting, i + 1, workdir))
    out["ours"] = _summary(ours)
    for key, runs in theirs.items():
        entry = out["peers"][key] | _summary(runs)
        entry["ratio_wall"] = entry["wall_s"]["median"] / out["ours"]["wall_s"]["median"]
        entry["ratio_cpu"] = entry["cpu_s"]["median"] / out["ours"]["cpu_s"]["median"]
        entry["ratio_cpu_paired"] = spread(
            [p["cpu"] / o["cpu"] for p, o in zip(runs, ours, strict=True)]
        )
        out["peers"][key] = entry
    return out


def bench_peers(rounds: int, sizes=SIZES, peers=tuple(PEERS), workdir=None) -> dict[str, Any]:
    """Every size: the density checks, the ladder search, then ``rounds`` timed rounds.

    Files (problems, results, run folders) go to ``workdir``, a temporary folder if None.
    """
    result: dict[str, Any] = {
        "target_ratio": TARGET_RATIO,
        "installed": {peer: installed(peer) for peer in PEERS},
        "versions": _versions(),
        "sizes": {},
    }
    scratch = tempfile.TemporaryDirectory() if workdir is None else contextlib.nullcontext(workdir)
    with scratch as d:
        for size in sizes:
            result["sizes"][str(size)] = bench_size(size, rounds, list(peers), Path(d))
    return result


def _versions() -> dict[str, str]:
    from importlib import metadata

    out = {}
    for name in ("numpyro", "jax", "jaxlib", "pymc", "pytensor"):
        try:
            out[name] = metadata.version(name)
        except metadata.PackageNotFoundError:
            out[name] = "not installed"
    return out


def peers_lines(r: dict[str, Any]) -> list[str]:
    """The report of this section (Markdown lines)."""
    lines = [f"## l. peers: time-to-quality (ESS >= {MIN_ESS:.0f}, R-hat < {MAX_RHAT})", ""]
    lines.append("versions: " + ", ".join(f"{k} {v}" for k, v in r["versions"].items()))
    lines.append("")
    for size, s in r["sizes"].items():
        lines += [f"### {size} ({s['data_points']} data points)", ""]
        if "ours" not in s:
            lines.append("no peer installed, so nothing timed (`make bench-peers`)")
        else:
            o = s["ours"]
            lines.append(
                f"bayes_tactile run: wall {fmt(o['wall_s'], ' s')}, CPU {fmt(o['cpu_s'], ' s')}, "
                f"min ESS {fmt(o['min_ess'])}, reached {o['reached']}/{o['runs']}"
            )
        lines += [
            "",
            "| peer | density check | warm-up, draws | wall | CPU | reached | "
            f"CPU ratio (target >= {TARGET_RATIO:g}x) |",
            "|---|---|---|---|---|---|---|",
        ]
        for key, p in s["peers"].items():
            if "status" in p:
                lines.append(f"| {key} | {p['status']} | | | | | |")
                continue
            check = f"{p['density_check']['max_rel']:.1g}"
            if p["setting"] is None:
                last = p["tries"][-1]
                lines.append(
                    f"| {key} | {check} | not reached up to {tuple(last['setting'])} (ESS "
                    f"{last['min_ess']:.0f}, R-hat {last['max_rhat']:.3f}) | | | | - |"
                )
                continue
            met = "met" if p["ratio_cpu"] >= TARGET_RATIO else "not met"
            lines.append(
                f"| {key} | {check} | {tuple(p['setting'])} | {fmt(p['wall_s'], ' s')} | "
                f"{fmt(p['cpu_s'], ' s')} | {p['reached']}/{p['runs']} | "
                f"{p['ratio_cpu']:.2f}x (paired {fmt(p['ratio_cpu_paired'], 'x')}; wall "
                f"{p['ratio_wall']:.2f}x): {met} |"
            )
        lines.append("")
    return lines
