"""Files of a design comparison: CSV tables, figures (PNG + PDF) and a self-contained HTML page."""

from __future__ import annotations

from pathlib import Path
from typing import Any

import numpy as np

from bayes_tactile.physics.units import LENGTH
from bayes_tactile.predict.bands import interpolate_to_force, nan_bands
from bayes_tactile.reporting.html import Report, Section, write_table_csv
from bayes_tactile.workflows.compare.config import CompareConfig
from bayes_tactile.workflows.compare.metrics import METRIC_INFO, curve_on_grid
from bayes_tactile.workflows.echo import GEOMETRY_ORDER as GEOMETRY_FIELDS

PAIR_HEADER = ["design A", "design B", "P(A more sensitive than B)"]
RANK_HEADER = ["rank", "design", "median mean sensitivity (fF/N)", "P(most sensitive)"]
SWEEP_HEADER = ["field", "value", "field unit", "metric", "unit", "q05", "q25", "q50", "q75", "q95"]
#: Per metric: (factor from SI, unit) and its title, as the figures take them.
UNITS = {name: (scale, unit) for name, (_, scale, unit) in METRIC_INFO.items()}
TITLES = {name: title for name, (title, _, _) in METRIC_INFO.items()}


def _bands_by_design(cfg: CompareConfig, per_design: dict[str, dict[str, np.ndarray]]):
    curves = {
        spec.label: curve_on_grid(per_design[spec.label], spec.resolved(), 400)
        for spec in cfg.designs
    }
    F_lo = max(float(np.max(F[:, 0])) for _, F, _ in curves.values())
    F_hi = min(float(np.min(F[:, -1])) for _, F, _ in curves.values())
    F_hi = min(F_hi, 2.0 * cfg.metrics.F_max)
    F_grid = np.linspace(F_lo, F_hi, 300)
    bands = {  # the quantile bands (nan_bands' first value) per design
        label: nan_bands(interpolate_to_force(F, mag, F_grid))[0]
        for label, (_, F, mag) in curves.items()
    }
    return F_grid, bands


def _design_data(cfg: CompareConfig) -> dict[str, tuple[np.ndarray, np.ndarray]]:
    from bayes_tactile.data.csv_reader import load_dataset

    out = {}
    for spec in cfg.designs:
        if spec.data:
            ds = load_dataset(spec.data)
            if ds.F is not None and ds.dC is not None:
                out[spec.label] = (ds.F, -ds.dC)
    return out


def _tables(cfg: CompareConfig, out_dir: Path, summary: dict[str, Any]) -> dict[str, list]:
    """Write ``metrics.csv``, ``pairwise.csv`` and ``ranking.csv``; return their rows.

    Metric rows are ``[design, metric, unit, q05, median, q95]`` in the shown unit.
    """
    labels = [spec.label for spec in cfg.designs]
    table = summary["metrics"]
    metric_rows = []
    for label in labels:
        for name, (_title, scale, unit) in METRIC_INFO.items():
            q = table[label][name]
            metric_rows.append(
                [label, name, unit, q["q05"] * scale, q["q50"] * scale, q["q95"] * scale]
            )
    header = ["design", "metric", "unit", "q05", "median", "q95"]
    write_table_csv(metric_rows, header, out_dir / "metrics.csv")
    pair_rows = [[a, b, summary["pairwise"][a][b]] for a in labels for b in labels if a != b]
    write_table_csv(pair_rows, PAIR_HEADER, out_dir / "pairwise.csv")
    rank_rows = [
        [r["rank"], r["design"], r["sensitivity_mean_q50_fF_per_N"], r["P_best"]]
        for r in summary["ranking"]
    ]
    write_table_csv(rank_rows, RANK_HEADER, out_dir / "ranking.csv")
    return {"metrics": metric_rows, "pairwise": pair_rows, "ranking": rank_rows}


