"""The calibration report of a run: one HTML page, every figure as PNG and PDF, every table as CSV.

::

    bayes-tactile report RUN_DIR [--out DIR]

writes, by default into ``reports/<run name>/`` under the current working directory,

* ``index.html``: self-contained (figures embedded, style inline), opens offline;
* ``figures/<name>.png`` and ``figures/<name>.pdf``;
* ``tables/<name>.csv`` (numbers in full precision, in the units named in the header).

The page follows the order of a reader's questions: the calibrated sensor in
numbers; the calibration curve with its bands; the posterior; what the data
determine; whether the sampler can be trusted; whether the model fits; how to
reproduce it. A run whose sampler did not converge says so in a banner at the top.

The numbers come from the run directory (``summary.json``, ``posterior.nc``,
``chain.h5``) through :mod:`bayes_tactile.workflows.rundir`; the computations live in
:mod:`~bayes_tactile.predict.core`, :mod:`~bayes_tactile.inference.identifiability`,
:mod:`~bayes_tactile.inference.convergence` and :mod:`~bayes_tactile.inference.model_checking`, the
figures in :mod:`~bayes_tactile.reporting.plots`, the page in :mod:`~bayes_tactile.reporting.html`.
"""

from __future__ import annotations

import argparse
import json
import os
from collections.abc import Mapping, Sequence
from pathlib import Path
from typing import Any

import numpy as np

from bayes_tactile import __version__
from bayes_tactile.data.dataset import dataset_from_arrays
from bayes_tactile.inference import convergence, identifiability, model_checking
from bayes_tactile.inference.baseline import BaselineFit, fit_baseline
from bayes_tactile.io.files import check_output_directory, write_marker
from bayes_tactile.physics import model, paper
from bayes_tactile.predict import core as predict
from bayes_tactile.reporting.html import Mark, Number, Report, Section, write_table_csv
from bayes_tactile.workflows.rundir import Run, load_run

__all__ = [
    "build_report",
    "convergence_warning",
    "default_out_dir",
    "headline_rows",
    "PAPER_VALUES",
    "DISPLAY_UNITS",
    "register",
]

#: Display unit and factor (display = SI x factor) of each SI unit in summary.json.
DISPLAY_UNITS = {"Pa": ("kPa", 1e-3), "F": ("fF", 1e15), "N": ("N", 1.0), "1": ("1", 1.0)}

#: The paper's values (SI). C10 and C01 are eq. 18; C1 = 2 C10, C2 = -2 C01 and
#: mu0 = C1 - C2 follow by eq. 15 (the paper prints mu0 = 224.02 kPa, which its own
#: C10 and C01 do not give, docs/paper.md §7); q and gamma are section 5.2's.
PAPER_VALUES: Mapping[str, float] = paper.VALUES
#: The paper's printed mu0 (section 4), Pa.
PAPER_MU0_PRINTED = paper.MU0_PRINTED

_SYMBOLS = {
    "C1": "C1",
    "C2": "C2",
    "C10": "C10",
    "C01": "C01",
    "mu0": "μ0 = C1 − C2",
    "q": "q",
    "gamma": "γ",
    "q_eps_r": "q·εr",
    "sigma_F": "σ_F (force noise)",
    "sigma_F_rel": "σ_F,rel (force noise, relative)",
    "nu_F": "ν_F (force tails)",
    "sigma_dC": "σ_ΔC (capacitance noise)",
    "sigma_dC_rel": "σ_ΔC,rel (capacitance noise, relative)",
    "nu_dC": "ν_ΔC (capacitance tails)",
}
_HEADLINE_ORDER = ("C1", "C2", "C10", "C01", "mu0", "q", "gamma", "q_eps_r")
_CORNER = ("C1", "C2", "q", "gamma", "mu0")
#: Posterior draws used for bands and predictive checks (evenly spaced through the
#: ensembles); quantiles of 4000 draws have a Monte Carlo error of about 1% of the
#: interval width at the 5% and 95% levels.
MAX_DRAWS = 4000
_TRACE_POINTS = 1500
_READ_BACK_DRAWS = 2000
_PLACEHOLDER_SIGMA = {"F": 1e-3, "dC": 1e-18}


def default_out_dir(run_name: str) -> Path:
    """``reports/<run name>/`` under the current working directory."""
    return Path.cwd() / "reports" / run_name


def symbol(name: str) -> str:
    """Plain-text (Unicode) symbol of a parameter for tables."""
    return _SYMBOLS.get(name, name)


def display(name: str, summary: Mapping[str, Any]) -> tuple[str, float]:
    """Display unit and factor of a parameter of ``summary``."""
    unit = summary["parameters"][name].get("unit", "1")
    return DISPLAY_UNITS.get(unit, (unit, 1.0))


def fmt(value: float | None, digits: int = 4) -> str:
    """Format a number with ``digits`` significant digits (an en dash for None or NaN)."""
    if value is None or not np.isfinite(value):
        return "–"
    return f"{value:.{digits}g}"


def num(value: float | None, digits: int = 4) -> Number | str:
    """Return a right-aligned table number with ``digits`` significant digits (or an en dash)."""
    if value is None or not np.isfinite(value):
        return "–"
    return Number(float(value), digits)


# --------------------------------------------------------------------------- headline


def _paper_value(name: str, eps_r: float) -> float | None:
    if name == "q_eps_r":
        return PAPER_VALUES["q"] * eps_r
    return PAPER_VALUES.get(name)


def _baseline_value(name: str, fit: BaselineFit | None) -> float | None:
    if fit is None:
        return None
    return {
        "mu0": fit.mu0_Pa,
        "q": fit.q,
        "gamma": fit.gamma,
        "q_eps_r": fit.q_eps_r,
        "sigma_F": fit.force_rms_N,
        "sigma_dC": fit.capacitance_rms_F,
    }.get(name)


def _note(name: str, summary: Mapping[str, Any], eps_r: float) -> str:
    likelihood = summary.get("likelihood", {})
    if name in ("C1", "C2", "C10", "C01"):
        return "the model sees only C1 − C2: this interval is the prior's"
    if name == "mu0":
        return f"paper: from its C10, C01 (eq. 15); it prints {PAPER_MU0_PRINTED / 1e3:.2f} kPa"
    if name == "q":
        return f"for the assumed εr = {eps_r:g} (not given in the paper); the data fix q·εr"
    if name == "q_eps_r":
        return f"paper: its q times εr = {eps_r:g}"
    if name.startswith("sigma_"):
        obs = "F" if name.startswith("sigma_F") else "dC"
        spec = likelihood.get(obs, {})
        kind = "Student-t scale" if spec.get("family") == "student_t" else "Gaussian sd"
        if spec.get("family") == "student_t" and spec.get("nu") is not None:
            kind += f" (ν = {spec['nu']:g})"
        return f"{kind}; least squares: rms residual"
    return ""


