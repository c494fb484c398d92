"""Section 6, whether the model fits: residuals, tail probabilities, PSIS-LOO, discrepancies.

Pareto k is put in ArviZ 0.23's categories: good up to ``min(1 - 1/log10(S), 0.7)``
for S draws, bad up to 1, very bad above.
"""

from __future__ import annotations

from collections.abc import Iterable

import numpy as np

from bayes_tactile.data.measurements import dataset_from_arrays
from bayes_tactile.inference import loo as model_checking
from bayes_tactile.physics import units
from bayes_tactile.predict import checks as predictive
from bayes_tactile.predict import core as predict
from bayes_tactile.reporting.html import Section
from bayes_tactile.reporting.sections.common import (
    ReportContext,
    fmt,
    num,
    predictive_checks,
    um,
    unusual_statement,
)
from bayes_tactile.reporting.sections.discrepancies import discrepancies


def good_k(n_samples: int) -> float:
    """ArviZ 0.23's good-k threshold for ``n_samples`` draws: ``min(1 - 1/log10 S, 0.7)``."""
    return float(min(1.0 - 1.0 / np.log10(n_samples), 0.7))


def k_category(k: float, threshold: float) -> str:
    """``"good"`` (k <= threshold), ``"bad"`` (<= 1), ``"very bad"`` (> 1); NaN gives ``"–"``."""
    if not np.isfinite(k):
        return "–"
    return "good" if k <= threshold else "bad" if k <= 1.0 else "very bad"


def k_counts(pareto_k: Iterable[float], threshold: float) -> dict[str, int]:
    """Counts of ``pareto_k`` per category of :func:`k_category`, in ArviZ's order."""
    words = [k_category(float(k), threshold) for k in pareto_k]
    return {c: words.count(c) for c in ("good", "bad", "very bad")}


def _n_samples(ctx: ReportContext) -> int:
    sizes = ctx.run.idata.posterior.sizes
    return int(sizes.get("chain", 1) * sizes.get("draw", 1))


def _point(ctx: ReportContext, observable: str, index: int) -> str:
    depth = f"{ctx.dataset.U[index] * units.TO_UM:g} µm"
    if observable == "F":
        return f"F at {depth}"
    if observable == "dC":
        return f"C0 − C at {depth}"
    return f"the point at {depth}"  # a joint entry (both values at one displacement)


def checking(ctx: ReportContext) -> Section:
    """Section 6: residual figure, per-observation checks, Pareto k, LOO, discrepancies."""
    from bayes_tactile.reporting import plots  # matplotlib only when drawing

    section = Section("6. Model checking")
    highlight, note = ctx.highlight()
    d, likelihood = ctx.dataset, ctx.likelihood
    used = [o for o in d.observables() if likelihood.get(o) is not None]
    checks = predictive_checks(ctx)
    fitted = dataset_from_arrays(
        d.U, d.F if "F" in used else None, d.dC if "dC" in used else None, name=d.name
    )
    panels = [
        predict.residual_bands(
            ctx.draws, ctx.design, d.U, getattr(fitted, o), o, ctx.rng, likelihood
        )
        for o in fitted.observables()
    ]
    fig = plots.residual_plot(
        panels, highlight=highlight, highlight_note=note, test=d.test, repeat=d.repeat
    )
    ctx.figure(
        section,
        "residuals",
        fig,
        "Residual of each observation (observed minus the posterior median of the mean "
        "curve) with the 50% (thick) and 90% (thin) intervals of a new observation at the "
        "same displacement. A point outside its thin bar is unusual under the fitted model.",
        pdf=False,
    )
    results = model_checking.loo(ctx.run.idata)
    threshold = good_k(_n_samples(ctx))
    # Per measured value: the LOO of its own observable.
    k_of = {
        obs: float(k)
        for r in results
        if r.label in ("F", "dC")
        for obs, k in zip(r.observations, r.pareto_k, strict=True)
    }
    _observation_table(ctx, section, checks, k_of, threshold)
    shown = [(c.observable, c.index) for c in checks]
    fig = plots.pareto_k_plot(
        [k_of.get(o, np.nan) for o in shown],
        [("F" if o == "F" else "C0−C") + f" {d.U[i] * units.TO_UM:g} µm" for o, i in shown],
        threshold=threshold,
    )
    ctx.figure(
        section,
        "pareto_k",
        fig,
        "Pareto k of every measured value (PSIS-LOO of its observable), in ArviZ's categories: "
        f"good up to {threshold:.2f} (min(1 − 1/log10 S, 0.7) for S = {_n_samples(ctx)} draws), "
        "bad up to 1, very bad above.",
        pdf=False,
    )
    section.bullets(_sentences(ctx, checks, k_of, threshold))
    _loo_table(ctx, section, results, threshold)
    return discrepancies(ctx, section)


