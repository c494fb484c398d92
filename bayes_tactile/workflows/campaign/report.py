"""The campaign report, ``report/index.html``.

A forest plot of each parameter across members, a LOO comparison of the likelihood
choices for members that share their data, and the prior sensitivity of every
posterior median.
"""

from __future__ import annotations

import hashlib
import math
from collections.abc import Mapping, Sequence
from pathlib import Path
from typing import Any

import numpy as np

from bayes_tactile import __version__
from bayes_tactile.physics import parameters
from bayes_tactile.physics.parameters import DERIVED
from bayes_tactile.workflows.campaign.config import Campaign
from bayes_tactile.workflows.campaign.members import Member
from bayes_tactile.workflows.campaign.results import (
    compare_likelihoods,
    prior_sensitivity,
    worst_diagnostics,
)


def _short_labels(members: Sequence[Member]) -> list[str]:
    """Row labels from the settings that differ between ``members`` (the name if none do)."""
    keys = [
        k
        for k in dict.fromkeys(k for m in members for k in m.settings)
        if len({str(m.settings.get(k)) for m in members}) > 1
    ]
    if not keys:
        return [m.name for m in members]
    return [", ".join(str(m.settings.get(k)) for k in keys) for m in members]


def _display(value: float | None, name: str, digits: int = 4) -> str:
    from bayes_tactile.reporting.plots.style import parameter_scale

    if value is None or not math.isfinite(value):
        return ""
    return f"{value * parameter_scale(name):.{digits}g}"


def _banners(report: Any, members: Sequence[Member], details: Mapping[str, Any]) -> None:
    failed = [m for m in members if details[m.name]["status"] == "failed"]
    if failed:
        report.banner(
            f"{len(failed)} of {len(members)} members failed: "
            + "; ".join(f"{m.name}: {details[m.name]['message']}" for m in failed),
            title="FAILED MEMBERS",
        )
    unfinished = [m for m in members if details[m.name]["status"] in ("pending", "interrupted")]
    if unfinished:
        report.banner(
            f"{len(unfinished)} members are not finished; run the campaign again to resume them.",
            title="INCOMPLETE",
            level="warning",
        )
    not_converged = [m for m in members if details[m.name]["status"] == "not_converged"]
    if not_converged:
        report.banner(
            "Not converged (step cap reached): "
            + ", ".join(m.name for m in not_converged)
            + ". Their numbers are shown but should not be used.",
            level="warning",
        )


def _overview(
    report: Any, campaign: Campaign, details: Mapping[str, Any], executor: str, counts: dict
) -> None:
    members = campaign.members
    overview = report.section("Members")
    overview.paragraph(
        f"{len(members)} members ({', '.join(f'{v} {k}' for k, v in counts.items())}); grid: "
        + "; ".join(
            f"{axis}: {', '.join(map(str, labels))}" for axis, labels in campaign.axes.items()
        )
        + (f". Executed on: {executor}." if executor else ".")
    )
    table_rows = []
    for m in members:
        d = details[m.name]
        s = d["summary"]
        mu0 = s["parameters"].get("mu0") if s else None
        interval = [_display(mu0[k], "mu0") for k in ("q50", "q05", "q95")] if mu0 else []
        loo_result = d["loo"] or {}
        table_rows.append(
            [
                m.name,
                d["status"],
                round(d["wall_time_s"], 1),
                "{} [{}, {}]".format(*interval) if interval else "",
                *(worst_diagnostics(s) if s else (None, None)),
                loo_result.get("elpd_loo"),
                loo_result.get("pareto_k_max"),
                d["message"][:200],
            ]
        )
    overview.table(
        table_rows,
        header=[
            "member",
            "status",
            "wall time (s)",
            "mu0 (kPa): median [90%]",
            "max R-hat",
            "min bulk ESS",
            "elpd-LOO",
            "max Pareto k",
            "message",
        ],
    )
    overview.paragraph(
        "The full table, with every parameter's quantiles in SI units, is campaign.csv."
    )


def _forest_section(
    report: Any, members: Sequence[Member], details: Mapping[str, Any], folder: Path
) -> None:
    from bayes_tactile.reporting.plots.campaign import forest_plot
    from bayes_tactile.reporting.plots.io import save_figure

    finished = [m for m in members if details[m.name]["summary"] is not None]
    if finished:
        names = parameters.order(
            n
            for m in finished
            for n, e in details[m.name]["summary"]["parameters"].items()
            if not e.get("fixed")
        )
        # mu0 and the sampled parameters; not the other transforms of C1, C2, q
        names = [n for n in names if n == "mu0" or n not in DERIVED]
        intervals = {
            n: np.array(
                [
                    [
                        details[m.name]["summary"]["parameters"].get(n, {}).get(k, math.nan)
                        for k in ("q05", "q50", "q95")
                    ]
                    for m in finished
                ],
                dtype=float,
            )
            for n in names
        }
        fig = forest_plot(
            _short_labels(finished),
            intervals,
            groups=[str(m.settings.get("likelihood", "")) for m in finished],
        )
        files = save_figure(fig, folder / "forest")
        section = report.section("Each parameter across members")
        section.figure(
            files["png"],
            pdf=files["pdf"],
            caption=(
                "Posterior median (marker) and 90% interval (5th-95th percentile, line) of each "
                "sampled parameter and mu0 = C1 - C2, one row per finished member, colour and "
                "marker by likelihood. C1 and C2 one by one are fixed by the prior, not the data "
                "(only mu0 is; docs/paper.md §6)."
            ),
        )


