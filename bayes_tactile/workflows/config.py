"""Run files (TOML) parsed into frozen dataclasses, validated key by key.

A run file::

    name = "paper-table1"
    description = "..."
    [data]
    dataset = "paper-table1"         # a shipped name or a CSV path (relative to this file)
    [design]                          # optional: fields of SensorDesign changed from the paper's
    units = "um"
    [prior]
    file = "weakly-informative"       # a shipped name or a TOML path (relative to this file)
    [likelihood.F]                    # see bayes_tactile.inference.likelihood
    family = "student_t"
    nu = 4
    [sampler]
    ensembles = 4
    walkers = 32
    seed = 1430

Unknown keys are refused with the file, the key and the allowed keys. No value is
ever evaluated as code. The ``[sampler]`` table becomes
:class:`~bayes_tactile.inference.sampler.settings.SamplerSettings` (re-exported here),
which checks its own values; :class:`~bayes_tactile.io.errors.ConfigError` is
re-exported too.
"""

from __future__ import annotations

import dataclasses
import hashlib
import json
import re
import tomllib
from pathlib import Path
from typing import Any

from bayes_tactile.inference.likelihood import (
    DEFAULT_LIKELIHOOD,
    LikelihoodConfig,
    likelihood_from_mapping,
)
from bayes_tactile.inference.sampler.settings import SamplerSettings
from bayes_tactile.io.errors import ConfigError
from bayes_tactile.physics.design import PAPER, SensorDesign, design_from_mapping

__all__ = [
    "ConfigError",
    "SamplerSettings",
    "RunConfig",
    "load_run_config",
    "run_config_from_mapping",
    "check_run_name",
]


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

    def to_dict(self) -> dict[str, Any]:
        """The resolved configuration as plain data (what ``config.json`` holds)."""
        return {
            "name": self.name,
            "description": self.description,
            "dataset": self.dataset,
            "design": self.design.to_dict(),
            "prior": self.prior,
            "likelihood": self.likelihood.to_dict(),
            "sampler": dataclasses.asdict(self.sampler),
        }

    def config_hash(self) -> str:
        """SHA-256 of the resolved configuration, excluding cosmetic fields."""
        data = self.to_dict()
        data.pop("description")
        data["sampler"].pop("progress")
        return hashlib.sha256(json.dumps(data, sort_keys=True).encode()).hexdigest()


_TOP_KEYS = {"name", "description", "data", "design", "prior", "likelihood", "sampler"}
# ASCII only and matched in full (``$`` alone would let a trailing newline through):
# the name becomes a directory, so it can hold no separator and cannot be '.' or '..'.
_NAME = re.compile(r"[A-Za-z0-9][A-Za-z0-9_.-]{0,99}")
#: Run files are short; refuse anything that cannot be one (protects memory).
MAX_BYTES = 1_000_000


def check_run_name(name: Any, source: str) -> str:
    """Return ``name`` if it can name a run directory, else raise.

    A run name is 1-100 ASCII letters, digits, ``_``, ``-`` and ``.``, starting with
    a letter or digit: no ``/``, no ``..``, no absolute path, so the run directory
    is always a child of the run file's folder.

    Raises
    ------
    ConfigError
        Naming ``source`` and what is allowed.
    """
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
    """Validate a parsed run file (``base`` resolves relative paths).

    Raises
    ------
    ConfigError
        Unknown or ill-typed keys, naming ``source``.
    """
    from bayes_tactile.data.dataset import BUILTIN_DATASETS
    from bayes_tactile.inference.priors import SHIPPED_PRIORS

    unknown = sorted(set(document) - _TOP_KEYS)
    if unknown:
        raise ConfigError(f"{source}: unknown key(s) {unknown}; allowed: {sorted(_TOP_KEYS)}")
    name = check_run_name(document.get("name"), source)
    description = document.get("description", "")
    if not isinstance(description, str):
        raise ConfigError(f"{source}: description must be a string")

    def table(key: str) -> dict[str, Any]:
        value = document.get(key, {})
        if not isinstance(value, dict):
            raise ConfigError(f"{source}: [{key}] must be a table")
        return value

    data = table("data")
    bad = sorted(set(data) - {"dataset"})
    if bad:
        raise ConfigError(f"{source}: unknown key(s) {bad} in [data]; allowed: ['dataset']")
    if "dataset" not in data:
        raise ConfigError(
            f"{source}: [data] needs 'dataset' "
            f"(a shipped name {sorted(BUILTIN_DATASETS)} or a CSV path)"
        )
    dataset = _resolve(
        data["dataset"], base, builtin=set(BUILTIN_DATASETS), source=source, key="data.dataset"
    )

    design_table = table("design")
    design = (
        design_from_mapping(design_table, source=f"{source} [design]") if design_table else PAPER
    )

    prior_table = table("prior")
    bad = sorted(set(prior_table) - {"file"})
    if bad:
        raise ConfigError(f"{source}: unknown key(s) {bad} in [prior]; allowed: ['file']")
    if "file" not in prior_table:
        raise ConfigError(
            f"{source}: [prior] needs 'file' "
            f"(a shipped name {sorted(SHIPPED_PRIORS)} or a TOML path)"
        )
    prior = _resolve(
        prior_table["file"], base, builtin=set(SHIPPED_PRIORS), source=source, key="prior.file"
    )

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
        design=design,
        design_table=dict(design_table),
        prior=prior,
        likelihood=likelihood,
        sampler=sampler,
        source=source,
    )


def load_run_config(path: str | Path, overrides: dict[str, Any] | None = None) -> RunConfig:
    """Read and validate a run file.

    Raises
    ------
    ConfigError
        Missing file, invalid TOML, or any invalid key (file, key and allowed values named).
    """
    path = Path(path)
    try:
        if path.is_dir():
            raise ConfigError(f"{path}: is a directory; give a run file (TOML)")
        size = path.stat().st_size
        if size > MAX_BYTES:
            raise ConfigError(f"{path}: file is {size} bytes; run files are limited to {MAX_BYTES}")
        text = path.read_bytes().decode("utf-8")
    except FileNotFoundError:
        raise ConfigError(f"{path}: run file not found") from None
    except UnicodeDecodeError as err:
        raise ConfigError(f"{path}: not UTF-8 text ({err})") from None
    except (OSError, ValueError) as err:
        if isinstance(err, ConfigError):
            raise
        # OSError: permissions, a name too long; ValueError: a NUL in the path.
        reason = err.strerror if isinstance(err, OSError) and err.strerror else str(err)
        raise ConfigError(f"{path!s}: cannot read run file ({reason})") from None
    try:
        document = tomllib.loads(text)
    except tomllib.TOMLDecodeError as err:
        raise ConfigError(f"{path}: invalid TOML: {err}") from None
    return run_config_from_mapping(
        document, source=str(path), base=path.resolve().parent, overrides=overrides
    )
