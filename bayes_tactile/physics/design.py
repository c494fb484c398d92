"""Sensor geometry: the in-plane capacitive unit sensor of Kalayeh & Charalambides (2018).

Fields are SI (metres; ``eps_r`` is dimensionless) and named after the paper's symbols
(section 3.1, Fig. 5). A sensor file (``sensors/*.toml``) has a ``[sensor]`` table with
``units`` (``um``, ``mm`` or ``m``, required), every length, ``eps_r`` and
``eps_r_source``; an inline ``[design]`` table (changes from the paper's sensor) needs
``units`` as soon as it gives a length. Both are checked for plausibility
(:func:`plausibility_problem`), with messages in the file's unit.
"""

from __future__ import annotations

import dataclasses
import math
from collections.abc import Callable
from pathlib import Path
from types import SimpleNamespace
from typing import Any

from bayes_tactile.io.errors import UserError
from bayes_tactile.io.toml import check_keys, get_str, get_table, read_toml
from bayes_tactile.physics import paper
from bayes_tactile.physics.units import LENGTH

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


def _what(name: str) -> str:
    """The field's description without its unit."""
    return _FIELD_DOC[name].rsplit(" [", 1)[0]


def _rule_problem(d: SensorDesign | SimpleNamespace, q: Callable[[float], str]) -> str | None:
    """The first broken physical rule of ``d``, lengths formatted by ``q``, or None."""
    if d.eps_r < 1.0:
        return f"eps_r = {d.eps_r!r}: a dielectric has eps_r >= 1"
    if d.S_b + d.T_e >= d.H:
        return (
            f"S_b + T_e = {q(d.S_b + d.T_e)}: the electrode must lie inside the layer, "
            f"S_b + T_e < H = {q(d.H)}"
        )
    if d.T_p > d.H:
        return f"T_p = {q(d.T_p)}: the pillar must fit in the layer, T_p <= H = {q(d.H)}"
    if d.D_p / 2.0 + d.D_e >= d.L_p:
        # Eqs. 1-4 describe the region under the punch near the symmetry plane (Fig. 3b).
        return (
            f"D_p / 2 + D_e = {q(d.D_p / 2.0 + d.D_e)}: the electrode must sit under the "
            f"punch, D_p / 2 + D_e < L_p = {q(d.L_p)}"
        )
    return None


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
                problem = "must be a real number"
            elif not math.isfinite(value) or value <= 0.0:
                problem = "must be positive and finite"
            else:
                object.__setattr__(self, name, float(value))
                continue
            raise DesignError(f"SensorDesign.{name} = {value!r}: {problem} ({_FIELD_DOC[name]})")
        broken = _rule_problem(self, lambda x: f"{x!r} m")
        if broken is not None:
            raise DesignError(f"SensorDesign.{broken}")

    def to_dict(self) -> dict[str, float]:
        """Return the fields as a plain ``{name: value}`` dict (SI units)."""
        return dataclasses.asdict(self)


#: The fabricated sensor of section 3.1 (value / 1e6 is the double nearest the decimal,
#: as the literal 600e-6 would be); eps_r is the one chosen in docs/paper.md §5.
PAPER = SensorDesign(
    **{name: value / 1e6 for name, value in paper.GEOMETRY_UM.items()},
    eps_r=paper.EPS_R_CHOSEN,
)


@dataclasses.dataclass(frozen=True)
class SensorSpec:
    """A sensor as a file states it: the design and what a report says about it.

    ``units`` is the length unit the file wrote (messages and the echo use it),
    ``eps_r_source`` where ``eps_r`` comes from, ``source`` the file (and table) it
    was read from, or ``builtin:paper``.
    """

    design: SensorDesign
    name: str
    units: str
    eps_r_source: str
    source: str


#: The paper's sensor as a spec (what a run without [sensor] or [design] uses).
PAPER_SPEC = SensorSpec(
    design=PAPER,
    name="paper-20um",
    units="um",
    eps_r_source=f"not given in the paper: {paper.EPS_R_CHOSEN} chosen (docs/paper.md §5)",
    source="builtin:paper",
)

