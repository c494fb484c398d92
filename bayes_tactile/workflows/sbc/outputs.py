"""The result files of an SBC: ``ranks.csv``, ``sbc.json``, figures, ``index.html``, ``README.md``.

``rank_histograms.png/pdf`` show the rank histograms with Talts et al.'s pointwise
99% binomial band per bin, ``ecdf_difference.png/pdf`` the ECDF of the fractional
ranks minus the uniform CDF with the simultaneous band of Säilynoja, Bürkner &
Vehtari (2022). Every page and the command line say "too few replicates to test"
rather than "uniform" or "calibrated" when there are fewer replicates than
:func:`~bayes_tactile.workflows.sbc.uniformity.minimum_replicates`.
"""

from __future__ import annotations

import datetime as _dt
import subprocess
from collections.abc import Mapping, Sequence
from pathlib import Path
from typing import Any

from bayes_tactile import __version__


def git_commit(path: Path) -> str | None:
    """The commit checked out at ``path`` (None outside a git work tree or without git)."""
    try:
        out = subprocess.run(
            ["git", "-C", str(path), "rev-parse", "HEAD"],
            capture_output=True,
            text=True,
            timeout=10,
            check=False,
        )
    except (OSError, subprocess.SubprocessError):
        return None
    return out.stdout.strip() or None if out.returncode == 0 else None


def verdict_text(report: Mapping[str, Any]) -> str:
    """One line on the whole SBC: calibrated, miscalibrated, or too few replicates to test."""
    if report["verdict"] == "too few replicates":
        needed = report["min_replicates"]
        least = f"at least {needed}" if needed is not None else "more (or other bins)"
        return (
            f"too few replicates to test: {report['n']} finished, {least} needed for "
            f"{report['minimum_power']:.0%} power against a posterior "
            f"{report['miscalibration_sd_ratio']:g} times too narrow"
        )
    return report["verdict"]


def _write_ranks_csv(rows: list[dict[str, Any]], path: Path) -> Path:
    from bayes_tactile.reporting.html import write_table_csv

    header = list(rows[0]) if rows else ["replicate"]
    return write_table_csv([[row[h] for h in header] for row in rows], header, path)


def _summary(result: Any, command: Sequence[str], times: Mapping[str, Any]) -> dict[str, Any]:
    cfg = result.config
    return {
        "name": cfg.name,
        "source": cfg.source,
        "description": cfg.description,
        "command": list(command),
        "version": __version__,
        "git_commit": times["commit"],
        "started": times["started"],
        "finished": times["finished"],
        "wall_time_s": result.wall_time_s,
        "replicate_wall_time_s_total": times["replicate_wall_time_s"],
        "fits_first_start": times["span"][0],
        "fits_last_end": times["span"][1],
        "fits_elapsed_s": times["span"][2],
        "replicates": cfg.replicates,
        "draws_L": cfg.draws,
        "seed": cfg.seed,
        "counts": result.counts,
        "complete": result.complete,
        "misspecified_simulation": cfg.misspecified,
        "run": cfg.run.to_dict(),
        "simulate_likelihood": cfg.simulate_likelihood.to_dict(),
        "displacements_m": cfg.U.tolist(),
        "parameters": list(cfg.parameters),
        "uniformity": result.report,
    }


def _banners(report: Any, result: Any) -> None:
    cfg, u = result.config, result.report
    if not result.complete:
        report.banner(
            f"Incomplete: {result.counts}. The tests use the {u['n'] if u else 0} finished "
            "replicates; run the command again to finish the others.",
            title="INCOMPLETE",
            level="warning",
        )
    if cfg.misspecified:
        report.banner(
            "The data are simulated with a different noise model from the fit's "
            "([simulate.likelihood]): a deliberate mismatch, which SBC should detect.",
            title="DELIBERATE MISMATCH",
            level="info",
        )
    if u is not None and u["verdict"] == "miscalibrated":
        rejected = [p for p, v in u["parameters"].items() if v["rejected"]]
        report.banner(
            f"Ranks not uniform for {', '.join(rejected)} (Holm-corrected chi-square, "
            f"level {cfg.alpha:g}).",
            title="MISCALIBRATED",
        )
    elif u is not None and u["verdict"] == "too few replicates":
        report.banner(
            f"No parameter rejected, but {verdict_text(u)}: the test could not have told.",
            title="TOO FEW REPLICATES TO TEST",
            level="warning",
        )


