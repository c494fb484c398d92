"""The one figure style of bayes_tactile: fonts, sizes, a colour-blind-safe palette.

Colours are the Okabe-Ito palette (Okabe & Ito 2008, "Color Universal Design"); the
style is applied in a :func:`matplotlib.rc_context` (:func:`style_context`).
"""

from __future__ import annotations

import contextlib
import dataclasses
import functools
import math
from collections.abc import Callable, Iterator
from typing import TYPE_CHECKING, Any, ParamSpec, TypeVar

import matplotlib as mpl
import numpy as np
from matplotlib.axes import Axes
from matplotlib.figure import Figure
from matplotlib.rcsetup import cycler

from bayes_tactile.physics import parameters

if TYPE_CHECKING:
    from matplotlib.typing import RcKeyType

#: The eight Okabe-Ito colours.
OKABE_ITO = {
    "black": "#000000",
    "orange": "#E69F00",
    "sky_blue": "#56B4E9",
    "bluish_green": "#009E73",
    "yellow": "#F0E442",
    "blue": "#0072B2",
    "vermillion": "#D55E00",
    "reddish_purple": "#CC79A7",
}

#: Colour cycle, most distinguishable first (yellow last: weak on white).
_ORDER = "blue orange bluish_green vermillion reddish_purple sky_blue black yellow"
PALETTE = tuple(OKABE_ITO[name] for name in _ORDER.split())

#: What each colour means, the same in every figure.
ROLE_COLORS = {
    "mean": OKABE_ITO["blue"],  # posterior of the mean curve
    "observation": OKABE_ITO["orange"],  # posterior predictive of a new reading
    "data": OKABE_ITO["black"],
    "paper": OKABE_ITO["bluish_green"],  # the paper's deterministic fit
    "highlight": OKABE_ITO["vermillion"],  # a suspicious data point
    "prior": OKABE_ITO["orange"],
    "posterior": OKABE_ITO["blue"],
    "reference": "#555555",  # guide lines (thresholds, N/50)
}

#: Colours of the tests in data points (the bands' blue and orange left out), and
#: markers of the repeats: a test's points share a colour, a repeat's a shape.
TEST_COLORS = tuple(
    OKABE_ITO[name]
    for name in ("black", "vermillion", "bluish_green", "reddish_purple", "sky_blue", "yellow")
)
REPEAT_MARKERS = ("o", "s", "D", "v", "P", "X", "^", "<")


@dataclasses.dataclass(frozen=True)
class DataGroup:
    """The data points (rows ``index``) of one test and repeat, ``label`` "test 2, repeat 1"."""

    label: str
    index: np.ndarray
    color: str
    marker: str


def data_groups(test: np.ndarray | None, repeat: np.ndarray | None, n: int) -> list[DataGroup]:
    """Split ``n`` data points by their test and repeat labels (None: the column is absent).

    Each test gets a colour of :data:`TEST_COLORS`, each repeat a marker of
    :data:`REPEAT_MARKERS`; without either column the points are one group, "data".
    """
    tests = np.ones(n, dtype=int) if test is None else np.asarray(test)
    repeats = np.ones(n, dtype=int) if repeat is None else np.asarray(repeat)
    test_ids, repeat_ids = list(np.unique(tests)), list(np.unique(repeats))
    if len(test_ids) == 1 and len(repeat_ids) == 1:
        return [DataGroup("data", np.arange(n), TEST_COLORS[0], REPEAT_MARKERS[0])]
    groups = []
    for t in test_ids:
        for r in repeat_ids:
            index = np.flatnonzero((tests == t) & (repeats == r))
            if index.size == 0:
                continue
            parts = ([f"test {t}"] if len(test_ids) > 1 else []) + (
                [f"repeat {r}"] if len(repeat_ids) > 1 else []
            )
            groups.append(
                DataGroup(
                    ", ".join(parts),
                    index,
                    TEST_COLORS[test_ids.index(t) % len(TEST_COLORS)],
                    REPEAT_MARKERS[repeat_ids.index(r) % len(REPEAT_MARKERS)],
                )
            )
    return groups


#: The micro sign used in unit labels ("µm").
MICRO = "\u00b5"

#: rcParams of the style (fonts readable at print size: 9-10 pt on a 6-7 inch figure).
RC_PARAMS: dict[RcKeyType, Any] = {
    "font.family": "DejaVu Sans",
    "mathtext.fontset": "dejavusans",
    "font.size": 10.0,
    "axes.titlesize": 10.5,
    "axes.labelsize": 10.0,
    "xtick.labelsize": 9.0,
    "ytick.labelsize": 9.0,
    "legend.fontsize": 8.5,
    "legend.frameon": True,
    "legend.framealpha": 0.9,
    "legend.edgecolor": "#cccccc",
    "figure.titlesize": 11.0,
    "axes.prop_cycle": cycler(color=list(PALETTE)),
    "axes.grid": True,
    "grid.color": "#dddddd",
    "grid.linewidth": 0.6,
    "axes.axisbelow": True,
    "axes.spines.top": False,
    "axes.spines.right": False,
    "lines.linewidth": 1.6,
    "lines.markersize": 5.5,
    "hatch.linewidth": 0.8,
    "figure.dpi": 100,
    "savefig.dpi": 200,
    "savefig.bbox": None,  # save_figure crops a figure without a layout engine
    "pdf.fonttype": 3,  # text stays text, without the font embedded in every file
}


