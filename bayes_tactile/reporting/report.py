"""The calibration report of a run: one HTML page, its figures as PNG (and PDF), its tables as CSV.

``bayes-tactile report RUN_DIR [--out DIR]`` writes, by default into
``reports/<run name>/``, a self-contained ``index.html``, ``figures/<name>.png``
(and ``.pdf`` for the figures of sections 1 to 3) and ``tables/<name>.csv`` (full
precision). Each section is one module of :mod:`bayes_tactile.reporting.sections`, a
function of the shared :class:`~bayes_tactile.reporting.sections.common.ReportContext`;
:data:`SECTIONS` puts them in the order of a reader's questions.
"""

from __future__ import annotations

import os
from collections.abc import Callable
from pathlib import Path

from bayes_tactile import __version__
from bayes_tactile.io.files import output_directory, staged_outputs
from bayes_tactile.reporting.html import Report, Section
from bayes_tactile.reporting.sections import (
    checks,
    curves,
    determined,
    diagnostics,
    headline,
    marginals,
    provenance,
)
from bayes_tactile.reporting.sections.common import ReportContext, make_context
from bayes_tactile.reporting.sections.headline import convergence_warning, headline_rows
from bayes_tactile.rundir.read import Run, load_run, sealed_file

__all__ = ["build_report", "convergence_warning", "default_out_dir", "headline_rows"]

#: Posterior draws for bands and predictive checks (evenly spaced through the ensembles):
#: a 90% band's edge then has a Monte Carlo error of about 1.5% of its width.
MAX_DRAWS = 2000

#: The page's sections in the order of a reader's questions.
SECTIONS: tuple[Callable[[ReportContext], Section], ...] = (
    headline.headline,
    curves.curves,
    marginals.posterior,
    determined.determined,
    diagnostics.diagnostics,
    checks.checking,
    provenance.reproducibility,
)


def default_out_dir(run_name: str) -> Path:
    """``reports/<run name>/`` under the current working directory."""
    return Path.cwd() / "reports" / run_name


def _subtitle(run: Run) -> str:
    config = run.config
    description = config.get("description") or ""
    parts = [description.rstrip(".") + "."] if description else []
    parts.append(
        f"data: {run.dataset.name} ({run.dataset.n} displacements); prior: "
        f"{Path(str(config.get('prior', '?'))).stem}; model: the semi-analytical one of "
        "Kalayeh & Charalambides, Sensors 2018."
    )
    return " ".join(parts)


#: Marker kind of a report folder (:data:`bayes_tactile.io.files.MARKER`).
REPORT_KIND = "report"


def build_report(
    run_dir: str | os.PathLike[str],
    out_dir: str | os.PathLike[str] | None = None,
    *,
    max_draws: int = MAX_DRAWS,
) -> Path:
    """Write the report of a finished run directory and return the path of its ``index.html``.

    ``out_dir``: default ``reports/<run name>/`` under the current working directory;
    a folder of other files (no report marker) is refused, and one another process
    writes a report into is locked. ``max_draws``: posterior draws for the bands and
    predictive checks (the tables, corner plot, marginals and LOO use every draw).
    """
    run = load_run(run_dir)
    # A chain.h5 that is not the file the run sealed is refused before anything is written.
    sealed_file(run.summary, run.path, "chain.h5")
    out = Path(out_dir) if out_dir is not None else default_out_dir(run.name)
    # Staged and moved into place at the end, the page last: a failure or a kill
    # leaves the previous report (or none), never half of one.
    with output_directory(out, REPORT_KIND, what="report folder"):
        with staged_outputs(out, last=("index.html",)) as stage:
            _write_report(run, stage, max_draws)
        return out / "index.html"


def _write_report(run: Run, out: Path, max_draws: int) -> Path:
    """Write the page, figures and tables of ``run`` into the locked folder ``out``."""
    ctx = make_context(run, out, max_draws)
    page = Report(
        f"Calibration report: {run.name}",
        subtitle=_subtitle(run),
        footer=(
            f"bayes_tactile {__version__}; run directory {run.path.resolve()}; config hash "
            f"{run.summary.get('config_hash', '?')}. Figures: PNG embedded, PDF linked "
            "(figures/) where a figure has one; tables as CSV (tables/)."
        ),
    )
    for message, title, level in headline.banners(ctx):
        page.banner(message, title=title, level=level)
    for section in SECTIONS:
        page.add(section(ctx))
    return page.write(out / "index.html")