def _observation_table(
    ctx: ReportContext,
    section: Section,
    checks: list[predictive.ObservationCheck],
    k_of: dict[tuple[str, int], float],
    threshold: float,
) -> None:
    rows, csv_rows = [], []
    for c in checks:
        unit = units.SHOWN_UNITS[c.observable]
        observed, residual, *ends = (
            units.shown(c.observable, v) for v in (c.observed, c.residual, c.lower, c.upper)
        )
        lo, hi = sorted(ends)
        k = k_of.get((c.observable, c.index), float("nan"))
        suspicious = c.observable == "F" and c.index in ctx.suspicious
        point = _point(ctx, c.observable, c.index) + (" (suspicious)" if suspicious else "")
        p, category = c.tail_probability, k_category(k, threshold)
        shown = [num(observed, 5), num(residual, 3), f"{fmt(lo)} – {fmt(hi)}", num(p, 2)]
        flag = "" if p >= 0.05 else "unusual"
        rows.append([point, unit, *shown, flag, num(k, 2), category])
        values = [observed, residual, lo, hi, p, k, category]
        csv_rows.append([c.observable, c.index, um(c.U), unit, *values])
    section.paragraph(
        "Per observation: the residual, the 90% interval of a new observation, the two-sided "
        "posterior predictive tail probability 2 min(P(y_rep ≤ y), P(y_rep ≥ y)) "
        f"(marked below 0.05: {unusual_statement([c.tail_probability for c in checks])}), "
        "and the Pareto k of PSIS-LOO (Vehtari, Gelman & Gabry "
        f"2017) in ArviZ's categories: above {threshold:.2f} ('bad') the observation is so "
        "influential that leaving it out changes the posterior more than importance sampling "
        "can follow, and its leave-one-out estimate is unreliable. Capacitance in the decrease "
        "convention C0 − C."
    )
    ctx.table(
        section,
        "observation_checks",
        ["observation", "unit", "observed", "residual", "new observation, 90%", "tail prob."]
        + ["p < 0.05", "Pareto k", "k category"],
        rows,
        csv_header="observable index U_um unit observed residual new_q05 new_q95 "
        "tail_probability pareto_k k_category".split(),
        csv_rows=csv_rows,
        summary="Every observation's check",
    )


def _suspicious_sentence(
    ctx: ReportContext, c: predictive.ObservationCheck, k_of: dict[tuple[str, int], float]
) -> str:
    k = k_of.get(("F", c.index), float("nan"))
    forces = [kk for (o, _), kk in k_of.items() if o == "F"]
    highest = bool(forces) and k >= max(forces)
    text = (
        f"The suspicious force at {c.U * units.TO_UM:g} µm sits {abs(c.residual):.3g} N "
        f"{'below' if c.residual < 0 else 'above'} the posterior median curve (tail "
        f"probability {c.tail_probability:.2g}, Pareto k {k:.2g}"
        + (", the highest among the forces" if highest else "")
        + ")."
    )
    spec = ctx.likelihood.get("F")
    if spec is not None and spec.dist.heavy_tailed and ctx.fit is not None:
        post = ctx.summary["parameters"].get("mu0", {}).get("q50")
        if post is not None:
            text += (
                f" The {spec.dist.label} force likelihood treats it as an outlier instead of "
                f"bending the curve to it: μ0 = {post * units.TO_KPA:.4g} kPa, against "
                f"{ctx.fit.mu0_Pa * units.TO_KPA:.4g} kPa from least squares"
            )
            if (c.residual < 0) == (ctx.fit.mu0_Pa < post):
                text += f", which the point pulls {'down' if c.residual < 0 else 'up'}"
            text += "."
    return text


