"""``bayes-tactile fit``: the deterministic least-squares baseline as a table or JSON.

With the table, where they apply: forces that do not increase with depth, a fitted
``q * eps_r`` that is not positive, and the paper's values for the paper's Table 1.
"""

from __future__ import annotations

import json
import sys
from typing import Any

import numpy as np

from bayes_tactile.data.measurements import DataError, Dataset

#: The fit's "likelihood" line of the echo ("This is what I understood").
FIT_METHOD = "least squares: eq. 10 for mu0, eq. 12 for q * eps_r and gamma (unweighted)"


def non_increasing_forces(dataset: Dataset) -> list[tuple[int, int]]:
    """Pairs ``(i - 1, i)`` of rows of one test and repeat, ``i`` deeper, with ``F[i] <= F[i - 1]``.

    The model's force grows with indentation (eq. 10): the model cannot follow these.
    """
    if dataset.F is None:
        return []
    deeper = np.diff(dataset.U) > 0
    for labels in (dataset.test, dataset.repeat):
        if labels is not None:
            deeper &= np.diff(labels) == 0
    falling = deeper & (np.diff(dataset.F) <= 0)
    return [(int(i) - 1, int(i)) for i in np.flatnonzero(falling) + 1]


def force_notes(dataset: Dataset) -> list[str]:
    """One line per force that does not exceed the force one step shallower."""
    pairs = non_increasing_forces(dataset)
    if not pairs or dataset.F is None:
        return []
    U, F = dataset.U, dataset.F
    notes = []
    for before, at in pairs:
        relation = "equals" if F[at] == F[before] else "lies below"
        notes.append(
            f"note: the {dataset.quote('U', U[at])} force ({dataset.quote('F', F[at])}) "
            f"{relation} the {dataset.quote('U', U[before])} force "
            f"({dataset.quote('F', F[before])}), although force grows with depth (eq. 10); "
            "the fit uses it as measured"
            + ("; see the data file's note" if "note" in dataset.metadata else "")
        )
    return notes


def q_warning(fit: Any, source: str) -> str | None:
    """A loud line when the fitted ``q * eps_r`` is not positive, else None."""
    if fit.q_eps_r > 0:
        return None
    return (
        f"WARNING: the fitted q * eps_r = {fit.q_eps_r:.4g} is not positive: the capacitance "
        "change q eps_r eps_0 A/D_e (U/D_e)^gamma of eq. 12 would have the wrong sign or "
        f"vanish. Check the dC column and its dC_convention in {source}; do not use this fit"
    )


def run_fit(data: str, design_file: str | None, *, as_json: bool, quiet: bool = False) -> int:
    """Fit, print the table (or JSON) on stdout and the echo (unless ``quiet``) on stderr."""
    from bayes_tactile.data.csv_reader import is_paper_table1, load_dataset
    from bayes_tactile.data.design_checks import check_against_design
    from bayes_tactile.inference.baseline import fit_baseline
    from bayes_tactile.physics.design import PAPER_SPEC, load_sensor_spec
    from bayes_tactile.workflows.echo import echo_lines, understood_inputs

    dataset = load_dataset(data)
    spec = load_sensor_spec(design_file) if design_file else PAPER_SPEC
    design = spec.design
    check_against_design(dataset, design)
    if dataset.F is None or dataset.dC is None:
        raise DataError(
            f"{dataset.source}: the baseline needs both F and dC columns, "
            f"found {dataset.observables()}"
        )
    if not quiet:
        echo = understood_inputs(spec, dataset, likelihood=FIT_METHOD, prior="none")
        print("\n".join(echo_lines(echo)), file=sys.stderr, flush=True)
    fit = fit_baseline(dataset, design)
    warning = q_warning(fit, dataset.source)
    if as_json:
        print(json.dumps(fit.to_dict(), indent=2))
        if warning:
            print(warning, file=sys.stderr)
        return 0
    print(f"Deterministic least-squares baseline on {dataset.name} ({dataset.n} points, all used)")
    print(_table(fit, design, is_paper_table1(dataset)))
    print(
        f"force rms residual: {fit.force_rms_N:.4f} N; capacitance rms residual: "
        f"{fit.capacitance_rms_F * 1e15:.4f} fF"
    )
    for note in force_notes(dataset):
        print(note)
    if warning:
        print(warning)
    return 0


def _table(fit: Any, design: Any, paper_column: bool) -> str:
    from bayes_tactile.physics import paper

    rows: list[tuple[str, ...]] = [
        ("mu0 = C1 - C2", f"{fit.mu0_Pa / 1e3:.2f}", f"{fit.mu0_Pa_se / 1e3:.2f}", "kPa"),
        ("q * eps_r", f"{fit.q_eps_r:.4f}", f"{fit.q_eps_r_se:.4f}", "-"),
        (f"q (eps_r = {design.eps_r:g})", f"{fit.q:.4f}", f"{fit.q_se:.4f}", "-"),
        ("gamma", f"{fit.gamma:.4f}", f"{fit.gamma_se:.4f}", "-"),
    ]
    header: tuple[str, ...] = ("parameter", "estimate", "std. error", "unit")
    if paper_column:
        header += ("paper",)
        values = (
            f"{paper.PARAMETERS['mu0'] / 1e3:.2f} (eq. 18)",
            f"{paper.Q * design.eps_r:.4f}",
            f"{paper.Q}",
            f"{paper.GAMMA:.4f}",
        )
        rows = [(*row, value) for row, value in zip(rows, values, strict=True)]
    widths = [max(len(r[i]) for r in (header, *rows)) for i in range(len(header))]
    return "\n".join(
        "  ".join(c.ljust(w) for c, w in zip(row, widths, strict=True)) for row in (header, *rows)
    )
