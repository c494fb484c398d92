"""Saving figures atomically: the only file I/O of :mod:`bayes_tactile.reporting.plots`."""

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
    """Write ``fig`` as ``<path_stem>.<format>`` for each of ``formats``, atomically.

    Returns the file written for each format; the folder must exist.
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
    # A figure without a layout engine is cropped to its artists, measured once.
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
            if k == 0 and engine is not None:  # laid out once, for every format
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