def _sentences(
    ctx: ReportContext,
    checks: list[predictive.ObservationCheck],
    k_of: dict[tuple[str, int], float],
    threshold: float,
) -> list[str]:
    out = [
        _suspicious_sentence(ctx, c, k_of)
        for i in ctx.suspicious
        for c in checks
        if c.observable == "F" and c.index == i
    ]
    influential = sorted(
        ((k, o, i) for (o, i), k in k_of.items() if np.isfinite(k) and k > threshold),
        reverse=True,
    )
    if influential:
        ends = (0, ctx.dataset.n - 1)
        out.append(
            f"Influential values (Pareto k above {threshold:.2f}): "
            + ", ".join(
                f"{_point(ctx, o, i)} (k = {k:.2f}, {k_category(k, threshold)}"
                + (", an end point of the data" if i in ends else "")
                + ")"
                for k, o, i in influential
            )
            + ". Their leave-one-out estimates are unreliable; each carries much of the fit, "
            "which is common with few points per observable. A warning, not a failure."
        )
    elif k_of:
        out.append(
            f"Every Pareto k is at most {threshold:.2f}: the leave-one-out estimates are usable."
        )
    unusual = [c for c in checks if c.tail_probability < 0.05]
    out.append(
        f"{len(unusual)} of {len(checks)} values have a tail probability below 0.05"
        + (": " + ", ".join(_point(ctx, c.observable, c.index) for c in unusual) if unusual else "")
        + "."
    )
    return out


def _loo_table(
    ctx: ReportContext,
    section: Section,
    results: list[model_checking.LooResult],
    threshold: float,
) -> None:
    rows, csv_rows = [], []
    flagged_any, unsettled_any = [], []
    for r in results:
        counts = k_counts(r.pareto_k, threshold)
        spread = r.pareto_k_ensembles
        unsettled = [
            _point(ctx, o, i) + f" (k = {r.pareto_k[j]:.2f}; {spread.shape[0]} ensembles alone "
            f"{np.nanmin(spread[:, j]):.2f}–{np.nanmax(spread[:, j]):.2f})"
            for j, (o, i) in enumerate(r.observations)
            if spread is not None and r.unsettled(threshold)[j]
        ]
        unsettled_any += [f"{r.label}: {u}" for u in unsettled]
        flagged = [
            _point(ctx, o, i) + f" (k = {k:.2f})"
            for (o, i), k in zip(r.observations, r.pareto_k, strict=True)
            if np.isfinite(k) and k > threshold
        ]
        flagged_any += [f for f in flagged if f not in flagged_any]
        text = (
            ", ".join(f"{n} {c}" for c, n in counts.items() if n)
            + ("; " + ", ".join(flagged) if flagged else "")
            + ("; label not settled: " + ", ".join(unsettled) if unsettled else "")
        )
        n = len(r.observations)
        rows.append([r.label, n, num(r.elpd, 5), num(r.se, 3), num(r.p_loo, 3), text])
        csv_rows.append(
            [r.label, n, r.elpd, r.se, r.p_loo, threshold, *counts.values(), len(unsettled)]
        )
    section.subheading("PSIS-LOO")
    section.paragraph(
        "Expected log pointwise predictive density (elpd) of leave-one-out prediction, per "
        "observable and jointly, one displacement (its force and its capacitance change) "
        "left out at a time, so that the joint standard error does not depend on the units. "
        "Higher is better; compare runs on the same data only. "
        "The Pareto k column counts the values per ArviZ category (good ≤ "
        f"{threshold:.2f}, bad ≤ 1, very bad > 1) and names the others. With few points per "
        "observable and three or more parameters each, high k values are common: each point "
        "carries much of the fit. Each point's k is also computed from each independent "
        "ensemble's draws alone: a point whose ensembles fall on both sides of "
        f"{threshold:.2f} has its label decided by the Monte Carlo error of k, not by the "
        "data, and is named as not settled."
    )
    if unsettled_any:
        section.banner(
            "The good/bad label of these points is within the Monte Carlo error of their "
            "Pareto k (the run's ensembles alone fall on both sides of "
            f"{threshold:.2f}): " + "; ".join(unsettled_any) + ". Treat them as near the "
            "threshold: a longer run or more ensembles settles the label.",
            title="PARETO K NOT SETTLED",
            level="warning",
        )
    if flagged_any:
        section.banner(
            "Some leave-one-out estimates are unreliable (Pareto k above "
            f"{threshold:.2f}): " + ", ".join(flagged_any) + ". The elpd rows that contain them "
            "are approximate; the fit itself is not affected.",
            title="PARETO K WARNING",
            level="warning",
        )
    ctx.table(
        section,
        "loo",
        ["observations", "n", "elpd_loo", "se", "p_loo", "Pareto k"],
        rows,
        csv_header="observations n elpd_loo se p_loo good_k n_good n_bad n_very_bad "
        "n_unsettled".split(),
        csv_rows=csv_rows,
    )
