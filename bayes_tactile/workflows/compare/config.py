"""The comparison file (TOML, e.g. ``runs/compare-gaps.toml``) read and validated.

Every refusal is a :class:`~bayes_tactile.io.errors.ConfigError` naming the file, the
key, the value as written and what is allowed; the format is described in
:mod:`bayes_tactile.workflows.compare.core`. A length (in a design or a ``[sweep]``)
needs ``units``. A design changes the fields it names of the sensor of the run it
starts from (:class:`DesignChanges`): the calibration run (``transfer``), the design's
own run (``separate``), or the paper's sensor or a ``base`` sensor file (``joint``);
a ``base`` that names another sensor than the run's is refused, naming both.
"""

from __future__ import annotations

import dataclasses
from collections.abc import Callable
from pathlib import Path
from typing import Any

from bayes_tactile.inference.sampler.settings import SamplerSettings
from bayes_tactile.io.errors import ConfigError
from bayes_tactile.io.limits import CURVE_POINT_S, check_time
from bayes_tactile.io.toml import check_keys, get_float, get_int, get_str, get_table, read_toml
from bayes_tactile.physics.design import (
    PAPER_SPEC,
    DesignError,
    SensorDesign,
    SensorSpec,
    design_changes,
    design_from_mapping,
    load_sensor_spec,
)
from bayes_tactile.physics.units import capacitance_noise_problem
from bayes_tactile.workflows.compare.metrics import MetricSettings
from bayes_tactile.workflows.echo import geometry_line

MODES = ("transfer", "separate", "joint")
_TOP = set("name description mode calibration metrics designs sweep joint draws seed".split())
_JOINT_KEYS = {"prior", "pooling", "likelihood", "sampler"}
#: Keys of [metrics] read as numbers, in the file's units (capacitance_noise in fF).
_METRIC_FLOATS = ("low_force", "sensitivity_fraction", "force_at", "capacitance_noise")
#: Comparison files are short; refuse anything that cannot be one (protects memory).
MAX_BYTES = 1_000_000


def _is_number(value: Any) -> bool:
    return isinstance(value, int | float) and not isinstance(value, bool)


@dataclasses.dataclass(frozen=True)
class DesignChanges:
    """A design as a comparison or plan file states it: fields changed from a base sensor.

    ``table`` holds ``units`` and the SensorDesign fields as written; ``base`` is None
    (the sensor of the run the file starts from), ``"paper"`` or a resolved sensor
    file, which must be that run's sensor; ``source`` names the file and table.
    """

    table: dict[str, Any]
    base: str | None
    source: str

    def stated_base(self) -> SensorSpec | None:
        """The sensor ``base`` names (None without one)."""
        if self.base is None:
            return None
        if self.base == "paper":
            return PAPER_SPEC
        try:
            return load_sensor_spec(self.base)
        except DesignError as err:
            raise ConfigError(f"{self.source}: base: {err}") from None

    def on(self, sensor: SensorSpec | None) -> SensorDesign:
        """The design: these changes of ``sensor`` (the run's; None: no run, ``base``).

        ConfigError when ``base`` names another sensor than ``sensor`` (both named) or
        the design is not physical or plausible.
        """
        stated = self.stated_base()
        if sensor is None:
            sensor = stated or PAPER_SPEC
        elif stated is not None and stated.design != sensor.design:
            raise ConfigError(
                f"{self.source}: base = {self.base!r} ({stated.name}: "
                f"{geometry_line(stated.design)}, eps_r {stated.design.eps_r:.6g}) is not the "
                f"sensor of the run it starts from, {sensor.name} ({sensor.source}: "
                f"{geometry_line(sensor.design)}, eps_r {sensor.design.eps_r:.6g}); its "
                "posterior belongs to the run's sensor: drop base to derive the design from it"
            )
        try:
            return design_from_mapping(self.table, source=self.source, base=sensor.design)
        except ValueError as err:
            raise ConfigError(f"{err} (changing sensor {sensor.name})") from None


@dataclasses.dataclass(frozen=True)
class DesignSpec:
    """One design of a comparison: its label, changes, (mode-dependent) run or data.

    ``design`` is the geometry once the base sensor is known
    (:func:`~bayes_tactile.workflows.compare.compute.resolve_designs`), None before.
    """

    label: str
    changes: DesignChanges
    run: str | None = None
    data: str | None = None
    design: SensorDesign | None = None

    def resolved(self) -> SensorDesign:
        """:attr:`design`, which ``resolve_designs`` has set (ValueError before)."""
        if self.design is None:
            raise ValueError(f"design {self.label!r}: its base sensor is not resolved yet")
        return self.design


