"""k. The whole ``bayes-tactile run`` against data points (5, 50, 500): the 1.5x target.

Synthetic data of the paper's sensor, made as section e. makes them (U from 10 to
400 um, the paper's parameters, 2 % noise), written as dataset CSVs beside a copy of
``runs/paper-table1.toml`` that points at them. Two measurements per size:

* the whole command from a fresh interpreter (``python -m bayes_tactile.cli run``),
  wall and CPU time of the child process (its rusage: every thread);
* the same run in this process, its CPU time split into sampling (``run_ensembles``),
  conversion (``build_inference_data``), write (``write_posterior_file``) and summary
  (``summarise``), and the size of ``posterior.nc``.

Target: the whole command at 500 points costs at most 1.5x what it
costs at 5 points, CPU time.
"""

from __future__ import annotations

import contextlib
import os
import subprocess
import sys
import tempfile
import time
from pathlib import Path
from typing import Any

import numpy as np

from benchmarks.common import ROOT, RUN_FILE, fmt, spread, synthetic_arrays

SIZES = (5, 50, 500)
TARGET_RATIO = 1.5


def write_problem(folder: Path, n: int, seed: int = 6) -> Path:
    """A dataset CSV of ``n`` synthetic points and a run file for it; returns the run file."""
    from bayes_tactile.physics.design import PAPER

    U, F, dC = synthetic_arrays(PAPER, n, np.random.default_rng(seed))
    csv = folder / f"synthetic-{n}.csv"
    lines = [
        "# bayes_tactile dataset v1",
        f"# name: synthetic-{n}",
        "# design: paper",
        "# dC_convention: C - C0",
        "U [um],F [N],dC [fF]",
    ]
    lines += [f"{u * 1e6:.9g},{f:.9g},{c * 1e15:.9g}" for u, f, c in zip(U, F, dC, strict=True)]
    csv.write_text("\n".join(lines) + "\n")
    text = RUN_FILE.read_text()
    text = text.replace('dataset = "paper-table1"', f'dataset = "{csv.name}"')
    text = text.replace('name = "paper-table1"', f'name = "synthetic-{n}"')
    sensor = (RUN_FILE.parent / "../sensors/paper-20um.toml").resolve()
    text = text.replace('file = "../sensors/paper-20um.toml"', f'file = "{sensor}"')
    run_file = folder / f"synthetic-{n}.toml"
    run_file.write_text(text)
    return run_file


def whole_command(run_file: Path, out: Path) -> dict[str, float]:
    """Wall and CPU seconds of ``bayes-tactile run`` in a fresh interpreter."""
    env = dict(os.environ, PYTHONPATH=str(ROOT))
    cmd = [sys.executable, "-m", "bayes_tactile.cli", "run", str(run_file), "--out", str(out)]
    cmd += ["--no-progress"]
    t = time.perf_counter()
    proc = subprocess.Popen(cmd, env=env, stdout=subprocess.DEVNULL, stderr=subprocess.PIPE)
    _, status, usage = os.wait4(proc.pid, 0)
    wall = time.perf_counter() - t
    proc.returncode = os.waitstatus_to_exitcode(status)
    err = proc.stderr.read().decode() if proc.stderr else ""
    if proc.stderr:
        proc.stderr.close()
    if proc.returncode != 0:
        raise RuntimeError(f"{' '.join(cmd)} failed ({proc.returncode}): {err[-2000:]}")
    return {"wall": wall, "cpu": usage.ru_utime + usage.ru_stime}


@contextlib.contextmanager
def _timed(module: Any, names: tuple[str, ...], cpu: dict[str, float]):
    """Replace ``module.<name>`` by a wrapper adding its CPU seconds to ``cpu[name]``."""
    saved = {n: getattr(module, n) for n in names}

    def wrap(name, fn):
        def timed(*args, **kwargs):
            t = time.process_time()
            try:
                return fn(*args, **kwargs)
            finally:
                cpu[name] = cpu.get(name, 0.0) + time.process_time() - t

        return timed

    for name, fn in saved.items():
        setattr(module, name, wrap(name, fn))
    try:
        yield
    finally:
        for name, fn in saved.items():
            setattr(module, name, fn)


