"""The model's parameters and derived quantities: one table, in the one order.

Every list of parameter names in the package (the prior's canonical order, the
sampler's columns, posterior.nc's variables, the report's tables and figures, the
campaign tables, the identifiability analysis, chain.h5's units) and every label or
display unit of a parameter reads :data:`TABLE`.

The order is: the material parameters of eqs. 10-12 (``C1, C2, q, gamma``), the
quantities derived from them (``mu0 = C1 - C2``, ``C10 = C1/2``, ``C01 = -C2/2``,
eq. 15, and ``q_eps_r = q * eps_r``), then the observation-noise parameters.
"""

from __future__ import annotations

import dataclasses
import types
from collections.abc import Iterable, Mapping
from typing import Literal

from bayes_tactile.physics import units

Kind = Literal["material", "derived", "noise", "baseline"]


@dataclasses.dataclass(frozen=True)
class Parameter:
    """One parameter or derived quantity.

    Attributes
    ----------
    name : str
        The internal name (keys of draws, prior tables, posterior.nc variables).
    quantity : str
        A key of :data:`bayes_tactile.physics.units.QUANTITIES` (its allowed units).
    kind : {"material", "derived", "noise", "baseline"}
        Its identifiability class: a material parameter is a direction of the
        eigen-analysis (``inference.identifiability``) and is required by every prior;
        a derived quantity is a function of them; a noise parameter belongs to a
        likelihood; a baseline parameter (one per test of an absolute-capacitance
        file) is integrated out of the likelihood and drawn from its conditional
        (``inference.noise.BaselineDensity``), never sampled by the ensemble.
    scale : {"linear", "log"}
        The coordinate it is sampled and analysed in (log: strictly positive).
    latex : str
        Matplotlib label (mathtext) of figures.
    text : str
        Plain-text (Unicode) symbol of HTML and CSV tables.
    description : str
        One line for reports and messages.
    """

    name: str
    quantity: str
    kind: Kind
    scale: Literal["linear", "log"]
    latex: str
    text: str
    description: str

    @property
    def si_unit(self) -> str:
        """The SI unit (``"1"`` for dimensionless)."""
        return next(u for u, f in units.QUANTITIES[self.quantity].items() if f == 1.0)

    @property
    def display_unit(self) -> str:
        """The unit the report shows it in."""
        return units.display(self.si_unit)[0]

    @property
    def display_factor(self) -> float:
        """Factor from SI to the display unit (display = SI x factor)."""
        return units.display(self.si_unit)[1]

    @property
    def linear(self) -> bool:
        """Whether it is sampled on its own (linear) scale rather than as its log."""
        return self.scale == "linear"

    @property
    def positive(self) -> bool:
        """Whether it must be strictly positive (the log-scale ones)."""
        return self.scale == "log"


def _p(
    name: str,
    quantity: str,
    kind: Kind,
    scale: Literal["linear", "log"],
    latex: str,
    text: str,
    what: str,
) -> Parameter:
    return Parameter(name, quantity, kind, scale, latex, text, what)


