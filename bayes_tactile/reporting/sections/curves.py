"""Section 2, the calibration curve: bands, calibration table, force read-back, data.

Also the calibration curve against force and the read-back figure of section 1.
The predictions come from :mod:`bayes_tactile.predict.core`; the figures only draw.
"""

from __future__ import annotations

import dataclasses
from typing import Any

import numpy as np

from bayes_tactile.physics import model, paper, units
from bayes_tactile.predict import core as predict
from bayes_tactile.reporting.html import Section
from bayes_tactile.reporting.sections.common import (
    ReportContext,
    binomial_range,
    fmt,
    num,
    um,
)

#: Posterior draws for the force read-back: an interval's width then varies by about
#: 2% from one seed to another, under a marker's diameter on the read-back figure.
READ_BACK_DRAWS = 1000
#: At most this many readings are read back (evenly chosen through the data set).
READ_BACK_READINGS = 60
_PLACEHOLDER_SIGMA = {"F": 1e-3, "dC": 1e-18}


def paper_label() -> str:
    """Legend text of the paper's deterministic fit (section 5.2, eq. 15)."""
    p = paper.PARAMETERS
    gamma = f"{p['gamma']:.4g}".replace("-", "\u2212")
    return f"paper's fit:\nμ0 = {p['mu0'] * units.TO_KPA:.1f} kPa, q = {p['q']:.4g}, γ = {gamma}"


def _plot_likelihood(ctx: ReportContext) -> dict[str, object]:
    """The likelihood, with a placeholder noise for an observable it leaves out (not drawn)."""
    return {
        obs: ctx.likelihood.get(obs) or predict.NoiseModel(sigma=_PLACEHOLDER_SIGMA[obs])
        for obs in ("F", "dC")
    }


#: The curves reach this far beyond the data (a share of the largest measured value).
_REACH = 1.4


@dataclasses.dataclass(frozen=True)
class ReadBack:
    """The force read back (median, 90% interval; N) from the readings ``index``, measured ``F``."""

    index: np.ndarray
    F: np.ndarray
    median: np.ndarray
    lower: np.ndarray
    upper: np.ndarray

    @property
    def n(self) -> int:
        """Readings read back."""
        return int(self.index.size)

    @property
    def inside(self) -> np.ndarray:
        """Whether each measured force lies inside its 90% interval."""
        return (self.lower <= self.F) & (self.F <= self.upper)

    @property
    def n_inside(self) -> int:
        """Measured forces inside their 90% interval."""
        return int(np.sum(self.inside))


