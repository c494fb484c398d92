"""Sensor geometry: the in-plane capacitive unit sensor of Kalayeh & Charalambides (2018).

All fields are SI (metres; ``eps_r`` is dimensionless). Field names follow the
paper's symbols (section 3.1, Fig. 5) so a reader can look each one up.

A sensor file (``sensors/*.toml``, see ``sensors/paper-20um.toml``) states one
sensor once: a ``[sensor]`` table with ``units`` (``um``, ``mm`` or ``m``, required),
every length, ``eps_r`` and ``eps_r_source`` (where the permittivity comes from).
:func:`load_sensor` reads it; a run file points at it with ``[sensor] file = ...``.
An inline ``[design]`` table (changes from the paper's sensor) needs ``units`` too
as soon as it gives a length. Both are checked for plausibility before anything
runs (:func:`plausibility_problem`: lengths between 1 um and 10 cm, the gap well
below the layer, the electrode under the punch), with messages in the file's unit.
"""

from __future__ import annotations

import dataclasses
import math
from collections.abc import Callable
from pathlib import Path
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


def _rule_problem(d: SensorDesign | _Unchecked, q: Callable[[float], str]) -> str | None:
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
        # The kinematics (eqs. 1-4) describe the region under the punch near the
        # symmetry plane (Fig. 3b); an electrode outside the punch is not modelled.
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
                raise DesignError(
                    f"SensorDesign.{name} = {value!r}: must be a real number ({_FIELD_DOC[name]})"
                )
            if not math.isfinite(value) or value <= 0.0:
                raise DesignError(
                    f"SensorDesign.{name} = {value!r}: must be positive and finite "
                    f"({_FIELD_DOC[name]})"
                )
            object.__setattr__(self, name, float(value))
        problem = _rule_problem(self, lambda x: f"{x!r} m")
        if problem is not None:
            raise DesignError(f"SensorDesign.{problem}")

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


