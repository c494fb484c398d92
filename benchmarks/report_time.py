"""p. ``bayes-tactile report`` of the paper run and of a 500-point run: the 5 s target.

Both runs are made once (``runs/paper-table1.toml``, and the 500-point synthetic
problem of section k.); then the whole ``report`` command is timed in a fresh
interpreter (wall and CPU of the child, as a user waits for it), for this tree and,
in the same session, for a reference commit unpacked into a temporary folder
(``git archive`` of :data:`BEFORE`, the report before its figures were written once
per format and its bands drawn from fewer draws), the two alternated, so they are
measured under the same load; the load average is recorded before and after. Where
the time goes is split by section in this process (CPU seconds of each section
function and of writing the figures).

Target: the paper run's report in at most 5 s (wall, fresh interpreter). On a
machine shared with other jobs the CPU time is the figure to compare.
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

from benchmarks.common import ROOT, RUN_FILE, fmt, spread
from benchmarks.runscale import write_problem

#: The commit the report is compared with (before the figure-writing speed-ups).
BEFORE = "c0cca7c"
TARGET_S = 5.0
POINTS = 500


def _command(root: Path, run_dir: Path, out: Path) -> dict[str, float]:
    """Wall and CPU seconds of ``bayes-tactile report`` from ``root`` in a fresh interpreter."""
    env = dict(os.environ, PYTHONPATH=str(root))
    cmd = [sys.executable, "-m", "bayes_tactile.cli", "report", str(run_dir), "--out", str(out)]
    t = time.perf_counter()
    proc = subprocess.Popen(
        cmd, env=env, cwd=root, stdout=subprocess.DEVNULL, stderr=subprocess.PIPE
    )
    _, status, usage = os.wait4(proc.pid, 0)
    wall = time.perf_counter() - t
    err = proc.stderr.read().decode() if proc.stderr else ""
    if proc.stderr:
        proc.stderr.close()
    if os.waitstatus_to_exitcode(status) != 0:
        raise RuntimeError(f"{' '.join(cmd)} failed: {err[-2000:]}")
    return {"wall": wall, "cpu": usage.ru_utime + usage.ru_stime}


@contextlib.contextmanager
def _reference_tree(ref: str):
    """The source tree of commit ``ref`` (``git archive``) in a temporary folder."""
    with tempfile.TemporaryDirectory(prefix="bt-report-before-") as tmp:
        archive = subprocess.run(
            ["git", "-C", str(ROOT), "archive", "--format=tar", ref],
            check=True,
            capture_output=True,
        ).stdout
        subprocess.run(["tar", "-x", "-C", tmp], input=archive, check=True)
        yield Path(tmp)


def _sections(run_dir: Path, out: Path) -> dict[str, float]:
    """CPU seconds of each report section in this process, and of writing its figures."""
    from bayes_tactile.reporting import report
    from bayes_tactile.reporting.plots import io as figure_io
    from bayes_tactile.reporting.sections import common
    from bayes_tactile.rundir.read import load_run

    cpu: dict[str, float] = {"figures": 0.0}
    save = figure_io.save_figure

    def timed_save(*args: Any, **kwargs: Any) -> Any:
        t = time.process_time()
        try:
            return save(*args, **kwargs)
        finally:
            cpu["figures"] += time.process_time() - t

    t = time.process_time()
    run = load_run(run_dir)
    cpu["load_run"] = time.process_time() - t
    out.mkdir(parents=True, exist_ok=True)
    ctx = common.make_context(run, out, report.MAX_DRAWS)
    import bayes_tactile.reporting.plots as plots

    plots.save_figure = timed_save
    try:
        for section in report.SECTIONS:
            t = time.process_time()
            section(ctx)
            cpu[section.__module__.rsplit(".", 1)[-1]] = time.process_time() - t
    finally:
        plots.save_figure = save
    return cpu


def bench_report_time(repeats: int, before: str | None = BEFORE) -> dict[str, Any]:
    """The report command's time for the paper run and a 500-point run, this tree and ``before``."""
    from bayes_tactile.workflows.run import run

    result: dict[str, Any] = {"before": before, "target_s": TARGET_S, "points": POINTS}
    with tempfile.TemporaryDirectory(prefix="bt-report-time-") as tmp:
        folder = Path(tmp)
        runs = {
            "paper": run(RUN_FILE, out=folder / "paper", progress=False).directory,
            f"{POINTS} points": run(
                write_problem(folder, POINTS), out=folder / "large", progress=False
            ).directory,
        }
        trees = {"after": ROOT}
        result["load_before"] = os.getloadavg()[0]
        with contextlib.ExitStack() as stack:
            if before:
                trees["before"] = stack.enter_context(_reference_tree(before))
            for label, run_dir in runs.items():
                times: dict[str, list[dict[str, float]]] = {which: [] for which in trees}
                # Alternated, so a change of the machine's load falls on both trees.
                for i in range(repeats):
                    for which, tree in trees.items():
                        out = folder / f"rep-{which}-{label}-{i}"
                        times[which].append(_command(tree, run_dir, out))
                row: dict[str, Any] = {}
                for which, measured in times.items():
                    row[f"{which}_wall_s"] = spread([t["wall"] for t in measured])
                    row[f"{which}_cpu_s"] = spread([t["cpu"] for t in measured])
                row["sections_cpu_s"] = _sections(run_dir, folder / f"sections-{label}")
                result[label] = row
        result["load_after"] = os.getloadavg()[0]
    return result


def report_time_lines(r: dict[str, Any]) -> list[str]:
    """Markdown lines of :func:`bench_report_time`'s results."""
    lines = [
        "## p. bayes-tactile report, fresh interpreter (wall, CPU)",
        "",
        f"this tree against {r['before']} (before the figure-writing speed-ups), same "
        f"session, alternated; load average {r['load_before']:.1f} before, "
        f"{r['load_after']:.1f} after",
        "",
        "| run | before | after | after: CPU by part |",
        "|---|---|---|---|",
    ]
    for label in ("paper", f"{r['points']} points"):
        row = r[label]
        before = (
            f"{fmt(row['before_wall_s'], ' s')}, CPU {fmt(row['before_cpu_s'], ' s')}"
            if "before_wall_s" in row
            else "-"
        )
        after = f"{fmt(row['after_wall_s'], ' s')}, CPU {fmt(row['after_cpu_s'], ' s')}"
        parts = ", ".join(f"{k} {v:.2f}" for k, v in row["sections_cpu_s"].items())
        lines.append(f"| {label} | {before} | {after} | {parts} |")
    paper = r["paper"]["after_wall_s"]["median"]
    cpu = r["paper"]["after_cpu_s"]["median"]
    verdict = "met" if paper <= r["target_s"] else "MISSED"
    lines += [
        "",
        f"target: paper run at most {r['target_s']:g} s (wall): {verdict} "
        f"(CPU {cpu:.3g} s, {'within' if cpu <= r['target_s'] else 'above'} the target "
        "whatever the load)",
        "",
    ]
    return lines
