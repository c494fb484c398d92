"""The units a user may write, and the factor from each to SI (value_SI = value x factor).

One table per quantity, used by every reader (data files, likelihood tables, readings
given to ``predict``), so a unit accepted in one place is accepted everywhere.
"""

from __future__ import annotations

import types
from collections.abc import Mapping

__all__ = ["LENGTH", "FORCE", "CAPACITANCE", "CAPACITANCE_NOISE_RANGE", "capacitance_noise_problem"]

#: Lengths (displacements, geometry), to metres.
LENGTH: Mapping[str, float] = types.MappingProxyType({"m": 1.0, "mm": 1e-3, "um": 1e-6})
#: Forces, to newtons.
FORCE: Mapping[str, float] = types.MappingProxyType({"N": 1.0, "mN": 1e-3})
#: Capacitances and capacitance changes, to farads.
CAPACITANCE: Mapping[str, float] = types.MappingProxyType(
    {"F": 1.0, "nF": 1e-9, "pF": 1e-12, "fF": 1e-15, "aF": 1e-18}
)

#: Plausible sd of one capacitance reading, F: from 1 zF (far below any readout's
#: resolution) to 1 pF (more than a sensor's whole signal). Outside it the value was
#: most likely written in another unit than the file's fF.
CAPACITANCE_NOISE_RANGE = (1e-21, 1e-12)


def capacitance_noise_problem(value_fF: float) -> str | None:
    """Why ``value_fF`` (a reading's sd, written in fF) cannot be one; None if it can."""
    lo, hi = CAPACITANCE_NOISE_RANGE
    if not value_fF > 0:
        return "must be positive"
    if not lo <= value_fF * 1e-15 <= hi:
        return f"must lie in [{lo * 1e15:g}, {hi * 1e15:g}] fF (the key is in fF, not in F)"
    return None
