"""The model's parameters and derived quantities: one table, in the one order.

Every list of parameter names in the package (prior order, sampler columns,
posterior.nc variables, report tables, chain.h5 units) and every label or display
unit of a parameter reads :data:`TABLE`: the material parameters of eqs. 10-12, the
quantities derived from them (eq. 15 and ``q_eps_r = q * eps_r``), then the
observation-noise parameters and the baselines.
"""

from __future__ import annotations

import dataclasses
import types
from collections.abc import Iterable, Mapping
from typing import Literal

from bayes_tactile.physics import units

Kind = Literal["material", "derived", "noise", "baseline"]
Scale = Literal["linear", "log"]


@dataclasses.dataclass(frozen=True)
class Parameter:
    """One parameter or derived quantity.

    ``quantity`` is a key of :data:`bayes_tactile.physics.units.QUANTITIES`. ``kind``:
    a material parameter is a direction of the identifiability analysis and required
    by every prior; a derived one is a function of them; a noise one belongs to a
    likelihood; a baseline (one per test of an absolute-capacitance file) is
    integrated out of the likelihood and drawn from its conditional, never sampled.
    ``scale`` is the coordinate it is sampled in (log: strictly positive); ``latex``
    labels figures, ``text`` HTML and CSV tables, ``description`` reports and messages.
    """

    name: str
    quantity: str
    kind: Kind
    scale: Scale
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
    def positive(self) -> bool:
        """Whether it must be strictly positive (the log-scale ones)."""
        return self.scale == "log"


def _rows(kind: Kind, *rows: tuple[str, str, Scale, str, str, str]) -> tuple[Parameter, ...]:
    """Rows of one kind from ``(name, quantity, scale, latex, text, description)``."""
    return tuple(
        Parameter(name, quantity, kind, scale, latex, text, description)
        for name, quantity, scale, latex, text, description in rows
    )


_ROWS = (
    *_rows(
        "material",
        ("C1", "pressure", "linear", r"$C_1$", "C1", "Mooney-Rivlin constant C1 = 2 C10 (eq. 15)"),
        ("C2", "pressure", "linear", r"$C_2$", "C2", "Mooney-Rivlin constant C2 = -2 C01 (eq. 15)"),
        (
            "q",
            "dimensionless",
            "log",
            r"$q$",
            "q",
            "capacitance correction factor of eq. 12 (with the design's eps_r)",
        ),
        (
            "gamma",
            "dimensionless",
            "linear",
            r"$\gamma$",
            "γ",
            "capacitance correction exponent of eq. 12",
        ),
    ),
    *_rows(
        "derived",
        (
            "mu0",
            "pressure",
            "linear",
            r"$\mu_0 = C_1 - C_2$",
            "μ0 = C1 − C2",
            "initial shear modulus mu0 = C1 - C2 (eq. 15)",
        ),
        (
            "C10",
            "pressure",
            "linear",
            r"$C_{10}$",
            "C10",
            "Mooney-Rivlin constant C10 = C1 / 2 (eq. 15)",
        ),
        (
            "C01",
            "pressure",
            "linear",
            r"$C_{01}$",
            "C01",
            "Mooney-Rivlin constant C01 = -C2 / 2 (eq. 15)",
        ),
        (
            "q_eps_r",
            "dimensionless",
            "log",
            r"$q\,\varepsilon_r$",
            "q·εr",
            "q times the design's eps_r, what eq. 12 sees",
        ),
    ),
    *_rows(
        "noise",
        ("sigma_F", "force", "log", r"$\sigma_F$", "σ_F (force noise)", "absolute force noise sd"),
        (
            "sigma_F_rel",
            "dimensionless",
            "log",
            r"$\sigma_{F,\mathrm{rel}}$",
            "σ_F,rel (force noise, relative)",
            "force noise sd relative to the predicted force",
        ),
        (
            "nu_F",
            "dimensionless",
            "log",
            r"$\nu_F$",
            "ν_F (force tails)",
            "degrees of freedom of a Student-t force likelihood",
        ),
        (
            "sigma_dC",
            "capacitance",
            "log",
            r"$\sigma_{\Delta C}$",
            "σ_ΔC (capacitance noise)",
            "absolute capacitance-change noise sd",
        ),
        (
            "sigma_dC_rel",
            "dimensionless",
            "log",
            r"$\sigma_{\Delta C,\mathrm{rel}}$",
            "σ_ΔC,rel (capacitance noise, relative)",
            "capacitance-change noise sd relative to the prediction",
        ),
        (
            "nu_dC",
            "dimensionless",
            "log",
            r"$\nu_{\Delta C}$",
            "ν_ΔC (capacitance tails)",
            "degrees of freedom of a Student-t capacitance likelihood",
        ),
        # Model discrepancy (off by default; ``[likelihood] discrepancy``): a systematic
        # relative error of the analytical model, shared by every point of the data.
        (
            "delta_F",
            "dimensionless",
            "linear",
            r"$\delta_F$",
            "δ_F (model error, force)",
            "relative model error of eq. 10's force: the likelihood sees F_model (1 + delta_F)",
        ),
        (
            "delta_dC",
            "dimensionless",
            "linear",
            r"$\delta_{\Delta C}$",
            "δ_ΔC (model error, capacitance)",
            "relative model error of eq. 12's dC: the likelihood sees dC_model (1 + delta_dC)",
        ),
    ),
    *_rows(
        "baseline",
        (
            "C0",
            "capacitance",
            "linear",
            r"$C_0$",
            "C0 (baseline)",
            "a test's baseline capacitance at zero displacement (absolute C data)",
        ),
        (
            "C0_drift",
            "capacitance",
            "linear",
            r"$\dot C_0$",
            "C0 drift (per reading)",
            "a test's baseline drift per reading in reading order (absolute C data)",
        ),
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
LINEAR = tuple(n for n in SAMPLED if TABLE[n].scale == "linear")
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