def split(run_file: Path, out: Path) -> dict[str, float]:
    """CPU seconds of each stage of one run in this process, and posterior.nc's size."""
    from bayes_tactile.workflows import run as run_module

    stages = ("run_ensembles", "build_inference_data", "write_posterior_file", "summarise")
    cpu: dict[str, float] = {}
    t = time.process_time()
    with _timed(run_module, stages, cpu):
        outcome = run_module.run(run_file, out=out, progress=False)
    total = time.process_time() - t
    return {
        "steps": outcome.summary["steps"],
        "sampling": cpu["run_ensembles"],
        "conversion": cpu["build_inference_data"],
        "write": cpu["write_posterior_file"],
        "summary": cpu["summarise"],
        "total": total,
        "posterior_nc_bytes": (out / "posterior.nc").stat().st_size,
    }


def bench_runscale(repeats: int, sizes: tuple[int, ...] = SIZES) -> dict[str, Any]:
    """Whole-command and per-stage CPU time at each size; the 500/5 ratio."""
    rows = []
    with tempfile.TemporaryDirectory(prefix="bt-run-scaling-") as tmp:
        folder = Path(tmp)
        run_files = {n: write_problem(folder, n) for n in sizes}
        # Warm the in-process imports so the first split does not carry them.
        split(run_files[sizes[0]], folder / "warm")
        for n in sizes:
            parts = [split(run_files[n], folder / f"split-{n}-{i}") for i in range(repeats)]
            whole = [whole_command(run_files[n], folder / f"cmd-{n}-{i}") for i in range(repeats)]
            rows.append(
                {
                    "data_points": n,
                    "command_wall_s": spread([w["wall"] for w in whole]),
                    "command_cpu_s": spread([w["cpu"] for w in whole]),
                    **{
                        key: spread([p[key] for p in parts])
                        for key in ("sampling", "conversion", "write", "summary", "total")
                    },
                    "posterior_nc_mb": parts[0]["posterior_nc_bytes"] / 1e6,
                    "steps": parts[0]["steps"],
                }
            )
    by_n = {r["data_points"]: r for r in rows}
    out: dict[str, Any] = {"rows": rows, "target_ratio": TARGET_RATIO}
    lo, hi = min(sizes), max(sizes)
    cpu = {n: row["command_cpu_s"]["median"] for n, row in by_n.items()}
    wall = {n: row["command_wall_s"]["median"] for n, row in by_n.items()}
    out["ratio_cpu"], out["ratio_wall"] = cpu[hi] / cpu[lo], wall[hi] / wall[lo]
    out["ratio_sizes"] = (lo, hi)
    # Against every smaller size too: the smallest may need more steps (a wider posterior).
    out["ratio_cpu_by_size"] = {n: cpu[hi] / cpu[n] for n in sizes if n != hi}
    return out


def runscale_lines(r: dict[str, Any]) -> list[str]:
    """The section's lines of the Markdown report: a row per size, then the ratio."""
    lines = [
        "## k. the whole `bayes-tactile run` against data points (CPU s)",
        "",
        "| data points | whole command CPU | wall | in process: steps | sampling | conversion "
        "| write | summary | posterior.nc |",
        "|---|---|---|---|---|---|---|---|---|",
    ]
    for row in r["rows"]:
        cells = [
            str(row["data_points"]),
            fmt(row["command_cpu_s"], " s"),
            fmt(row["command_wall_s"], " s"),
            str(row["steps"]),
        ]
        cells += [fmt(row[k], " s") for k in ("sampling", "conversion", "write", "summary")]
        cells.append(f"{row['posterior_nc_mb']:.1f} MB")
        lines.append("| " + " | ".join(cells) + " |")
    lo, hi = r["ratio_sizes"]
    verdict = "met" if r["ratio_cpu"] <= r["target_ratio"] else "MISSED"
    lines += [
        "",
        f"whole command, {hi} points over {lo}: CPU {r['ratio_cpu']:.2f}x (target <= "
        f"{r['target_ratio']:g}x: {verdict}); wall {r['ratio_wall']:.2f}x; CPU against "
        + ", ".join(f"{n} points {x:.2f}x" for n, x in r["ratio_cpu_by_size"].items()),
        "",
    ]
    return lines