def headline_rows(
    summary: Mapping[str, Any], eps_r: float, fit: BaselineFit | None
) -> list[dict[str, Any]]:
    """Return the headline table as plain data, one dict per parameter, display units.

    Keys: ``name``, ``symbol``, ``unit``, ``median``, ``q05``, ``q95``, ``paper``,
    ``least_squares``, ``contraction``, ``set_by``, ``note``. ``median``, ``q05`` and
    ``q95`` are summary.json's ``q50``, ``q05``, ``q95`` times the display factor.
    """
    params = summary["parameters"]
    names = [n for n in _HEADLINE_ORDER if n in params]
    names += [n for n in params if n not in names]
    rows = []
    for name in names:
        p = params[name]
        unit, factor = display(name, summary)
        prior_sd = p.get("prior", {}).get("sd") if p.get("prior") else None
        shrink = identifiability.contraction(p["sd"], prior_sd) if prior_sd else float("nan")
        paper = _paper_value(name, eps_r)
        base = _baseline_value(name, fit)
        set_by = "fixed" if p.get("fixed") else identifiability.determined_by(shrink)
        if name in ("C1", "C2", "C10", "C01"):
            set_by = "the prior (individually)"
        rows.append(
            {
                "name": name,
                "symbol": symbol(name),
                "unit": "–" if unit == "1" else unit,
                "median": p["q50"] * factor,
                "q05": p["q05"] * factor,
                "q95": p["q95"] * factor,
                "paper": None if paper is None else paper * factor,
                "least_squares": None if base is None else base * factor,
                "contraction": shrink,
                "set_by": set_by,
                "note": _note(name, summary, eps_r),
            }
        )
    return rows


def convergence_warning(summary: Mapping[str, Any], tau_factor: float = 50.0) -> str | None:
    """Return the text of the NOT CONVERGED banner, or None for a converged run.

    Parameters
    ----------
    summary : mapping
        ``summary.json``; a missing ``converged`` counts as not converged.
    tau_factor : float
        The run's convergence rule (chain longer than ``tau_factor`` tau).
    """
    if summary.get("converged", False) is True:
        return None
    return (
        f"The sampler stopped after {summary.get('steps')} steps per ensemble (status "
        f"{summary.get('status')!r}) without meeting its convergence criterion: every ensemble "
        f"longer than {tau_factor:g} autocorrelation times and the estimate stable (largest tau "
        f"now {fmt(summary.get('tau_max'), 3)} steps). The intervals below may be too narrow or "
        "in the wrong place: do not use them to calibrate a sensor. Run again with a larger "
        "sampler.max_steps."
    )


# --------------------------------------------------------------------------- builder