def _loo_section(report: Any, members: Sequence[Member], details: Mapping[str, Any]) -> None:
    comparisons = compare_likelihoods(members, details)
    section = report.section("LOO comparison of the likelihood choices")
    section.paragraph(
        "PSIS-LOO with one displacement left out at a time: the pointwise log-likelihood of a draw "
        "is the sum over the observables measured at that displacement (force and capacitance). "
        "Members are compared only when they share dataset, design, prior and seed. elpd_diff is "
        "the difference to the best model and dse its standard error; with five data points a "
        "difference below about 2 dse says little. Pareto k above 0.7 marks a LOO estimate that "
        "cannot be trusted (often the 90 um force, docs/paper.md §8)."
    )
    if not comparisons:
        section.paragraph("No group of finished members differs in the likelihood alone.")
    for comp in comparisons:
        section.subheading(comp["group"])
        if "note" in comp:
            section.paragraph(comp["note"])
            continue
        columns = ("likelihood", "rank", "elpd_loo", "se", "p_loo", "elpd_diff", "dse", "weight")
        section.table(
            [[*(r[c] for c in columns), "yes" if r["warning"] else "no"] for r in comp["rows"]],
            header=[*columns, "Pareto k warning"],
        )
        if comp["warnings"]:
            section.bullets(f"ArviZ: {w}." for w in comp["warnings"])


def _sensitivity_section(
    report: Any, campaign: Campaign, details: Mapping[str, Any], folder: Path
) -> None:
    from bayes_tactile.reporting.plots.campaign import sensitivity_plot
    from bayes_tactile.reporting.plots.io import save_figure

    members = campaign.members
    sensitivities = prior_sensitivity(members, details, campaign.axes.get("prior", []))
    section = report.section("Prior sensitivity")
    section.paragraph(
        "Shift of each posterior median from the reference prior (the first in the campaign file), "
        "in units of the reference posterior sd, (median - median_ref) / sd_ref, and in units of "
        "the other member's posterior sd. |shift| < 1: the prior moves the answer by less than its "
        "uncertainty. The data fix mu0 = C1 - C2 but not C1 and C2 one by one (docs/paper.md §6): "
        "those follow the prior, so a narrow prior can move them by many of its own sds while the "
        "shift in the wide reference's sd stays small."
    )
    if not sensitivities:
        section.paragraph("No group of finished members differs in the prior alone.")
    for sens in sensitivities:
        section.subheading(f"{sens['group']} (reference prior: {sens['reference']})")
        rows = []
        for n in sens["parameters"]:
            pairs = zip(sens["shifts"][n], sens["shifts_own"][n], strict=True)
            rows.append([n, *("" if x is None else round(x, 3) for pair in pairs for x in pair)])
        header = ["parameter"]
        for p in sens["priors"]:
            header += [f"shift under {p} (reference sd)", f"shift under {p} (its sd)"]
        section.table(rows, header=header)
        shown = [n for n in sens["parameters"] if any(v is not None for v in sens["shifts"][n])]
        if shown:
            fig = sensitivity_plot(
                shown,
                sens["priors"],
                np.array(
                    [[math.nan if v is None else v for v in sens["shifts"][n]] for n in shown],
                    dtype=float,
                ),
            )
            stem = "sensitivity-" + hashlib.sha256(sens["group"].encode()).hexdigest()[:8]
            files = save_figure(fig, folder / stem)
            section.figure(
                files["png"],
                pdf=files["pdf"],
                caption=(
                    f"Posterior median shift from the {sens['reference']} prior, in units of the "
                    "reference posterior sd; the shaded band marks |shift| < 1."
                ),
            )


def write_campaign_report(
    campaign: Campaign,
    details: Mapping[str, Any],
    folder: Path,
    *,
    executor: str = "",
) -> Path:
    """Write ``folder/index.html`` and its figures; ``details`` as from :func:`campaign_table`."""
    from bayes_tactile.reporting.html import Report

    folder.mkdir(parents=True, exist_ok=True)
    members = campaign.members
    statuses = [details[m.name]["status"] for m in members]
    counts = {s: statuses.count(s) for s in dict.fromkeys(statuses)}
    report = Report(
        f"Campaign {campaign.name}",
        subtitle=campaign.description or None,
        footer=f"bayes_tactile {__version__}; campaign file {campaign.source}",
    )
    _banners(report, members, details)
    _overview(report, campaign, details, executor, counts)
    _forest_section(report, members, details, folder)
    _loo_section(report, members, details)
    _sensitivity_section(report, campaign, details, folder)
    return report.write(folder / "index.html")