_ROWS = (
    _p(
        "C1",
        "pressure",
        "material",
        "linear",
        r"$C_1$",
        "C1",
        "Mooney-Rivlin constant C1 = 2 C10 (eq. 15)",
    ),
    _p(
        "C2",
        "pressure",
        "material",
        "linear",
        r"$C_2$",
        "C2",
        "Mooney-Rivlin constant C2 = -2 C01 (eq. 15)",
    ),
    _p(
        "q",
        "dimensionless",
        "material",
        "log",
        r"$q$",
        "q",
        "capacitance correction factor of eq. 12 (with the design's eps_r)",
    ),
    _p(
        "gamma",
        "dimensionless",
        "material",
        "linear",
        r"$\gamma$",
        "γ",
        "capacitance correction exponent of eq. 12",
    ),
    _p(
        "mu0",
        "pressure",
        "derived",
        "linear",
        r"$\mu_0 = C_1 - C_2$",
        "μ0 = C1 − C2",
        "initial shear modulus mu0 = C1 - C2 (eq. 15)",
    ),
    _p(
        "C10",
        "pressure",
        "derived",
        "linear",
        r"$C_{10}$",
        "C10",
        "Mooney-Rivlin constant C10 = C1 / 2 (eq. 15)",
    ),
    _p(
        "C01",
        "pressure",
        "derived",
        "linear",
        r"$C_{01}$",
        "C01",
        "Mooney-Rivlin constant C01 = -C2 / 2 (eq. 15)",
    ),
    _p(
        "q_eps_r",
        "dimensionless",
        "derived",
        "log",
        r"$q\,\varepsilon_r$",
        "q·εr",
        "q times the design's eps_r, what eq. 12 sees",
    ),
    _p(
        "sigma_F",
        "force",
        "noise",
        "log",
        r"$\sigma_F$",
        "σ_F (force noise)",
        "absolute force noise sd",
    ),
    _p(
        "sigma_F_rel",
        "dimensionless",
        "noise",
        "log",
        r"$\sigma_{F,\mathrm{rel}}$",
        "σ_F,rel (force noise, relative)",
        "force noise sd relative to the predicted force",
    ),
    _p(
        "nu_F",
        "dimensionless",
        "noise",
        "log",
        r"$\nu_F$",
        "ν_F (force tails)",
        "degrees of freedom of a Student-t force likelihood",
    ),
    _p(
        "sigma_dC",
        "capacitance",
        "noise",
        "log",
        r"$\sigma_{\Delta C}$",
        "σ_ΔC (capacitance noise)",
        "absolute capacitance-change noise sd",
    ),
    _p(
        "sigma_dC_rel",
        "dimensionless",
        "noise",
        "log",
        r"$\sigma_{\Delta C,\mathrm{rel}}$",
        "σ_ΔC,rel (capacitance noise, relative)",
        "capacitance-change noise sd relative to the prediction",
    ),
    _p(
        "nu_dC",
        "dimensionless",
        "noise",
        "log",
        r"$\nu_{\Delta C}$",
        "ν_ΔC (capacitance tails)",
        "degrees of freedom of a Student-t capacitance likelihood",
    ),
    # Model discrepancy (off by default; ``[likelihood] discrepancy``): a systematic
    # relative error of the analytical model, shared by every point of the data.
    _p(
        "delta_F",
        "dimensionless",
        "noise",
        "linear",
        r"$\delta_F$",
        "δ_F (model error, force)",
        "relative model error of eq. 10's force: the likelihood sees F_model (1 + delta_F)",
    ),
    _p(
        "delta_dC",
        "dimensionless",
        "noise",
        "linear",
        r"$\delta_{\Delta C}$",
        "δ_ΔC (model error, capacitance)",
        "relative model error of eq. 12's dC: the likelihood sees dC_model (1 + delta_dC)",
    ),
    _p(
        "C0",
        "capacitance",
        "baseline",
        "linear",
        r"$C_0$",
        "C0 (baseline)",
        "a test's baseline capacitance at zero displacement (absolute C data)",
    ),
    _p(
        "C0_drift",
        "capacitance",
        "baseline",
        "linear",
        r"$\dot C_0$",
        "C0 drift (per reading)",
        "a test's baseline drift per reading in reading order (absolute C data)",
    ),
)

#: Every parameter and derived quantity by name, in the one order.
TABLE: Mapping[str, Parameter] = types.MappingProxyType({p.name: p for p in _ROWS})


def _names(*kinds: Kind) -> tuple[str, ...]:
    return tuple(p.name for p in _ROWS if p.kind in kinds)


#: The material parameters (required by every prior; the identifiability directions).
MATERIAL = _names("material")
#: The quantities derived from the material parameters.
DERIVED = _names("derived")
#: The observation-noise parameters.
NOISE = _names("noise")
#: The baselines of an absolute-capacitance file, one per test.
BASELINE = _names("baseline")
#: What a prior may define and a sampler draw: the canonical sampled order.
SAMPLED = _names("material", "noise")
#: What every run reports (the noise scales are added per run).
REPORTED = _names("material", "derived")
#: The sampled parameters on their own (linear) scale; the others are sampled as logs.
LINEAR = tuple(n for n in SAMPLED if TABLE[n].linear)
#: The sampled parameters that must be strictly positive.
POSITIVE = tuple(n for n in SAMPLED if TABLE[n].positive)
#: SI unit of every parameter and derived quantity.
SI_UNITS: Mapping[str, str] = types.MappingProxyType({p.name: p.si_unit for p in _ROWS})


def get(name: str) -> Parameter | None:
    """The table's row of ``name``; None for a name it does not hold."""
    return TABLE.get(name)


def order(names: Iterable[str]) -> list[str]:
    """``names`` without repeats in the table's order; names it does not hold follow as given."""
    names = list(dict.fromkeys(names))
    return [n for n in TABLE if n in names] + [n for n in names if n not in TABLE]