@dataclasses.dataclass(frozen=True)
class CompareConfig:
    """A validated comparison file (paths resolved against the file's folder)."""

    name: str
    description: str
    mode: str
    source: str
    calibration_run: str | None
    designs: tuple[DesignSpec, ...]
    metrics: MetricSettings
    sweep_field: str | None
    sweep_values: tuple[float, ...]
    sweep_units: str
    joint_prior: str | None
    joint_pooling: str
    joint_likelihood: dict[str, Any]
    joint_sampler: SamplerSettings | None
    draws: int
    seed: int
    #: The sensor the designs and the sweep change, once known (None before).
    base: SensorSpec | None = None


def load_compare_config(path: str | Path) -> CompareConfig:
    """Read and validate a comparison file.

    Raises
    ------
    ConfigError
        The file is missing or not TOML; unknown keys, a wrong mode, a non-physical
        design (field and reason named), a length without ``units``, or a run/data
        entry the mode needs but lacks.
    """
    path = Path(path)
    source = str(path)
    doc = read_toml(path, what="comparison file", max_bytes=MAX_BYTES, error=ConfigError)
    folder = path.resolve().parent
    check_keys(doc, _TOP, source=source, error=ConfigError)
    name = doc.get("name")
    if not isinstance(name, str) or not name or "/" in name or name.startswith("."):
        raise ConfigError(
            f"{source}: name = {name!r}: a plain name is needed (it names the output directory)"
        )
    mode = doc.get("mode", "transfer")
    if mode not in MODES:
        raise ConfigError(f"{source}: mode = {mode!r}; allowed: {list(MODES)}")
    description = doc.get("description", "")
    if not isinstance(description, str):
        raise ConfigError(f"{source}: description = {description!r}: must be a string")
    limit = _time_limit(doc, source)
    limit(0)
    sweep_field: str | None = None
    sweep_values: tuple[float, ...] = ()
    sweep_units = "m"
    if "sweep" in doc:
        sweep = get_table(doc, "sweep", source=source, error=ConfigError)
        if mode != "transfer":
            raise ConfigError(
                f"{source}: [sweep] needs mode 'transfer': swept designs have no data of their own"
            )
        sweep_field, sweep_values, sweep_units = read_sweep(sweep, source, limit=limit)
    joint = get_table(doc, "joint", source=source, error=ConfigError)
    if mode == "joint":
        check_keys(joint, _JOINT_KEYS, source=source, table="joint", error=ConfigError)
    calibration_run = _calibration_run(doc, mode, source, folder)
    designs = _designs(doc, mode, source, folder)
    metrics = _metrics(doc, source)

    def joint_str(key: str, default: str, choices: tuple[str, ...] | None = None) -> str:
        return get_str(
            joint,
            key,
            source=source,
            table="joint",
            default=default,
            choices=choices,
            error=ConfigError,
        )

    return CompareConfig(
        name=name,
        description=description,
        mode=mode,
        source=source,
        calibration_run=calibration_run,
        designs=designs,
        metrics=metrics,
        sweep_field=sweep_field,
        sweep_values=sweep_values,
        sweep_units=sweep_units,
        joint_prior=joint_str("prior", "weakly-informative") if mode == "joint" else None,
        joint_pooling=joint_str("pooling", "none", ("none", "partial")),
        joint_likelihood=dict(get_table(joint, "likelihood", source=source, error=ConfigError)),
        joint_sampler=_joint_sampler(joint, source) if mode == "joint" else None,
        draws=get_int(doc, "draws", source=source, default=4000, minimum=100, error=ConfigError),
        seed=get_int(doc, "seed", source=source, default=2018, minimum=0, error=ConfigError),
    )


def _time_limit(doc: dict[str, Any], source: str) -> Callable[[int], None]:
    """The bound on the designs and swept values (each evaluates every draw and point).

    Read from the values as written (a bad one is refused by its own check later).
    """

    def raw_int(value: Any, default: int) -> int:
        return value if isinstance(value, int) and _is_number(value) and value > 0 else default

    draws = raw_int(doc.get("draws"), 4000)
    metrics = doc.get("metrics")
    U_points = raw_int(
        metrics.get("U_points") if isinstance(metrics, dict) else None, MetricSettings.U_points
    )
    designs = doc.get("designs")
    count = len(designs) if isinstance(designs, list) else 0

    def limit(swept: int) -> None:
        check_time(
            f"{source}: designs and [sweep] values",
            count + swept,
            seconds_each=draws * U_points * CURVE_POINT_S,
            what=f"designs of {draws} draws x {U_points} curve points",
            low=2,
            error=ConfigError,
        )

    return limit