def _figures(
    cfg: CompareConfig, figures: Path, summary: dict[str, Any], per_design
) -> dict[str, dict[str, Path]]:
    """The curves and metric-interval figures (PNG + PDF), by name."""
    from bayes_tactile.reporting.plots.compare import design_curves_figure, metric_intervals_figure
    from bayes_tactile.reporting.plots.io import save_figure

    labels = [spec.label for spec in cfg.designs]
    table = summary["metrics"]
    F_grid, bands = _bands_by_design(cfg, per_design)
    reach = [d["F_max_N"] for d in summary["calibration_data"].values() if "F_max_N" in d]
    fig = design_curves_figure(
        F_grid, bands, mode=cfg.mode, data=_design_data(cfg), data_end=max(reach, default=None)
    )
    files = {"curves": save_figure(fig, figures / "dC_force_by_design")}
    intervals = {
        name: {lab: tuple(table[lab][name][q] for q in ("q05", "q50", "q95")) for lab in labels}
        for name in METRIC_INFO
    }
    fig = metric_intervals_figure(intervals, UNITS, TITLES, mode=cfg.mode)
    files["intervals"] = save_figure(fig, figures / "metrics_by_design")
    return files


def _sweep_outputs(
    cfg: CompareConfig, out_dir: Path, figures: Path, sweep: dict[str, Any]
) -> dict[str, Path]:
    """Write ``sweep.csv`` and the sweep figure; return the figure's files."""
    from bayes_tactile.reporting.plots.compare import sweep_figure
    from bayes_tactile.reporting.plots.io import save_figure

    rows = []
    for name, (_, scale, unit) in METRIC_INFO.items():
        q = np.array(sweep["quantiles"][name])
        for j, v in enumerate(sweep["values"]):
            rows.append([sweep["field"], v, sweep["units"], name, unit, *(q[:, j] * scale)])
    write_table_csv(rows, SWEEP_HEADER, out_dir / "sweep.csv")
    scale = 1.0 if sweep["units"] == "1" else 1.0 / LENGTH[sweep["units"]]
    fig = sweep_figure(
        np.array(sweep["values"]),
        {name: np.array(sweep["quantiles"][name]) for name in METRIC_INFO},
        field_label=f"{sweep['field']} ({sweep['units']})",
        units=UNITS,
        titles=TITLES,
        mode=cfg.mode,
        calibrated=getattr(cfg.base.design, sweep["field"]) * scale if cfg.base else None,
    )
    return save_figure(fig, figures / "sweep")


def _assumptions_section(report: Report, cfg: CompareConfig, messages: list[str]) -> None:
    for message in messages:
        if "NOT converge" in message:
            report.banner(message, title="NOT CONVERGED", level="danger")
        elif message.startswith(("ASSUMPTION", "EXTRAPOLATED")) or any(
            word in message for word in ("DIFFERENT", "SAME")
        ):
            report.banner(message, title="READ FIRST", level="warning")
    s = report.section("What transfers between designs")
    s.paragraph(f"Active mode: {cfg.mode}.")
    s.bullets(messages)
    s.paragraph(
        "Within the paper's model the gap D_e enters eq. 12 only as "
        "(t_e/d_e - T_e/D_e)(U/D_e)^gamma with d_e = D_e f(S_b), so for fixed q and gamma the "
        "whole curve scales as D_e^-(1 + gamma): in transfer mode the gap changes the sensitivity "
        "but not the shape of the curve (the dynamic-range force is the same for every gap)."
    )


def _designs_section(s: Section, cfg: CompareConfig, summary: dict[str, Any]) -> None:
    """Every design's full geometry, the sweep's base sensor, where the data end."""
    header = ["design", *(f"{f} (um)" for f in GEOMETRY_FIELDS), "eps_r"]
    rows = [
        [label, *(f"{g[f + '_um']:.6g}" for f in GEOMETRY_FIELDS), f"{g['eps_r']:.6g}"]
        for label, g in summary["designs"].items()
    ]
    base = summary.get("base_sensor")
    if base is not None and cfg.sweep_field:
        rows.append(
            [
                f"sweep: {cfg.sweep_field} varied on {base['name']}",
                *(
                    "swept" if f == cfg.sweep_field else f"{base[f + '_um']:.6g}"
                    for f in GEOMETRY_FIELDS
                ),
                "swept" if cfg.sweep_field == "eps_r" else f"{base['eps_r']:.6g}",
            ]
        )
    where = (
        f"changes of the calibration run's sensor ({base['name']})"
        if base is not None
        else "as stated (mode 'separate': each design is its own run's sensor; 'joint': "
        "changes of the paper's sensor or of the sensor file named by base)"
    )
    s.table(rows, header, caption=f"Every design's geometry: {where}.")
    data = [
        f"{path}: depths {d['U_min_um']:.4g}-{d['U_max_um']:.4g} um"
        + (f", forces up to {d['F_max_N']:.3g} N" if "F_max_N" in d else "")
        for path, d in summary["calibration_data"].items()
    ]
    if data:
        s.paragraph(
            "Where the calibration data end (marked on the figures; beyond, the curves "
            "are extrapolated): " + "; ".join(data) + "."
        )