def _setup_section(report: Any, result: Any, command: Sequence[str], times: Mapping) -> None:
    cfg, span = result.config, times["span"]
    setup = report.section("Set-up")
    setup.paragraph(
        f"{cfg.replicates} replicates: truth from the prior {cfg.run.prior}, data simulated at "
        f"{len(cfg.U)} displacements ({', '.join(f'{x * 1e6:g}' for x in cfg.U)} um) with "
        + "; ".join(o.describe() for o in cfg.simulate_likelihood.observables)
        + ", then the full sampler ("
        + f"{cfg.run.sampler.ensembles} ensembles x {cfg.run.sampler.walkers} "
        f"walkers, until {cfg.run.sampler.tau_factor:g} tau or {cfg.run.sampler.max_steps} steps; "
        "draws "
        f"thinned by tau) and the rank of each true value among L = {cfg.draws} evenly spaced "
        "posterior draws."
    )
    setup.table([[k, v] for k, v in result.counts.items()], header=["replicate status", "count"])
    setup.paragraph(
        f"Run time: the fits ran from {span[0]} to {span[1]} ({span[2] / 3600:.2f} h elapsed; "
        f"{times['replicate_wall_time_s'] / 3600:.2f} h of fits added over workers); this call "
        f"took {result.wall_time_s:.0f} s. Command: {' '.join(command)}"
    )


def _tests_section(report: Any, result: Any, folder: Path, outputs: dict[str, Path]) -> None:
    from bayes_tactile.reporting.html import Mark
    from bayes_tactile.reporting.plots.io import save_figure
    from bayes_tactile.reporting.plots.sbc import ecdf_difference_plot, rank_histograms

    cfg, u = result.config, result.report
    tests = report.section("Uniformity tests")
    needed = u["min_replicates"]
    tests.paragraph(
        f"Pearson chi-square on {u['bins']} equal-probability bins of the ranks ({u['n']} "
        f"replicates, expected {u['n'] / u['bins']:.1f} per bin), Holm-corrected over the "
        f"{len(u['parameters'])} parameters; reject at {u['alpha']:g}. "
        + (
            f"The test reaches {u['minimum_power']:.0%} power against a posterior "
            f"{u['miscalibration_sd_ratio']:g} times too narrow from {needed} replicates; "
            "with fewer, a parameter that is not rejected is reported as too few to test. "
            if needed is not None
            else "No number of replicates gives these bins power against a too narrow posterior. "
        )
        + f"Second opinion: the simultaneous {1 - u['alpha']:.0%} ECDF "
        "band of Säilynoja, Bürkner & Vehtari (2022), simulation method."
    )
    marks = {"rejected": False, "uniform": True, "too few to test": None}
    tests.table(
        [
            [
                p,
                v["chi2"],
                v["df"],
                v["p"],
                v["p_holm"],
                Mark(marks[v["decision"]], v["decision"]),
                Mark(v["ecdf_inside_band"], f"p = {v['ecdf_p']:.3g}"),
            ]
            for p, v in u["parameters"].items()
        ],
        header=["parameter", "chi-square", "df", "p", "p (Holm)", "decision", "ECDF inside band"],
    )
    figures = {
        "rank_histograms": (
            rank_histograms(result.ranks, cfg.draws, u["bins"]),
            f"Rank histograms ({u['bins']} bins). Grey band: the pointwise 99% interval of a "
            "bin count under uniformity, Binomial(N, 1/B) (Talts et al. 2018). A U shape means "
            "too narrow posteriors, a hump too wide ones, a slope a bias.",
        ),
        "ecdf_difference": (
            ecdf_difference_plot(result.ranks, cfg.draws, u["band"]),
            "ECDF of the fractional ranks minus the uniform CDF, with the simultaneous "
            f"{1 - u['alpha']:.0%} band (Säilynoja, Bürkner & Vehtari 2022): a uniform sample "
            f"stays inside everywhere with probability {1 - u['alpha']:.0%}.",
        ),
    }
    for name, (fig, caption) in figures.items():
        files = save_figure(fig, folder / name)
        outputs[name] = files["png"]
        tests.figure(files["png"], pdf=files["pdf"], caption=caption)