# The reciprocals of the length factors are the decimals exactly, and value / 1e6 is
# the double nearest the decimal, so sensors/paper-20um.toml reads back exactly PAPER.
_UNIT_DIVISOR = {unit: 1.0 / factor for unit, factor in LENGTH.items()}
#: Plausible lengths of a sensor of this kind (a layer, a punch, a gap), metres.
LENGTH_RANGE = (1e-6, 0.1)
#: "D_e well below H": the kinematics (eqs. 1-4) treat the gap as a thin slice of the layer.
MAX_GAP_FRACTION = 0.2
#: Relative permittivities of solid dielectrics lie far below this (PDMS: 2.3-2.8).
MAX_EPS_R = 100.0


def _in_units(units: str) -> Callable[[float], str]:
    """Format a length in metres in ``units``."""
    return lambda x: f"{x * _UNIT_DIVISOR[units]:.6g} {units}"


def plausibility_problem(d: SensorDesign, units: str = "um") -> str | None:
    """The first implausible feature of a physical design, in ``units``, or None.

    Every length between 1 um and 10 cm (a layer in metres read as micrometres is a
    kilometre), ``D_e <= H / 5``, ``w_e <= w_p``, ``eps_r <= 100``.
    """
    q = _in_units(units)
    low, high = LENGTH_RANGE
    for name in _LENGTH_FIELDS:
        value = getattr(d, name)
        if not low <= value <= high:
            return (
                f"{name} = {q(value)}: outside the plausible 1 um to 10 cm of a "
                f"{_what(name)}; check 'units'"
            )
    if d.D_e > MAX_GAP_FRACTION * d.H:
        return (
            f"D_e = {q(d.D_e)}: the electrode-pillar gap must be well below the layer "
            f"thickness, D_e <= H / 5 = {q(MAX_GAP_FRACTION * d.H)}"
        )
    if d.w_e > d.w_p:
        return f"w_e = {q(d.w_e)}: the electrode must lie under the punch, w_e <= w_p = {q(d.w_p)}"
    if d.eps_r > MAX_EPS_R:
        return f"eps_r = {d.eps_r:.6g}: a relative permittivity of a soft dielectric is below 100"
    return None


def _lengths(
    table: dict[str, Any], units: str, *, source: str, table_name: str
) -> dict[str, float]:
    """SI fields from a table: numbers checked as written, lengths divided by the unit."""
    changes: dict[str, float] = {}
    for key in (*_LENGTH_FIELDS, "eps_r"):
        if key not in table:
            continue
        value = table[key]
        is_length = key in _LENGTH_FIELDS
        unit = f" {units}" if is_length else ""
        if isinstance(value, bool) or not isinstance(value, (int, float)):
            raise DesignError(f"{source}: {table_name}.{key} = {value!r}: must be a number")
        if not math.isfinite(value) or value <= 0:
            raise DesignError(
                f"{source}: {table_name}.{key} = {value!r}{unit}: must be positive and finite "
                f"({_what(key)})"
            )
        changes[key] = float(value) / _UNIT_DIVISOR[units] if is_length else float(value)
    return changes


def _units(table: dict[str, Any], *, source: str, table_name: str, needed: bool) -> str:
    """The table's length unit; ``um`` if it gives no length and states none."""
    if "units" not in table:
        if needed:
            raise DesignError(
                f"{source}: {table_name}.units is missing; state the unit of the lengths: "
                f'units = "um" (or "mm", "m"); nothing is assumed'
            )
        return "um"
    return get_str(
        table, "units", source=source, table=table_name, choices=_UNIT_DIVISOR, error=DesignError
    )


def _checked(
    changes: dict[str, float], units: str, *, source: str, base: SensorDesign = PAPER
) -> SensorDesign:
    """``base`` with ``changes``, its broken rule or implausibility worded in ``units``."""
    problem = _rule_problem(SimpleNamespace(**{**base.to_dict(), **changes}), _in_units(units))
    if problem is None:
        design = dataclasses.replace(base, **changes)
        problem = plausibility_problem(design, units)
        if problem is None:
            return design
    raise DesignError(f"{source}: {problem}")


def design_from_mapping(
    table: dict[str, Any], *, source: str = "<mapping>", base: SensorDesign = PAPER
) -> SensorDesign:
    """Build a design from an inline ``[design]`` table: changes from ``base``.

    ``base`` is :data:`PAPER` for a run file's ``[design]``; a comparison or plan
    file's designs change the sensor of the run they start from. The table may set
    ``base = "paper"``, ``name`` and any :class:`SensorDesign` field; ``units``
    (``um``, ``mm`` or ``m``) is required as soon as a length is given.

    Raises
    ------
    DesignError
        Unknown key, missing unit, wrong type, a non-physical or implausible design,
        naming ``source`` and the value as written.
    """
    changes, units = design_changes(table, source=source)
    return _checked(changes, units, source=source, base=base)