@dataclasses.dataclass(frozen=True)
class SensorSpec:
    """A sensor as a file states it: the design and what a report says about it.

    Attributes
    ----------
    design : SensorDesign
    name : str
    units : str
        The length unit the file wrote (``um``, ``mm``, ``m``); messages and the echo use it.
    eps_r_source : str
        Where ``eps_r`` comes from (a datasheet, a measurement, "chosen").
    source : str
        The file (and table) it was read from, or ``builtin:paper``.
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
    eps_r_source=f"not given in the paper: {PAPER_EPS_R} chosen (docs/paper.md §5)",
    source="builtin:paper",
)

# Division by the decimal (value / 1e6) gives the double nearest the decimal, as the
# literal 600e-6 would be, so sensors/paper-20um.toml reads back exactly PAPER. The
# reciprocals of the length factors are these decimals exactly.
_UNIT_DIVISOR = {unit: 1.0 / factor for unit, factor in LENGTH.items()}
#: Plausible lengths of a sensor of this kind (a layer, a punch, a gap), metres.
LENGTH_RANGE = (1e-6, 0.1)
#: "D_e well below H": the kinematics (eqs. 1-4) treat the gap as a thin slice of the layer.
MAX_GAP_FRACTION = 0.2
#: Relative permittivities of solid dielectrics lie far below this (PDMS: 2.3-2.8).
MAX_EPS_R = 100.0


def plausibility_problem(d: SensorDesign, units: str = "um") -> str | None:
    """The first implausible feature of a design read from a file, in ``units``, or None.

    Beyond the physical rules of :class:`SensorDesign`: every length between 1 um and
    10 cm (a layer in metres read as micrometres is a kilometre), ``D_e <= H / 5``,
    the electrode no wider than the punch (``w_e <= w_p``), ``eps_r <= 100``.
    """
    divisor = _UNIT_DIVISOR[units]

    def q(x: float) -> str:
        return f"{x * divisor:.6g} {units}"

    low, high = LENGTH_RANGE
    for name in _LENGTH_FIELDS:
        value = getattr(d, name)
        if not low <= value <= high:
            return (
                f"{name} = {q(value)}: outside the plausible 1 um to 10 cm of a "
                f"{_FIELD_DOC[name].rsplit(' [', 1)[0]}; check 'units'"
            )
    problem = _rule_problem(d, q)
    if problem is not None:
        return problem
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
                f"({_FIELD_DOC[key].rsplit(' [', 1)[0]})"
            )
        changes[key] = float(value) / _UNIT_DIVISOR[units] if is_length else float(value)
    return changes


def _units(table: dict[str, Any], *, source: str, table_name: str, needed: bool) -> str | None:
    if "units" not in table:
        if needed:
            raise DesignError(
                f"{source}: {table_name}.units is missing; state the unit of the lengths: "
                f'units = "um" (or "mm", "m"); nothing is assumed'
            )
        return None
    return get_str(
        table, "units", source=source, table=table_name, choices=_UNIT_DIVISOR, error=DesignError
    )


def _checked(
    design_changes: dict[str, float], units: str, *, source: str, base: SensorDesign = PAPER
) -> SensorDesign:
    try:
        design = dataclasses.replace(base, **design_changes)
    except DesignError:
        design = None
    if design is None:
        # A broken cross-field rule: say it in the file's unit (the SI message is for code).
        fields = {**base.to_dict(), **design_changes}
        probe = _Unchecked(**fields)
        problem = _rule_problem(probe, lambda x: f"{x * _UNIT_DIVISOR[units]:.6g} {units}")
        raise DesignError(f"{source}: {problem}")
    problem = plausibility_problem(design, units)
    if problem is not None:
        raise DesignError(f"{source}: {problem}")
    return design


@dataclasses.dataclass(frozen=True)
class _Unchecked:
    """The fields of a design that failed its rules (to word the message)."""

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


def design_from_mapping(
    table: dict[str, Any], *, source: str = "<mapping>", base: SensorDesign = PAPER
) -> SensorDesign:
    """Build a design from an inline ``[design]`` table: changes from ``base``.

    ``base`` is :data:`PAPER` for a run file's ``[design]``; a comparison or plan
    file's designs change the sensor of the run they start from. The table may set
    ``base = "paper"`` (for a run file, the only value), ``name`` and any
    :class:`SensorDesign` field; ``units`` (``um``, ``mm`` or ``m``) is required as
    soon as a length is given (a missing unit once read metres: a 1.2 km sensor).
    The result is checked by :func:`plausibility_problem`.

    Raises
    ------
    DesignError
        Unknown key, missing unit, wrong type, a non-physical or implausible design,
        naming ``source`` and the value as written.
    """
    changes, units = design_changes(table, source=source)
    return _checked(changes, units, source=source, base=base)


def design_changes(table: dict[str, Any], *, source: str) -> tuple[dict[str, float], str]:
    """The SI changes of a ``[design]`` table and its unit, keys, types and units checked.

    Raises
    ------
    DesignError
        Unknown key, ``base`` other than ``"paper"``, a length without ``units``, a
        value that is not a positive finite number.
    """
    allowed = {"base", "units", "name", *_LENGTH_FIELDS, "eps_r"}
    unknown = sorted(set(table) - allowed)
    if unknown:
        raise DesignError(f"{source}: unknown design key(s) {unknown}; allowed: {sorted(allowed)}")
    base = table.get("base", "paper")
    if base != "paper":
        raise DesignError(f"{source}: design.base = {base!r}; allowed: 'paper'")
    has_length = any(key in table for key in _LENGTH_FIELDS)
    units = _units(table, source=source, table_name="design", needed=has_length) or "um"
    return _lengths(table, units, source=source, table_name="design"), units


def sensor_from_mapping(table: dict[str, Any], *, source: str) -> SensorSpec:
    """Build a :class:`SensorSpec` from a sensor file's ``[sensor]`` table (all stated).

    Raises
    ------
    DesignError
        Unknown or missing key (``units``, every length, ``eps_r``, ``eps_r_source``),
        a non-physical or implausible design, naming ``source``.
    """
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
    assert units is not None  # needed: a missing unit raised
    eps_r_source = get_str(table, "eps_r_source", source=source, table="sensor", error=DesignError)
    name = get_str(
        table, "name", source=source, table="sensor", default=Path(source).stem, error=DesignError
    )
    changes = _lengths(table, units, source=source, table_name="sensor")
    design = _checked(changes, units, source=f"{source}: [sensor]")
    return SensorSpec(
        design=design, name=name, units=units, eps_r_source=eps_r_source, source=source
    )


def load_sensor(path: str | Path) -> SensorSpec:
    """Read a sensor file (``sensors/*.toml``): a ``[sensor]`` table stating every field.

    Raises
    ------
    DesignError
        Missing or unreadable file, invalid TOML, no ``[sensor]`` table, or an invalid sensor.
    """
    path = Path(path)
    document = read_toml(path, what="sensor file", error=DesignError)
    check_keys(document, {"sensor"}, source=str(path), required=("sensor",), error=DesignError)
    table = get_table(document, "sensor", source=str(path), error=DesignError)
    return sensor_from_mapping(table, source=str(path))


def load_sensor_spec(path: str | Path) -> SensorSpec:
    """A sensor file (``[sensor]``) or a file with a ``[design]`` table, as a :class:`SensorSpec`.

    Raises
    ------
    DesignError
        As :func:`load_sensor` or :func:`load_design`.
    """
    path = Path(path)
    document = read_toml(path, what="sensor file", error=DesignError)
    if "sensor" in document and "design" not in document:
        return load_sensor(path)
    table = document.get("design")
    design = load_design(path)
    eps = "eps_r from [design]" if isinstance(table, dict) and "eps_r" in table else None
    return SensorSpec(
        design=design,
        name=str(table.get("name", path.stem)) if isinstance(table, dict) else path.stem,
        units=str(table.get("units", "um")) if isinstance(table, dict) else "um",
        eps_r_source=eps or PAPER_SPEC.eps_r_source,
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
    if table == "design" and "sensor" in document and "design" not in document:
        return load_sensor(path).design
    if table not in document or not isinstance(document[table], dict):
        raise DesignError(f"{path}: no [{table}] table")
    return design_from_mapping(document[table], source=f"{path} [{table}]")
