"""Section 3, the posterior: corner plot and each parameter's prior against its posterior.

The paper's values are drawn as reference lines for the paper's own data only.
"""

from __future__ import annotations

import numpy as np

from bayes_tactile.physics import parameters
from bayes_tactile.reporting.html import Section
from bayes_tactile.reporting.sections.common import ReportContext
from bayes_tactile.reporting.sections.headline import headline_rows, paper_value

CORNER = (*parameters.MATERIAL, "mu0")


def posterior(ctx: ReportContext) -> Section:
    """Section 3: corner plot (every draw) and prior-against-posterior marginals."""
    from bayes_tactile.reporting import plots  # matplotlib only when drawing

    section = Section("3. Posterior: corner plot and prior against posterior")
    all_draws = ctx.run.draws()
    eps_r = ctx.design.eps_r
    names = [n for n in CORNER if n in ctx.draws and np.ptp(ctx.draws[n]) > 0]
    if len(names) >= 2:
        truths = (
            {n: v for n in names if (v := paper_value(n, eps_r)) is not None}
            if ctx.paper_data
            else None
        )
        fig = plots.corner_plot(all_draws, names, truths=truths)
        ctx.figure(
            section,
            "corner",
            fig,
            plots.CORNER_CAPTION
            + (" Green lines: the paper's values." if ctx.paper_data else "")
            + " C1 and C2 lie on a ridge C1 − C2 = μ0: the data fix the difference only.",
        )
    prior = ctx.run.prior_draws()
    shown = [
        r["name"]
        for r in headline_rows(ctx.summary, eps_r, None)
        if not ctx.summary["parameters"][r["name"]].get("fixed") and r["name"] in all_draws
    ]
    reference = (
        {n: v for n in shown if (v := paper_value(n, eps_r)) is not None}
        if ctx.paper_data
        else None
    )
    fig = plots.prior_posterior_marginals(
        {n: all_draws[n] for n in shown},
        {n: prior[n] for n in shown if n in prior},
        reference=reference,
        reference_label="paper",
    )
    ctx.figure(
        section,
        "prior_posterior",
        fig,
        "Marginal posterior (filled) and prior (line, from the prior draws stored with the "
        "run, restricted to μ0 > 0) of every parameter"
        + ("; green: the paper's value" if ctx.paper_data else "")
        + ". Where the prior is far wider than the posterior the axis is cut and the panel "
        "says so. A posterior that looks like its prior was not informed by the data.",
    )
    return section
