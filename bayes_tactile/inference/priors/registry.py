"""The parameter registry: names, order, units and conventions of the model parameters.

:data:`PARAMETERS` is the one canonical parameter order: the joint prior orders its
marginals by it, adds their log densities in it, and the log-posterior's sampled
columns follow it. Every distribution is on these canonical parameters in SI units;
a ``[C10]`` or ``[C01]`` table of a prior file becomes ``C1 = 2 C10`` or
``C2 = -2 C01`` (:data:`ALIASES`, eq. 15 and docs/paper.md §7).
"""

from __future__ import annotations

from collections.abc import Mapping
from types import MappingProxyType

__all__ = [
    "PARAMETERS",
    "REQUIRED",
    "NOISE_PARAMETERS",
    "POSITIVE_PARAMETERS",
    "ALIASES",
    "UNITS",
    "SI_UNITS",
    "DESCRIPTIONS",
]


#: Canonical parameter order (internal names, SI units).
PARAMETERS = (
    "C1",
    "C2",
    "q",
    "gamma",
    "sigma_F",
    "sigma_F_rel",
    "nu_F",
    "sigma_dC",
    "sigma_dC_rel",
    "nu_dC",
)
#: Parameters every prior must define (``C1`` may come as ``C10``, ``C2`` as ``C01``).
REQUIRED = ("C1", "C2", "q", "gamma")
#: Optional noise parameters; a likelihood asks for its own with :meth:`Prior.require`.
NOISE_PARAMETERS = PARAMETERS[4:]
#: Parameters that must be strictly positive: the prior's support may not reach below 0.
POSITIVE_PARAMETERS = ("q", *NOISE_PARAMETERS)
#: Alternative tables: name -> (canonical name, factor) with canonical = factor * name
#: (eq. 15: C1 = 2 C10, C2 = -2 C01; docs/paper.md §7).
ALIASES: Mapping[str, tuple[str, float]] = MappingProxyType(
    {"C10": ("C1", 2.0), "C01": ("C2", -2.0)}
)

_MODULUS = MappingProxyType({"Pa": 1.0, "kPa": 1e3, "MPa": 1e6})
_DIMENSIONLESS = MappingProxyType({"1": 1.0})
#: Allowed units per table and their factor to SI.
UNITS: Mapping[str, Mapping[str, float]] = MappingProxyType(
    {
        "C1": _MODULUS,
        "C2": _MODULUS,
        "C10": _MODULUS,
        "C01": _MODULUS,
        "q": _DIMENSIONLESS,
        "gamma": _DIMENSIONLESS,
        "sigma_F": MappingProxyType({"N": 1.0, "mN": 1e-3}),
        "sigma_F_rel": _DIMENSIONLESS,
        "nu_F": _DIMENSIONLESS,
        "sigma_dC": MappingProxyType({"F": 1.0, "pF": 1e-12, "fF": 1e-15}),
        "sigma_dC_rel": _DIMENSIONLESS,
        "nu_dC": _DIMENSIONLESS,
    }
)
#: SI unit of each parameter and table (dimensionless ones are "1").
SI_UNITS: Mapping[str, str] = MappingProxyType(
    {
        "C1": "Pa",
        "C2": "Pa",
        "C10": "Pa",
        "C01": "Pa",
        "sigma_F": "N",
        "sigma_dC": "F",
    }
)

#: One-line description of each canonical parameter, for reports and messages.
DESCRIPTIONS: Mapping[str, str] = MappingProxyType(
    {
        "C1": "Mooney-Rivlin constant C1 = 2 C10 (eq. 15)",
        "C2": "Mooney-Rivlin constant C2 = -2 C01 (eq. 15)",
        "q": "capacitance correction factor of eq. 12 (with the design's eps_r)",
        "gamma": "capacitance correction exponent of eq. 12",
        "sigma_F": "absolute force noise sd",
        "sigma_F_rel": "force noise sd relative to the predicted force",
        "nu_F": "degrees of freedom of a Student-t force likelihood",
        "sigma_dC": "absolute capacitance-change noise sd",
        "sigma_dC_rel": "capacitance-change noise sd relative to the prediction",
        "nu_dC": "degrees of freedom of a Student-t capacitance likelihood",
    }
)
