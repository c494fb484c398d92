"""The parameter registry: names, order, units and conventions of the model parameters."""

from __future__ import annotations

from collections.abc import Mapping
from types import MappingProxyType

from bayes_tactile.physics import parameters, units

#: Canonical parameter order (internal names, SI units): the table's sampled parameters.
PARAMETERS = parameters.SAMPLED
#: Parameters every prior must define (``C1`` may come as ``C10``, ``C2`` as ``C01``).
REQUIRED = parameters.MATERIAL
#: Parameters that must be strictly positive: the prior's support may not reach below 0.
POSITIVE_PARAMETERS = parameters.POSITIVE
#: Alternative tables: name -> (canonical name, factor) with canonical = factor * name
#: (eq. 15: C1 = 2 C10, C2 = -2 C01; docs/paper.md §7).
ALIASES: Mapping[str, tuple[str, float]] = MappingProxyType(
    {"C10": ("C1", 2.0), "C01": ("C2", -2.0)}
)

_TABLES = {
    **{n: p for n, p in parameters.TABLE.items() if n in PARAMETERS},
    **{a: parameters.TABLE[a] for a in ALIASES},
}
#: Allowed units per table and their factor to SI (the units module's, per quantity).
UNITS: Mapping[str, Mapping[str, float]] = MappingProxyType(
    {n: units.QUANTITIES[p.quantity] for n, p in _TABLES.items()}
)
#: SI unit of each dimensional parameter and table (dimensionless ones are "1").
SI_UNITS: Mapping[str, str] = MappingProxyType(
    {n: p.si_unit for n, p in _TABLES.items() if p.si_unit != "1"}
)
#: One-line description of each canonical parameter, for reports and messages.
DESCRIPTIONS: Mapping[str, str] = MappingProxyType(
    {n: parameters.TABLE[n].description for n in PARAMETERS}
)
