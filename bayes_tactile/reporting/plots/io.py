"""Saving figures: the only file I/O of :mod:`bayes_tactile.reporting.plots`.

Each file is written through :func:`bayes_tactile.io.files.atomic_path` (a temporary
file in the target folder, renamed over the target), so a crash or a full disk never
leaves a truncated figure where a good one was.
"""

from __future__ import annotations

import os
from pathlib import Path

from matplotlib.figure import Figure

from bayes_tactile.io.files import atomic_path
from bayes_tactile.reporting.plots.style import style_context

__all__ = ["save_figure"]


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
    # A figure with a layout engine is laid out to its edges; cropping it ("tight")
    # would draw it once more only to measure it.
    crop = None if fig.get_layout_engine() is not None else "tight"
    written: dict[str, Path] = {}
    for fmt in formats:
        target = stem.with_name(f"{stem.name}.{fmt}")
        with atomic_path(target) as tmp, open(tmp, "wb") as stream, style_context():
            fig.savefig(stream, format=fmt, dpi=dpi, metadata=metadata.get(fmt), bbox_inches=crop)
        written[fmt] = target
    return written