def parameter_label(name: str) -> str:
    """Return the axis label of a parameter with its display unit, e.g. ``mu0 (kPa)``."""
    p = parameters.get(name)
    if p is None:
        return name
    return f"{p.latex} ({p.display_unit})" if p.display_unit != "1" else p.latex


def parameter_symbol(name: str) -> str:
    """Return the display symbol of a parameter without its unit (the name if unknown)."""
    p = parameters.get(name)
    return name if p is None else p.latex


def tint(color: str, amount: float) -> str:
    """``color`` mixed with white (``amount``: the colour's share), as an opaque hex colour."""
    rgb = np.asarray(mpl.colors.to_rgb(color))
    return mpl.colors.to_hex(1.0 - amount * (1.0 - rgb))


def parameter_scale(name: str) -> float:
    """Return the factor from SI to the display unit of a parameter (1 if unknown)."""
    p = parameters.get(name)
    return 1.0 if p is None else p.display_factor


@contextlib.contextmanager
def style_context() -> Iterator[None]:
    """Apply the style inside a ``with`` block; the global rcParams are restored after."""
    with mpl.rc_context(RC_PARAMS):
        yield


P = ParamSpec("P")
R = TypeVar("R")


def styled(func: Callable[P, R]) -> Callable[P, R]:
    """Decorate a figure function so that it draws inside :func:`style_context`."""

    @functools.wraps(func)
    def wrapper(*args: P.args, **kwargs: P.kwargs) -> R:
        with style_context():
            return func(*args, **kwargs)

    return wrapper


def figure_of(ax: Axes) -> Figure:
    """The figure ``ax`` is drawn on."""
    fig = ax.get_figure(root=True)
    assert fig is not None  # an Axes is always on a figure
    return fig


def new_figure(
    figsize: tuple[float, float], nrows: int = 1, ncols: int = 1, **subplot_kw: Any
) -> tuple[Figure, Any]:
    """A :class:`matplotlib.figure.Figure` (no pyplot) with constrained layout, and its axes."""
    fig = Figure(figsize=figsize, layout="constrained")
    return fig, fig.subplots(nrows, ncols, squeeze=True, **subplot_kw)


def panel_grid(
    n: int,
    ncols: int,
    size: tuple[float, float],
    fig: Figure | None = None,
    pad: tuple[float, float] = (0.0, 0.0),
    **subplot_kw: Any,
) -> tuple[Figure, np.ndarray]:
    """``n`` axes in rows of ``ncols``, each ``size`` inches (plus ``pad``); spare cells hidden."""
    ncols = max(1, min(ncols, n))
    nrows = math.ceil(n / ncols)
    if fig is None:
        figsize = (size[0] * ncols + pad[0], size[1] * nrows + pad[1])
        fig = Figure(figsize=figsize, layout="constrained")
    axes = np.atleast_1d(fig.subplots(nrows, ncols, squeeze=False, **subplot_kw)).ravel()
    for ax in axes[n:]:
        ax.set_visible(False)
    return fig, axes[:n]


def figure_legend(fig: Figure, axes: Any, ncols: int = 3, **kwargs: Any) -> None:
    """One legend for all ``axes``, each label once, outside them under constrained layout."""
    handles: dict[str, Any] = {}
    for ax in np.atleast_1d(axes).ravel():
        for handle, label in zip(*ax.get_legend_handles_labels(), strict=True):
            handles.setdefault(label, handle)
    if not handles:
        return
    loc = kwargs.pop("loc", "outside upper center")
    options = {"ncols": min(ncols, len(handles)), "fontsize": 8, "frameon": False, **kwargs}
    engine = fig.get_layout_engine()
    if engine is not None and type(engine).__name__ == "ConstrainedLayoutEngine":
        fig.legend(list(handles.values()), list(handles), loc=loc, **options)
    else:
        np.atleast_1d(axes).ravel()[0].legend(list(handles.values()), list(handles), **options)


def contain_points(ax: Axes, x: np.ndarray, y: np.ndarray, pad: float = 0.05) -> None:
    """Widen the axes limits (never narrow them) so every finite point is inside, ``pad`` clear."""
    for values, get, put in ((x, ax.get_xlim, ax.set_xlim), (y, ax.get_ylim, ax.set_ylim)):
        values = np.asarray(values, dtype=float)
        values = values[np.isfinite(values)]
        if values.size == 0:
            continue
        lo, hi = get()
        span = max(hi, values.max()) - min(lo, values.min())
        new_lo = min(lo, values.min() - pad * span) if values.min() <= lo else lo
        new_hi = max(hi, values.max() + pad * span) if values.max() >= hi else hi
        if (new_lo, new_hi) != (lo, hi):
            put(new_lo, new_hi)