def _readme(result: Any, command: Sequence[str], times: Mapping[str, Any]) -> str:
    cfg, u, span, commit = result.config, result.report, times["span"], times["commit"]
    lines = [
        f"# SBC result: {cfg.name}",
        "",
        f"- command: `{' '.join(command)}`",
        f"- finished: {times['finished']} (started {times['started']}); bayes_tactile "
        f"{__version__}" + (f", commit `{commit}`" if commit else ""),
        f"- run time: fits from {span[0]} to {span[1]}, {span[2] / 3600:.2f} h elapsed "
        f"({times['replicate_wall_time_s'] / 3600:.2f} h of fits added over workers); this call "
        f"{result.wall_time_s:.0f} s",
        f"- replicates: {cfg.replicates} "
        f"({', '.join(f'{v} {k}' for k, v in result.counts.items())}); "
        f"L = {cfg.draws} draws per rank; seed {cfg.seed}",
        f"- run file under test: {cfg.run_file}; prior {cfg.run.prior}",
    ]
    if cfg.misspecified:
        lines.append(
            "- deliberate mismatch: data simulated with another noise model than the fit's"
        )
    if u is not None:
        verdict = {
            "calibrated": "**no parameter rejected**",
            "miscalibrated": "**miscalibrated**",
        }.get(u["verdict"], f"**{verdict_text(u)}**")
        lines += [
            "",
            f"Chi-square on {u['bins']} bins, Holm-corrected, level {u['alpha']:g}: {verdict}.",
            "",
            "| parameter | chi-square | df | p | p (Holm) | decision | ECDF in band (p) |",
            "|---|---|---|---|---|---|---|",
        ]
        for p, v in u["parameters"].items():
            lines.append(
                f"| {p} | {v['chi2']:.2f} | {v['df']} | {v['p']:.3g} | {v['p_holm']:.3g} | "
                f"{v['decision']} | "
                f"{'yes' if v['ecdf_inside_band'] else 'no'} ({v['ecdf_p']:.3g}) |"
            )
    lines += [
        "",
        "Files: ranks.csv (truth and rank per replicate), sbc.json (everything above), "
        "rank_histograms.png/pdf, ecdf_difference.png/pdf, index.html.",
        "",
    ]
    return "\n".join(lines)


def write_sbc_outputs(
    result: Any,
    folder: str | Path,
    *,
    started: str,
    replicate_wall_time_s: float,
    command: Sequence[str],
    span: tuple[str | None, str | None, float] = (None, None, 0.0),
) -> dict[str, Path]:
    """Write ``ranks.csv``, ``sbc.json``, the figures, ``index.html`` and ``README.md``.

    ``replicate_wall_time_s`` adds up every fit over calls and workers; ``span`` is
    the first fit's start, the last one's end and the seconds between.
    """
    from bayes_tactile.io.files import atomic_write_json, atomic_write_text
    from bayes_tactile.reporting.html import Report

    cfg = result.config
    folder = Path(folder)
    folder.mkdir(parents=True, exist_ok=True)
    outputs = {"ranks": _write_ranks_csv(result.rows, folder / "ranks.csv")}
    commit = git_commit(Path(__file__).resolve().parent)
    times = {
        "started": started,
        "finished": _dt.datetime.now(_dt.UTC).isoformat(timespec="seconds"),
        "replicate_wall_time_s": replicate_wall_time_s,
        "span": span,
        "commit": commit,
    }
    outputs["summary"] = folder / "sbc.json"
    atomic_write_json(outputs["summary"], _summary(result, command, times))

    report = Report(
        f"Simulation-based calibration: {cfg.name}",
        subtitle=cfg.description or None,
        footer=f"bayes_tactile {__version__}" + (f", commit {commit[:12]}" if commit else ""),
    )
    _banners(report, result)
    _setup_section(report, result, command, times)
    if result.report is not None:
        _tests_section(report, result, folder, outputs)
    outputs["report"] = report.write(folder / "index.html")
    outputs["readme"] = folder / "README.md"
    atomic_write_text(outputs["readme"], _readme(result, command, times))
    return outputs
