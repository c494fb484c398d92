"""Sensor geometry: the in-plane capacitive unit sensor of Kalayeh & Charalambides (2018).

All fields are SI (metres; ``eps_r`` is dimensionless). Field names follow the
paper's symbols (section 3.1, Fig. 5) so a reader can look each one up.
"""

from __future__ import annotations

import dataclasses
import math
import tomllib
from pathlib import Path
from typing import Any

from bayes_tactile.io.errors import UserError
from bayes_tactile.physics import paper

__all__ = ["SensorDesign", "PAPER", "design_from_mapping", "load_design", "DesignError"]

#: Largest admissible U/H: eq. 4 gives alpha*H = 1.6718 (U/H)^0.5313 and eq. 2 needs
#: tan(alpha*H), so alpha*H < pi/2, that is U/H < (pi / 2 / 1.6718)^(1 / 0.5313).
U_OVER_H_MAX = (math.pi / 2.0 / paper.ALPHA_COEFF) ** (1.0 / paper.ALPHA_EXPONENT)


class DesignError(UserError, ValueError):
    """A sensor design that is not physical, or a design file that cannot be read."""


_LENGTH_FIELDS = ("H", "L_p", "w_p", "T_e", "T_p", "S_b", "D_e", "D_p", "w_e")

_FIELD_DOC = {
    "H": "layer thickness [m]",
    "L_p": "punch half-length [m]",
    "w_p": "punch out-of-plane width [m]",
    "T_e": "reference electrode thickness [m]",
    "T_p": "pillar thickness [m]",
    "S_b": "height of the electrode's lower face above the bonded base [m]",
    "D_e": "reference electrode-pillar gap [m]",
    "D_p": "pillar in-plane width [m]",
    "w_e": "electrode out-of-plane width [m]",
    "eps_r": "relative permittivity of the dielectric (PDMS) [-]",
}


@dataclasses.dataclass(frozen=True)
class SensorDesign:
    """Geometry and dielectric of one sensor (section 3.1, Fig. 5), SI units.

    Parameters
    ----------
    H : float, metres
        Initial thickness of the PDMS layer.
    L_p : float, metres
        Half-length of the flat punch (in-plane).
    w_p : float, metres
        Out-of-plane width of the punch.
    T_e : float, metres
        Reference (undeformed) electrode thickness.
    T_p : float, metres
        Pillar thickness.
    S_b : float, metres
        Height of the electrode's lower face above the bonded base ``x2 = 0``.
    D_e : float, metres
        Reference gap between electrode and pillar.
    D_p : float, metres
        In-plane width of the pillar; its face sits at ``x1 = D_p / 2``.
    w_e : float, metres
        Out-of-plane width of the electrodes.
    eps_r : float
        Relative permittivity of the dielectric. Only the product ``q * eps_r``
        is identifiable from capacitance data (docs/paper.md §5).

    Raises
    ------
    DesignError
        (a ``ValueError``) on construction, also through ``dataclasses.replace``,
        naming the field, its value and the rule it breaks.
    """

    H: float
    L_p: float
    w_p: float
    T_e: float
    T_p: float
    S_b: float
    D_e: float
    D_p: float
    w_e: float
    eps_r: float

    def __post_init__(self) -> None:
        for name in (*_LENGTH_FIELDS, "eps_r"):
            value = getattr(self, name)
            if isinstance(value, bool) or not isinstance(value, (int, float)):
                raise DesignError(
                    f"SensorDesign.{name} = {value!r}: must be a real number ({_FIELD_DOC[name]})"
                )
            if not math.isfinite(value) or value <= 0.0:
                raise DesignError(
                    f"SensorDesign.{name} = {value!r}: must be positive and finite "
                    f"({_FIELD_DOC[name]})"
                )
            object.__setattr__(self, name, float(value))
        if self.eps_r < 1.0:
            raise DesignError(f"SensorDesign.eps_r = {self.eps_r!r}: a dielectric has eps_r >= 1")
        if self.S_b + self.T_e >= self.H:
            raise DesignError(
                f"SensorDesign.S_b + T_e = {self.S_b + self.T_e!r} m: the electrode must lie "
                f"inside the layer, S_b + T_e < H = {self.H!r} m"
            )
        if self.T_p > self.H:
            raise DesignError(
                f"SensorDesign.T_p = {self.T_p!r} m: the pillar must fit in the layer, "
                f"T_p <= H = {self.H!r} m"
            )
        if self.D_p / 2.0 + self.D_e >= self.L_p:
            # The kinematics (eqs. 1-4) describe the region under the punch near the
            # symmetry plane (Fig. 3b); an electrode outside the punch is not modelled.
            raise DesignError(
                f"SensorDesign.D_p / 2 + D_e = {self.D_p / 2.0 + self.D_e!r} m: the electrode "
                f"must sit under the punch, D_p / 2 + D_e < L_p = {self.L_p!r} m"
            )

    def to_dict(self) -> dict[str, float]:
        """Return the fields as a plain ``{name: value}`` dict (SI units)."""
        return dataclasses.asdict(self)


