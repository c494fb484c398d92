"""What the columns of ``chain.h5`` are: names, transforms and units, as HDF5 attributes.

``chain.h5`` is emcee's HDFBackend layout (one group per ensemble); emcee stores no
column names. Each ensemble group also carries, written by :func:`describe_ensemble`:

* ``parameter_names``: the stored columns (sampler coordinates, e.g. ``log_q``);
* ``parameters``: the parameter each column is (``q``);
* ``transforms``: ``"log"`` (the column is the natural log of the parameter in
  ``units``) or ``"identity"``;
* ``units``: the parameter's SI unit (``"1"`` for dimensionless).

The attributes are not inputs of the ensemble checksum (it covers the chain, the
log-probabilities, the acceptances and the random state only).
"""

from __future__ import annotations

from collections.abc import Mapping, Sequence
from typing import Any

from bayes_tactile.physics import parameters

#: SI unit of every parameter and derived quantity of a run.
SI_UNITS: Mapping[str, str] = parameters.SI_UNITS


def describe_ensemble(group: Any, sampler_names: Sequence[str]) -> None:
    """Write the column attributes onto one ensemble group (an open ``h5py.Group``).

    Parameters
    ----------
    group : h5py.Group
        ``ensemble_K`` of ``chain.h5``.
    sampler_names : sequence of str, length ndim
        The stored columns in order; ``log_X`` is the natural log of ``X``.
    """
    names = [str(n) for n in sampler_names]
    natural = [n[4:] if n.startswith("log_") else n for n in names]
    group.attrs["parameter_names"] = names
    group.attrs["parameters"] = natural
    group.attrs["transforms"] = ["log" if n.startswith("log_") else "identity" for n in names]
    group.attrs["units"] = [SI_UNITS.get(n, "1") for n in natural]
