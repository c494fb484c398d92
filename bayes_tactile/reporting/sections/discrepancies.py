"""The known discrepancies of the semi-analytical model, closing section 6.

The model's own (eq. 4's kinematics, eq. 7's force at U = 0) are stated for every
run; the paper's printed mu0 and its missing eps_r only for the paper's data.
"""

from __future__ import annotations

import numpy as np

from bayes_tactile.physics import model, paper
from bayes_tactile.physics.units import TO_KPA
from bayes_tactile.reporting.html import Section
from bayes_tactile.reporting.sections.common import ReportContext, eps_r_statement


def discrepancies(ctx: ReportContext, section: Section) -> Section:
    """Add the list of known model discrepancies to ``section`` and return it."""
    design = ctx.design
    H = design.H
    top = float(model.g(H, model.alpha(0.03 * H, H), H)) / H
    K0 = float(model.force_per_mu0(np.array([1e-6 * H]), design)[0])
    if ctx.paper_data:
        mu0, whose = paper.VALUES["mu0"], "the paper's μ0"
    else:
        mu0, whose = float(np.median(ctx.draws.mu0)), "the posterior median μ0"
    items = [
        f"The empirical α of eq. 4 does not put the top surface at H − U: at U/H = 0.03, "
        f"g(H)/H = {top:.4f}, not {1 - 0.03:.2f} (docs/paper.md §9). The kinematics are "
        "approximate; residuals of a few per cent are the model's, not the sensor's.",
        f"The force of eq. 10 does not go to zero as U → 0: F(0+) = μ0 K(0+) ≈ "
        f"{mu0 * K0:.3g} N for {whose} (eq. 7's hydrostatic term). Forces below it are "
        "outside the model's range: a tiny capacitance change maps to about that force, "
        "not to zero.",
    ]
    if ctx.paper_data:
        items.append(
            f"The paper states μ0 = {paper.MU0_PRINTED * TO_KPA:.2f} kPa, but its own C10 = "
            f"{paper.C10 * TO_KPA:.2f} kPa and C01 = {paper.C01 * TO_KPA:.2f} kPa give "
            f"2 (C10 + C01) = {paper.VALUES['mu0'] * TO_KPA:.2f} kPa (eq. 15; docs/paper.md §7). "
            "This report uses the latter as the paper's value."
        )
    items.append(
        "Permittivity: "
        + eps_r_statement(ctx.run.config, design.eps_r, ctx.paper_data)
        + ". Only q·εr is identifiable (docs/paper.md §5)."
    )
    section.subheading("Known discrepancies of the semi-analytical model")
    section.bullets(items)
    return section
