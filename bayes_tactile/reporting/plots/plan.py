"""Figure of a measurement plan: EIG against indentation depth, and the chosen readings."""

from __future__ import annotations

from collections.abc import Sequence

import numpy as np
from matplotlib.figure import Figure

from bayes_tactile.reporting.plots.style import (
    MICRO,
    PALETTE,
    ROLE_COLORS,
    new_figure,
    styled,
    tint,
)


@styled
def eig_depth_figure(
    depths_um: np.ndarray,
    gains: np.ndarray,
    gains_se: np.ndarray,
    chosen_um: Sequence[float],
    even_um: Sequence[float],
    *,
    z: float = 2.0,
    ylabel: str = "expected information gain\nof one more reading (nats)",
    title: str = "Which depth to measure next: EIG about (\u03bc0, q\u03b5r, \u03b3)",
    chosen_label: str = "chosen plan (greedy EIG)",
    data_end_um: float | None = None,
    fig: Figure | None = None,
) -> Figure:
    """Gain of one more reading against depth at each greedy step; readings per depth.

    ``gains``, ``gains_se``: (readings, depths) gain and its Monte Carlo SE at each
    step (row 0: the EIG of one reading), banded at ``z`` SE; ``chosen_um``,
    ``even_um``: the depths of the chosen and the evenly spaced plans.
    """
    if fig is None:
        fig, (top, bottom) = new_figure((7.0, 6.0), 2, 1, sharex=True, height_ratios=[2.2, 1.0])
    else:
        top, bottom = fig.subplots(2, 1, sharex=True, height_ratios=[2.2, 1.0])
    colour = ROLE_COLORS["posterior"]
    first, se = gains[0], gains_se[0]
    top.fill_between(
        depths_um,
        first - z * se,
        first + z * se,
        color=tint(colour, 0.6),
        lw=0,
        label=f"first reading, \u00b1{z:g} MC standard errors",
    )
    top.plot(depths_um, first, "o-", color=colour, lw=1.8, ms=3.5, label="first reading")
    later = gains[1:]
    for k, row in enumerate(later):
        shade = 0.15 + 0.6 * (k + 1) / max(1, len(later))
        top.plot(
            depths_um,
            row,
            "-",
            color=tint(PALETTE[1], shade),
            lw=1.0,
            label="later readings (darker: later)" if k == 0 else None,
        )
    for k, u in enumerate(chosen_um):
        i = int(np.argmin(np.abs(depths_um - u)))
        top.plot(
            u,
            gains[k, i],
            "v",
            color=ROLE_COLORS["highlight"],
            ms=6,
            mec="black",
            mew=0.5,
            label="chosen at each step" if k == 0 else None,
        )
    if data_end_um is not None:
        for ax in (top, bottom):
            ax.axvline(data_end_um, color="0.3", ls="--", lw=1.0)
        top.plot([], [], ls="--", color="0.3", lw=1.0,
                 label=f"calibration data end ({data_end_um:.4g} um)")  # fmt: skip
    top.set_ylabel(ylabel)
    top.set_title(title)
    top.set_ylim(bottom=min(0.0, float(np.min(gains - z * gains_se))))
    top.legend(fontsize=8, frameon=False, loc="best")

    width = 0.38 * float(np.min(np.diff(depths_um))) if depths_um.size > 1 else 1.0
    chosen_n = [list(np.round(chosen_um, 9)).count(round(float(u), 9)) for u in depths_um]
    even_n = [list(np.round(even_um, 9)).count(round(float(u), 9)) for u in depths_um]
    bottom.bar(
        depths_um - width / 2,
        chosen_n,
        width,
        color=ROLE_COLORS["highlight"],
        label=chosen_label,
    )
    bottom.bar(
        depths_um + width / 2,
        even_n,
        width,
        color="white",
        edgecolor=ROLE_COLORS["reference"],
        hatch="///",
        label="evenly spaced plan",
    )
    bottom.set_ylabel("readings")
    bottom.set_xlabel(f"indentation depth U ({MICRO}m)")
    bottom.yaxis.get_major_locator().set_params(integer=True)
    bottom.legend(fontsize=8, frameon=False, loc="upper left")
    return fig