def read_back(ctx: ReportContext) -> ReadBack | None:
    """The read-back of every reading (computed once per report; None without F and dC)."""
    if "read_back" in ctx.cache:
        return ctx.cache["read_back"]
    d = ctx.dataset
    result = None
    if {"F", "dC"} <= set(ctx.likelihood.names()) and d.F is not None and d.dC is not None:
        draws = {k: v[:: max(1, v.size // READ_BACK_DRAWS)] for k, v in ctx.draws.items()}
        rows = []
        chosen = np.unique(np.linspace(0, d.n - 1, min(d.n, READ_BACK_READINGS)).round())
        for i in chosen.astype(int):
            try:
                pred = predict.predict_measured_force_from_dC(
                    draws, ctx.design, float(d.dC[i]), ctx.rng, ctx.likelihood
                )
            except ValueError:
                continue
            rows.append((i, float(d.F[i]), pred.median, pred.lower, pred.upper))
        if rows:
            index, F, med, lo, hi = (np.array(c) for c in zip(*rows, strict=True))
            result = ReadBack(index.astype(int), F, med, lo, hi)
    ctx.cache["read_back"] = result
    return result


def _plot_range(ctx: ReportContext) -> tuple[float, float]:
    """Largest displacement and force the curves are computed to: the data's, and beyond."""
    d = ctx.dataset
    U_max = min(0.5 * ctx.design.H, _REACH * float(np.max(d.U)))
    F_max = _REACH * float(np.max(d.F)) if d.F is not None else np.inf
    return U_max, F_max


def calibration_figure(ctx: ReportContext, section: Section) -> None:
    """The calibration curve C0 − C against force over the data's range, extrapolation shaded."""
    from bayes_tactile.reporting import plots  # matplotlib only when drawing

    d, design = ctx.dataset, ctx.design
    if not ({"F", "dC"} <= set(ctx.likelihood.names()) and d.F is not None and d.dC is not None):
        return
    highlight, note = ctx.highlight()
    U_max, F_max = _plot_range(ctx)
    # The force grid needs curves that reach F_max: twice the data's depth, within 0.5 H.
    U_curve = min(0.5 * design.H, 2.0 * float(np.max(d.U)))
    mean, observed = predict.calibration_curve_bands(
        ctx.draws, design, ctx.rng, _plot_likelihood(ctx), U_max=U_curve, F_max=F_max
    )
    ref = None
    if ctx.paper_data:
        U_ref = predict.default_U_grid(design, U_curve, n=300)
        F_ref, dC_ref = predict.curves(paper.PARAMETERS, design, U_ref)
        ref = (F_ref[0], dC_ref[0])
    fig = plots.dC_force_bands(
        mean,
        observed,
        dataset=d,
        highlight=highlight,
        highlight_note=note,
        reference=ref,
        reference_label=paper_label() if ctx.paper_data else None,
        unloading=d.unloading,
    )
    K0 = float(model.force_per_mu0(np.array([1e-6 * design.H]), design)[0])
    F0 = float(np.median(ctx.draws.mu0)) * K0
    ctx.figure(
        section,
        "dC_force",
        fig,
        "The calibration curve: capacitance decrease against applied force (cf. the paper's "
        "Fig. 11) over the data's range; in the grey strip beyond the largest measured force "
        "the curve is extrapolated. Bands are quantiles at fixed force. "
        + _bands_caption(ctx)
        + " Depth labels: the displacement of a point (one per depth, none overlapping)."
        + _unloading_note(ctx)
        + f" The model's force does not vanish as U → 0 (eq. 7): F(0+) ≈ {F0:.3g} N for the "
        "median μ0.",
    )


def read_back_figure(ctx: ReportContext, section: Section) -> None:
    """How accurately a force is read from a reading: interval width and error, by test."""
    from bayes_tactile.reporting import plots  # matplotlib only when drawing

    back = read_back(ctx)
    if back is None:
        return
    d = ctx.dataset
    test = None if d.test is None else d.test[back.index]
    repeat = None if d.repeat is None else d.repeat[back.index]
    ring = [k for k, i in enumerate(back.index) if i in ctx.suspicious]
    fig = plots.read_back_plot(
        back.F,
        back.median,
        back.lower,
        back.upper,
        test=test,
        repeat=repeat,
        highlight=ring,
        highlight_note=ctx.highlight()[1],
    )
    lo, hi = binomial_range(back.n, 0.9)
    ctx.figure(
        section,
        "force_read_back",
        fig,
        "Reading a force from a capacitance (bayes-tactile predict RUN_DIR --dC VALUE) at "
        "each calibration reading. Left: the width of the 90% interval of the force read "
        "back, against the force measured: the sensor's resolution in force there. Right: "
        "measured minus read-back median, with the 90% interval (orange bar); a bar that "
        f"misses zero is a force outside its interval.{_subset(ctx, back)} "
        f"{back.n_inside} of {back.n} lie "
        f"inside; a correct model puts {lo} to {hi} inside (the central 95% of a "
        f"binomial({back.n}, 0.9) count). The readings are part of the calibration data: a "
        "consistency check, not a validation.",
    )


def _subset(ctx: ReportContext, back: ReadBack) -> str:
    """`` Shown: n of N readings, ...`` when the read-back leaves readings out."""
    if back.n == ctx.dataset.n:
        return ""
    return (
        f" Shown: {back.n} of the {ctx.dataset.n} readings (at most {READ_BACK_READINGS}, evenly "
        "chosen through the data; a reading beyond every draw's curve is left out)."
    )


def _bands_caption(ctx: ReportContext) -> str:
    return (
        "Blue fills: 50% and 90% bands of the mean curve (parameter uncertainty); orange "
        "lines: 50% (dotted) and 90% (dashed) bands of a new reading (parameter uncertainty "
        "plus measurement noise)."
        + (" Green dash-dot: the paper's deterministic fit." if ctx.paper_data else "")
        + " Markers: the data"
        + (
            ", a colour per test and a shape per repeat"
            if ctx.dataset.test is not None or ctx.dataset.repeat is not None
            else ""
        )
        + "."
    )


def _unloading_note(ctx: ReportContext) -> str:
    if ctx.dataset.unloading is None:
        return ""
    return (
        " Grey triangles: the unloading readings, shown and not fitted (the model has no "
        "hysteresis)."
    )


def curves(ctx: ReportContext) -> Section:
    """Section 2: the curves against displacement, the calibration table, read-back, data."""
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
    section.paragraph(
        "The calibration curve against force and the read-back accuracy are in section 1; "
        "here are the curves against displacement, the calibration table, the read-back "
        "of every reading and the data."
    )
    common: dict[str, Any] = {"dataset": d, "highlight": highlight, "highlight_note": note}
    U_max, _ = _plot_range(ctx)
    U_ref = predict.default_U_grid(design, U_max, n=200)
    ref = predict.curves(paper.PARAMETERS, design, U_ref) if ctx.paper_data else None
    ref_label = paper_label() if ctx.paper_data else None
    if {"F", "dC"} <= used and d.F is not None and d.dC is not None:
        _calibration_table(ctx, section)
        _read_back_table(ctx, section)
    bands = predict.displacement_bands(
        ctx.draws, design, predict.default_U_grid(design, U_max, n=200), ctx.rng, likelihood
    )
    figures = (
        ("F", plots.force_displacement_bands, "Contact force", " (eq. 10, cf. Fig. 10)"),
        ("dC", plots.dC_displacement_bands, "Capacitance decrease", " (eq. 12)"),
    )
    for k, (observable, plot, what, where) in enumerate(figures):
        if observable not in used:
            continue
        reference = None if ref is None else (U_ref, ref[k][0])
        fig = plot(bands, reference=reference, reference_label=ref_label, **common)
        ctx.figure(
            section,
            "force_displacement" if observable == "F" else "dC_displacement",
            fig,
            f"{what} against punch displacement{where}; grey strip: extrapolated beyond the "
            "data. " + _bands_caption(ctx) + _unloading_note(ctx),
        )
    _data_table(ctx, section)
    return section


def _nice_step(span: float, rows: int = 8) -> float:
    """A 1-2-5 step that cuts ``span`` into about ``rows`` pieces."""
    raw = span / rows
    exponent = np.floor(np.log10(raw))
    for m in (1.0, 2.0, 5.0, 10.0):
        if m * 10**exponent >= raw:
            return float(m * 10**exponent)
    return float(10 ** (exponent + 1))


def _calibration_table(ctx: ReportContext, section: Section) -> None:
    """C0 - C expected at round forces over the data's range (and a little beyond)."""
    U_max = min(0.5 * ctx.design.H, 2.0 * float(np.max(ctx.dataset.U)))
    U = predict.default_U_grid(ctx.design, U_max, n=400)
    F, _ = predict.curves(ctx.draws, ctx.design, U)
    F_lo, F_reach = float(np.quantile(F[:, 0], 0.995)), float(np.quantile(F[:, -1], 0.005))
    assert ctx.dataset.F is not None  # the table is drawn for data with forces
    F_min, F_max = float(ctx.dataset.F.min()), float(ctx.dataset.F.max())
    step = _nice_step(F_max - F_min)
    start = max(F_lo, F_min - step)
    grid = np.arange(np.ceil(start / step) * step, min(F_reach, F_max + 2.5 * step), step)
    if grid.size == 0:
        return
    mean, observed = predict.dC_bands_at_fixed_force(
        ctx.draws, ctx.design, grid, ctx.rng, ctx.likelihood, U_grid=U
    )
    # C0 - C in fF; the quantile p of C - C0 is the 1 - p of C0 - C.
    csv_rows, shown = [], []
    for j, force in enumerate(grid):
        m = [units.shown("dC", mean.quantile(p)[j]) for p in (0.95, 0.75, 0.5, 0.25, 0.05)]
        o = [units.shown("dC", observed.quantile(p)[j]) for p in (0.95, 0.5, 0.05)]
        where = "measured" if F_min <= force <= F_max else "extrapolated"
        csv_rows.append([float(force), *m, *o, where])
        bands = [f"{fmt(m[0])} – {fmt(m[4])}", f"{fmt(o[0])} – {fmt(o[2])}"]
        shown.append([num(force, 3), num(m[2]), *bands, where])
    section.subheading("Calibration table")
    section.paragraph(
        "Capacitance decrease C0 − C expected at a given applied force: median and 90% "
        f"interval of the mean curve and of one new reading, every {step:g} N over the data's "
        f"range ({F_min:.3g} to {F_max:.3g} N, 'measured') and a little beyond it "
        "('extrapolated': the model's, not the data's)."
    )
    ctx.table(
        section,
        "calibration_table",
        ["force F (N)", "C0 − C median (fF)", "mean curve, 90% (fF)", "new reading, 90% (fF)"]
        + ["force range"],
        shown,
        csv_header="F_N mean_q05_fF mean_q25_fF mean_q50_fF mean_q75_fF mean_q95_fF new_q05_fF "
        "new_q50_fF new_q95_fF range".split(),
        csv_rows=csv_rows,
    )


def _read_back_table(ctx: ReportContext, section: Section) -> None:
    """The force read back from each reading, against the one measured (section 1's figure)."""
    back = read_back(ctx)
    if back is None:
        return
    d = ctx.dataset
    assert d.dC is not None  # a read-back exists for data with dC
    labels = _labels(ctx)
    rows, csv_rows = [], []
    for k, i in enumerate(back.index):
        dC = units.shown("dC", float(d.dC[i]))
        inside = bool(back.inside[k])
        F, median, lower, upper = back.F[k], back.median[k], back.lower[k], back.upper[k]
        measured = [num(d.U[i] * units.TO_UM, 4), num(dC, 5), num(F, 5)]
        where = "inside" if inside else "outside"
        rows.append(labels(i) + [*measured, num(median), f"{fmt(lower)} – {fmt(upper)}", where])
        csv_rows.append(labels(i) + [um(d.U[i]), dC, F, median, lower, upper, inside])
    lo, hi = binomial_range(back.n, 0.9)
    section.subheading("The force read back from each measured capacitance change")
    section.paragraph(
        "The calibration curve inverted (bayes-tactile predict RUN_DIR --dC VALUE), plus the "
        "force gauge's own noise: the posterior predictive of the force a measurement would "
        "show at each reading, with parameter, capacitance-noise and force-noise uncertainty "
        "and a force prior uniform over the model's range, against the force measured at the "
        "same displacement. The readings are part of the calibration data, so this is a "
        f"consistency check, not a validation.{_subset(ctx, back)} {back.n_inside} of "
        f"{back.n} measured forces lie "
        f"inside their 90% interval; a correct model puts {lo} to {hi} inside (the central 95% "
        f"of a binomial({back.n}, 0.9) count; about {0.1 * back.n:.2g} outside on average): a "
        "point outside is worth a look, not a failed calibration."
    )
    header = _label_header(ctx)
    ctx.table(
        section,
        "force_read_back",
        header
        + ["U (µm)", "measured C0 − C (fF)", "measured F (N)", "predicted F median (N)"]
        + ["predicted F measurement, 90% (N)", "measured F in interval"],
        rows,
        csv_header=header
        + "U_um C0_minus_C_fF F_measured_N F_median_N F_q05_N F_q95_N inside_90".split(),
        csv_rows=csv_rows,
        summary=f"Read-back of every reading ({back.n_inside} of {back.n} inside 90%)",
    )


def _label_header(ctx: ReportContext) -> list[str]:
    """The label columns the data have: test, repeat."""
    return [name for name in ("test", "repeat") if getattr(ctx.dataset, name) is not None]


def _labels(ctx: ReportContext):
    """A function of a row giving its label cells (test, repeat), as the data have them."""
    columns = [getattr(ctx.dataset, name) for name in _label_header(ctx)]
    return lambda i: [int(c[i]) for c in columns]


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
    labels = _labels(ctx)
    rows, csv_rows = [], []
    for i in range(d.n):
        F = None if d.F is None else float(d.F[i])
        dC = None if d.dC is None else float(d.dC[i])
        flag = "force below a shallower one" if i in ctx.suspicious else ""
        decrease = None if dC is None else units.shown("dC", dC)
        rows.append(labels(i) + [num(d.U[i] * units.TO_UM), num(F, 5), num(decrease, 5), flag])
        csv_rows.append(labels(i) + [um(d.U[i]), F, decrease, flag])
    source = d.metadata.get("source", d.source)
    header = _label_header(ctx)
    ctx.table(
        section,
        "data",
        header + ["U (µm)", "F (N)", "C0 − C (fF)", "flag"],
        rows,
        csv_header=header + ["U_um", "F_N", "C0_minus_C_fF", "flag"],
        csv_rows=csv_rows,
        caption=f"{d.name}: {source}",
        summary=f"The {d.n} fitted readings"
        + (f" ({len(ctx.suspicious)} flagged)" if ctx.suspicious else ""),
    )