def _path(value: Any, base: Path, source: str, key: str) -> str | None:
    """``value`` resolved against ``base`` (``paper-table1`` is the shipped data set)."""
    if value is None:
        return None
    if not isinstance(value, str) or not value or "\x00" in value:
        raise ConfigError(f"{source}: {key} = {value!r}: must be a path (a non-empty string)")
    return value if value == "paper-table1" else str((base / value).resolve())


def _metrics(doc: dict[str, Any], source: str) -> MetricSettings:
    table = get_table(doc, "metrics", source=source, error=ConfigError)
    allowed = {f.name for f in dataclasses.fields(MetricSettings)}
    check_keys(table, allowed, source=source, table="metrics", error=ConfigError)
    values: dict[str, Any] = {
        key: get_float(table, key, source=source, table="metrics", error=ConfigError)
        for key in _METRIC_FLOATS
        if key in table
    }
    if "capacitance_noise" in values:
        problem = capacitance_noise_problem(values["capacitance_noise"])
        if problem:
            raise ConfigError(
                f"{source}: metrics.capacitance_noise = {table['capacitance_noise']!r} fF: "
                + problem
            )
        values["capacitance_noise"] *= 1e-15  # fF -> F
    if "U_points" in table:
        values["U_points"] = get_int(
            table, "U_points", source=source, table="metrics", minimum=50, error=ConfigError
        )
    if "force_range" in table:
        pair = table["force_range"]
        if not (isinstance(pair, list) and len(pair) == 2 and all(map(_is_number, pair))):
            raise ConfigError(
                f"{source}: metrics.force_range = {pair!r}: must be two forces [F_a, F_b] in N"
            )
        values["force_range"] = (float(pair[0]), float(pair[1]))
    try:
        return MetricSettings(**values)
    except ValueError as err:
        raise ConfigError(f"{source}: {err}") from None


def read_designs(
    tables: Any,
    source: str,
    *,
    folder: Path,
    where: str = "designs",
    extra: frozenset[str] = frozenset(),
) -> list[tuple[str, DesignChanges, dict[str, Any]]]:
    """Labelled designs of an array of tables (``[[designs]]``), as changes of a base.

    ``where`` is the key as written (``designs``, ``designs.list``), ``folder`` the
    file's folder (for a ``base`` sensor file), ``extra`` the keys of a table that are
    not design fields besides ``label``. Returns ``(label, changes, extras)`` per table
    (``label`` defaults to ``"design i"``); keys, types and units are checked here,
    each design once its base sensor is known (:meth:`DesignChanges.on`).

    Raises
    ------
    ConfigError
        No tables, a table that is not one, a label used twice, a ``base`` that is
        not a string, or a key, type or unit that
        :func:`~bayes_tactile.physics.design.design_from_mapping` refuses.
    """
    if not isinstance(tables, list) or not tables:
        raise ConfigError(f"{source}: needs at least one [[{where}]] table")
    out: list[tuple[str, DesignChanges, dict[str, Any]]] = []
    for i, table in enumerate(tables):
        at = f"{where}[{i}]"
        if not isinstance(table, dict):
            raise ConfigError(f"{source}: {at} must be a table")
        label = get_str(table, "label", source=source, table=at, default=f"design {i + 1}")
        if any(seen == label for seen, _, _ in out):
            raise ConfigError(f"{source}: {at}.label = {label!r} is used twice")
        geometry = {k: v for k, v in table.items() if k not in extra | {"label", "base"}}
        base = table.get("base")
        if base is not None:
            if not isinstance(base, str) or not base or "\x00" in base:
                raise ConfigError(
                    f"{source}: {at}.base = {base!r}: allowed: 'paper' or a sensor file"
                )
            base = base if base == "paper" else str((folder / base).resolve())
        _check_changes(geometry, f"{source} {at}")
        changes = DesignChanges(geometry, base, f"{source} {at}")
        out.append((label, changes, {k: v for k, v in table.items() if k in extra}))
    return out


def _check_changes(table: dict[str, Any], source: str) -> None:
    """Keys, types and units of a design's changes (the design once its base is known)."""
    try:
        design_changes(table, source=source)
    except ValueError as err:
        raise ConfigError(str(err)) from None


