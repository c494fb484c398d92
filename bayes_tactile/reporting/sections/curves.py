"""Section 2, the calibration curve: bands, calibration table, force read-back, data.

The curves against force and displacement with their bands, the calibration
table, the force read back from each reading, and the data.

Every prediction is computed here with :mod:`bayes_tactile.predict.core` and handed
to the figures in :mod:`bayes_tactile.reporting.plots`, which only draw. The
paper's deterministic curve is drawn for the paper's own data only.
"""

from __future__ import annotations

import numpy as np
from scipy import stats

from bayes_tactile.physics import model, paper, units
from bayes_tactile.predict import core as predict
from bayes_tactile.reporting.html import Section
from bayes_tactile.reporting.sections.common import ReportContext, fmt, num, um

__all__ = ["READ_BACK_DRAWS", "paper_label", "curves"]

#: Posterior draws for the force read-back: each inversion builds a (draws, 768)
#: grid; with 2000 draws the intervals' Monte Carlo error stays near 1% of their width.
READ_BACK_DRAWS = 2000
_PLACEHOLDER_SIGMA = {"F": 1e-3, "dC": 1e-18}


def paper_label() -> str:
    """Legend text of the paper's deterministic fit (section 5.2, eq. 15)."""
    p = paper.PARAMETERS
    gamma = f"{p['gamma']:.4g}".replace("-", "\u2212")
    return f"paper's fit:\nμ0 = {p['mu0'] * units.TO_KPA:.1f} kPa, q = {p['q']:.4g}, γ = {gamma}"


def _plot_likelihood(ctx: ReportContext) -> dict[str, object]:
    # The band functions draw new readings of both observables; one the likelihood
    # leaves out gets a placeholder noise (its bands are not shown).
    return {
        obs: ctx.likelihood.get(obs) or predict.NoiseModel(sigma=_PLACEHOLDER_SIGMA[obs])
        for obs in ("F", "dC")
    }


def curves(ctx: ReportContext) -> Section:
    """Section 2: the three curves with bands, the calibration table, read-back, data."""
    from bayes_tactile.reporting import plots  # matplotlib only when drawing

    section = Section("2. Calibration curve with predictive bands")
    highlight, note = ctx.highlight()
    used = set(ctx.likelihood.names())
    missing = sorted({"F", "dC"} - used)
    if missing:
        section.banner(
            f"This run's likelihood leaves out {', '.join(missing)}: the curves of "
            f"{' and '.join(missing)} show the prior, not a calibration, and are not drawn.",
            title="PARTIAL CALIBRATION",
            level="warning",
        )
    likelihood = _plot_likelihood(ctx)
    d, design = ctx.dataset, ctx.design
    common = {"dataset": d, "highlight": highlight, "highlight_note": note}
    U_ref = predict.default_U_grid(design, n=400)
    ref = predict.curves(paper.PARAMETERS, design, U_ref) if ctx.paper_data else None
    ref_label = paper_label() if ctx.paper_data else None
    K0 = float(model.force_per_mu0(np.array([1e-6 * design.H]), design)[0])
    F0 = float(np.median(predict.mu0_draws(ctx.draws))) * K0
    bands_caption = (
        "Blue fills: 50% and 90% bands of the mean curve (parameter uncertainty); orange "
        "lines: 50% (dotted) and 90% (dashed) bands of a new reading (parameter uncertainty "
        "plus measurement noise)."
        + (" Green dash-dot: the paper's deterministic fit." if ctx.paper_data else "")
        + " Circles: the data; right of the dotted line the curve is extrapolated."
    )
    unloading_note = (
        " Grey triangles: the unloading readings, shown and not fitted (the model has no "
        "hysteresis)."
        if d.unloading is not None
        else ""
    )
    if {"F", "dC"} <= used and d.F is not None and d.dC is not None:
        mean, observed = predict.calibration_curve_bands(ctx.draws, design, ctx.rng, likelihood)
        fig = plots.dC_force_bands(
            mean,
            observed,
            reference=None if ref is None else (ref[0][0], ref[1][0]),
            reference_label=ref_label,
            unloading=d.unloading,
            **common,
        )
        ctx.figure(
            section,
            "dC_force",
            fig,
            "Capacitance decrease against applied force, the calibration curve (cf. the "
            "paper's Fig. 11), up to U = 0.5 H. Bands are quantiles at fixed force: each "
            "draw's curve, parametric in U, is interpolated onto one force grid. Data are "
            f"labelled with their displacement. {bands_caption}{unloading_note} The model's "
            "force does not "
            f"vanish as U → 0 (eq. 7): F(0+) ≈ {F0:.3g} N for the median μ0, so the curve "
            "starts there.",
        )
        _calibration_table(ctx, section)
        _read_back(ctx, section)
    bands = predict.displacement_bands(
        ctx.draws, design, predict.default_U_grid(design, n=300), ctx.rng, likelihood
    )
    if "F" in used:
        fig = plots.force_displacement_bands(
            bands,
            reference=None if ref is None else (U_ref, ref[0][0]),
            reference_label=ref_label,
            **common,
        )
        ctx.figure(
            section,
            "force_displacement",
            fig,
            "Contact force against punch displacement (eq. 10, cf. Fig. 10). " + bands_caption,
        )
    if "dC" in used:
        fig = plots.dC_displacement_bands(
            bands,
            reference=None if ref is None else (U_ref, ref[1][0]),
            reference_label=ref_label,
            **common,
        )
        ctx.figure(
            section,
            "dC_displacement",
            fig,
            "Capacitance decrease against punch displacement (eq. 12). " + bands_caption,
        )
    _data_table(ctx, section)
    return section


