"""Figures of the design comparison.

Curves of every design on one axes, metric intervals, sweeps.
"""

from __future__ import annotations

from collections.abc import Mapping, Sequence

import numpy as np
from matplotlib.figure import Figure

from bayes_tactile.physics.units import TO_FF
from bayes_tactile.reporting.plots.style import PALETTE, contain_points, new_figure, styled


def _grid(fig: Figure | None, n: int, height: float) -> list:
    """``n`` axes in rows of three (unused cells removed)."""
    cols = min(3, n)
    rows = -(-n // cols)
    if fig is None:
        fig, axes = new_figure((3.6 * cols, height * rows), rows, cols)
    else:
        axes = fig.subplots(rows, cols)
    axes = list(np.atleast_1d(axes).ravel())
    for ax in axes[n:]:
        ax.remove()
    return axes[:n]


@styled
def design_curves_figure(
    F_grid: np.ndarray,
    bands: Mapping[str, np.ndarray],
    *,
    mode: str,
    data: Mapping[str, tuple[np.ndarray, np.ndarray]] | None = None,
    data_end: float | None = None,
    fig: Figure | None = None,
) -> Figure:
    """Capacitance decrease against force, median and 50%/90% bands, one colour per design.

    ``bands``: per design the (5, m) quantiles 5-95% of ``C0 - C`` (F) on ``F_grid``
    (N); ``data``: measured (F, C0 - C) points; ``data_end``: the data's largest force.
    """
    if fig is None:
        fig, ax = new_figure((7.0, 4.6))
    else:
        ax = fig.subplots()
    for i, (label, q) in enumerate(bands.items()):
        colour = PALETTE[i % len(PALETTE)]
        ax.fill_between(F_grid, q[0] * TO_FF, q[4] * TO_FF, color=colour, alpha=0.18, lw=0)
        ax.fill_between(F_grid, q[1] * TO_FF, q[3] * TO_FF, color=colour, alpha=0.35, lw=0)
        ax.plot(
            F_grid, q[2] * TO_FF, color=colour, lw=1.8, label=f"{label} (median, 50%/90% bands)"
        )
        if data and label in data:
            F, mag = data[label]
            ax.plot(
                F, mag * TO_FF, "o", color=colour, mec="black", mew=0.6, ms=5, label=f"{label} data"
            )
    ax.set_xlabel("applied force F (N)")
    ax.set_ylabel("capacitance decrease C0 \u2212 C (fF)")
    ax.set_title(f"Calibration curves by design, mode: {mode}")
    ax.set_xlim(F_grid[0], F_grid[-1])
    ax.set_ylim(bottom=0)
    if data_end is not None and data_end < F_grid[-1]:
        ax.axvline(
            data_end, color="0.3", ls="--", lw=1.0,
            label=f"calibration data end ({data_end:.3g} N); beyond: extrapolated",
        )  # fmt: skip
        ax.axvspan(data_end, F_grid[-1], color="0.5", alpha=0.08, lw=0)
    elif data_end is not None:  # every force shown lies within the data: said in the legend
        ax.plot([], [], ls="--", color="0.3", lw=1.0,
                label=f"calibration data reach {data_end:.3g} N (beyond this axis)")  # fmt: skip
    for F, mag in (data or {}).values():
        contain_points(ax, F, mag * TO_FF)  # a point beyond the bands stays in view
    ax.legend(fontsize=8, frameon=False, loc="upper left")
    return fig


@styled
def metric_intervals_figure(
    intervals: Mapping[str, Mapping[str, tuple[float, float, float]]],
    units: Mapping[str, tuple[float, str]],
    titles: Mapping[str, str],
    *,
    mode: str,
    fig: Figure | None = None,
) -> Figure:
    """One panel per metric: median and 90% interval (SI, shown times ``units``' scale)."""
    metrics = list(intervals)
    axes = _grid(fig, len(metrics), height=2.6)
    fig = axes[0].figure
    for ax, metric in zip(axes, metrics, strict=True):
        scale, unit = units[metric]
        labels = list(intervals[metric])
        for j, label in enumerate(labels):
            lo, mid, hi = (v * scale for v in intervals[metric][label])
            colour = PALETTE[j % len(PALETTE)]
            ax.plot([lo, hi], [j, j], color=colour, lw=2.5)
            ax.plot([mid], [j], "o", color=colour, mec="black", mew=0.6)
        ax.set_yticks(range(len(labels)), labels)
        ax.set_ylim(-0.6, len(labels) - 0.4)
        ax.invert_yaxis()
        ax.set_xlabel(unit)
        ax.set_title(titles[metric], fontsize=9)
        ax.grid(axis="x", alpha=0.3)
    fig.suptitle(f"Median and 90% credible interval per design (mode: {mode})", fontsize=10)
    return fig


@styled
def sweep_figure(
    values: np.ndarray,
    quantiles: Mapping[str, np.ndarray],
    *,
    field_label: str,
    units: Mapping[str, tuple[float, str]],
    titles: Mapping[str, str],
    mode: str,
    calibrated: float | None = None,
    fig: Figure | None = None,
) -> Figure:
    """Each metric's (5, k) quantiles against the swept ``values``; ``calibrated`` is marked."""
    metrics: Sequence[str] = list(quantiles)
    axes = _grid(fig, len(metrics), height=3.0)
    fig = axes[0].figure
    for ax, metric in zip(axes, metrics, strict=True):
        scale, unit = units[metric]
        q = quantiles[metric] * scale
        ax.fill_between(values, q[0], q[4], color=PALETTE[0], alpha=0.18, lw=0, label="90%")
        ax.fill_between(values, q[1], q[3], color=PALETTE[0], alpha=0.35, lw=0, label="50%")
        ax.plot(values, q[2], "o-", color=PALETTE[0], ms=3, label="median")
        if calibrated is not None:
            ax.axvline(calibrated, color="0.3", ls="--", lw=1.0, label="calibrated sensor")
        ax.set_xlabel(field_label)
        ax.set_ylabel(unit)
        ax.set_title(titles[metric], fontsize=9)
    axes[0].legend(fontsize=8, frameon=False)
    fig.suptitle(f"Sweep over {field_label} (mode: {mode})", fontsize=10)
    return fig