def _metrics_section(s: Section, cfg: CompareConfig, metric_rows: list, files: dict) -> None:
    m = cfg.metrics
    s.paragraph(
        f"Low force {m.low_force:g} N; "
        f"force range {m.force_range[0]:g}-{m.force_range[1]:g} N; dynamic range: "
        f"force where the sensitivity has fallen to {m.sensitivity_fraction:g} of its "
        f"low-force value; dC and force resolution at {m.force_at:g} N with a capacitance "
        f"noise of {m.capacitance_noise * 1e15:g} fF."
    )
    s.table(
        [[r[0], r[1], r[2], f"{r[4]:.4g}", f"[{r[3]:.4g}, {r[5]:.4g}]"] for r in metric_rows],
        ["design", "metric", "unit", "median", "90% interval"],
    )
    s.figure(
        files["png"],
        pdf=files["pdf"],
        caption="Median and 90% credible interval of each metric.",
    )


def _page(
    cfg: CompareConfig,
    out_dir: Path,
    summary: dict[str, Any],
    rows: dict[str, list],
    files: dict[str, dict[str, Path]],
) -> None:
    """Write ``index.html``: assumptions first, then ranking, curves, metrics, sweep."""
    report = Report(
        f"Design comparison: {cfg.name}",
        subtitle=f"mode: {cfg.mode} | bayes_tactile {summary['version']}",
    )
    _assumptions_section(report, cfg, summary["messages"])
    _designs_section(report.section("Designs"), cfg, summary)
    s = report.section("Ranking")
    s.table(
        rows["ranking"],
        RANK_HEADER,
        caption="Ranked by the median mean sensitivity over the force range "
        f"{cfg.metrics.force_range[0]:g}-{cfg.metrics.force_range[1]:g} N; "
        "P(most sensitive) over the posterior draws.",
    )
    s.table(
        rows["pairwise"], PAIR_HEADER, caption="Pairwise probabilities on the mean sensitivity."
    )
    s = report.section("Calibration curves")
    s.figure(
        files["curves"]["png"],
        pdf=files["curves"]["pdf"],
        caption="Capacitance decrease against force for every design: median and 50%/90% "
        "bands of the mean curve (parameter uncertainty).",
    )
    _metrics_section(report.section("Metrics"), cfg, rows["metrics"], files["intervals"])
    if "sweep" in files:
        s = report.section("Sweep")
        s.figure(
            files["sweep"]["png"],
            pdf=files["sweep"]["pdf"],
            caption="Each metric against the swept field, with 50% and 90% bands.",
        )
    report.write(out_dir / "index.html")


def write_comparison_outputs(
    cfg: CompareConfig, out_dir: Path, summary: dict[str, Any], per_design
) -> None:
    """Write the tables (``metrics``, ``pairwise``, ``ranking``, ``sweep`` .csv), figures, page.

    From the summary (with ``messages`` and ``version``) and the draws per design.
    """
    figures = out_dir / "figures"
    figures.mkdir(parents=True, exist_ok=True)
    rows = _tables(cfg, out_dir, summary)
    files = _figures(cfg, figures, summary, per_design)
    if "sweep" in summary:
        files["sweep"] = _sweep_outputs(cfg, out_dir, figures, summary["sweep"])
    _page(cfg, out_dir, summary, rows, files)
