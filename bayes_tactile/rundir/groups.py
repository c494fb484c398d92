"""InferenceData groups laid out as ArviZ 0.23 lays them out, built with xarray alone.

A run writes ``posterior.nc`` from these groups instead of from ``az.from_dict``:
importing ArviZ costs more CPU than the whole conversion (it loads matplotlib's
pyplot and scipy.stats), and a run needs none of it. Plain ArviZ reads the file as
before (``az.from_netcdf``); ``tests/test_rundir_groups.py`` checks each group against
``arviz.data.base.dict_to_dataset`` on the same arrays (identical but for the
creation time).

The layout, as ArviZ's ``numpy_to_data_array``:

* sampled groups (posterior, prior, predictive, ...): each variable has dims
  ``(chain, draw, *rest)``, at least two of them;
* other groups (observed and constant data): at least one dim (a scalar becomes a
  length-1 array);
* ``rest`` dims are named by ``dims[var]`` where given, else ``{var}_dim_{i}``; every
  dim gets a coordinate, ``coords[dim]`` where given, else ``0 .. n - 1``;
* the group's attributes ``created_at`` (UTC, ISO 8601) and ``arviz_version``.
"""

from __future__ import annotations

import datetime
from collections.abc import Mapping, Sequence
from importlib import metadata
from typing import Any

import numpy as np

__all__ = ["group", "tree"]


def _arviz_version() -> str:
    try:
        return metadata.version("arviz")
    except metadata.PackageNotFoundError:  # pragma: no cover - arviz is a dependency
        return "unknown"


def group(
    data: Mapping[str, Any],
    *,
    sampled: bool = True,
    coords: Mapping[str, Any] | None = None,
    dims: Mapping[str, Sequence[str]] | None = None,
) -> Any:
    """One group as an ``xarray.Dataset`` in ArviZ's layout (module docstring).

    Parameters
    ----------
    data : mapping of name to array
        Sampled groups: shape (chains, draws, ...); other groups: any shape.
    sampled : bool
        Whether the leading dims are ``chain`` and ``draw``.
    coords, dims : mappings, optional
        Coordinate values by dim name; dim names of each variable's trailing axes.
    """
    import xarray as xr

    coords, dims = dict(coords or {}), dict(dims or {})
    lead = ["chain", "draw"] if sampled else []
    variables, values = {}, {}
    for name, raw in data.items():
        array = np.asarray(raw)
        array = np.atleast_2d(array) if sampled else np.atleast_1d(array)
        given = list(dims.get(name, []))
        trailing = array.ndim - len(lead)
        names = lead + given + [f"{name}_dim_{i}" for i in range(len(given), trailing)]
        variables[name] = (names, array)
        for dim, size in zip(names, array.shape, strict=True):
            values.setdefault(dim, np.asarray(coords[dim]) if dim in coords else np.arange(size))
    dataset = xr.Dataset(variables, coords=values)
    dataset.attrs.update(
        {
            "created_at": datetime.datetime.now(datetime.UTC).isoformat(),
            "arviz_version": _arviz_version(),
        }
    )
    return dataset


def tree(groups: Mapping[str, Any]) -> Any:
    """The groups as one ``xarray.DataTree``, in the order given (ArviZ's ``to_datatree``)."""
    import xarray as xr

    return xr.DataTree.from_dict(dict(groups))
