"""Figures of bayes_tactile: one style, functions that take ``ax=``/``fig=`` and return the Figure.

No function here writes a file except
:func:`~bayes_tactile.reporting.plots.io.save_figure`, which writes PNG and PDF
atomically. Figures are :class:`matplotlib.figure.Figure` objects
made without pyplot, so no global figure state is touched.
"""

from bayes_tactile.reporting.plots.curves import (
    dC_displacement_bands,
    dC_force_bands,
    force_displacement_bands,
    read_back_plot,
    residual_plot,
)
from bayes_tactile.reporting.plots.diagnostics import pareto_k_plot, tau_plot, trace_plot
from bayes_tactile.reporting.plots.io import save_figure
from bayes_tactile.reporting.plots.marginals import (
    CORNER_CAPTION,
    CORNER_LEVELS,
    corner_plot,
    prior_posterior_marginals,
)
from bayes_tactile.reporting.plots.style import style_context

__all__ = [
    "dC_force_bands",
    "force_displacement_bands",
    "dC_displacement_bands",
    "residual_plot",
    "read_back_plot",
    "trace_plot",
    "tau_plot",
    "pareto_k_plot",
    "prior_posterior_marginals",
    "corner_plot",
    "CORNER_LEVELS",
    "CORNER_CAPTION",
    "save_figure",
    "style_context",
]
