"""What the columns of ``chain.h5`` are: names, transforms and units, as HDF5 attributes."""

from __future__ import annotations

from collections.abc import Mapping, Sequence
from typing import Any

from bayes_tactile.physics import parameters

#: SI unit of every parameter and derived quantity of a run.
SI_UNITS: Mapping[str, str] = parameters.SI_UNITS


def describe_ensemble(group: Any, sampler_names: Sequence[str]) -> None:
    """Write the column attributes onto one ensemble group (an open ``h5py.Group``)."""
    names = [str(n) for n in sampler_names]
    natural = [n[4:] if n.startswith("log_") else n for n in names]
    group.attrs["parameter_names"] = names
    group.attrs["parameters"] = natural
    group.attrs["transforms"] = ["log" if n.startswith("log_") else "identity" for n in names]
    group.attrs["units"] = [SI_UNITS.get(n, "1") for n in natural]
