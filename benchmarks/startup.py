"""Fresh processes: ``--help``, ``fit`` and the paper run, with targets.

Each command runs in a new interpreter, timed from outside: wall seconds and the CPU
seconds of the child (user + system, from ``getrusage``). Targets: ``bayes-tactile
--help`` and ``bayes-tactile fit`` under 0.5 s, ``bayes-tactile run
runs/paper-table1.toml`` (to a converged posterior and every file written) under
1.5 s. Then the same run once more under :mod:`benchmarks.phases`, which says where
its time goes (imports, MAP search, sampling, posterior.nc, summary, the rest).
"""

from __future__ import annotations

import json
import resource
import subprocess
import sys
import tempfile
import time
from pathlib import Path
from typing import Any

from benchmarks.common import RUN_FILE, fmt, spread

REPOSITORY = Path(__file__).resolve().parents[1]
#: Seconds (wall, fresh process) each command is to stay under.
TARGETS = {"--help": 0.5, "fit": 0.5, "run": 1.5}


def _bayes_tactile() -> str:
    return str(Path(sys.executable).with_name("bayes-tactile"))


def _child(argv: list[str]) -> tuple[float, float, str]:
    """Wall and CPU seconds of one child process (run from the repository), its stdout."""
    before = resource.getrusage(resource.RUSAGE_CHILDREN)
    wall = time.perf_counter()
    done = subprocess.run(argv, check=True, capture_output=True, text=True, cwd=REPOSITORY)
    wall = time.perf_counter() - wall
    after = resource.getrusage(resource.RUSAGE_CHILDREN)
    cpu = (after.ru_utime - before.ru_utime) + (after.ru_stime - before.ru_stime)
    return wall, cpu, done.stdout


def bench_startup(repeats: int) -> dict[str, Any]:
    """Each command ``repeats`` times (the run at least twice), then the run's phases."""
    commands = {"--help": [_bayes_tactile(), "--help"], "fit": [_bayes_tactile(), "fit"]}
    out: dict[str, Any] = {"targets_s": TARGETS}
    with tempfile.TemporaryDirectory() as d:
        for i in range(max(2, repeats)):
            commands[f"run {i}"] = [
                _bayes_tactile(),
                "run",
                str(RUN_FILE),
                "--out",
                f"{d}/run{i}",
                "--no-progress",
            ]
        timings: dict[str, tuple[list[float], list[float]]] = {}
        for name, argv in commands.items():
            key = name.split()[0]
            walls, cpus = timings.setdefault(key, ([], []))
            for _ in range(repeats if key != "run" else 1):
                wall, cpu, _ = _child(argv)
                walls.append(wall)
                cpus.append(cpu)
        for key, (walls, cpus) in timings.items():
            out[key] = {"wall_s": spread(walls), "cpu_s": spread(cpus)}
        phases = [sys.executable, "-m", "benchmarks.phases", str(RUN_FILE), f"{d}/phases"]
        out["run_phases_s"] = json.loads(_child(phases)[2])
    return out


def startup_lines(r: dict[str, Any]) -> list[str]:
    """The report of :func:`bench_startup`: each command beside its target, the phases."""
    lines = ["## m. fresh processes", ""]
    for key, label in (
        ("--help", "bayes-tactile --help"),
        ("fit", "bayes-tactile fit"),
        ("run", "bayes-tactile run runs/paper-table1.toml --no-progress"),
    ):
        target = r["targets_s"][key]
        wall, cpu = r[key]["wall_s"], r[key]["cpu_s"]
        verdict = "met" if wall["median"] < target else "MISSED"
        lines.append(
            f"{label}: wall {fmt(wall, ' s')}, CPU {fmt(cpu, ' s')} "
            f"(target < {target:g} s wall: {verdict})"
        )
    phases = r["run_phases_s"]
    lines += ["", "where a fresh run's time goes (one run, wall / CPU s):", ""]
    lines += [f"- {name}: {t['wall']:.3f} / {t['cpu']:.3f}" for name, t in phases.items()]
    return lines + [""]
