"""InferenceData groups laid out as ArviZ 0.23 lays them out, in numpy, and their netCDF-4 writer.

A run builds ``posterior.nc``'s groups as plain numpy (:class:`Group`, :func:`layout`)
and writes them with h5py (:func:`write_netcdf`), doing what xarray's h5netcdf writer
does: importing ArviZ costs more CPU than the whole conversion (it loads matplotlib's
pyplot and scipy.stats), and xarray with pandas (about 0.3 s), the dask.array that
xarray's array-type checks import and h5netcdf's bookkeeping (3.5 ms a variable)
would be most of what a run does after sampling. Plain ArviZ reads the file as before
(``az.from_netcdf``); :func:`to_dataset` and :func:`tree` give the groups as xarray
objects to whoever needs them (imported only there).

``tests/test_rundir_groups.py`` checks each group against
``arviz.data.base.dict_to_dataset`` on the same arrays (identical but for the creation
time), and that the file :func:`write_netcdf` writes is the one xarray's own writer
(``DataTree.to_netcdf``, engine h5netcdf) writes of the same groups: identical opened
in xarray, and in HDF5 the same objects in the same order with the same dtypes,
chunks, filters, fill values, dimension scales and attributes (in order), but for the
root's ``_NCProperties``, which names the writer.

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

import dataclasses
import datetime
from collections.abc import Collection, Iterator, Mapping, Sequence
from importlib import metadata
from typing import IO, Any

import numpy as np

__all__ = ["Group", "Variable", "layout", "group", "to_dataset", "tree", "write_netcdf"]


def _arviz_version() -> str:
    try:
        return metadata.version("arviz")
    except metadata.PackageNotFoundError:  # pragma: no cover - arviz is a dependency
        return "unknown"


@dataclasses.dataclass
class Variable:
    """One variable of a group: its dim names, values and attributes (as ``xarray.Variable``)."""

    dims: tuple[str, ...]
    values: np.ndarray
    attrs: dict[str, Any] = dataclasses.field(default_factory=dict)


class Group:
    """One group in memory: data variables, coordinates and attributes, in order.

    Offers the part of ``xarray.Dataset`` the run's summary reads, as
    :class:`bayes_tactile.rundir.netcdf.Group` does for a file: ``data_vars``,
    ``name in group``, ``group[name].values`` and ``.attrs``, ``group.sizes``,
    ``group.attrs``.

    Parameters
    ----------
    data_vars, coords : mapping of str to Variable
        Data variables and coordinates (dimension coordinates first, then the
        others, e.g. ``U`` on ``obs_id``).
    attrs : mapping
        The group's attributes.
    """

    def __init__(
        self,
        data_vars: Mapping[str, Variable],
        coords: Mapping[str, Variable],
        attrs: Mapping[str, Any],
    ) -> None:
        self.data_vars = dict(data_vars)
        self.coords = dict(coords)
        self.attrs = dict(attrs)

    @property
    def sizes(self) -> dict[str, int]:
        """Length of each dimension, in order of first use."""
        out: dict[str, int] = {}
        for var in (*self.data_vars.values(), *self.coords.values()):
            out.update(zip(var.dims, var.values.shape, strict=True))
        return out

    def variables(self) -> dict[str, Variable]:
        """Every variable, data variables first (xarray's ``Dataset.variables`` order)."""
        return {**self.data_vars, **self.coords}

    def __contains__(self, name: object) -> bool:
        return name in self.data_vars or name in self.coords

    def __getitem__(self, name: str) -> Variable:
        return self.data_vars[name] if name in self.data_vars else self.coords[name]

    def __iter__(self) -> Iterator[str]:
        return iter(self.data_vars)


def layout(
    data: Mapping[str, Any],
    *,
    sampled: bool = True,
    coords: Mapping[str, Any] | None = None,
    dims: Mapping[str, Sequence[str]] | None = None,
) -> Group:
    """One group in ArviZ's layout (module docstring), as numpy.

    Parameters
    ----------
    data : mapping of name to array
        Sampled groups: shape (chains, draws, ...); other groups: any shape.
    sampled : bool
        Whether the leading dims are ``chain`` and ``draw``.
    coords, dims : mappings, optional
        Coordinate values by dim name; dim names of each variable's trailing axes.
    """
    coords, dims = dict(coords or {}), dict(dims or {})
    lead = ["chain", "draw"] if sampled else []
    variables, values = {}, {}
    for name, raw in data.items():
        array = np.asarray(raw)
        array = np.atleast_2d(array) if sampled else np.atleast_1d(array)
        given = list(dims.get(name, []))
        trailing = array.ndim - len(lead)
        names = lead + given + [f"{name}_dim_{i}" for i in range(len(given), trailing)]
        variables[name] = Variable(tuple(names), array)
        for dim, size in zip(names, array.shape, strict=True):
            if dim not in values:
                value = np.asarray(coords[dim]) if dim in coords else np.arange(size)
                values[dim] = Variable((dim,), value)
    attrs = {
        "created_at": datetime.datetime.now(datetime.UTC).isoformat(),
        "arviz_version": _arviz_version(),
    }
    return Group(variables, values, attrs)


def to_dataset(group: Group) -> Any:
    """``group`` as an ``xarray.Dataset`` (what ArviZ's ``dict_to_dataset`` builds)."""
    import xarray as xr

    def triple(var: Variable) -> tuple:
        return (var.dims, var.values, dict(var.attrs))

    return xr.Dataset(
        {n: triple(v) for n, v in group.data_vars.items()},
        coords={n: triple(v) for n, v in group.coords.items()},
        attrs=dict(group.attrs),
    )


def group(
    data: Mapping[str, Any],
    *,
    sampled: bool = True,
    coords: Mapping[str, Any] | None = None,
    dims: Mapping[str, Sequence[str]] | None = None,
) -> Any:
    """One group as an ``xarray.Dataset`` in ArviZ's layout: ``to_dataset(layout(...))``."""
    return to_dataset(layout(data, sampled=sampled, coords=coords, dims=dims))


def tree(groups: Mapping[str, Any]) -> Any:
    """The groups (:class:`Group` or ``xarray.Dataset``) as one ``xarray.DataTree``.

    In the order given (ArviZ's ``to_datatree``).
    """
    import xarray as xr

    return xr.DataTree.from_dict(
        {n: to_dataset(g) if isinstance(g, Group) else g for n, g in groups.items()}
    )


def _encoded_attrs(group: Group) -> tuple[dict[str, dict[str, Any]], dict[str, Any]]:
    """Each variable's attributes and the group's as xarray's CF encoder writes them.

    A data variable gets ``coordinates``: the non-dimension coordinates whose dims
    are among its own, sorted; one that no variable names goes to the group's.
    """
    attrs = {name: dict(var.attrs) for name, var in group.variables().items()}
    extra = [n for n, v in group.coords.items() if v.dims != (n,)]
    written: set[str] = set()
    for name, var in group.data_vars.items():
        if "coordinates" in attrs[name]:
            written.update(str(attrs[name]["coordinates"]).split())
            continue
        named = sorted(c for c in extra if set(group.coords[c].dims) <= set(var.dims))
        if named:
            attrs[name]["coordinates"] = " ".join(named)
            written.update(named)
    group_attrs = dict(group.attrs)
    unnamed = sorted(set(extra) - written)
    if unnamed and "coordinates" not in group_attrs:
        group_attrs["coordinates"] = " ".join(unnamed)
    return attrs, group_attrs


#: The name HDF5 gives a dimension scale that is not (yet) a netCDF variable (netCDF-C's).
_NOT_A_VARIABLE = b"This is a netCDF dimension but not a netCDF variable."


def _attribute(value: Any) -> Any:
    """An attribute value as netCDF-4 stores it: a non-string scalar as a 1-element array."""
    if np.isscalar(value) and np.asarray(value).dtype.kind not in "SU":
        return np.atleast_1d(value)
    return value


def _write_group(node: Any, group: Group, compress: bool, next_dimid: int) -> int:
    """Write ``group`` into the new HDF5 group ``node``; return the next free dimension id.

    Step for step what h5netcdf 1.8 does under xarray's writer (module docstring): the
    group's attributes; each dimension as a placeholder dimension scale (float32, no
    values) carrying its ``_Netcdf4Dimid``; then each variable in order. A data
    variable is attached to its dimensions' scales; a dimension's coordinate variable
    replaces its placeholder (detached, deleted, recreated with the values' dtype,
    made a scale and attached again to what referred to it). Then ``_Netcdf4Coordinates``
    (the dimension ids), ``_Netcdf4Dimid`` (the first dimension's, as netCDF-C does on
    the first write), ``_FillValue`` (NaN for floats), the variable's own attributes
    and its values.
    """
    attrs, group_attrs = _encoded_attrs(group)
    for key, value in group_attrs.items():
        node.attrs[key] = _attribute(value)
    # What h5netcdf reads back from the file (each scale's _Netcdf4Dimid and
    # REFERENCE_LIST, in attachment order) is kept here instead: the same values.
    scales: dict[str, Any] = {}
    dimids: dict[str, int] = {}
    attached: dict[str, list[tuple[Any, int]]] = {}
    for dim, size in group.sizes.items():
        scale = node.create_dataset(dim, shape=(size,), dtype=">f4", track_order=True)
        scale.attrs["_Netcdf4Dimid"] = np.array(next_dimid, dtype=np.int32)
        scale.make_scale(_NOT_A_VARIABLE + bytes(f"{size:10}", "ascii"))
        scales[dim], dimids[dim], attached[dim] = scale, next_dimid, []
        next_dimid += 1
    kwargs = {"chunks": None} | ({"compression": "gzip"} if compress else {})
    for name, var in group.variables().items():
        dtype = var.values.dtype
        if dtype.kind not in "iuf":
            raise TypeError(f"{node.name}/{name}: dtype {dtype} is not written here")
        fill = dtype.type(np.nan) if dtype.kind == "f" else None
        coordinate = name in scales  # the coordinate variable of a dimension
        if coordinate:
            for dataset, axis in attached[name]:
                dataset.dims[axis].detach_scale(scales[name])
            del node[name]
        created = node.create_dataset(
            name,
            var.values.shape,
            dtype=dtype,
            fillvalue=fill,
            track_order=True,
            **(kwargs if var.values.shape else {}),
        )
        if coordinate:
            created.attrs["_Netcdf4Dimid"] = np.array(dimids[name], dtype=np.int32)
            created.make_scale(name)
            for dataset, axis in attached[name]:
                dataset.dims[axis].attach_scale(created)
            scales[name] = created
        else:
            for axis, dim in enumerate(var.dims):
                created.dims[axis].attach_scale(scales[dim])
                attached[dim].append((created, axis))
        if var.dims:
            ids = np.array([dimids[dim] for dim in var.dims], dtype=np.int32)
            created.attrs["_Netcdf4Coordinates"] = ids
            # Set unless already there and non-zero (h5netcdf's test; 0 is rewritten).
            if not (coordinate and dimids[name]):
                created.attrs["_Netcdf4Dimid"] = ids[0]
        if fill is not None:
            created.attrs["_FillValue"] = np.atleast_1d(fill)
        for key, value in attrs[name].items():
            created.attrs[key] = _attribute(value)
        created[...] = var.values
    return next_dimid


def write_netcdf(
    groups: Mapping[str, Group], target: str | IO[bytes], *, uncompressed: Collection[str] = ()
) -> None:
    """Write ``groups`` as the netCDF-4 groups of one file, as xarray's h5netcdf writer does.

    The file ``DataTree.to_netcdf(target, engine="h5netcdf", encoding=...)`` writes with
    ``zlib`` on every variable of a group not in ``uncompressed``, built with h5py
    directly: h5netcdf's bookkeeping costs about 3.5 ms per variable (0.24 s for the
    paper run's 67), the file is written here in 0.06 s, 0.03 s of it zlib's. The same
    h5py calls h5netcdf makes, in its order (``_write_group``); what it reads back
    from the file is kept in Python. Dimensions in order of first use, numbered
    across the file; variables in order (data variables first) with NaN as the fill
    value of a float, gzip (level 4) and h5py's chunking where compressed, no chunks
    where not. The root's ``_NCProperties`` names this package as the writer. The
    module docstring says how the file is checked against xarray's.

    Parameters
    ----------
    groups : mapping of str to Group
        The groups, in file order; a group's variables must be numeric.
    target : path or binary file object
        Where the file goes (an ``io.BytesIO`` for the in-memory write).
    uncompressed : collection of str
        Names of the groups written without compression.

    Raises
    ------
    TypeError
        A variable that is not numeric (strings and objects are not written here).
    """
    import h5py

    from bayes_tactile import __version__

    # track_order: h5netcdf's default with h5py >= 3.7 (netCDF-C needs creation order).
    with h5py.File(target, "w", track_order=True) as root:
        dimid = 0
        for name, group in groups.items():
            node = root.create_group(name, track_order=True)
            dimid = _write_group(node, group, name not in uncompressed, dimid)
        properties = (
            f"version=2,bayes_tactile={__version__},"
            f"hdf5={h5py.version.hdf5_version},h5py={h5py.__version__}"
        )
        root.attrs["_NCProperties"] = np.array(
            properties, dtype=h5py.string_dtype(encoding="ascii", length=len(properties))
        )