#: Relative permittivity chosen for the paper's PDMS. The paper does not state it;
#: with eps_r = 2.48 its q = 0.2469, gamma = -0.272 reproduce Table 1's dC to a few
#: per cent (docs/paper.md §5), and 2.48 lies inside the 2.3-2.8 usually quoted for PDMS.
PAPER_EPS_R = paper.EPS_R_CHOSEN

#: The fabricated sensor of section 3.1: H = 1000 um, 3 x 3 mm probe, T_e = 100 um,
#: T_p = 300 um, S_b = 600 um, D_e = 20 um, D_p = 1000 um, w_e = 1000 um.
PAPER = SensorDesign(
    # value / 1e6 is the double nearest the decimal (as the literal 600e-6 would be).
    **{name: value / 1e6 for name, value in paper.GEOMETRY_UM.items()},
    eps_r=PAPER_EPS_R,
)

_UNIT_SCALE = {"m": 1.0, "mm": 1e-3, "um": 1e-6}


def design_from_mapping(table: dict[str, Any], *, source: str = "<mapping>") -> SensorDesign:
    """Build a design from a TOML-like table, starting from :data:`PAPER`.

    The table may set ``base = "paper"`` (the default), ``units`` (one of ``m``,
    ``mm``, ``um``; lengths only, default ``m``) and any :class:`SensorDesign` field.

    Raises
    ------
    DesignError
        Unknown key, wrong type or a non-physical design, naming ``source``.
    """
    allowed = {"base", "units", "name", *_LENGTH_FIELDS, "eps_r"}
    unknown = sorted(set(table) - allowed)
    if unknown:
        raise DesignError(f"{source}: unknown design key(s) {unknown}; allowed: {sorted(allowed)}")
    base = table.get("base", "paper")
    if base != "paper":
        raise DesignError(f"{source}: design.base = {base!r}; allowed: 'paper'")
    units = table.get("units", "m")
    if units not in _UNIT_SCALE:
        raise DesignError(f"{source}: design.units = {units!r}; allowed: {sorted(_UNIT_SCALE)}")
    scale = _UNIT_SCALE[units]
    changes: dict[str, float] = {}
    for key, value in table.items():
        if key in ("base", "units", "name"):
            continue
        if isinstance(value, bool) or not isinstance(value, (int, float)):
            raise DesignError(f"{source}: design.{key} = {value!r}: must be a number")
        changes[key] = float(value) * (scale if key in _LENGTH_FIELDS else 1.0)
    try:
        return dataclasses.replace(PAPER, **changes)
    except DesignError as err:
        raise DesignError(f"{source}: {err}") from None


def load_design(path: str | Path, table: str = "design") -> SensorDesign:
    """Load a design from the table ``[table]`` of a TOML file.

    Raises
    ------
    DesignError
        Missing file, invalid TOML, missing table, or an invalid design.
    """
    path = Path(path)
    try:
        document = tomllib.loads(path.read_text(encoding="utf-8"))
    except FileNotFoundError:
        raise DesignError(f"{path}: design file not found") from None
    except tomllib.TOMLDecodeError as err:
        raise DesignError(f"{path}: invalid TOML: {err}") from None
    if table not in document or not isinstance(document[table], dict):
        raise DesignError(f"{path}: no [{table}] table")
    return design_from_mapping(document[table], source=f"{path} [{table}]")