def _designs(doc: dict[str, Any], mode: str, source: str, base: Path) -> tuple[DesignSpec, ...]:
    designs: list[DesignSpec] = []
    read = read_designs(
        doc.get("designs", []), source, folder=base, extra=frozenset({"run", "data"})
    )
    for i, (label, changes, extras) in enumerate(read):
        where = f"designs[{i}]"
        run = _path(extras.get("run"), base, source, f"{where}.run")
        data = _path(extras.get("data"), base, source, f"{where}.data")
        if mode == "separate" and not run:
            raise ConfigError(
                f"{source}: {where} ({label!r}): mode 'separate' needs 'run', "
                "this design's calibrated run directory"
            )
        if mode == "joint" and not data:
            raise ConfigError(
                f"{source}: {where} ({label!r}): mode 'joint' needs 'data', this design's dataset"
            )
        designs.append(DesignSpec(label, changes, run, data))
    if mode == "joint" and len(designs) < 2:
        raise ConfigError(
            f"{source}: mode 'joint' needs at least two [[designs]] (C1, C2 are shared "
            f"between them), got {len(designs)}"
        )
    return tuple(designs)


def _calibration_run(doc: dict[str, Any], mode: str, source: str, base: Path) -> str | None:
    calibration = get_table(doc, "calibration", source=source, error=ConfigError)
    check_keys(calibration, {"run"}, source=source, table="calibration", error=ConfigError)
    if mode != "transfer":
        return None
    if "run" not in calibration:
        raise ConfigError(
            f"{source}: mode 'transfer' needs [calibration] run = <calibrated run directory>"
        )
    _path(calibration["run"], base, source, "calibration.run")  # type and NUL checks
    return str((base / calibration["run"]).resolve())


def read_sweep(
    sweep: dict[str, Any],
    source: str,
    *,
    where: str = "sweep",
    limit: Callable[[int], None] | None = None,
) -> tuple[str, tuple[float, ...], str]:
    """``(field, values, units)`` of a sweep table (``field``, ``values``, ``units``).

    ``units`` is ``"1"`` for ``eps_r`` and required for a length. ``limit(number of
    values)``, a bound that raises, runs before the values are checked as designs.

    Raises
    ------
    ConfigError
        Unknown key or field, fewer than two values, a length without units, or a
        unit not allowed, naming ``source`` and ``where``.
    """
    check_keys(sweep, {"field", "values", "units"}, source=source, table=where, error=ConfigError)
    fields = list(SensorDesign.__dataclass_fields__)
    field = sweep.get("field")
    if field not in fields:
        raise ConfigError(f"{source}: {where}.field = {field!r}; allowed: {fields}")
    raw = sweep.get("values", [])
    if not isinstance(raw, list) or not all(map(_is_number, raw)):
        raise ConfigError(f"{source}: {where}.values = {raw!r}: must be a list of numbers")
    values = tuple(float(v) for v in raw)
    if len(values) < 2:
        raise ConfigError(f"{source}: {where}.values needs at least two values")
    if limit is not None:
        limit(len(values))
    units = "1"
    if "units" in sweep:
        units = get_str(sweep, "units", source=source, table=where, error=ConfigError)
    elif field != "eps_r":
        raise ConfigError(
            f"{source}: {where}.units is missing; state the unit of {where}.values ({field}): "
            'units = "um" (or "mm", "m"); nothing is assumed'
        )
    units = "1" if field == "eps_r" else units
    for v in values:
        _check_changes(sweep_changes(field, v, units, source="").table, f"{source} [{where}]")
    return field, values, units


def sweep_label(field: str, value: float, units: str) -> str:
    """How a swept design is labelled in tables and pages: ``"D_e = 50 um"``."""
    return f"{field} = {value:g}" + ("" if units == "1" else f" {units}")


def sweep_changes(field: str, value: float, units: str, *, source: str) -> DesignChanges:
    """The swept design ``field = value`` as changes of the run's sensor."""
    table = {field: value} if field == "eps_r" else {"units": units, field: value}
    return DesignChanges(table, None, source)


def sweep_design(
    field: str, value: float, units: str, *, source: str, base: SensorSpec | None
) -> SensorDesign:
    """The design ``base`` with ``field`` set to ``value`` (ConfigError if not physical)."""
    return sweep_changes(field, value, units, source=source).on(base)


def _joint_sampler(joint: dict[str, Any], source: str) -> SamplerSettings:
    table = get_table(joint, "sampler", source=source, error=ConfigError)
    fields = {f.name for f in dataclasses.fields(SamplerSettings)}
    check_keys(table, fields, source=source, table="joint.sampler", error=ConfigError)
    try:
        return SamplerSettings(**table)
    except (ValueError, TypeError) as err:
        raise ConfigError(f"{source}: [joint.sampler]: {err}") from None