def _calibration_table(ctx: ReportContext, section: Section) -> None:
    """C0 - C expected at round forces, of the mean curve and of a new reading."""
    U = predict.default_U_grid(ctx.design, n=400)
    F, _ = predict.curves(ctx.draws, ctx.design, U)
    F_lo, F_hi = float(np.quantile(F[:, 0], 0.995)), float(np.quantile(F[:, -1], 0.005))
    step = 0.5 if F_hi < 20 else float(np.ceil(F_hi / 40))
    grid = np.arange(np.ceil(F_lo / step) * step, F_hi, step)
    if grid.size == 0:
        return
    mean, observed = predict.dC_bands_at_fixed_force(
        ctx.draws, ctx.design, grid, ctx.rng, ctx.likelihood, U_grid=U
    )
    # C0 - C in fF; the quantile p of C - C0 is the 1 - p of C0 - C.
    csv_rows, shown = [], []
    F_min, F_max = float(ctx.dataset.F.min()), float(ctx.dataset.F.max())
    for j, force in enumerate(grid):
        m = [units.shown("dC", mean.quantile(p)[j]) for p in (0.95, 0.75, 0.5, 0.25, 0.05)]
        o = [units.shown("dC", observed.quantile(p)[j]) for p in (0.95, 0.5, 0.05)]
        where = "measured" if F_min <= force <= F_max else "extrapolated"
        csv_rows.append([float(force), *m, *o, where])
        if np.isclose(force, round(force)):
            shown.append(
                [
                    num(force, 3),
                    num(m[2]),
                    f"{fmt(m[0])} – {fmt(m[4])}",
                    f"{fmt(o[0])} – {fmt(o[2])}",
                    where,
                ]
            )
    section.subheading("Calibration table")
    section.paragraph(
        "Capacitance decrease C0 − C expected at a given applied force: median and 90% "
        "interval of the mean curve and of one new reading (whole newtons shown; the CSV has "
        f"every {step:g} N). 'Measured' forces lie within the calibration data "
        f"({F_min:.3g} to {F_max:.3g} N); the others are the model's extrapolation."
    )
    ctx.table(
        section,
        "calibration_table",
        [
            "force F (N)",
            "C0 − C median (fF)",
            "mean curve, 90% (fF)",
            "new reading, 90% (fF)",
            "force range",
        ],
        shown,
        csv_header=[
            "F_N",
            "mean_q05_fF",
            "mean_q25_fF",
            "mean_q50_fF",
            "mean_q75_fF",
            "mean_q95_fF",
            "new_q05_fF",
            "new_q50_fF",
            "new_q95_fF",
            "range",
        ],
        csv_rows=csv_rows,
    )


