"""What every report section shares: the run's :class:`ReportContext`, number formats."""

from __future__ import annotations

import dataclasses
from collections.abc import Mapping, Sequence
from pathlib import Path
from typing import Any

import numpy as np

from bayes_tactile.data.csv_reader import is_paper_table1
from bayes_tactile.data.measurements import Dataset
from bayes_tactile.inference.baseline import BaselineFit, fit_baseline
from bayes_tactile.inference.draws import Draws
from bayes_tactile.physics import parameters, units
from bayes_tactile.physics.design import SensorDesign
from bayes_tactile.reporting.html import Number, Section, write_table_csv
from bayes_tactile.rundir.read import Run

#: Tables longer than this are collapsed under a summary line (the CSV has every row).
COLLAPSE_ROWS = 12
#: Tail probability below which an observation is called unusual.
UNUSUAL = 0.05


def binomial_range(n: int, p: float) -> tuple[int, int]:
    """Range ``[lo, hi]`` of a binomial(n, p) count holding at least 95% of its mass."""
    from scipy import stats

    return int(stats.binom.ppf(0.025, n, p)), int(stats.binom.ppf(0.975, n, p))


def unusual_statement(tail_probabilities: Sequence[float], level: float = UNUSUAL) -> str:
    """How many observations are unusual, against the binomial(m, ``level``) count of chance."""
    from scipy import stats

    p = np.asarray(tail_probabilities, dtype=float)
    p = p[np.isfinite(p)]
    m, k = int(p.size), int(np.sum(p < level))
    chance = float(stats.binom.sf(k - 1, m, level)) if k else 1.0
    expected = f"{level * m:.2g} expected by chance"
    if k == 0:
        return f"none of {m} observations unusual (tail probability < {level:g}; {expected})"
    return (
        f"{k} of {m} observations unusual (tail probability < {level:g}; {expected}, "
        f"at least {k} with chance {chance:.2g})"
    )


def predictive_checks(ctx: ReportContext) -> list[Any]:
    """The posterior predictive check of every fitted value (computed once per report)."""
    if "predictive_checks" not in ctx.cache:
        from bayes_tactile.predict import checks as predictive

        d, likelihood = ctx.dataset, ctx.likelihood
        used = [o for o in d.observables() if likelihood.get(o) is not None]
        ctx.cache["predictive_checks"] = predictive.predictive_checks(
            ctx.draws, ctx.design, d, ctx.rng, likelihood, observables=used
        )
    return ctx.cache["predictive_checks"]


#: Display unit and factor (display = SI x factor) of each SI unit in summary.json.
DISPLAY_UNITS = units.DISPLAY


def symbol(name: str) -> str:
    """Plain-text (Unicode) symbol of a parameter for tables."""
    p = parameters.get(name)
    return name if p is None else p.text


def display(name: str, summary: Mapping[str, Any]) -> tuple[str, float]:
    """Display unit and factor of a parameter of ``summary``."""
    unit = summary["parameters"][name].get("unit", "1")
    return units.display(unit)


def fmt(value: float | None, digits: int = 4) -> str:
    """Format a number with ``digits`` significant digits (an en dash for None or NaN)."""
    if value is None or not np.isfinite(value):
        return "–"
    return f"{value:.{digits}g}"


def num(value: float | None, digits: int = 4, style: str = "g") -> Number | str:
    """Return a right-aligned table number with ``digits`` significant digits (or an en dash)."""
    if value is None or not np.isfinite(value):
        return "–"
    return Number(float(value), digits, style)


def fixed3(value: float | None) -> Number | str:
    """Show a contraction with three decimals (0.99998 as 1.000, not 1)."""
    return num(value, 3, "f")


def um(U: float) -> float:
    """Metres to micrometres, rounded to 12 digits (90e-6 m is 90, not 89.99999999999999)."""
    return float(f"{U * units.TO_UM:.12g}")


def _find_key(table: Any, key: str) -> Any:
    if isinstance(table, Mapping):
        if key in table:
            return table[key]
        for value in table.values():
            found = _find_key(value, key)
            if found is not None:
                return found
    return None


def eps_r_statement(config: Mapping[str, Any], eps_r: float, paper_data: bool) -> str:
    """Where the run's εr comes from: assumed (paper), or its ``eps_r_source`` in config.json."""
    if paper_data:
        return f"εr = {eps_r:g}, assumed (not given in the paper; docs/paper.md §5)"
    source = _find_key(config, "eps_r_source")
    where = f"source: {source}" if source else "no source stated"
    return f"εr = {eps_r:g} as set in the run's sensor design ({where})"