class _Builder:
    """Collects sections, figures and tables for one run."""

    def __init__(self, run: Run, out_dir: Path, max_draws: int) -> None:
        self.run = run
        self.out = out_dir
        self.figures = out_dir / "figures"
        self.tables = out_dir / "tables"
        for folder in (self.figures, self.tables):
            folder.mkdir(parents=True, exist_ok=True)
        seed = int(run.summary.get("seed", 0))
        self.rng = np.random.default_rng(np.random.SeedSequence([seed, 4]))
        self.draws = run.draws(max_draws=max_draws)
        self.design = run.design
        self.dataset = run.dataset
        self.summary = run.summary
        self.tau_factor = float(run.config.get("sampler", {}).get("tau_factor", 50.0))
        try:
            self.fit = fit_baseline(self.dataset, self.design)
        except ValueError:
            self.fit = None
        self.suspicious = _non_monotone_forces(self.dataset)
        # The band functions draw new readings of both observables; one the likelihood
        # leaves out gets a placeholder noise (its bands are not shown).
        self.plot_likelihood = {
            obs: run.likelihood.get(obs) or predict.NoiseModel(sigma=_PLACEHOLDER_SIGMA[obs])
            for obs in ("F", "dC")
        }
        self.report = Report(
            f"Calibration report: {run.name}",
            subtitle=self._subtitle(),
            footer=(
                f"bayes_tactile {__version__}; run directory {run.path.resolve()}; config hash "
                f"{self.summary.get('config_hash', '?')}. Figures: PNG embedded, PDF linked "
                "(figures/); tables as CSV (tables/)."
            ),
        )

    # -- helpers ------------------------------------------------------------------
    def _subtitle(self) -> str:
        config = self.run.config
        description = config.get("description") or ""
        parts = [description.rstrip(".") + "."] if description else []
        parts.append(
            f"data: {self.dataset.name} ({self.dataset.n} displacements); prior: "
            f"{Path(str(config.get('prior', '?'))).stem}; model: the semi-analytical one of "
            "Kalayeh & Charalambides, Sensors 2018."
        )
        return " ".join(parts)

    def figure(self, section: Section, stem: str, fig: Any, caption: str) -> None:
        from bayes_tactile.reporting.plots import save_figure

        written = save_figure(fig, self.figures / stem)
        section.figure(written["png"], pdf=written["pdf"], caption=caption, alt=caption)

    def table(
        self,
        section: Section,
        stem: str,
        header: Sequence[str],
        rows: Sequence[Sequence[Any]],
        *,
        csv_header: Sequence[str] | None = None,
        csv_rows: Sequence[Sequence[Any]] | None = None,
        caption: str | None = None,
    ) -> None:
        """Add a table to the page and write it as ``tables/<stem>.csv``.

        The CSV gets ``csv_rows`` (full-precision numbers) when given, else the rows
        shown.
        """
        section.table(rows, header=list(header), caption=caption)
        write_table_csv(
            csv_rows if csv_rows is not None else rows,
            list(csv_header if csv_header is not None else header),
            self.tables / f"{stem}.csv",
        )
        section.link(self.tables / f"{stem}.csv", f"table as CSV: tables/{stem}.csv")

    def _highlight(self) -> tuple[dict[str, list[int]] | None, str | None]:
        if not self.suspicious:
            return None, None
        i = self.suspicious[0]
        note = (
            f"F({self.dataset.U[i] * 1e6:g} µm) < F({self.dataset.U[i - 1] * 1e6:g} µm): suspicious"
        )
        return {"F": list(self.suspicious)}, note

    # -- sections -----------------------------------------------------------------
    def banners(self) -> None:
        s = self.summary
        warning = convergence_warning(s, self.tau_factor)
        if warning is not None:
            self.report.banner(warning, title="NOT CONVERGED", level="danger")
        failing = [
            f"{c.quantity} {c.diagnostic}"
            for row in convergence.parameter_checks(s, self.tau_factor)
            for c in row
            if c.passed is False
        ]
        if failing and s.get("converged", False):
            self.report.banner(
                "Some diagnostics fail (see Diagnostics): "
                + ", ".join(failing[:8])
                + (" ..." if len(failing) > 8 else ""),
                title="CHECK THE DIAGNOSTICS",
                level="warning",
            )
        for message in self.run.messages:
            self.report.banner(message, title="NOTE", level="warning")

    def headline(self) -> None:
        s = self.summary
        section = self.report.section("1. The calibrated sensor")
        section.paragraph(
            "Posterior medians and 90% credible intervals (5% and 95% quantiles) of every "
            f"parameter, from {s['ensembles']} ensembles x {s.get('draws_per_ensemble', '?')} "
            f"draws (burn-in {s['burn_in']} steps, thinned by {s['thin']}), beside the paper's "
            "values and the deterministic least-squares baseline (the paper's method: eq. 10 for "
            "mu0 on the forces, eq. 12 for q·εr and γ on the capacitances). "
            "'Set by' says whether the data or the prior determine the value "
            "(prior-to-posterior contraction, section 4)."
        )
        rows = headline_rows(s, self.design.eps_r, self.fit)
        header = [
            "quantity",
            "unit",
            "median",
            "5%",
            "95%",
            "paper",
            "least squares",
            "set by",
            "note",
        ]
        shown = [
            [
                r["symbol"],
                r["unit"],
                num(r["median"]),
                num(r["q05"]),
                num(r["q95"]),
                num(r["paper"]),
                num(r["least_squares"]),
                r["set_by"],
                r["note"],
            ]
            for r in rows
        ]
        section.paragraph(self._one_line(rows))
        csv_header = [
            "name",
            "symbol",
            "unit",
            "median",
            "q05",
            "q95",
            "paper",
            "least_squares",
            "contraction",
            "set_by",
            "note",
        ]
        csv_rows = [[r[k] for k in csv_header] for r in rows]
        self.table(
            section,
            "headline",
            header,
            shown,
            csv_header=csv_header,
            csv_rows=csv_rows,
            caption="Posterior median and 90% credible interval",
        )
        items = [self._likelihood_line(obs) for obs in self.run.likelihood.names()]
        fixed = s.get("fixed") or {}
        if fixed:
            items.append("held fixed: " + ", ".join(f"{k} = {v:g}" for k, v in fixed.items()))
        items.append(
            "capacitance sign: the model's ΔC = C − C0 is negative (the gap widens "
            "under load); tables and figures show the decrease C0 − C, the positive number "
            "Table 1 lists."
        )
        if self.suspicious:
            i = self.suspicious[0]
            items.append(
                f"data: the force at U = {self.dataset.U[i] * 1e6:g} µm "
                f"({self.dataset.F[i]:.4f} N) is below the force at "
                f"{self.dataset.U[i - 1] * 1e6:g} µm ({self.dataset.F[i - 1]:.4f} N), though "
                "force must grow with indentation; it is used as published (ringed in the figures)."
            )
        section.bullets(items)

    @staticmethod
    def _one_line(rows: list[dict[str, Any]]) -> str:
        by_name = {r["name"]: r for r in rows}
        parts = []
        for name in ("mu0", "q_eps_r", "gamma"):
            r = by_name.get(name)
            if r is None:
                continue
            unit = "" if r["unit"] == "–" else f" {r['unit']}"
            interval = f"90%: {fmt(r['q05'])} to {fmt(r['q95'])}"
            parts.append(f"{r['symbol']} = {fmt(r['median'])}{unit} ({interval})")
        return "In one line: " + "; ".join(parts) + "." if parts else ""

    def _likelihood_line(self, observable: str) -> str:
        spec = self.run.likelihood.get(observable)
        return "likelihood: " + spec.describe() if spec is not None else observable

    def curves(self) -> None:
        from bayes_tactile.reporting import plots

        section = self.report.section("2. Calibration curve with predictive bands")
        highlight, note = self._highlight()
        common = {
            "dataset": self.dataset,
            "likelihood": self.plot_likelihood,
            "highlight": highlight,
            "highlight_note": note,
        }
        used = set(self.run.likelihood.names())
        missing = sorted({"F", "dC"} - used)
        if missing:
            section.banner(
                f"This run's likelihood leaves out {', '.join(missing)}: the curves of "
                f"{' and '.join(missing)} show the prior, not a calibration, and are not drawn.",
                title="PARTIAL CALIBRATION",
                level="warning",
            )
        K0 = float(model.force_per_mu0(np.array([1e-6 * self.design.H]), self.design)[0])
        F0 = float(np.median(predict.mu0_draws(self.draws))) * K0
        bands_caption = (
            "Blue fills: 50% and 90% bands of the mean curve (parameter uncertainty); orange "
            "lines: 50% (dotted) and 90% (dashed) bands of a new reading (parameter uncertainty "
            "plus measurement noise). Green dash-dot: the paper's deterministic fit. Circles: the "
            "data; right of the dotted line the curve is extrapolated."
        )
        both = {"F", "dC"} <= used and self.dataset.F is not None and self.dataset.dC is not None
        if both:
            fig = plots.dC_force_bands(self.draws, self.design, self.rng, F_max=np.inf, **common)
            self.figure(
                section,
                "dC_force",
                fig,
                "Capacitance decrease against applied force, the calibration curve (cf. the "
                "paper's Fig. 11), up to U = 0.5 H as the paper plots. Bands are quantiles at "
                "fixed force: each draw's curve, parametric in U, is interpolated onto one force "
                f"grid. Data are labelled with their displacement. {bands_caption} The model's "
                f"force does not vanish as U → 0 (eq. 7): F(0+) ≈ {F0:.3f} N for the "
                "median μ0, so the curve starts there.",
            )
            self._calibration_tables(section)
        if "F" in used:
            fig = plots.force_displacement_bands(self.draws, self.design, self.rng, **common)
            self.figure(
                section,
                "force_displacement",
                fig,
                "Contact force against punch displacement (eq. 10, cf. Fig. 10). " + bands_caption,
            )
        if "dC" not in used:
            self._data_table(section)
            return
        fig = plots.dC_displacement_bands(self.draws, self.design, self.rng, **common)
        self.figure(
            section,
            "dC_displacement",
            fig,
            "Capacitance decrease against punch displacement (eq. 12). " + bands_caption,
        )
        self._data_table(section)

    def _calibration_tables(self, section: Section) -> None:
        """C0 - C expected at round forces, and the force read back from each measured dC."""
        U = predict.default_U_grid(self.design, n=400)
        F, _ = predict.curves(self.draws, self.design, U)
        F_lo, F_hi = float(np.quantile(F[:, 0], 0.995)), float(np.quantile(F[:, -1], 0.005))
        step = 0.5 if F_hi < 20 else float(np.ceil(F_hi / 40))
        grid = np.arange(np.ceil(F_lo / step) * step, F_hi, step)
        if grid.size == 0:
            return
        mean, observed = predict.dC_bands_at_fixed_force(
            self.draws, self.design, grid, self.rng, self.run.likelihood, U_grid=U
        )
        to_fF = -1e15  # C - C0 in farads -> C0 - C in fF; quantile p of C - C0 is 1 - p of C0 - C
        csv_rows, shown = [], []
        F_min, F_max = float(self.dataset.F.min()), float(self.dataset.F.max())
        for j, force in enumerate(grid):
            m = [mean.quantile(p)[j] * to_fF for p in (0.95, 0.75, 0.5, 0.25, 0.05)]
            o = [observed.quantile(p)[j] * to_fF for p in (0.95, 0.5, 0.05)]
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
        self.table(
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
        self._read_back(section)

    def _read_back(self, section: Section) -> None:
        # 2000 draws: each inversion builds a (draws, 768) grid; the intervals' Monte
        # Carlo error stays near 1% of their width.
        draws = {k: v[:: max(1, v.size // _READ_BACK_DRAWS)] for k, v in self.draws.items()}
        rows, csv_rows = [], []
        for i in range(self.dataset.n):
            dC = float(self.dataset.dC[i])
            try:
                pred = predict.predict_force_from_dC(
                    draws, self.design, dC, self.rng, self.run.likelihood
                )
            except ValueError:
                continue
            F = float(self.dataset.F[i])
            inside = pred.lower <= F <= pred.upper
            rows.append(
                [
                    num(self.dataset.U[i] * 1e6, 4),
                    num(-dC * 1e15, 5),
                    num(F, 5),
                    num(pred.median),
                    f"{fmt(pred.lower)} – {fmt(pred.upper)}",
                    Mark(inside, "inside" if inside else "outside"),
                ]
            )
            csv_rows.append(
                [
                    _um(self.dataset.U[i]),
                    -dC * 1e15,
                    F,
                    pred.median,
                    pred.lower,
                    pred.upper,
                    inside,
                ]
            )
        if not rows:
            return
        section.subheading("The force read back from each measured capacitance change")
        section.paragraph(
            "The calibration curve inverted (bayes-tactile predict RUN_DIR --dC VALUE): the "
            "posterior predictive of the applied force behind each measured reading, with "
            "parameter and capacitance-noise uncertainty and a force prior uniform over the "
            "model's range, against the force measured at the same displacement. The readings "
            "are part of the calibration data, so this is a consistency check, not a validation."
        )
        self.table(
            section,
            "force_read_back",
            [
                "U (µm)",
                "measured C0 − C (fF)",
                "measured F (N)",
                "predicted F median (N)",
                "predicted F, 90% (N)",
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

    def _data_table(self, section: Section) -> None:
        d = self.dataset
        section.subheading("The data")
        if self.suspicious:
            i = self.suspicious[0]
            section.banner(
                (
                    f"Data file note: {d.metadata['note']}"
                    if d.metadata.get("note")
                    else f"The force at U = {d.U[i] * 1e6:g} µm ({d.F[i]:.4f} N) is below the "
                    f"force at U = {d.U[i - 1] * 1e6:g} µm ({d.F[i - 1]:.4f} N), though force must "
                    "grow with indentation."
                )
                + " The point is used as published; the likelihood's tails decide how much it "
                "pulls (section 6).",
                title="SUSPICIOUS DATA POINT",
                level="warning",
            )
        rows, csv_rows = [], []
        for i in range(d.n):
            F = None if d.F is None else float(d.F[i])
            dC = None if d.dC is None else float(d.dC[i])
            flag = "force below the previous one" if i in self.suspicious else ""
            rows.append(
                [num(d.U[i] * 1e6), num(F, 5), num(None if dC is None else -dC * 1e15, 5), flag]
            )
            csv_rows.append([_um(d.U[i]), F, None if dC is None else -dC * 1e15, flag])
        source = d.metadata.get("source", d.source)
        self.table(
            section,
            "data",
            ["U (µm)", "F (N)", "C0 − C (fF)", "flag"],
            rows,
            csv_header=["U_um", "F_N", "C0_minus_C_fF", "flag"],
            csv_rows=csv_rows,
            caption=f"{d.name}: {source}",
        )

    def posterior(self) -> None:
        from bayes_tactile.reporting import plots

        section = self.report.section("3. Posterior: corner plot and prior against posterior")
        names = [n for n in _CORNER if n in self.draws and np.ptp(self.draws[n]) > 0]
        all_draws = self.run.draws()
        if len(names) >= 2:
            truths = {n: PAPER_VALUES[n] for n in names if n in PAPER_VALUES}
            fig = plots.corner_plot(all_draws, names, truths=truths)
            self.figure(
                section,
                "corner",
                fig,
                plots.CORNER_CAPTION + " Green lines: the paper's values. C1 and C2 lie "
                "on a ridge C1 − C2 = μ0: the data fix the difference only.",
            )
        prior = self.run.prior_draws()
        shown = [
            n
            for n in headline_rows(self.summary, self.design.eps_r, None)
            if not self.summary["parameters"][n["name"]].get("fixed")
        ]
        shown_names = [r["name"] for r in shown if r["name"] in all_draws]
        reference = {
            n: v for n in shown_names if (v := _paper_value(n, self.design.eps_r)) is not None
        }
        fig = plots.prior_posterior_marginals(
            {n: all_draws[n] for n in shown_names},
            {n: prior[n] for n in shown_names if n in prior},
            reference=reference,
            reference_label="paper",
        )
        self.figure(
            section,
            "prior_posterior",
            fig,
            "Marginal posterior (filled) and prior (line, from the prior draws stored with the "
            "run, restricted to μ0 > 0) of every parameter. Where the prior is far wider than "
            "the posterior the axis is cut and the panel says so. A posterior that looks like its "
            "prior was not informed by the data.",
        )

    def determined(self) -> None:
        section = self.report.section("4. What the data determine")
        s = self.summary
        rows, csv_rows = [], []
        for r in headline_rows(s, self.design.eps_r, None):
            p = s["parameters"][r["name"]]
            if not p.get("prior"):
                continue
            unit, factor = display(r["name"], s)
            rows.append(
                [
                    r["symbol"],
                    "–" if unit == "1" else unit,
                    num(p["prior"]["sd"] * factor),
                    num(p["sd"] * factor),
                    _fixed(r["contraction"]),
                    r["set_by"],
                ]
            )
            csv_rows.append(
                [
                    r["name"],
                    unit,
                    p["prior"]["sd"] * factor,
                    p["sd"] * factor,
                    r["contraction"],
                    r["set_by"],
                ]
            )
        ident = s.get("identifiability", {})
        for key, label in (("C1_minus_C2", "C1 − C2"), ("C1_plus_C2", "C1 + C2")):
            entry = ident.get(key)
            if entry:
                c = entry.get("contraction")
                c = float("nan") if c is None else float(c)
                rows.append(
                    [
                        label,
                        "kPa",
                        num(entry["prior_sd"] * 1e-3),
                        num(entry["posterior_sd"] * 1e-3),
                        _fixed(c),
                        identifiability.determined_by(c),
                    ]
                )
                csv_rows.append(
                    [
                        key,
                        "kPa",
                        entry["prior_sd"] * 1e-3,
                        entry["posterior_sd"] * 1e-3,
                        c,
                        identifiability.determined_by(c),
                    ]
                )
        section.paragraph(
            "Contraction = 1 − var(posterior) / var(prior): 1 when the data fix a quantity, 0 "
            "when it stays as uncertain as the prior made it. 'The data' means at least "
            f"{identifiability.DATA_DETERMINED:g}, 'the prior' below "
            f"{identifiability.PRIOR_DETERMINED:g}."
        )
        self.table(
            section,
            "contraction",
            ["quantity", "unit", "prior sd", "posterior sd", "contraction", "set by"],
            rows,
            csv_header=["name", "unit", "prior_sd", "posterior_sd", "contraction", "set_by"],
            csv_rows=csv_rows,
        )
        directions = self._directions(section)
        section.subheading("In words")
        section.bullets(self._sentences(directions))

    def _directions(self, section: Section) -> identifiability.Directions | None:
        prior = self.run.prior_draws()
        try:
            d = identifiability.constrained_directions(self.run.draws(), prior)
        except (ValueError, KeyError) as err:
            section.paragraph(f"Constrained directions not computed: {err}")
            return None
        section.subheading("Directions the data constrain")
        section.paragraph(
            "Eigen-directions of the posterior covariance against the prior's (the generalised "
            "eigenproblem Σ_post a = λ Σ_prior a) on C1, C2, log q and γ, each "
            "standardised by its prior mean and sd (marked *). λ is the posterior-to-prior "
            "variance ratio of the combination a·x*; a small λ is a direction the data "
            "pin down, λ near 1 one the data do not see."
        )
        rows, csv_rows = [], []
        for j in range(d.variance_ratio.size):
            lam = float(d.variance_ratio[j])
            rows.append(
                [
                    j + 1,
                    d.describe(j),
                    d.name(j) or "–",
                    num(lam, 3),
                    num(np.sqrt(max(lam, 0.0)), 3),
                    _fixed(1.0 - lam),
                ]
            )
            csv_rows.append([j + 1, *d.vectors[:, j].tolist(), lam, 1.0 - lam, d.name(j)])
        self.table(
            section,
            "constrained_directions",
            [
                "direction",
                "combination",
                "reading",
                "λ (variance ratio)",
                "sd ratio √λ",
                "contraction 1 − λ",
            ],
            rows,
            csv_header=[
                "direction",
                *[f"weight_{c.replace(' ', '_')}" for c in d.coordinates],
                "variance_ratio",
                "contraction",
                "reading",
            ],
            csv_rows=csv_rows,
        )
        return d

    def _sentences(self, d: identifiability.Directions | None) -> list[str]:
        s = self.summary
        p = s["parameters"]
        out = []
        ident = s.get("identifiability", {})
        minus = ident.get("C1_minus_C2", {})
        if "mu0" in p and minus:
            out.append(
                f"The force data fix μ0 = C1 − C2 = {fmt(p['mu0']['q50'] * 1e-3)} kPa "
                f"(90%: {fmt(p['mu0']['q05'] * 1e-3)} to {fmt(p['mu0']['q95'] * 1e-3)} kPa): its "
                f"sd fell from {fmt(minus['prior_sd'] * 1e-3, 3)} kPa in the prior to "
                f"{fmt(minus['posterior_sd'] * 1e-3, 3)} kPa (contraction "
                f"{minus.get('contraction', float('nan')):.3f})."
            )
        if (
            "q_eps_r" in p
            and "gamma" in p
            and p["q_eps_r"].get("prior")
            and p["gamma"].get("prior")
        ):
            cq = identifiability.contraction(p["q_eps_r"]["sd"], p["q_eps_r"]["prior"]["sd"])
            cg = identifiability.contraction(p["gamma"]["sd"], p["gamma"]["prior"]["sd"])
            out.append(
                f"The capacitance data fix q·εr = {fmt(p['q_eps_r']['q50'], 3)} and "
                f"γ = {fmt(p['gamma']['q50'], 3)} (contractions {cq:.3f} and {cg:.3f}). "
                f"q alone is q·εr divided by the assumed εr = {self.design.eps_r:g}: "
                "the data cannot tell q from εr (docs/paper.md §5)."
            )
        plus = ident.get("C1_plus_C2", {})
        if plus and "C1" in p and "C2" in p:
            cp = plus.get("contraction")
            out.append(
                "C1 and C2 one by one come from the prior: the model sees only their difference "
                "(eq. 10 depends on μ0 alone, the capacitance on neither), so C1 + C2 keeps "
                f"its prior spread (contraction {fmt(cp, 2)}), and the 90% intervals of C1 "
                f"({fmt(p['C1']['q05'] * 1e-3)} to {fmt(p['C1']['q95'] * 1e-3)} kPa) and C2 "
                f"({fmt(p['C2']['q05'] * 1e-3)} to {fmt(p['C2']['q95'] * 1e-3)} kPa) are the "
                "prior's, cut by the measured difference. A different prior gives different C1 "
                "and C2 and the same μ0."
            )
        if d is not None:
            tight = [j for j in range(d.variance_ratio.size) if d.variance_ratio[j] < 0.1]
            loose = [j for j in range(d.variance_ratio.size) if d.variance_ratio[j] >= 0.5]
            text = (
                f"Of the four directions of (C1, C2, log q, γ), the data constrain "
                f"{len(tight)} (λ < 0.1)"
            )
            if loose:
                text += "; " + ", ".join(
                    f"{d.name(j) or d.describe(j)} keeps "
                    f"{100 * min(d.variance_ratio[j], 9.99):.0f}% of its prior variance"
                    for j in loose
                )
            out.append(text + ".")
        if "sigma_F" in p and p["sigma_F"].get("prior"):
            c = identifiability.contraction(p["sigma_F"]["sd"], p["sigma_F"]["prior"]["sd"])
            out.append(
                f"Noise scales are learnt from {self.dataset.n} points per observable only: "
                f"σ_F contracts by {fmt(c, 2)}; their intervals are wide, and so are the "
                "new-reading bands."
            )
        return out

    def diagnostics(self) -> None:
        from bayes_tactile.reporting import plots

        s = self.summary
        section = self.report.section("5. Sampler diagnostics")
        status = "converged" if s.get("converged") else f"NOT CONVERGED ({s.get('status')})"
        section.paragraph(
            f"Status: {status} after {s['steps']} steps per walker, "
            f"{s['ensembles']} independent ensembles of {s['walkers']} walkers; largest "
            f"autocorrelation time at the end {fmt(s.get('tau_max'), 3)} steps. Thresholds: "
            f"R-hat < {convergence.RHAT_MAX:g} and bulk and tail ESS ≥ {convergence.ESS_MIN:g} "
            "(Vehtari et al. 2021), chain length ≥ "
            f"{self.tau_factor:g} τ (emcee's guidance), acceptance fraction in "
            f"[{convergence.ACCEPTANCE_RANGE[0]:g}, {convergence.ACCEPTANCE_RANGE[1]:g}] (the "
            "stretch move's 0.2–0.5 rule of thumb widened for differential-evolution moves, "
            "which accept less often at the same efficiency). R-hat compares the ensembles."
        )
        sampled = set(s.get("sampled", [])) | {"mu0"}
        rows, csv_rows = [], []
        for row in convergence.parameter_checks(s, self.tau_factor):
            name = row[0].quantity
            if name not in sampled:
                continue
            rows.append([symbol(name), *[_mark(c) for c in row]])
            csv_rows.append([name, *[x for c in row for x in (c.value, c.passed)]])
        self.table(
            section,
            "diagnostics",
            [
                "quantity",
                f"R-hat (< {convergence.RHAT_MAX:g})",
                f"ESS bulk (≥ {convergence.ESS_MIN:g})",
                f"ESS tail (≥ {convergence.ESS_MIN:g})",
                f"steps / τ (≥ {self.tau_factor:g})",
            ],
            rows,
            csv_header=[
                "name",
                "r_hat",
                "r_hat_pass",
                "ess_bulk",
                "ess_bulk_pass",
                "ess_tail",
                "ess_tail_pass",
                "steps_over_tau",
                "steps_over_tau_pass",
            ],
            csv_rows=csv_rows,
        )
        section.paragraph(
            "C10, C01 and q·εr are fixed multiples of C1, C2 and q and share their "
            "diagnostics. τ here is of the kept draws, the largest over the ensembles."
        )
        checks = convergence.acceptance_checks(s.get("acceptance_fraction_per_ensemble", []))
        self.table(
            section,
            "acceptance",
            ["ensemble", "acceptance fraction", "check"],
            [[c.quantity, num(c.value, 3), Mark(c.passed)] for c in checks],
            csv_header=["ensemble", "acceptance_fraction", "pass"],
            csv_rows=[[c.quantity, c.value, c.passed] for c in checks],
        )
        try:
            chains, names = self.run.chains()
        except ValueError as err:
            section.banner(str(err), title="NO TRACES", level="warning")
            return
        stride = max(1, chains[0].shape[0] // _TRACE_POINTS)
        fig = plots.trace_plot(
            [c[::stride] for c in chains], names, burn_in=int(s["burn_in"]), stride=stride
        )
        self.figure(
            section,
            "traces",
            fig,
            "Walker traces, one colour per ensemble: thin lines are walkers, thick lines the "
            "ensemble's median. Grey: burn-in, discarded. Well-mixed ensembles overlap and show "
            "no trend after the burn-in."
            + (f" One step in {stride} is drawn." if stride > 1 else ""),
        )
        lengths = convergence.length_grid(chains[0].shape[0])
        tau = convergence.tau_against_length(chains, lengths)
        fig = plots.tau_plot(lengths, tau, names)
        self.figure(
            section,
            "tau",
            fig,
            "Integrated autocorrelation time estimated on the first N steps of each ensemble "
            "(the largest over the ensembles; natural scale of each parameter) against N. The "
            "estimate is reliable, and the chain long enough, below the dashed N/50 line; it "
            "should level off as N grows.",
        )
        rows = [
            [str(int(n)), *[num(t, 3) for t in tau_row]]
            for n, tau_row in zip(lengths, tau, strict=True)
        ]
        self.table(
            section,
            "tau_against_length",
            ["N (steps)", *[symbol(n) for n in names]],
            rows,
            csv_header=["N", *names],
            csv_rows=[[int(n), *t.tolist()] for n, t in zip(lengths, tau, strict=True)],
        )

    def checking(self) -> None:
        from bayes_tactile.reporting import plots

        section = self.report.section("6. Model checking")
        highlight, note = self._highlight()
        checks = model_checking.predictive_checks(
            self.draws,
            self.design,
            self.dataset,
            self.rng,
            self.run.likelihood,
            observables=[
                o for o in self.dataset.observables() if self.run.likelihood.get(o) is not None
            ],
        )
        d = self.dataset
        used = self.run.likelihood.names()
        fitted = dataset_from_arrays(
            d.U, d.F if "F" in used else None, d.dC if "dC" in used else None, name=d.name
        )
        fig = plots.residual_plot(
            self.draws,
            self.design,
            fitted,
            self.rng,
            likelihood=self.run.likelihood,
            highlight=highlight,
            highlight_note=note,
        )
        self.figure(
            section,
            "residuals",
            fig,
            "Residual of each observation (observed minus the posterior median of the mean "
            "curve) with the 50% (thick) and 90% (thin) intervals of a new observation at the "
            "same displacement. A point outside its thin bar is unusual under the fitted model.",
        )
        loo = {r.label: r for r in model_checking.loo(self.run.idata)}
        joint = loo.get("joint") or next(iter(loo.values()))
        k_of = {obs: k for obs, k in zip(joint.observations, joint.pareto_k, strict=True)}
        rows, csv_rows = [], []
        for c in checks:
            scale, unit = (1.0, "N") if c.observable == "F" else (-1e15, "fF")
            lo, hi = sorted((c.lower * scale, c.upper * scale))
            k = k_of.get((c.observable, c.index), float("nan"))
            label = "F" if c.observable == "F" else "C0 − C"
            rows.append(
                [
                    f"{label} at {c.U * 1e6:g} µm"
                    + (
                        " (suspicious)"
                        if c.observable == "F" and c.index in self.suspicious
                        else ""
                    ),
                    unit,
                    num(c.observed * scale, 5),
                    num(c.residual * scale, 3),
                    f"{fmt(lo)} – {fmt(hi)}",
                    num(c.tail_probability, 2),
                    Mark(
                        c.tail_probability >= 0.05, "" if c.tail_probability >= 0.05 else "unusual"
                    ),
                    num(k, 2),
                    Mark(bool(k <= model_checking.PARETO_K_MAX), "" if k <= 0.7 else "influential")
                    if np.isfinite(k)
                    else Mark(None),
                ]
            )
            csv_rows.append(
                [
                    c.observable,
                    c.index,
                    _um(c.U),
                    unit,
                    c.observed * scale,
                    c.residual * scale,
                    lo,
                    hi,
                    c.tail_probability,
                    k,
                ]
            )
        section.paragraph(
            "Per observation: the residual, the 90% interval of a new observation, the two-sided "
            "posterior predictive tail probability 2 min(P(y_rep ≤ y), P(y_rep ≥ y)) "
            "(marked below 0.05; with ten values, one below 0.1 is expected by chance), and the "
            "Pareto k of PSIS-LOO (Vehtari, Gelman & Gabry 2017): above "
            f"{model_checking.PARETO_K_MAX:g} the observation is so influential that leaving it "
            "out changes the posterior more than importance sampling can follow. Capacitance in "
            "the decrease convention C0 − C."
        )
        self.table(
            section,
            "observation_checks",
            [
                "observation",
                "unit",
                "observed",
                "residual",
                "new observation, 90%",
                "tail prob.",
                "p ≥ 0.05",
                "Pareto k",
                f"k ≤ {model_checking.PARETO_K_MAX:g}",
            ],
            rows,
            csv_header=[
                "observable",
                "index",
                "U_um",
                "unit",
                "observed",
                "residual",
                "new_q05",
                "new_q95",
                "tail_probability",
                "pareto_k",
            ],
            csv_rows=csv_rows,
        )
        labels = [
            ("F" if o == "F" else "C0−C") + f" {self.dataset.U[i] * 1e6:g} µm"
            for o, i in joint.observations
        ]
        fig = plots.pareto_k_plot(joint.pareto_k, labels, threshold=model_checking.PARETO_K_MAX)
        self.figure(
            section,
            "pareto_k",
            fig,
            "Pareto k of every measured value (PSIS-LOO over all observations together).",
        )
        section.bullets(self._checking_sentences(checks, joint))
        self._loo_table(section, list(loo.values()))
        self._discrepancies(section)

    def _checking_sentences(
        self, checks: list[model_checking.ObservationCheck], joint: model_checking.LooResult
    ) -> list[str]:
        out = []
        k_of = dict(zip(joint.observations, joint.pareto_k, strict=True))
        family = {o: self.run.likelihood.get(o).family for o in self.run.likelihood.names()}
        for i in self.suspicious:
            c = next((c for c in checks if c.observable == "F" and c.index == i), None)
            if c is None:
                continue
            k = k_of.get(("F", i), float("nan"))
            robust = family.get("F") == "student_t"
            forces = [
                kk
                for (o, _), kk in zip(joint.observations, joint.pareto_k, strict=True)
                if o == "F"
            ]
            highest = bool(forces) and k >= max(forces)
            text = (
                f"The suspicious force at {c.U * 1e6:g} µm sits {abs(c.residual):.3g} N "
                f"{'below' if c.residual < 0 else 'above'} the posterior median curve (tail "
                f"probability {c.tail_probability:.2g}, Pareto k {k:.2g}"
                + (", the highest among the forces" if highest else "")
                + ")."
            )
            if robust and self.fit is not None and "mu0" in self.summary["parameters"]:
                post = self.summary["parameters"]["mu0"]["q50"]
                text += (
                    " The Student-t force likelihood treats it as an outlier instead of bending "
                    f"the curve to it: μ0 = {post / 1e3:.4g} kPa, against "
                    f"{self.fit.mu0_Pa / 1e3:.4g} kPa from least squares"
                )
                if (c.residual < 0) == (self.fit.mu0_Pa < post):
                    text += f", which the point pulls {'down' if c.residual < 0 else 'up'}"
                text += "."
            out.append(text)
        worst = int(np.nanargmax(joint.pareto_k))
        obs, i = joint.observations[worst]
        label = "force" if obs == "F" else "capacitance change"
        out.append(
            f"The most influential value is the {label} at {self.dataset.U[i] * 1e6:g} µm "
            f"(k = {joint.pareto_k[worst]:.2f}): "
            + (
                "above 0.7, so its leave-one-out estimate, and the joint elpd, are unreliable"
                + (
                    ": an end point of the data, it carries much of the curve's slope."
                    if i in (0, self.dataset.n - 1)
                    else "."
                )
                if joint.pareto_k[worst] > model_checking.PARETO_K_MAX
                else "every k is at most 0.7, so the leave-one-out estimates are usable."
            )
        )
        unusual = [c for c in checks if c.tail_probability < 0.05]
        out.append(
            f"{len(unusual)} of {len(checks)} values have a tail probability below 0.05"
            + (
                ": " + ", ".join(f"{c.observable} at {c.U * 1e6:g} µm" for c in unusual)
                if unusual
                else ""
            )
            + "."
        )
        return out

    def _loo_table(self, section: Section, results: list[model_checking.LooResult]) -> None:
        rows, csv_rows = [], []
        for r in results:
            flagged = [
                f"{o} {self.dataset.U[i] * 1e6:g} µm"
                for (o, i), k in zip(r.observations, r.pareto_k, strict=True)
                if k > 0.7
            ]
            rows.append(
                [
                    r.label,
                    len(r.observations),
                    num(r.elpd, 5),
                    num(r.se, 3),
                    num(r.p_loo, 3),
                    Mark(r.n_bad == 0, ", ".join(flagged) if flagged else "all k ≤ 0.7"),
                ]
            )
            csv_rows.append([r.label, len(r.observations), r.elpd, r.se, r.p_loo, r.n_bad])
        section.subheading("PSIS-LOO")
        section.paragraph(
            "Expected log pointwise predictive density (elpd) of leave-one-out prediction, per "
            "observable and over all measured values. Higher is better; compare runs on the same "
            "data only (the densities are per newton and per farad, so F and ΔC values are not "
            "comparable with each other). With five points per observable and three or more "
            "parameters each, high k values are common: each point carries much of the fit."
        )
        self.table(
            section,
            "loo",
            ["observations", "n", "elpd_loo", "se", "p_loo", "Pareto k"],
            rows,
            csv_header=["observations", "n", "elpd_loo", "se", "p_loo", "n_k_above_0.7"],
            csv_rows=csv_rows,
        )

    def _discrepancies(self, section: Section) -> None:
        H = self.design.H
        U = 0.03 * H
        top = float(model.g(H, model.alpha(U, H), H)) / H
        K0 = float(model.force_per_mu0(np.array([1e-6 * H]), self.design)[0])
        F0 = PAPER_VALUES["mu0"] * K0
        section.subheading("Known discrepancies of the semi-analytical model")
        section.bullets(
            [
                f"The empirical α of eq. 4 does not put the top surface at H − U: at U/H = 0.03, "
                f"g(H)/H = {top:.4f}, not {1 - 0.03:.2f} (docs/paper.md §9). The kinematics are "
                "approximate; residuals of a few per cent are the model's, not the sensor's.",
                f"The force of eq. 10 does not go to zero as U → 0: F(0+) = μ0 K(0+) ≈ "
                f"{F0:.3f} N for the paper's μ0 (eq. 7's hydrostatic term). Forces below it are "
                "outside the model's range: a tiny capacitance change maps to about that force, "
                "not to zero.",
                f"The paper states μ0 = {PAPER_MU0_PRINTED / 1e3:.2f} kPa, but its own C10 = "
                f"{paper.C10 / 1e3:.2f} kPa and C01 = {paper.C01 / 1e3:.2f} kPa give "
                "2 (C10 + C01) = "
                f"{PAPER_VALUES['mu0'] / 1e3:.2f} kPa (eq. 15; docs/paper.md §7). This report uses "
                "the latter as the paper's value.",
                "The relative permittivity εr is not given in the paper; the design assumes "
                f"{self.design.eps_r:g}. Only q·εr is identifiable (docs/paper.md §5).",
            ]
        )

    def reproducibility(self) -> None:
        s, config = self.summary, self.run.config
        section = self.report.section("7. Reproducibility")
        command = s.get("command")
        command_text = " ".join(command) if isinstance(command, list) else str(command)
        rows = [
            ["run name", s.get("name", "")],
            ["run directory", str(self.run.path.resolve())],
            ["command", command_text],
            ["seed", str(s.get("seed", ""))],
            ["dataset", s.get("dataset", "")],
            ["data sha256", s.get("data_sha256", "")],
            ["prior", s.get("prior", "")],
            ["prior sha256", s.get("prior_sha256", "")],
            ["config hash (sha256 of the resolved config)", s.get("config_hash", "")],
            ["run fingerprint", s.get("fingerprint", "")],
            ["report made by", f"bayes_tactile {__version__}"],
        ]
        self.table(section, "reproducibility", ["item", "value"], rows)
        versions = s.get("versions", {})
        self.table(
            section,
            "versions",
            ["package", "version"],
            [[k, v] for k, v in versions.items()],
            caption="Versions the run used",
        )
        if s.get("messages"):
            section.subheading("Messages of the run")
            section.bullets(s["messages"])
        toml = self.run.path / "config.toml"
        if toml.is_file():
            section.subheading("Run file as given (config.toml)")
            section.preformatted(toml.read_text(encoding="utf-8"))
        section.subheading("Resolved configuration (config.json)")
        section.preformatted(json.dumps(config, indent=2))
        section.paragraph(
            "To reproduce: bayes-tactile run <run file> --out <dir> with the versions above, then "
            "bayes-tactile report <dir>. The same seed, config and data give the same chains."
        )

    def write(self) -> Path:
        return self.report.write(self.out / "index.html")


def _mark(check: convergence.Check) -> Mark:
    if check.value is None or check.passed is None:
        return Mark(None, "fixed" if check.value is None else fmt(check.value, 4))
    if check.diagnostic == "R-hat":
        value = f"{check.value:.4f}"
    elif check.diagnostic.startswith("ESS"):
        value = f"{check.value:.0f}"
    else:
        value = fmt(check.value, 3)
    return Mark(check.passed, value)


def _fixed(value: float) -> Number | str:
    """Show a contraction with three decimals (0.99998 as 1.000, not 1)."""
    if value is None or not np.isfinite(value):
        return "–"
    return Number(float(value), 3, "f")


def _non_monotone_forces(dataset: Any) -> list[int]:
    """Return the indices whose force is below the force at the previous displacement."""
    if dataset.F is None:
        return []
    return [int(i) for i in np.flatnonzero(np.diff(dataset.F) < 0) + 1]


#: Marker kind of a report folder (:data:`bayes_tactile.io.files.MARKER`).
REPORT_KIND = "report"
#: Largest index.html read to recognise a report of 0.2.0 (its pages are a few MB).
_LEGACY_INDEX_MAX_BYTES = 64 * 1024 * 1024


def _is_report_of_0_2_0(folder: Path) -> bool:
    """Whether ``folder`` holds a report written before the marker existed.

    Judged by content: its ``index.html`` is a page of this builder (its title and
    its footer naming bayes_tactile), not merely a file called index.html.
    """
    index = folder / "index.html"
    try:
        if not index.is_file() or index.stat().st_size > _LEGACY_INDEX_MAX_BYTES:
            return False
        text = index.read_text(encoding="utf-8")
    except (OSError, ValueError):
        return False
    return "<h1>Calibration report: " in text and "<footer>bayes_tactile " in text


def build_report(
    run_dir: str | os.PathLike[str],
    out_dir: str | os.PathLike[str] | None = None,
    *,
    max_draws: int = MAX_DRAWS,
) -> Path:
    """Write the report of a run directory and return the path of its ``index.html``.

    Parameters
    ----------
    run_dir : path
        A finished run directory (``bayes-tactile run``).
    out_dir : path, optional
        Default ``reports/<run name>/`` under the current working directory.
    max_draws : int
        Posterior draws for the bands and the predictive checks (evenly spaced through
        the ensembles); the headline, corner plot, marginals, LOO and the
        identifiability analysis use every draw.

    Returns
    -------
    Path
        ``<out_dir>/index.html``.

    Raises
    ------
    bayes_tactile.workflows.rundir.RunDirectoryError
        (a ``ValueError``) the run directory is incomplete or inconsistent.
    bayes_tactile.io.files.ForeignDirectoryError
        (a ``ValueError``) ``out_dir`` holds files and is not a report folder (it has
        no marker and no report of 0.2.0); nothing is written.
    """
    run = load_run(run_dir)
    out = Path(out_dir) if out_dir is not None else default_out_dir(run.name)
    # A folder of the user's (not empty, no report marker) is refused before anything
    # is written: the report would overwrite its index.html, figures/ and tables/.
    state = check_output_directory(
        out, REPORT_KIND, what="report folder", recognise=_is_report_of_0_2_0
    )
    out.mkdir(parents=True, exist_ok=True)
    if state != "ours":
        write_marker(out, REPORT_KIND, written_by=f"bayes_tactile {__version__}")
    builder = _Builder(run, out, max_draws)
    builder.banners()
    builder.headline()
    builder.curves()
    builder.posterior()
    builder.determined()
    builder.diagnostics()
    builder.checking()
    builder.reproducibility()
    return builder.write()


def _cmd_report(args: argparse.Namespace) -> int:
    path = build_report(args.run_dir, args.out)
    run_converged = json.loads((Path(args.run_dir) / "summary.json").read_text()).get(
        "converged", False
    )
    if not run_converged:
        print("WARNING: the run did NOT converge; the report says so at the top")
    print(f"report: {path}")
    return 0


def register(subparsers: Any) -> None:
    """Add the ``report`` subcommand to ``bayes-tactile``."""
    parser = subparsers.add_parser(
        "report",
        help="HTML report of a run (figures as PNG/PDF, tables as CSV)",
        description="Write a self-contained HTML report of a finished run directory: the "
        "calibrated parameters beside the paper's and the least-squares baseline, the dC-F "
        "calibration curve and the F-U and dC-U curves with posterior predictive bands, the "
        "corner plot and prior-vs-posterior marginals, what the data determine, sampler "
        "diagnostics, model checks (PSIS-LOO) and what is needed to reproduce the run. Every "
        "figure is also written as PNG and PDF, every table as CSV.",
    )
    parser.add_argument("run_dir", metavar="RUN_DIR", help="run directory (holds summary.json)")
    parser.add_argument(
        "--out",
        default=None,
        help="output folder (default: reports/<run name>/ under the current directory)",
    )
    parser.set_defaults(handler=_cmd_report)


def _um(U: float) -> float:
    """Metres to micrometres, rounded to 12 digits (90e-6 m is 90, not 89.99999999999999)."""
    return float(f"{U * 1e6:.12g}")
