"""Run files (TOML) parsed into frozen dataclasses, validated key by key.

A run file names its data (``[data] dataset``), its sensor (``[sensor] file``, a
sensor file, or an inline ``[design]``: never both; neither is the paper's sensor),
its prior (``[prior] file``), its likelihood (:mod:`bayes_tactile.inference.likelihood`)
and its ``[sampler]`` settings (:class:`~bayes_tactile.inference.sampler.settings.SamplerSettings`,
which checks its own values); shipped names or paths relative to the file. Unknown
keys are refused with the file, the key and the allowed keys; no value is evaluated
as code. ``runs/paper-table1.toml`` is the example.
"""

from __future__ import annotations

import dataclasses
import re
from collections.abc import Iterable
from pathlib import Path
from typing import Any

from bayes_tactile.inference.likelihood import (
    DEFAULT_LIKELIHOOD,
    LikelihoodConfig,
    likelihood_from_mapping,
)
from bayes_tactile.inference.sampler.settings import SamplerSettings
from bayes_tactile.io.errors import ConfigError
from bayes_tactile.io.toml import check_keys, get_table, read_toml
from bayes_tactile.physics.design import (
    PAPER_SPEC,
    SensorDesign,
    SensorSpec,
    design_from_mapping,
    load_sensor,
)
from bayes_tactile.rundir.read import resolved_config_hash


@dataclasses.dataclass(frozen=True)
class RunConfig:
    """A resolved run configuration (paths absolute)."""

    name: str
    description: str
    dataset: str
    design: SensorDesign
    design_table: dict[str, Any]
    prior: str
    likelihood: LikelihoodConfig
    sampler: SamplerSettings
    source: str
    #: The sensor as stated (name, units, eps_r's source); the echo and reports use it.
    sensor: SensorSpec = PAPER_SPEC

    def to_dict(self) -> dict[str, Any]:
        """The resolved configuration as plain data (what ``config.json`` holds)."""
        return {
            "name": self.name,
            "description": self.description,
            "dataset": self.dataset,
            "design": self.design.to_dict(),
            "sensor": {"name": self.sensor.name, "eps_r_source": self.sensor.eps_r_source},
            "prior": self.prior,
            "likelihood": self.likelihood.to_dict(),
            "sampler": self.sampler.to_table(),
        }

    def config_hash(self) -> str:
        """SHA-256 of the resolved configuration, excluding cosmetic fields (:meth:`to_dict`)."""
        return resolved_config_hash(self.to_dict())


_TOP_KEYS = {"name", "description", "data", "sensor", "design", "prior", "likelihood", "sampler"}
# ASCII only and matched in full (``$`` alone would let a trailing newline through):
# the name becomes a directory, so it can hold no separator and cannot be '.' or '..'.
_NAME = re.compile(r"[A-Za-z0-9][A-Za-z0-9_.-]{0,99}")
#: Run files are short; refuse anything that cannot be one (protects memory).
MAX_BYTES = 1_000_000


def check_run_name(name: Any, source: str) -> str:
    """Return ``name`` if it can name a run directory (a child of the run file's folder)."""
    if not isinstance(name, str) or not _NAME.fullmatch(name):
        raise ConfigError(
            f"{source}: name = {name!r}: must be 1-100 characters of letters, digits, '_', '-', "
            "'.', starting with a letter or digit (it names the run directory)"
        )
    return name


def _resolve(value: str, base: Path, *, builtin: set[str], source: str, key: str) -> str:
    if not isinstance(value, str) or not value:
        raise ConfigError(f"{source}: {key} = {value!r}: must be a non-empty string")
    if value in builtin:
        return value
    if "\x00" in value:
        raise ConfigError(f"{source}: {key} = {value!r}: a path cannot hold a NUL character")
    return str((base / value).resolve())


