"""q. This checkout against others (e.g. the last release) on the paper's run: time to quality.

``python -m benchmarks.versions --other 0.7.1=/path/to/checkout [--other ...]``

Every checkout runs with the same interpreter, its own directory first on
``PYTHONPATH``, round by round in turn (so that the machine's load, shared with other
work, hits all alike):

* **fresh**: ``bayes-tactile run runs/paper-table1.toml --no-progress`` (``python -m
  bayes_tactile.cli``) in a new interpreter: wall and CPU time of the child (its
  rusage), and the smallest bulk or tail ESS over the sampled parameters of its
  summary.json over the wall time. Budget: under 3 s.
* **warm**: one interpreter per checkout and size runs ``workflows.run.run`` once
  untimed, then ``repeats`` times timed: wall and CPU time of the call, the smallest
  bulk ESS over the sampled parameters (the runs stop at ESS 400), and that ESS per
  second of CPU. Sizes: the paper's five points and 50 and 500 synthetic points of
  the paper's sensor (the files of ``runscale.write_problem``). Budget: at least 0.75x
  the last release's ESS per second at every size.
"""

from __future__ import annotations

import argparse
import json
import os
import subprocess
import sys
import tempfile
import time
from pathlib import Path
from typing import Any

from benchmarks.common import ROOT, RUN_FILE, spread
from benchmarks.runscale import write_problem

SIZES = ("paper", 50, 500)

_WARM = """
import json, sys, tempfile, time
from pathlib import Path
from bayes_tactile.workflows.run import run

run_file, repeats = Path(sys.argv[1]), int(sys.argv[2])
out = []
with tempfile.TemporaryDirectory() as d:
    run(run_file, out=Path(d) / "warm", progress=False)
    for i in range(repeats):
        c, w = time.process_time(), time.perf_counter()
        summary = run(run_file, out=Path(d) / f"run{i}", progress=False).summary
        out.append({"wall": time.perf_counter() - w, "cpu": time.process_time() - c,
                    "summary": summary})
print(json.dumps(out, default=float))
"""


def _min_ess(summary: dict[str, Any], kinds: tuple[str, ...] = ("ess_bulk", "ess_tail")) -> float:
    parameters = summary["parameters"]
    return min(float(parameters[n][k]) for n in summary["sampled"] for k in kinds)


def _env(checkout: Path) -> dict[str, str]:
    return dict(os.environ, PYTHONPATH=str(checkout))


def fresh_run(checkout: Path) -> dict[str, float]:
    """One fresh ``bayes-tactile run`` of the paper's run file of ``checkout``."""
    with tempfile.TemporaryDirectory() as d:
        cmd = [sys.executable, "-m", "bayes_tactile.cli", "run", str(RUN_FILE), "--no-progress"]
        cmd += ["--out", f"{d}/run"]
        t = time.perf_counter()
        proc = subprocess.Popen(
            cmd, env=_env(checkout), cwd=d, stdout=subprocess.DEVNULL, stderr=subprocess.PIPE
        )
        _, status, usage = os.wait4(proc.pid, 0)
        wall = time.perf_counter() - t
        err = proc.stderr.read().decode() if proc.stderr else ""
        if os.waitstatus_to_exitcode(status) != 0:
            raise RuntimeError(f"{checkout}: {' '.join(cmd)} failed: {err[-2000:]}")
        summary = json.loads(Path(f"{d}/run/summary.json").read_text())
    ess = _min_ess(summary)
    return {
        "wall": wall,
        "cpu": usage.ru_utime + usage.ru_stime,
        "min_ess": ess,
        "ess_per_s": ess / wall,
    }


def warm_runs(checkout: Path, run_file: Path, repeats: int) -> list[dict[str, float]]:
    """``repeats`` timed runs of ``run_file`` in one warm interpreter of ``checkout``."""
    proc = subprocess.run(
        [sys.executable, "-c", _WARM, str(run_file), str(repeats)],
        env=_env(checkout),
        cwd=tempfile.gettempdir(),
        capture_output=True,
        text=True,
    )
    if proc.returncode != 0:
        raise RuntimeError(f"{checkout}: warm runs of {run_file} failed: {proc.stderr[-2000:]}")
    out = []
    for r in json.loads(proc.stdout.strip().splitlines()[-1]):
        ess = _min_ess(r["summary"], ("ess_bulk",))
        out.append(
            {
                "wall": r["wall"],
                "cpu": r["cpu"],
                "steps": r["summary"]["steps"],
                "min_ess": ess,
                "ess_per_cpu_s": ess / r["cpu"],
            }
        )
    return out


def bench_versions(others: dict[str, Path], repeats: int) -> dict[str, Any]:
    """The fresh and warm figures of this checkout and ``others`` (name -> checkout)."""
    checkouts = {"this": ROOT, **others}
    fresh: dict[str, list] = {name: [] for name in checkouts}
    warm: dict[str, dict] = {name: {str(s): [] for s in SIZES} for name in checkouts}
    loads = [os.getloadavg()[0]]
    with tempfile.TemporaryDirectory() as d:
        files = {"paper": RUN_FILE, **{n: write_problem(Path(d), n) for n in SIZES[1:]}}
        for _ in range(repeats):
            for name, path in checkouts.items():
                fresh[name].append(fresh_run(path))
        loads.append(os.getloadavg()[0])
        for size in SIZES:
            for name, path in checkouts.items():
                warm[name][str(size)] = warm_runs(path, files[size], repeats)
            loads.append(os.getloadavg()[0])

    def table(rows: list[dict[str, float]]) -> dict[str, Any]:
        return {k: spread([r[k] for r in rows]) for k in rows[0]}

    return {
        "load_average": loads,
        "fresh": {n: table(rows) for n, rows in fresh.items()},
        "warm": {n: {s: table(rows) for s, rows in by.items()} for n, by in warm.items()},
    }


def main() -> None:
    """Print the figures as JSON."""
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--other", action="append", default=[], metavar="NAME=PATH")
    parser.add_argument("--repeats", type=int, default=3)
    args = parser.parse_args()
    others = {}
    for item in args.other:
        name, _, path = item.partition("=")
        others[name] = Path(path).resolve()
    print(json.dumps(bench_versions(others, args.repeats), indent=1, default=float))


if __name__ == "__main__":
    main()
