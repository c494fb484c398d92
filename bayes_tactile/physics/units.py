"""Units: those a user may write per quantity, their factors to SI and display, the dC sign.

Every reader (data, sensor, plan and prior files, likelihood tables, ``predict``)
takes a quantity's units from :data:`QUANTITIES`: ``value_SI = value x factor``. The
report shows each SI unit in one display unit (:data:`DISPLAY`, ``display = SI x
factor``); code writing a number for a reader multiplies by :data:`TO_UM`,
:data:`TO_FF`, :data:`TO_KPA`, never by a literal.

The capacitance change is fitted as ``dC = C - C0`` (eq. 12's sign, negative for this
sensor); Table 1, the report and ``predict`` show the decrease ``C0 - C``.
:func:`signed_change` and :func:`decrease` are the one place that sign is turned.
"""

from __future__ import annotations

import types
from collections.abc import Mapping
from typing import TYPE_CHECKING, TypeVar

if TYPE_CHECKING:
    import numpy as np
    from numpy.typing import NDArray

LENGTH: Mapping[str, float] = types.MappingProxyType({"m": 1.0, "mm": 1e-3, "um": 1e-6})
FORCE: Mapping[str, float] = types.MappingProxyType({"N": 1.0, "mN": 1e-3})
CAPACITANCE: Mapping[str, float] = types.MappingProxyType(
    {"F": 1.0, "nF": 1e-9, "pF": 1e-12, "fF": 1e-15, "aF": 1e-18}
)
#: The allowed units of each quantity and their factors to SI.
QUANTITIES: Mapping[str, Mapping[str, float]] = types.MappingProxyType(
    {
        "length": LENGTH,
        "force": FORCE,
        "capacitance": CAPACITANCE,
        "pressure": types.MappingProxyType({"Pa": 1.0, "kPa": 1e3, "MPa": 1e6}),
        "dimensionless": types.MappingProxyType({"1": 1.0}),
    }
)

#: Factors from SI to the display units of lengths (um), capacitances (fF), moduli (kPa).
TO_UM = 1e6
TO_FF = 1e15
TO_KPA = 1e-3
#: Display unit and factor (display = SI x factor) of each SI unit.
DISPLAY: Mapping[str, tuple[str, float]] = types.MappingProxyType(
    {
        "m": ("um", TO_UM),
        "N": ("N", 1.0),
        "F": ("fF", TO_FF),
        "Pa": ("kPa", TO_KPA),
        "1": ("1", 1.0),
    }
)

#: The sign conventions a data file may state for its dC column, and the factor that
#: turns each into ``C - C0``.
CONVENTIONS: Mapping[str, float] = types.MappingProxyType({"C - C0": 1.0, "C0 - C": -1.0})

_T = TypeVar("_T", float, "NDArray[np.float64]")


def display(si_unit: str) -> tuple[str, float]:
    """Display unit and factor of a quantity in ``si_unit`` (itself and 1 if it has none)."""
    return DISPLAY.get(si_unit, (si_unit, 1.0))


def signed_change(value: _T, convention: str = "C0 - C") -> _T:
    """Turn a capacitance change between ``C - C0`` and ``convention`` (either way: +-1)."""
    return value * CONVENTIONS[convention]


def decrease(dC: _T) -> _T:
    """The capacitance decrease ``C0 - C`` from ``dC = C - C0`` (same unit)."""
    return -dC


#: Display unit of each observable as :func:`shown` gives it.
SHOWN_UNITS: Mapping[str, str] = types.MappingProxyType({"F": "N", "dC": "fF"})


def shown(observable: str, value: _T) -> _T:
    """An observable (SI, ``dC`` as ``C - C0``) as shown: ``F`` in N, ``dC`` as ``C0 - C`` in fF.

    The decrease reverses order: the quantile at ``p`` of ``C - C0`` is the one at
    ``1 - p`` of ``C0 - C``.
    """
    if observable == "dC":
        return decrease(value) * TO_FF
    return value


#: Plausible sd of one capacitance reading, F: from 1 zF (far below any readout's
#: resolution) to 1 pF (more than a sensor's whole signal).
CAPACITANCE_NOISE_RANGE = (1e-21, 1e-12)


def capacitance_noise_problem(value_fF: float) -> str | None:
    """Why ``value_fF`` (a reading's sd, written in fF) cannot be one; None if it can."""
    lo, hi = CAPACITANCE_NOISE_RANGE
    if not value_fF > 0:
        return "must be positive"
    if not lo <= value_fF / TO_FF <= hi:
        return f"must lie in [{lo * TO_FF:g}, {hi * TO_FF:g}] fF (the key is in fF, not in F)"
    return None