def run_config_from_mapping(
    document: dict[str, Any], *, source: str, base: Path, overrides: dict[str, Any] | None = None
) -> RunConfig:
    """Validate a parsed run file (``base`` resolves relative paths)."""
    from bayes_tactile.data.csv_reader import BUILTIN_DATASETS
    from bayes_tactile.inference.priors.files import SHIPPED_PRIORS

    check_keys(document, _TOP_KEYS, source=source, error=ConfigError)
    name = check_run_name(document.get("name"), source)
    description = document.get("description", "")
    if not isinstance(description, str):
        raise ConfigError(f"{source}: description = {description!r}: must be a string")

    def table(key: str) -> dict[str, Any]:
        return get_table(document, key, source=source, error=ConfigError)

    def input_file(name: str, key: str, shipped: Iterable[str], kind: str) -> str:
        """``[name] key``: a shipped name or a path, resolved against ``base``."""
        entries = table(name)
        check_keys(entries, {key}, source=source, table=name, error=ConfigError)
        if key not in entries:
            raise ConfigError(
                f"{source}: [{name}] needs '{key}' "
                f"(a shipped name {sorted(shipped)} or a {kind} path)"
            )
        return _resolve(
            entries[key], base, builtin=set(shipped), source=source, key=f"{name}.{key}"
        )

    dataset = input_file("data", "dataset", BUILTIN_DATASETS, "CSV")
    sensor, design_table = _sensor(document, table, source=source, base=base)
    prior = input_file("prior", "file", SHIPPED_PRIORS, "TOML")

    likelihood_table = table("likelihood")
    likelihood = (
        likelihood_from_mapping(likelihood_table, source=source)
        if likelihood_table
        else DEFAULT_LIKELIHOOD
    )

    sampler_table = dict(table("sampler"))
    sampler_table.update(overrides or {})
    fields = {f.name for f in dataclasses.fields(SamplerSettings)}
    bad = sorted(set(sampler_table) - fields)
    if bad:
        raise ConfigError(f"{source}: unknown key(s) {bad} in [sampler]; allowed: {sorted(fields)}")
    try:
        sampler = SamplerSettings(**sampler_table)
    except ConfigError as err:
        raise ConfigError(f"{source}: {err}") from None

    return RunConfig(
        name=name,
        description=description,
        dataset=dataset,
        design=sensor.design,
        design_table=dict(design_table),
        prior=prior,
        likelihood=likelihood,
        sampler=sampler,
        source=source,
        sensor=sensor,
    )


def _sensor(document, table, *, source: str, base: Path) -> tuple[SensorSpec, dict[str, Any]]:
    """The run's sensor and its ``[design]`` table (a sensor file's values as written)."""
    sensor_table = table("sensor")
    design_table = table("design")
    if sensor_table and design_table:
        raise ConfigError(
            f"{source}: both [sensor] and [design]; state the sensor once: a sensor file "
            "([sensor] file = ...) or an inline [design] table"
        )
    if sensor_table:
        check_keys(
            sensor_table,
            {"file"},
            source=source,
            table="sensor",
            required=("file",),
            error=ConfigError,
        )
        path = Path(
            _resolve(sensor_table["file"], base, builtin=set(), source=source, key="sensor.file")
        )
        spec = load_sensor(path)
        raw = read_toml(path, what="sensor file")["sensor"]
        fields = ("units", *spec.design.to_dict())
        return spec, {key: raw[key] for key in fields}
    if design_table:
        where = f"{source} [design]"
        design = design_from_mapping(design_table, source=where)
        name = design_table.get("name", "inline [design]")
        units = design_table.get("units", "um")
        eps = "eps_r from [design]" if "eps_r" in design_table else PAPER_SPEC.eps_r_source
        spec = SensorSpec(
            design=design, name=str(name), units=units, eps_r_source=eps, source=where
        )
        return spec, design_table
    return PAPER_SPEC, {}


def load_run_config(path: str | Path, overrides: dict[str, Any] | None = None) -> RunConfig:
    """Read and validate a run file (a ConfigError names the file, the key and what is allowed)."""
    path = Path(path)
    document = read_toml(path, what="run file", max_bytes=MAX_BYTES, error=ConfigError)
    return run_config_from_mapping(
        document, source=str(path), base=path.resolve().parent, overrides=overrides
    )
