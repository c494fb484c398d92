"""``posterior.nc`` read with h5py alone: its groups' arrays and attributes, no ArviZ.

A netCDF-4 file is an HDF5 file: one HDF5 group per InferenceData group, one dataset
per variable, dimensions as HDF5 dimension scales. Importing ArviZ (with xarray,
pandas, scipy.stats and matplotlib) costs about a second of CPU; a prediction from a
run directory needs only the draws, so :func:`bayes_tactile.rundir.read.load_run`
reads the file here, in full, and loads the ``arviz.InferenceData`` only when asked
(``Run.idata``: the report, a notebook).

:class:`PosteriorFile` and :class:`Group` offer the part of the InferenceData and
``xarray.Dataset`` interface the run reader uses (``groups()``, ``file.posterior``,
``group.data_vars``, ``name in group``, ``group[name].values`` and ``.attrs``,
``group.sizes``), with what xarray would give: variables in file order, the
coordinates named by a variable's ``coordinates`` attribute and the dimension
variables apart from the data variables, one-element attributes as scalars.
"""

from __future__ import annotations

import dataclasses
from collections.abc import Iterator, Mapping
from pathlib import Path
from typing import Any

import numpy as np

__all__ = [
    "Group",
    "PosteriorFile",
    "Variable",
    "fixed_parameters",
    "read_inference_data",
    "read_posterior_file",
    "to_si",
]

#: Attributes netCDF-4 and HDF5 dimension scales keep for themselves (xarray hides them).
_INTERNAL = frozenset(
    {
        "CLASS",
        "DIMENSION_LIST",
        "NAME",
        "REFERENCE_LIST",
        "_FillValue",
        "_Netcdf4Coordinates",
        "_Netcdf4Dimid",
        "_nc3_strict",
    }
)


@dataclasses.dataclass(frozen=True)
class Variable:
    """One variable: its values (read in full) and its attributes."""

    values: np.ndarray
    attrs: Mapping[str, Any]


class Group:
    """One group of the file (``posterior``, ``constant_data``, ...).

    Parameters
    ----------
    variables : mapping of str to Variable
        Every variable, coordinates included, in file order.
    coordinates : set of str
        The names among them that are coordinates, not data variables.
    sizes : mapping of str to int
        Length of each dimension.
    """

    def __init__(
        self, variables: Mapping[str, Variable], coordinates: set[str], sizes: Mapping[str, int]
    ) -> None:
        self._variables = dict(variables)
        self.data_vars = tuple(n for n in self._variables if n not in coordinates)
        self.sizes = dict(sizes)

    def __contains__(self, name: object) -> bool:
        return name in self._variables

    def __getitem__(self, name: str) -> Variable:
        return self._variables[name]

    def __iter__(self) -> Iterator[str]:
        return iter(self.data_vars)


class PosteriorFile:
    """The groups of a ``posterior.nc``, by name (``file.posterior``, ``file["prior"]``)."""

    def __init__(self, groups: Mapping[str, Group]) -> None:
        self._groups = dict(groups)

    def groups(self) -> list[str]:
        """Names of the groups, in file order."""
        return list(self._groups)

    def __getitem__(self, name: str) -> Group:
        return self._groups[name]

    def __getattr__(self, name: str) -> Group:
        groups = self.__dict__.get("_groups", {})
        if name in groups:
            return groups[name]
        raise AttributeError(f"posterior file has no group {name!r}")


def _attribute(value: Any) -> Any:
    if isinstance(value, bytes):
        return value.decode("utf-8")
    if isinstance(value, np.ndarray) and value.size == 1:
        return value.reshape(-1)[0]
    return value


def read_posterior_file(path: str | Path) -> PosteriorFile:
    """Read every group of a netCDF-4 InferenceData file in full (h5py).

    Raises
    ------
    OSError, KeyError, ValueError, RuntimeError
        A file h5py cannot open, or a dataset it cannot read (a damaged chunk).
    """
    import h5py

    groups = {}
    with h5py.File(path, "r") as handle:
        for group_name, group in handle.items():
            if not isinstance(group, h5py.Group):
                continue
            variables: dict[str, Variable] = {}
            coordinates: set[str] = set()
            sizes: dict[str, int] = {}
            for name, dataset in group.items():
                if not isinstance(dataset, h5py.Dataset):
                    continue
                raw = dict(dataset.attrs.items())
                if _attribute(raw.get("CLASS")) == "DIMENSION_SCALE":
                    sizes[name] = int(dataset.shape[0]) if dataset.shape else 1
                    coordinates.add(name)
                    if str(_attribute(raw.get("NAME", ""))).startswith("This is a netCDF"):
                        continue  # a dimension without values
                attrs = {k: _attribute(v) for k, v in raw.items() if k not in _INTERNAL}
                coordinates.update(str(attrs.get("coordinates", "")).split())
                attrs.pop("coordinates", None)
                variables[name] = Variable(np.asarray(dataset[()]), attrs)
            groups[group_name] = Group(variables, coordinates, sizes)
    return PosteriorFile(groups)


def read_inference_data(path: str | Path) -> Any:
    """``posterior.nc`` as an ``arviz.InferenceData``, every group loaded into memory."""
    import arviz as az

    idata = az.from_netcdf(str(path), engine="h5netcdf")
    for group in idata.groups():
        idata[group].load()
    return idata


def to_si(variable: Any) -> np.ndarray:
    """Values of a ``posterior.nc`` variable (a :class:`Variable` or an xarray DataArray) in SI."""
    return np.asarray(variable.values, dtype=float) * float(variable.attrs.get("si_factor", 1.0))


def fixed_parameters(posterior: Any) -> dict[str, float]:
    """The fixed parameters stored in ``constant_data`` (SI).

    ``posterior``: a :class:`PosteriorFile` or an ``arviz.InferenceData``.
    """
    if "constant_data" not in posterior.groups():
        return {}
    group = posterior.constant_data
    return {
        str(n): float(to_si(group[n]).ravel()[0])
        for n in group.data_vars
        if group[n].attrs.get("fixed_parameter")
    }
