"""Prior files: the TOML parser that builds a :class:`~.joint.Prior`."""

from __future__ import annotations

import hashlib
import json
import math
import os
from collections.abc import Mapping
from pathlib import Path
from types import MappingProxyType
from typing import Any

from bayes_tactile.inference.priors.distributions import (
    DISTRIBUTIONS,
    Distribution,
    PriorError,
    affine,
)
from bayes_tactile.inference.priors.joint import Prior, PriorEntry
from bayes_tactile.inference.priors.registry import ALIASES, PARAMETERS, UNITS
from bayes_tactile.io.shipped import shipped_dir
from bayes_tactile.io.toml import check_keys, get_float, get_str, parse_toml, read_bounded

#: Folder of the shipped prior files (the repository's ``priors/``, package data).
PRIORS_DIR = shipped_dir("priors")
#: Names accepted by :func:`load_prior` in place of a path.
SHIPPED_PRIORS = ("weakly-informative", "pdms-literature", "paper-fe")
#: Prior files are short hand-written files; anything larger cannot be one.
MAX_BYTES = 1_000_000

_TOP_LEVEL = ("title", "description")
_TABLE_META = ("unit", "rationale", "source")


def _text(mapping: Mapping[str, Any], key: str, src: str, table: str | None = None) -> str:
    """An optional free-text key (rationale, source, title, description), ``""`` if absent."""
    if key not in mapping:
        return ""
    return get_str(mapping, key, source=src, table=table, error=PriorError)


def _number(body: Mapping[str, Any], key: str, src: str, table: str) -> float:
    try:
        return get_float(body, key, source=src, table=table, error=PriorError)
    except OverflowError:  # an integer too large for a float
        raise PriorError(f"{src}: {table}.{key} = {body[key]!r}: must be a finite number") from None


def _entry_from_table(
    src: str, table: str, body: Mapping[str, Any]
) -> tuple[PriorEntry, Distribution]:
    """Validate one ``[table]`` and build its distribution in SI units (for ``table``)."""
    if "unit" not in body:
        raise PriorError(f"{src}: [{table}] has no unit; add unit = one of {list(UNITS[table])}")
    unit = get_str(body, "unit", source=src, table=table, choices=UNITS[table], error=PriorError)
    factor_to_si = UNITS[table][unit]
    if "fixed" in body and "distribution" in body:
        raise PriorError(
            f"{src}: [{table}] has both fixed = ... and distribution = ...; give one of them"
        )
    if "fixed" in body:
        kind, keys = "fixed", {"value": "fixed"}
    elif "distribution" in body:
        kind = get_str(
            body, "distribution", source=src, table=table, choices=DISTRIBUTIONS, error=PriorError
        )
        keys = {k: k for k in (*DISTRIBUTIONS[kind].required, *DISTRIBUTIONS[kind].optional)}
    else:
        raise PriorError(
            f"{src}: [{table}] needs distribution = one of {list(DISTRIBUTIONS)}, or fixed = VALUE"
        )
    cls = DISTRIBUTIONS[kind]
    allowed = {*keys.values(), *_TABLE_META, *(("distribution",) if "fixed" not in body else ())}
    check_keys(body, allowed, source=src, table=table, error=PriorError)
    missing = [k for k in cls.required if keys[k] not in body]
    if missing:
        raise PriorError(
            f"{src}: [{table}] distribution {kind!r} needs {list(cls.required)}; missing: {missing}"
        )
    if cls.optional and not any(k in body for k in cls.optional):
        raise PriorError(
            f"{src}: [{table}] distribution {kind!r} needs at least one of "
            f"{list(cls.optional)} (an untruncated normal is distribution = 'normal')"
        )
    written: dict[str, float] = {}
    si: dict[str, float] = {}
    for param, key in keys.items():
        if key not in body:
            continue
        value = _number(body, key, src, table)
        scaled = value * factor_to_si if param in cls.scaled else value
        if not math.isfinite(scaled):
            raise PriorError(f"{src}: {table}.{key} = {value!r} {unit} overflows in SI units")
        written[param] = value
        si[param] = scaled
    try:
        dist = cls(**si)
    except PriorError as err:
        raise PriorError(f"{src}: [{table}] {err}") from None
    canonical, factor = ALIASES.get(table, (table, 1.0))
    entry = PriorEntry(
        name=canonical,
        table=table,
        distribution=kind,
        unit=unit,
        parameters_file=MappingProxyType(written),
        parameters_si=MappingProxyType(si),
        factor=factor,
        rationale=_text(body, "rationale", src, table),
        source=_text(body, "source", src, table),
    )
    return entry, dist