def suspicious_forces(dataset: Dataset) -> list[int]:
    """Indices of forces below the mean force at the next shallower depth (force grows with U)."""
    if dataset.F is None:
        return []
    U = np.asarray(dataset.U, dtype=float)
    F = np.asarray(dataset.F, dtype=float)
    depths = np.unique(U)
    out = []
    for shallower, deeper in zip(depths[:-1], depths[1:], strict=True):
        reference = float(np.mean(F[U == shallower]))
        out += [int(i) for i in np.flatnonzero((U == deeper) & (F < reference))]
    return sorted(out)


@dataclasses.dataclass
class ReportContext:
    """What the sections of one run's report read, and where they write.

    ``draws``: at most ``max_draws`` posterior draws for bands and predictive checks;
    ``rng``: seeded from the run's seed; ``fit``: the least-squares baseline or None;
    ``tau_factor``: the run's convergence rule (chain longer than tau_factor tau).
    """

    run: Run
    figures: Path
    tables: Path
    draws: Draws
    rng: np.random.Generator
    fit: BaselineFit | None
    suspicious: list[int]
    paper_data: bool
    tau_factor: float
    #: Results two sections share (the predictive checks, the read-back), computed once.
    cache: dict[str, Any] = dataclasses.field(default_factory=dict)

    @property
    def design(self) -> SensorDesign:
        """``run.design``."""
        return self.run.design

    @property
    def dataset(self) -> Dataset:
        """``run.dataset``."""
        return self.run.dataset

    @property
    def summary(self) -> Mapping[str, Any]:
        """``run.summary``."""
        return self.run.summary

    @property
    def likelihood(self) -> Any:
        """``run.likelihood``."""
        return self.run.likelihood

    def figure(
        self,
        section: Section,
        stem: str,
        fig: Any,
        caption: str,
        *,
        dpi: float = 200.0,
        pdf: bool = True,
    ) -> None:
        """Write ``fig`` as ``figures/<stem>.png`` (and ``.pdf``) and add it to ``section``."""
        from bayes_tactile.reporting.plots import save_figure  # matplotlib only when drawing

        formats = ("png", "pdf") if pdf else ("png",)
        written = save_figure(fig, self.figures / stem, formats=formats, dpi=dpi)
        section.figure(written["png"], pdf=written.get("pdf"), caption=caption, alt=caption)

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
        summary: str | None = None,
    ) -> None:
        """Add a table to ``section`` and write it (or ``csv_rows``) as ``tables/<stem>.csv``.

        A table of more than :data:`COLLAPSE_ROWS` rows is collapsed under ``summary``.
        """
        collapsed = None
        if len(rows) > COLLAPSE_ROWS:
            collapsed = f"{summary or caption or stem}: {len(rows)} rows (click to show)"
        section.table(rows, header=list(header), caption=caption, collapsed=collapsed)
        write_table_csv(
            csv_rows if csv_rows is not None else rows,
            list(csv_header if csv_header is not None else header),
            self.tables / f"{stem}.csv",
        )
        section.link(self.tables / f"{stem}.csv", f"table as CSV: tables/{stem}.csv")

    def highlight(self) -> tuple[dict[str, list[int]] | None, str | None]:
        """Points to ring in the figures and the legend text of the ring."""
        if not self.suspicious:
            return None, None
        i = self.suspicious[0]
        d = self.dataset
        shallower = float(np.max(d.U[d.U < d.U[i]]))
        note = f"F({d.U[i] * units.TO_UM:g} µm) < F({shallower * units.TO_UM:g} µm): suspicious"
        if len(self.suspicious) > 1:
            note = "force below the one at a shallower depth: suspicious"
        return {"F": list(self.suspicious)}, note


def make_context(run: Run, out_dir: Path, max_draws: int) -> ReportContext:
    """Prepare the sections' shared state and the report's ``figures/`` and ``tables/``."""
    figures, tables = out_dir / "figures", out_dir / "tables"
    for folder in (figures, tables):
        folder.mkdir(parents=True, exist_ok=True)
    seed = int(run.summary.get("seed", 0))
    try:
        fit = fit_baseline(run.dataset, run.design)
    except ValueError:
        fit = None
    return ReportContext(
        run=run,
        figures=figures,
        tables=tables,
        draws=run.draws(max_draws=max_draws),
        rng=np.random.default_rng(np.random.SeedSequence([seed, 4])),
        fit=fit,
        suspicious=suspicious_forces(run.dataset),
        paper_data=is_paper_table1(run.dataset),
        tau_factor=float(run.config.get("sampler", {}).get("tau_factor", 50.0)),
    )
