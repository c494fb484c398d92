"""The units a user may write, and the factor from each to SI (value_SI = value x factor).

One table per quantity, used by every reader (data files, likelihood tables, readings
given to ``predict``), so a unit accepted in one place is accepted everywhere.
"""

from __future__ import annotations

import types
from collections.abc import Mapping

__all__ = ["LENGTH", "FORCE", "CAPACITANCE"]

#: Lengths (displacements, geometry), to metres.
LENGTH: Mapping[str, float] = types.MappingProxyType({"m": 1.0, "mm": 1e-3, "um": 1e-6})
#: Forces, to newtons.
FORCE: Mapping[str, float] = types.MappingProxyType({"N": 1.0, "mN": 1e-3})
#: Capacitances and capacitance changes, to farads.
CAPACITANCE: Mapping[str, float] = types.MappingProxyType(
    {"F": 1.0, "nF": 1e-9, "pF": 1e-12, "fF": 1e-15, "aF": 1e-18}
)
