"""The calibration report of a run: one HTML page, its figures as PNG (and PDF), its tables as CSV.

::

    bayes-tactile report RUN_DIR [--out DIR]

writes, by default into ``reports/<run name>/`` under the current working directory,

* ``index.html``: self-contained (figures embedded, style inline), opens offline;
* ``figures/<name>.png``, and ``figures/<name>.pdf`` for the figures of the sensor and
  its posterior (sections 1 to 3; the sampler's and the model check's diagnostics are
  read on the page);
* ``tables/<name>.csv`` (numbers in full precision, in the units named in the header).

The page follows the order of a reader's questions: the calibrated sensor in
numbers; the calibration curve with its bands; the posterior; what the data
determine; whether the sampler can be trusted; whether the model fits; how to
reproduce it. A run whose sampler did not converge says so in a banner at the top.

The numbers come from the run directory (``summary.json``, ``posterior.nc``,
``chain.h5``) through :mod:`bayes_tactile.rundir.read`; the computations live in
:mod:`~bayes_tactile.predict.core`, :mod:`~bayes_tactile.inference.identifiability`,
:mod:`~bayes_tactile.inference.convergence` and :mod:`~bayes_tactile.inference.loo`, the
figures in :mod:`~bayes_tactile.reporting.plots`, the page in :mod:`~bayes_tactile.reporting.html`.
Each section is one module of :mod:`bayes_tactile.reporting.sections` (a function
of the shared :class:`~bayes_tactile.reporting.sections.common.ReportContext`
returning an :class:`~bayes_tactile.reporting.html.Section`); this module puts
them in order. The paper's values and curves appear only for the paper's own data
(:func:`~bayes_tactile.reporting.sections.common.is_paper_data`).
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

#: Posterior draws used for bands and predictive checks (evenly spaced through the
#: ensembles, so nearly independent). The 5% and 95% quantiles of 2000 draws have a
#: Monte Carlo error of about 1.5% of the 90% interval's width (sqrt(0.05 * 0.95 / n)
#: over the normal density there); a band's edge moves by that share of the band's
#: width, under a line's width on the figures (the bands fill a fraction of the axis).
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
    bayes_tactile.rundir.read.RunDirectoryError
        (a ``ValueError``) the run directory is incomplete or inconsistent.
    bayes_tactile.io.files.ForeignDirectoryError
        (a ``ValueError``) ``out_dir`` holds files and is not a report folder (it has
        no marker and no report of 0.2.0), or is a file, the root or the home folder;
        nothing is written.
    bayes_tactile.io.files.LockedError
        Another process writes a report into ``out_dir``.
    """
    run = load_run(run_dir)
    # The traces and autocorrelation times come from chain.h5: one that is not the
    # file the run sealed is refused before anything is computed or written.
    sealed_file(run.summary, run.path, "chain.h5")
    out = Path(out_dir) if out_dir is not None else default_out_dir(run.name)
    # A folder of the user's (not empty, no report marker) is refused before anything
    # is written: the report would overwrite its index.html, figures/ and tables/. The
    # folder's lock is held while the report is written: a second report into the
    # same folder is refused, not mixed with this one.
    with output_directory(out, REPORT_KIND, what="report folder", recognise=_is_report_of_0_2_0):
        # Staged and moved into place at the end, the page last: a failure or a kill
        # leaves the previous report (or none), never half of one.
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
