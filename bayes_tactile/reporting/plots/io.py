"""Saving figures: the only file I/O of :mod:`bayes_tactile.reporting.plots`.

Each file is written through :func:`bayes_tactile.io.files.atomic_path` (a temporary
file in the target folder, renamed over the target), so a crash or a full disk never
leaves a truncated figure where a good one was.
"""

from __future__ import annotations

import os
from pathlib import Path

import matplotlib as mpl
from matplotlib.backends.backend_agg import FigureCanvasAgg
from matplotlib.figure import Figure
from matplotlib.transforms import Bbox

from bayes_tactile.io.files import atomic_path
from bayes_tactile.reporting.plots.style import style_context


def save_figure(
    fig: Figure,
    path_stem: str | os.PathLike[str],
    *,
    formats: tuple[str, ...] = ("png", "pdf"),
    dpi: float = 200.0,
) -> dict[str, Path]:
    """Write ``fig`` as ``<path_stem>.png`` and ``<path_stem>.pdf``, atomically.

    Parameters
    ----------
    fig : matplotlib.figure.Figure
    path_stem : str or path
        Target without suffix; its folder must exist.
    formats : tuple of str
        Matplotlib output formats, default PNG and PDF.
    dpi : float
        Resolution of raster formats, dots per inch.

    Returns
    -------
    dict of str to Path
        The written file of each format.

    Raises
    ------
    FileNotFoundError
        The target folder does not exist.
    ValueError
        An empty ``formats`` or a suffix already on ``path_stem``.
    """
    stem = Path(path_stem)
    if not formats:
        raise ValueError("formats is empty; give at least one, e.g. ('png', 'pdf')")
    if stem.suffix.lower().lstrip(".") in formats:
        raise ValueError(f"{stem}: give the path without its suffix ({stem.with_suffix('')})")
    if not stem.parent.is_dir():
        raise FileNotFoundError(f"{stem.parent}: folder does not exist")
    # Dates in the metadata would make identical figures differ byte for byte.
    metadata = {
        "png": {"Software": "bayes_tactile (matplotlib)"},
        "pdf": {"Creator": "bayes_tactile (matplotlib)", "CreationDate": None},
    }
    engine = fig.get_layout_engine()
    # A figure with a layout engine is laid out to its edges and needs no crop. One
    # without is cropped to its artists ("tight"), measured here once for every
    # format: savefig's own "tight" would draw the figure once more per format.
    crop = None if engine is not None else _tight_box(fig)
    written: dict[str, Path] = {}
    try:
        for k, fmt in enumerate(formats):
            target = stem.with_name(f"{stem.name}.{fmt}")
            with atomic_path(target) as tmp, open(tmp, "wb") as stream, style_context():
                fig.savefig(
                    stream, format=fmt, dpi=dpi, metadata=metadata.get(fmt), bbox_inches=crop
                )
            written[fmt] = target
            if k == 0 and engine is not None:
                # The first format's draw has laid the figure out (in figure
                # coordinates, the same for every format): the others keep it.
                fig.set_layout_engine("none")
    finally:
        if engine is not None:
            fig.set_layout_engine(engine)
    return written


def _tight_box(fig: Figure) -> Bbox:
    """The box, inches, around everything drawn on ``fig``, padded as savefig pads it."""
    with style_context():
        box = fig.get_tightbbox(FigureCanvasAgg(fig).get_renderer())
        return box.padded(mpl.rcParams["savefig.pad_inches"])