def _read_back(ctx: ReportContext, section: Section) -> None:
    """The force measurement expected from each reading, against the one measured."""
    draws = {k: v[:: max(1, v.size // READ_BACK_DRAWS)] for k, v in ctx.draws.items()}
    d = ctx.dataset
    rows, csv_rows = [], []
    for i in range(d.n):
        dC = float(d.dC[i])
        try:
            pred = predict.predict_measured_force_from_dC(
                draws, ctx.design, dC, ctx.rng, ctx.likelihood
            )
        except ValueError:
            continue
        F = float(d.F[i])
        inside = pred.lower <= F <= pred.upper
        rows.append(
            [
                num(d.U[i] * units.TO_UM, 4),
                num(units.shown("dC", dC), 5),
                num(F, 5),
                num(pred.median),
                f"{fmt(pred.lower)} – {fmt(pred.upper)}",
                "inside" if inside else "outside",
            ]
        )
        csv_rows.append(
            [um(d.U[i]), units.shown("dC", dC), F, pred.median, pred.lower, pred.upper, inside]
        )
    if not rows:
        return
    n_in = sum(bool(r[-1]) for r in csv_rows)
    n = len(csv_rows)
    # A binomial(n, 0.9) count: its central ~95% range, what a correct model gives.
    lo, hi = _binomial_range(n, 0.9)
    section.subheading("The force read back from each measured capacitance change")
    section.paragraph(
        "The calibration curve inverted (bayes-tactile predict RUN_DIR --dC VALUE), plus the "
        "force gauge's own noise: the posterior predictive of the force a measurement would "
        "show at each reading, with parameter, capacitance-noise and force-noise uncertainty "
        "and a force prior uniform over the model's range, against the force measured at the "
        "same displacement. The readings are part of the calibration data, so this is a "
        f"consistency check, not a validation. {n_in} of {n} measured forces lie inside their "
        f"90% interval; a correct model puts {lo} to {hi} inside (the central 95% of a "
        f"binomial({n}, 0.9) count; about {0.1 * n:.2g} outside on average): a point "
        "outside is worth a look, not a failed calibration."
    )
    ctx.table(
        section,
        "force_read_back",
        [
            "U (µm)",
            "measured C0 − C (fF)",
            "measured F (N)",
            "predicted F median (N)",
            "predicted F measurement, 90% (N)",
            "measured F in interval",
        ],
        rows,
        csv_header=[
            "U_um",
            "C0_minus_C_fF",
            "F_measured_N",
            "F_median_N",
            "F_q05_N",
            "F_q95_N",
            "inside_90",
        ],
        csv_rows=csv_rows,
    )


def _binomial_range(n: int, p: float) -> tuple[int, int]:
    """Range ``[lo, hi]`` of a binomial(n, p) count holding at least 95% of its mass."""
    return int(stats.binom.ppf(0.025, n, p)), int(stats.binom.ppf(0.975, n, p))


def _data_table(ctx: ReportContext, section: Section) -> None:
    d = ctx.dataset
    section.subheading("The data")
    if ctx.suspicious:
        where = ", ".join(f"{d.U[i] * units.TO_UM:g} µm" for i in ctx.suspicious)
        section.banner(
            f"The force at U = {where} is below the force at a shallower depth, though force "
            "must grow with indentation."
            + (f" Data file note: {d.metadata['note']}" if d.metadata.get("note") else "")
            + " The point is used as given; the likelihood's tails decide how much it "
            "pulls (section 6).",
            title="SUSPICIOUS DATA POINT",
            level="warning",
        )
    rows, csv_rows = [], []
    for i in range(d.n):
        F = None if d.F is None else float(d.F[i])
        dC = None if d.dC is None else float(d.dC[i])
        flag = "force below a shallower one" if i in ctx.suspicious else ""
        rows.append(
            [
                num(d.U[i] * units.TO_UM),
                num(F, 5),
                num(None if dC is None else units.shown("dC", dC), 5),
                flag,
            ]
        )
        csv_rows.append([um(d.U[i]), F, None if dC is None else units.shown("dC", dC), flag])
    source = d.metadata.get("source", d.source)
    ctx.table(
        section,
        "data",
        ["U (µm)", "F (N)", "C0 − C (fF)", "flag"],
        rows,
        csv_header=["U_um", "F_N", "C0_minus_C_fF", "flag"],
        csv_rows=csv_rows,
        caption=f"{d.name}: {source}",
    )