def design_changes(table: dict[str, Any], *, source: str) -> tuple[dict[str, float], str]:
    """The SI changes of a ``[design]`` table and its unit, keys, types and units checked."""
    allowed = {"base", "units", "name", *_LENGTH_FIELDS, "eps_r"}
    unknown = sorted(set(table) - allowed)
    if unknown:
        raise DesignError(f"{source}: unknown design key(s) {unknown}; allowed: {sorted(allowed)}")
    base = table.get("base", "paper")
    if base != "paper":
        raise DesignError(f"{source}: design.base = {base!r}; allowed: 'paper'")
    has_length = any(key in table for key in _LENGTH_FIELDS)
    units = _units(table, source=source, table_name="design", needed=has_length)
    return _lengths(table, units, source=source, table_name="design"), units


def sensor_from_mapping(table: dict[str, Any], *, source: str) -> SensorSpec:
    """Build a :class:`SensorSpec` from a sensor file's ``[sensor]`` table (all stated)."""
    required = ("units", *_LENGTH_FIELDS, "eps_r", "eps_r_source")
    check_keys(
        table,
        {"name", "description", *required},
        source=source,
        table="sensor",
        required=required,
        error=DesignError,
    )
    units = _units(table, source=source, table_name="sensor", needed=True)
    eps_r_source = get_str(table, "eps_r_source", source=source, table="sensor", error=DesignError)
    name = get_str(
        table, "name", source=source, table="sensor", default=Path(source).stem, error=DesignError
    )
    changes = _lengths(table, units, source=source, table_name="sensor")
    design = _checked(changes, units, source=f"{source}: [sensor]")
    return SensorSpec(
        design=design, name=name, units=units, eps_r_source=eps_r_source, source=source
    )


def _is_sensor_file(document: dict[str, Any]) -> bool:
    return "sensor" in document and "design" not in document


def _sensor(document: dict[str, Any], path: Path) -> SensorSpec:
    """The ``[sensor]`` table of a sensor file read into ``document``."""
    check_keys(document, {"sensor"}, source=str(path), required=("sensor",), error=DesignError)
    table = get_table(document, "sensor", source=str(path), error=DesignError)
    return sensor_from_mapping(table, source=str(path))


def _table(document: dict[str, Any], path: Path, name: str) -> dict[str, Any]:
    table = document.get(name)
    if not isinstance(table, dict):
        raise DesignError(f"{path}: no [{name}] table")
    return table


def load_sensor(path: str | Path) -> SensorSpec:
    """Read a sensor file (``sensors/*.toml``): a ``[sensor]`` table stating every field."""
    path = Path(path)
    return _sensor(read_toml(path, what="sensor file", error=DesignError), path)


def load_sensor_spec(path: str | Path) -> SensorSpec:
    """A sensor file (``[sensor]``) or a file's ``[design]`` table, as a :class:`SensorSpec`."""
    path = Path(path)
    document = read_toml(path, what="sensor file", error=DesignError)
    if _is_sensor_file(document):
        return _sensor(document, path)
    table = _table(document, path, "design")
    return SensorSpec(
        design=design_from_mapping(table, source=f"{path} [design]"),
        name=str(table.get("name", path.stem)),
        units=str(table.get("units", "um")),
        eps_r_source="eps_r from [design]" if "eps_r" in table else PAPER_SPEC.eps_r_source,
        source=f"{path} [design]",
    )


def load_design(path: str | Path, table: str = "design") -> SensorDesign:
    """Load a design from a sensor file (``[sensor]``) or the table ``[table]`` of a TOML file.

    Raises
    ------
    DesignError
        Missing file, invalid TOML, missing table, or an invalid design.
    """
    path = Path(path)
    document = read_toml(path, what="design file", error=DesignError)
    if table == "design" and _is_sensor_file(document):
        return _sensor(document, path).design
    return design_from_mapping(_table(document, path, table), source=f"{path} [{table}]")