def _build(document: Mapping[str, Any], *, source: str, sha256: str) -> Prior:
    src = source
    if not isinstance(document, Mapping):
        raise PriorError(f"{src}: a prior must be a table of parameter tables")
    tables = [*PARAMETERS, *ALIASES]
    for key, value in document.items():
        if isinstance(value, Mapping) and key not in tables:
            raise PriorError(f"{src}: unknown parameter table [{key}]; allowed: {tables}")
    check_keys(document, [*_TOP_LEVEL, *tables], source=src, error=PriorError)
    metadata = {key: _text(document, key, src) for key in _TOP_LEVEL if key in document}
    for key in tables:
        if key in document and not isinstance(document[key], Mapping):
            raise PriorError(
                f"{src}: {key} = {document[key]!r}: {key} must be a table [{key}] with a "
                "distribution (or fixed = VALUE) and a unit"
            )
    for alias, (canonical, factor) in ALIASES.items():
        if alias in document and canonical in document:
            raise PriorError(
                f"{src}: both [{canonical}] and [{alias}] are given; give one "
                f"({canonical} = {factor:g} {alias}, eq. 15)"
            )
    entries: dict[str, PriorEntry] = {}
    parameters: dict[str, Distribution] = {}
    for table in tables:
        if table not in document:
            continue
        entry, dist = _entry_from_table(src, table, document[table])
        entries[entry.name] = entry
        parameters[entry.name] = affine(dist, entry.factor) if entry.factor != 1.0 else dist
    return Prior(
        source=src, parameters=parameters, metadata=metadata, entries=entries, sha256=sha256
    )


def prior_from_mapping(document: Mapping[str, Any], *, source: str = "<mapping>") -> Prior:
    """Build a prior from a parsed TOML document (a dict of tables)."""
    try:
        canonical = json.dumps(document, sort_keys=True, default=str).encode()
    except (TypeError, ValueError):
        canonical = repr(document).encode()
    return _build(document, source=source, sha256=hashlib.sha256(canonical).hexdigest())


def prior_from_toml(text: str, *, source: str = "<string>") -> Prior:
    """Build a prior from TOML text; ``sha256`` is that of the UTF-8 bytes."""
    document = parse_toml(text, source=source, error=PriorError)
    return _build(document, source=source, sha256=hashlib.sha256(text.encode()).hexdigest())


def load_prior(path_or_name: str | os.PathLike[str]) -> Prior:
    """Load a prior file, or a shipped prior by name."""
    if isinstance(path_or_name, str) and path_or_name in SHIPPED_PRIORS:
        path = PRIORS_DIR / f"{path_or_name}.toml"
    else:
        path = Path(path_or_name)
    try:
        raw = read_bounded(path, MAX_BYTES, what="prior file", error=PriorError)
    except PriorError as err:
        raise PriorError(
            f"{err} (a prior is a TOML file or one of the shipped priors "
            f"{list(SHIPPED_PRIORS)} in {PRIORS_DIR})"
        ) from None
    try:
        text = raw.decode("utf-8")
    except UnicodeDecodeError as err:
        raise PriorError(f"{path}: not UTF-8 text ({err})") from None
    document = parse_toml(text, source=str(path), error=PriorError)
    return _build(document, source=str(path), sha256=hashlib.sha256(raw).hexdigest())
