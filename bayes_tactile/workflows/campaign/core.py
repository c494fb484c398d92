"""Campaigns: a grid of ordinary calibration runs, in parallel, resumable, compared.

A campaign file (TOML, see ``runs/campaign-priors.toml``) declares a grid::

    name = "campaign-priors"
    description = "..."
    base = "paper-table1.toml"           # optional: a run file giving every default
    datasets = ["paper-table1"]          # shipped names or CSV paths
    priors = ["weakly-informative", "pdms-literature", "paper-fe"]
    seeds = [1430]

    [designs.paper]                      # label -> a run file's [design] table
    [likelihoods.student_t]              # label -> a run file's [likelihood] table
    F = { family = "student_t", nu = 4 }
    [likelihoods.normal]
    F = { family = "normal" }
    [sampler]                            # overrides of the base's [sampler], every member
    progress = false

Members are the product datasets x designs x priors x likelihoods x seeds, in that
order. Left out, ``datasets``, ``priors`` and ``seeds`` take the base run file's
value, ``designs`` and ``likelihoods`` its table (label ``"base"``; without a base
the paper's sensor, label ``"paper"``, and the default likelihood, ``"default"``).
Relative paths are relative to the file that names them. Every member is built as a
:class:`~bayes_tactile.workflows.config.RunConfig` and validated before anything runs.

Each member is an ordinary run: its directory holds the files of ``bayes-tactile
run`` (``chain.h5``, ``posterior.nc``, ``summary.json``, ``config.json``,
``config.toml``), the generated run file ``run.toml`` (``bayes-tactile run run.toml
--out .`` repeats the member) and ``member.json``, one entry per attempt (time,
wall time, status, host, message). The directory is
``<out>/members/<name>-<key>``, where ``key`` hashes the resolved configuration, the
SHA-256 of the data and prior files and the package version, so a changed input
never reuses a stale result. Running the campaign again skips members whose
``summary.json`` carries the same hashes, resumes interrupted ones from their
checkpoint and retries failed ones. A member that fails is recorded with its error
and the others carry on.

Outputs in ``<out>``: ``campaign.csv`` (one row per member: settings, status, wall
time, posterior quantiles, R-hat, ESS, elpd-LOO), ``campaign.json`` (the state of
every member), and ``report/index.html`` with a forest plot of each parameter
across members, a LOO comparison of the likelihood choices for members that share
their data, and the prior sensitivity of every posterior median.

elpd-LOO: the unit left out is one displacement. The observables measured there
(force and capacitance) are left out together, so the pointwise log-likelihood of a
draw is the sum of the observables' pointwise values,
``log p(F_i | theta) + log p(dC_i | theta)``, and PSIS-LOO (:func:`arviz.loo`) runs
on that sum.
"""

from __future__ import annotations

import argparse
import dataclasses
import datetime as _dt
import hashlib
import json
import math
import os
import re
import socket
import sys
import time
import tomllib
import traceback
import warnings
from collections.abc import Callable, Iterable, Mapping, Sequence
from importlib import resources
from pathlib import Path
from typing import Any

import numpy as np

from bayes_tactile import __version__
from bayes_tactile.io.files import (
    atomic_write_bytes,
    atomic_write_json,
    atomic_write_text,
    directory_lock,
    safe_child,
)
from bayes_tactile.workflows.campaign.executors import Executor, make_executor
from bayes_tactile.workflows.config import (
    ConfigError,
    RunConfig,
    SamplerSettings,
    run_config_from_mapping,
)

__all__ = [
    "Campaign",
    "Member",
    "MemberTask",
    "load_campaign",
    "campaign_from_mapping",
    "input_sha256",
    "member_key",
    "finished_summary",
    "execute_member",
    "run_members",
    "run_campaign",
    "CampaignResult",
    "member_status",
    "campaign_table",
    "member_loo",
    "compare_likelihoods",
    "prior_sensitivity",
    "write_campaign_report",
    "toml_dumps",
    "read_run_document",
    "build_member",
    "add_executor_arguments",
    "register",
    "FINISHED",
]

#: Statuses of a member whose run directory holds a final result.
FINISHED = ("converged", "not_converged")
_TOP_KEYS = {
    "name",
    "description",
    "base",
    "datasets",
    "designs",
    "priors",
    "likelihoods",
    "seeds",
    "sampler",
}
_LABEL = re.compile(r"^[A-Za-z0-9][A-Za-z0-9_-]{0,39}$")
_NAME_CHARS = re.compile(r"[^A-Za-z0-9_.-]+")
#: Parameters in the order tables and figures show them (others follow).
_ORDER = (
    "mu0",
    "C1",
    "C2",
    "C10",
    "C01",
    "q",
    "q_eps_r",
    "gamma",
    "sigma_F",
    "sigma_F_rel",
    "nu_F",
    "sigma_dC",
    "sigma_dC_rel",
    "nu_dC",
)


# --------------------------------------------------------------------------------------
# A minimal TOML writer (tomllib reads only); checked by reading the text back.
# --------------------------------------------------------------------------------------


def _toml_key(key: str) -> str:
    return key if re.fullmatch(r"[A-Za-z0-9_-]+", key) else json.dumps(key)


def _toml_value(value: Any) -> str:
    if isinstance(value, bool):
        return "true" if value else "false"
    if isinstance(value, int):
        return str(value)
    if isinstance(value, float):
        if math.isnan(value):
            return "nan"
        if math.isinf(value):
            return "inf" if value > 0 else "-inf"
        text = repr(value)
        return text if any(c in text for c in ".eE") else text + ".0"
    if isinstance(value, str):
        return json.dumps(value, ensure_ascii=False)  # a JSON string is a TOML basic string
    if isinstance(value, (list, tuple)):
        return "[" + ", ".join(_toml_value(v) for v in value) + "]"
    if isinstance(value, Mapping):
        return (
            "{ " + ", ".join(f"{_toml_key(k)} = {_toml_value(v)}" for k, v in value.items()) + " }"
        )
    raise TypeError(f"cannot write {type(value).__name__} {value!r} as TOML")


def toml_dumps(document: Mapping[str, Any]) -> str:
    """Write a document of tables, strings, numbers, booleans and lists as TOML.

    Raises
    ------
    TypeError
        A value TOML cannot hold.
    ValueError
        The text does not read back as ``document`` (a bug here, never silent).
    """
    lines: list[str] = []

    def emit(table: Mapping[str, Any], prefix: tuple[str, ...]) -> None:
        scalars = {k: v for k, v in table.items() if not isinstance(v, Mapping)}
        tables = {k: v for k, v in table.items() if isinstance(v, Mapping)}
        if prefix and (scalars or not tables):
            lines.append("[" + ".".join(_toml_key(p) for p in prefix) + "]")
        lines.extend(f"{_toml_key(k)} = {_toml_value(v)}" for k, v in scalars.items())
        for key, sub in tables.items():
            if lines and lines[-1] != "":
                lines.append("")
            emit(sub, (*prefix, key))

    emit(document, ())
    text = "\n".join(lines) + "\n"
    if tomllib.loads(text) != _plain(document):
        raise ValueError("TOML writer: the text does not read back as the document")
    return text


def _plain(value: Any) -> Any:
    if isinstance(value, Mapping):
        return {k: _plain(v) for k, v in value.items()}
    if isinstance(value, tuple):
        return [_plain(v) for v in value]
    return value


# --------------------------------------------------------------------------------------
# Members and their identity
# --------------------------------------------------------------------------------------


def input_sha256(kind: str, value: str) -> str | None:
    """SHA-256 of the bytes of a dataset or prior file, as the loaders compute it.

    Parameters
    ----------
    kind : {"data", "prior"}
    value : str
        A shipped name or an absolute path (as in a resolved :class:`RunConfig`).

    Returns
    -------
    str or None
        None when the file cannot be read (the run itself then reports why).
    """
    from bayes_tactile.data.dataset import BUILTIN_DATASETS
    from bayes_tactile.inference.priors import PRIORS_DIR, SHIPPED_PRIORS

    try:
        if kind == "data" and value in BUILTIN_DATASETS:
            raw = (
                resources.files("bayes_tactile.data.datasets")
                .joinpath(BUILTIN_DATASETS[value])
                .read_bytes()
            )
        elif kind == "prior" and value in SHIPPED_PRIORS:
            raw = (PRIORS_DIR / f"{value}.toml").read_bytes()
        else:
            raw = Path(value).read_bytes()
    except OSError:
        return None
    return hashlib.sha256(raw).hexdigest()


def member_key(config: RunConfig, data_sha256: str | None, prior_sha256: str | None) -> str:
    """Identity of a member: SHA-256 of the resolved configuration, the inputs and the version."""
    text = json.dumps(
        {
            "config": config.config_hash(),
            "data": data_sha256,
            "prior": prior_sha256,
            "version": __version__,
        },
        sort_keys=True,
    )
    return hashlib.sha256(text.encode()).hexdigest()


@dataclasses.dataclass(frozen=True)
class Member:
    """One run of a campaign (or one replicate of a simulation-based calibration).

    Attributes
    ----------
    name : str
        The run's name (also the row label).
    config : RunConfig
        The resolved run; ``config.source`` is ``directory / "run.toml"``.
    directory : Path
        The run directory.
    key : str
        :func:`member_key` of the run: a finished result is reused only when it matches.
    data_sha256, prior_sha256 : str or None
        Hashes of the input files (None: unreadable; the run reports the error).
    settings : dict
        Labels of the grid point (``dataset``, ``design``, ``prior``, ``likelihood``,
        ``seed``, ...), the table's first columns.
    run_file : str
        Text of ``run.toml``.
    files : tuple of (str, bytes)
        Extra files written into the directory before the run (a simulated dataset).
    """

    name: str
    config: RunConfig
    directory: Path
    key: str
    data_sha256: str | None
    prior_sha256: str | None
    settings: Mapping[str, Any]
    run_file: str
    files: tuple[tuple[str, bytes], ...] = ()


def build_member(
    document: Mapping[str, Any],
    *,
    root: Path,
    settings: Mapping[str, Any],
    source: str,
    base: Path,
    directory_name: Callable[[RunConfig, str], str] | None = None,
    files: tuple[tuple[str, bytes], ...] = (),
    data_sha256: str | None = None,
) -> Member:
    """Validate a run document and place it in ``root``.

    Parameters
    ----------
    document : mapping
        A run file's content (``name``, ``data``, ``prior``, ...).
    root : Path
        Folder of the member directories.
    settings : mapping
        Table columns of this member.
    source : str
        Where the document came from, for error messages.
    base : Path
        Folder relative paths in ``document`` are relative to.
    directory_name : callable, optional
        ``(config, key) -> name`` of the directory; default ``"<name>-<key[:12]>"``.
    files : tuple of (str, bytes)
        Written into the directory before the run.
    data_sha256 : str, optional
        Hash of the data when they are among ``files`` (otherwise read from the file).

    Raises
    ------
    ConfigError
        An invalid document (``source`` named), or a directory name that would leave ``root``.
    """
    config = run_config_from_mapping(dict(document), source=source, base=base)
    data_sha = data_sha256 if data_sha256 is not None else input_sha256("data", config.dataset)
    prior_sha = input_sha256("prior", config.prior)
    key = member_key(config, data_sha, prior_sha)
    name = directory_name(config, key) if directory_name else f"{config.name}-{key[:12]}"
    try:
        directory = safe_child(root, name)
    except ValueError as err:
        raise ConfigError(f"{source}: {err}") from None
    run_document = _run_document(config)
    config = dataclasses.replace(config, source=str(directory / "run.toml"))
    return Member(
        name=config.name,
        config=config,
        directory=directory,
        key=key,
        data_sha256=data_sha,
        prior_sha256=prior_sha,
        settings=dict(settings),
        run_file=toml_dumps(run_document),
        files=files,
    )


def _run_document(config: RunConfig) -> dict[str, Any]:
    """Return the resolved run as a run file (absolute paths), for ``run.toml``."""
    document: dict[str, Any] = {"name": config.name}
    if config.description:
        document["description"] = config.description
    document["data"] = {"dataset": config.dataset}
    if config.design_table:
        document["design"] = dict(config.design_table)
    document["prior"] = {"file": config.prior}
    document["likelihood"] = _likelihood_table(config)
    document["sampler"] = dataclasses.asdict(config.sampler)
    return document


def _likelihood_table(config: RunConfig) -> dict[str, Any]:
    table: dict[str, Any] = {"observables": list(config.likelihood.names())}
    for obs in config.likelihood.observables:
        entry: dict[str, Any] = {"family": obs.family, "noise": obs.noise}
        if obs.sigma is None:
            entry["sigma"] = "sampled"
        else:
            entry["sigma"] = obs.sigma
            # SI values: newtons, farads, or a fraction for proportional noise.
            entry["sigma_unit"] = (
                "1" if obs.noise == "proportional" else ("N" if obs.observable == "F" else "F")
            )
        if obs.family == "student_t":
            entry["nu"] = "sampled" if obs.nu_sampled else obs.nu
        table[obs.observable] = entry
    return table


def finished_summary(member: Member) -> dict[str, Any] | None:
    """Return the member's ``summary.json`` if it is a finished result of exactly this member."""
    path = member.directory / "summary.json"
    try:
        summary = json.loads(path.read_text(encoding="utf-8"))
    except (OSError, ValueError):
        return None
    matches = (
        summary.get("config_hash") == member.config.config_hash()
        and summary.get("data_sha256") == member.data_sha256
        and summary.get("prior_sha256") == member.prior_sha256
        and summary.get("versions", {}).get("bayes_tactile") == __version__
    )
    return summary if matches else None


# --------------------------------------------------------------------------------------
# Campaign files
# --------------------------------------------------------------------------------------


@dataclasses.dataclass(frozen=True)
class Campaign:
    """A parsed campaign: its members and where its outputs go.

    Attributes
    ----------
    name, description, source : str
    out : Path
        Output folder (members under ``out / "members"``).
    members : tuple of Member
    axes : dict of str to list
        The labels of every grid axis in file order (``prior``, ``likelihood``, ...);
        the first prior is the reference of the sensitivity table.
    """

    name: str
    description: str
    source: str
    out: Path
    members: tuple[Member, ...]
    axes: Mapping[str, list[Any]]


def _string_list(document: Mapping[str, Any], key: str, source: str) -> list[str] | None:
    if key not in document:
        return None
    value = document[key]
    if not isinstance(value, list) or not value or not all(isinstance(v, str) and v for v in value):
        raise ConfigError(f"{source}: {key} = {value!r}: must be a non-empty list of strings")
    if len(set(value)) != len(value):
        raise ConfigError(f"{source}: {key} = {value!r} repeats an entry")
    return value


def _labelled_tables(document: Mapping[str, Any], key: str, source: str) -> dict[str, dict] | None:
    if key not in document:
        return None
    value = document[key]
    if not isinstance(value, Mapping) or not value:
        raise ConfigError(f"{source}: [{key}] must hold at least one [{key}.LABEL] table")
    for label, table in value.items():
        if not _LABEL.match(label):
            raise ConfigError(
                f"{source}: [{key}.{label}]: a label is 1-40 letters, digits, '_' or '-', "
                "starting with a letter or digit"
            )
        if not isinstance(table, Mapping):
            raise ConfigError(f"{source}: {key}.{label} must be a table")
    return {label: dict(table) for label, table in value.items()}


def read_run_document(path: str | Path, *, source: str = "") -> tuple[dict[str, Any], Path]:
    """Parse a run file as plain data; return it and its folder (for relative paths).

    Raises
    ------
    ConfigError
        Missing or unreadable file, invalid TOML (``source`` named).
    """
    path = Path(path).resolve()
    where = f"{source}: " if source else ""
    try:
        document = tomllib.loads(path.read_text(encoding="utf-8"))
    except FileNotFoundError:
        raise ConfigError(f"{where}run file {path} not found") from None
    except (OSError, UnicodeDecodeError, tomllib.TOMLDecodeError) as err:
        raise ConfigError(f"{where}run file {path}: {err}") from None
    return document, path.parent


def _resolve_input(value: str, base: Path, builtin: Iterable[str]) -> str:
    return value if value in builtin else str((base / value).resolve())


def _input_label(value: str) -> str:
    return Path(value).stem if ("/" in value or value.endswith((".csv", ".toml"))) else value


def _member_name(parts: Sequence[str]) -> str:
    name = _NAME_CHARS.sub("-", ".".join(parts)).strip("-.") or "member"
    if not name[0].isalnum():
        name = "m" + name
    return name[:100]


def campaign_from_mapping(
    document: Mapping[str, Any], *, source: str, base: Path, out: str | Path | None = None
) -> Campaign:
    """Validate a parsed campaign file and build its members.

    Parameters
    ----------
    document : mapping
        The parsed TOML.
    source : str
        The file, for messages.
    base : Path
        Folder of the campaign file (relative paths).
    out : path, optional
        Output folder; default ``base / name``.

    Raises
    ------
    ConfigError
        Unknown or ill-typed keys, an invalid member (the member and key named).
    """
    from bayes_tactile.data.dataset import BUILTIN_DATASETS
    from bayes_tactile.inference.priors import SHIPPED_PRIORS

    unknown = sorted(set(document) - _TOP_KEYS)
    if unknown:
        raise ConfigError(f"{source}: unknown key(s) {unknown}; allowed: {sorted(_TOP_KEYS)}")
    name = document.get("name")
    if not isinstance(name, str) or not _LABEL.match(name.replace(".", "-")):
        raise ConfigError(
            f"{source}: name = {name!r}: must be 1-40 letters, digits, '_', '-' or '.', starting "
            "with a letter or digit (it names the output folder)"
        )
    description = document.get("description", "")
    if not isinstance(description, str):
        raise ConfigError(f"{source}: description must be a string")

    base_doc: dict[str, Any] = {}
    base_dir = base
    if "base" in document:
        if not isinstance(document["base"], str):
            raise ConfigError(f"{source}: base = {document['base']!r}: must be a run file path")
        base_doc, base_dir = read_run_document(base / document["base"], source=f"{source}: base")

    def base_table(key: str) -> dict[str, Any]:
        value = base_doc.get(key, {})
        if not isinstance(value, Mapping):
            raise ConfigError(f"{source}: base run file: [{key}] must be a table")
        return dict(value)

    datasets = _string_list(document, "datasets", source)
    if datasets is None:
        if "dataset" not in base_table("data"):
            raise ConfigError(
                f"{source}: give datasets = [...] (or a base run file with [data] dataset)"
            )
        datasets = [_resolve_input(base_table("data")["dataset"], base_dir, BUILTIN_DATASETS)]
    else:
        datasets = [_resolve_input(d, base, BUILTIN_DATASETS) for d in datasets]
    priors = _string_list(document, "priors", source)
    if priors is None:
        if "file" not in base_table("prior"):
            raise ConfigError(
                f"{source}: give priors = [...] (or a base run file with [prior] file)"
            )
        priors = [_resolve_input(base_table("prior")["file"], base_dir, SHIPPED_PRIORS)]
    else:
        priors = [_resolve_input(p, base, SHIPPED_PRIORS) for p in priors]

    seeds = document.get("seeds")
    if seeds is None:
        seeds = [base_table("sampler").get("seed", SamplerSettings.seed)]
    if (
        not isinstance(seeds, list)
        or not seeds
        or not all(isinstance(s, int) and not isinstance(s, bool) and s >= 0 for s in seeds)
        or len(set(seeds)) != len(seeds)
    ):
        raise ConfigError(
            f"{source}: seeds = {seeds!r}: must be a list of distinct non-negative integers"
        )

    designs = _labelled_tables(document, "designs", source)
    if designs is None:
        designs = {"base": base_table("design")} if "design" in base_doc else {"paper": {}}
    likelihoods = _labelled_tables(document, "likelihoods", source)
    if likelihoods is None:
        likelihoods = (
            {"base": base_table("likelihood")} if "likelihood" in base_doc else {"default": {}}
        )

    sampler = base_table("sampler")
    overrides = document.get("sampler", {})
    if not isinstance(overrides, Mapping):
        raise ConfigError(f"{source}: [sampler] must be a table")
    sampler.update(overrides)

    out_dir = Path(out) if out is not None else base / name
    root = out_dir / "members"
    dataset_labels = _unique_labels([_input_label(d) for d in datasets])
    prior_labels = _unique_labels([_input_label(p) for p in priors])

    members = []
    used_names: set[str] = set()
    for dataset, dataset_label in zip(datasets, dataset_labels, strict=True):
        for design_label, design in designs.items():
            for prior, prior_label in zip(priors, prior_labels, strict=True):
                for likelihood_label, likelihood in likelihoods.items():
                    for seed in seeds:
                        member_name = _member_name(
                            [dataset_label, design_label, prior_label, likelihood_label, f"s{seed}"]
                        )
                        while member_name in used_names:
                            member_name = _member_name([member_name, "x"])
                        used_names.add(member_name)
                        run_doc: dict[str, Any] = {
                            "name": member_name,
                            "description": f"member of campaign {name}",
                            "data": {"dataset": dataset},
                            "prior": {"file": prior},
                            "sampler": {**sampler, "seed": seed},
                        }
                        if design:
                            run_doc["design"] = design
                        if likelihood:
                            run_doc["likelihood"] = likelihood
                        settings = {
                            "dataset": dataset_label,
                            "design": design_label,
                            "prior": prior_label,
                            "likelihood": likelihood_label,
                            "seed": seed,
                        }
                        members.append(
                            build_member(
                                run_doc,
                                root=root,
                                settings=settings,
                                source=f"{source} (member {member_name})",
                                base=base,
                            )
                        )
    axes = {
        "dataset": dataset_labels,
        "design": list(designs),
        "prior": prior_labels,
        "likelihood": list(likelihoods),
        "seed": list(seeds),
    }
    return Campaign(name, description, source, out_dir.resolve(), tuple(members), axes)


def _unique_labels(labels: list[str]) -> list[str]:
    seen: dict[str, int] = {}
    out = []
    for label in labels:
        seen[label] = seen.get(label, 0) + 1
        out.append(label if seen[label] == 1 else f"{label}-{seen[label]}")
    return out


def load_campaign(path: str | Path, *, out: str | Path | None = None) -> Campaign:
    """Read and validate a campaign file.

    Raises
    ------
    ConfigError
        Missing file, invalid TOML, or any invalid key or member.
    """
    path = Path(path)
    try:
        text = path.read_text(encoding="utf-8")
    except FileNotFoundError:
        raise ConfigError(f"{path}: campaign file not found") from None
    except (IsADirectoryError, UnicodeDecodeError) as err:
        raise ConfigError(f"{path}: cannot read campaign file ({err})") from None
    try:
        document = tomllib.loads(text)
    except tomllib.TOMLDecodeError as err:
        raise ConfigError(f"{path}: invalid TOML: {err}") from None
    return campaign_from_mapping(document, source=str(path), base=path.resolve().parent, out=out)


# --------------------------------------------------------------------------------------
# Running members (in a worker process or on a Dask worker)
# --------------------------------------------------------------------------------------


@dataclasses.dataclass(frozen=True)
class MemberTask:
    """What a worker needs to run one member.

    Attributes
    ----------
    member : Member
    force : bool
        Move a stale result aside first (a ``summary.json`` that is not this member's).
    stop_after_chunks : int or None
        Passed to :func:`bayes_tactile.workflows.run.run` (interruption tests).
    command : tuple of str
        Recorded in ``summary.json``; the same for every executor.
    keep_checkpoint : bool
        Keep ``chain.h5`` once the run has finished (False saves disk in SBC).
    """

    member: Member
    force: bool = False
    stop_after_chunks: int | None = None
    command: tuple[str, ...] = ()
    keep_checkpoint: bool = True


def _now() -> str:
    return _dt.datetime.now(_dt.UTC).isoformat(timespec="seconds")


def _read_member_json(directory: Path) -> dict[str, Any]:
    try:
        return json.loads((directory / "member.json").read_text(encoding="utf-8"))
    except (OSError, ValueError):
        return {}


def _record_attempt(member: Member, attempt: dict[str, Any]) -> None:
    record = _read_member_json(member.directory)
    attempts = record.get("attempts", []) if record.get("key") == member.key else []
    attempts.append(attempt)
    atomic_write_json(
        member.directory / "member.json",
        {
            "name": member.name,
            "key": member.key,
            "settings": dict(member.settings),
            "attempts": attempts,
        },
    )


def execute_member(task: MemberTask) -> dict[str, Any]:
    """Run one member into its directory; never raises for a failing run.

    Returns
    -------
    dict
        ``name``, ``status`` (``converged``, ``not_converged``, ``interrupted`` or
        ``failed``), ``message``, ``wall_time_s``, ``host``, ``pid``; the same entry
        is appended to the directory's ``member.json``.
    """
    from bayes_tactile.workflows.run import ResultExistsError, mark_run_directory, run

    member = task.member
    directory = member.directory
    directory.mkdir(parents=True, exist_ok=True)
    # The campaign made this run directory and puts the member's files in it: mark it
    # as a run directory before they make it a folder that run() refuses.
    mark_run_directory(directory)
    started = _now()
    t0 = time.perf_counter()
    status, message, trace = "failed", "", None
    try:
        for name, data in member.files:
            target = safe_child(directory, name)
            if not target.is_file() or target.read_bytes() != data:
                atomic_write_bytes(target, data)
        run_file = directory / "run.toml"
        if not run_file.is_file() or run_file.read_text(encoding="utf-8") != member.run_file:
            atomic_write_text(run_file, member.run_file)
        outcome = run(
            member.config,
            out=directory,
            force=task.force,
            progress=False,
            stop_after_chunks=task.stop_after_chunks,
            command=list(task.command),
        )
        message = "; ".join(outcome.messages)
        if outcome.summary is None:
            status = "interrupted"
            message = message or "stopped before convergence; run the campaign again to resume"
        else:
            status = outcome.summary["status"]
            if not task.keep_checkpoint:
                (directory / "chain.h5").unlink(missing_ok=True)
    except ResultExistsError:
        # Another campaign process finished it meanwhile: nothing was run here.
        summary = finished_summary(member)
        status = summary["status"] if summary else "failed"
        message = (
            "finished by another process"
            if summary
            else "a result of another configuration is in the way"
        )
    except Exception as err:  # a failing member is recorded, the campaign carries on
        status, message = "failed", f"{type(err).__name__}: {err}"
        trace = traceback.format_exc(limit=8)
    attempt = {
        "started": started,
        "wall_time_s": time.perf_counter() - t0,
        "status": status,
        "message": message,
        "host": socket.gethostname(),
        "pid": os.getpid(),
    }
    if trace:
        attempt["traceback"] = trace
    _record_attempt(member, attempt)
    return {"name": member.name, **attempt}


def member_status(member: Member) -> tuple[str, str, float, int]:
    """State of a member on disk: (status, message, total wall time s, attempts).

    ``converged`` / ``not_converged`` for a finished result of this member; otherwise
    the last attempt's status (``failed``, ``interrupted``), or ``pending`` (never run).
    The wall time adds up every attempt (an interrupted member's parts).
    """
    record = _read_member_json(member.directory)
    attempts = record.get("attempts", []) if record.get("key") == member.key else []
    wall = float(sum(a.get("wall_time_s", 0.0) for a in attempts))
    summary = finished_summary(member)
    if summary is not None:
        return summary["status"], "; ".join(summary.get("messages", [])), wall, len(attempts)
    if attempts:
        last = attempts[-1]
        return last.get("status", "failed"), last.get("message", ""), wall, len(attempts)
    return "pending", "", wall, 0


def run_members(
    members: Sequence[Member],
    *,
    executor: Executor | None = None,
    scheduler: str | None = None,
    workers: int | None = None,
    progress: bool = True,
    max_members: int | None = None,
    stop_after_chunks: int | None = None,
    command: Sequence[str] = (),
    keep_checkpoint: bool = True,
    description: str = "members",
) -> dict[str, dict[str, Any]]:
    """Run every member that has no finished result; return this call's records by name.

    Parameters
    ----------
    members : sequence of Member
    executor : Executor, optional
        Use this executor (left open); otherwise one is made from ``scheduler`` and
        ``workers``
        (:func:`~bayes_tactile.workflows.campaign.executors.make_executor`) only if something is
        left to run, and closed after.
    scheduler : str, optional
        Address of a dask.distributed scheduler.
    workers : int, optional
        Local processes; with a scheduler, the most members in flight at once.
    progress : bool
        A progress bar over members (tqdm).
    max_members : int, optional
        Start at most this many members in this call (the rest stay pending).
    stop_after_chunks : int, optional
        Interrupt every member after this many chunks (tests of resuming).
    command : sequence of str
        Recorded in each summary.
    keep_checkpoint : bool
        Keep ``chain.h5`` after a member finishes.
    description : str
        Progress bar label.

    Raises
    ------
    KeyboardInterrupt
        Propagated after cancelling the members not yet started.
    """
    todo = []
    for member in members:
        if finished_summary(member) is not None:
            continue
        stale = (member.directory / "summary.json").exists()
        todo.append(
            MemberTask(
                member,
                force=stale,
                stop_after_chunks=stop_after_chunks,
                command=tuple(command),
                keep_checkpoint=keep_checkpoint,
            )
        )
    if max_members is not None:
        todo = todo[: max(0, int(max_members))]
    records: dict[str, dict[str, Any]] = {}
    if not todo:
        return records

    from tqdm.auto import tqdm

    own = executor is None
    ex = make_executor(scheduler, workers) if own else executor
    bar = tqdm(
        total=len(members),
        initial=len(members) - len(todo),
        desc=description,
        unit="run",
        disable=not progress,
        leave=True,
    )
    failed = 0
    try:
        window = workers if (scheduler or not own) and workers else None
        for index, result in ex.imap_unordered(execute_member, todo, window=window):
            member = todo[index].member
            if isinstance(result, KeyboardInterrupt):
                raise result
            if isinstance(result, BaseException):
                # The worker itself died (killed process, lost Dask worker): record it here.
                result = {
                    "name": member.name,
                    "started": _now(),
                    "wall_time_s": 0.0,
                    "status": "failed",
                    "message": f"worker lost: {type(result).__name__}: {result}",
                    "host": socket.gethostname(),
                    "pid": os.getpid(),
                }
                member.directory.mkdir(parents=True, exist_ok=True)
                _record_attempt(member, {k: v for k, v in result.items() if k != "name"})
            records[member.name] = result
            failed += result["status"] == "failed"
            bar.update(1)
            if failed:
                bar.set_postfix(failed=failed)
    finally:
        bar.close()
        if own:
            ex.close()
    return records


# --------------------------------------------------------------------------------------
# Results: table, LOO, comparison, sensitivity
# --------------------------------------------------------------------------------------


def _parameter_order(names: Iterable[str]) -> list[str]:
    names = list(dict.fromkeys(names))
    return [n for n in _ORDER if n in names] + [n for n in names if n not in _ORDER]


def _joint_log_likelihood(idata):
    """Sum of the observables' pointwise log-likelihoods per draw and displacement."""
    ll = idata.log_likelihood
    names = list(ll.data_vars)
    joint = ll[names[0]]
    for name in names[1:]:
        joint = joint + ll[name]
    return joint, names


def _loo_data(directory: Path):
    """Read a run's InferenceData and add the joint log-likelihood as ``log_likelihood.joint``."""
    import arviz as az

    idata = az.from_netcdf(str(directory / "posterior.nc"))
    joint, names = _joint_log_likelihood(idata)
    idata.log_likelihood["joint"] = joint
    return idata, names


def _relative_ess(idata) -> float:
    """Mean relative effective sample size of the varying posterior quantities (PSIS's r_eff)."""
    import arviz as az

    post = idata.posterior
    varying = [v for v in post.data_vars if float(np.ptp(post[v].values)) > 0]
    n = post.sizes["chain"] * post.sizes["draw"]
    if not varying or post.sizes["chain"] < 2:
        return 1.0
    ess = az.ess(post, var_names=varying, method="mean")
    return float(np.mean([float(ess[v]) for v in varying]) / n)


def member_loo(
    directory: str | Path, *, loaded: tuple[Any, list[str]] | None = None
) -> dict[str, Any]:
    """PSIS-LOO of a finished run: one displacement (all its observables) left out at a time.

    Parameters
    ----------
    directory : path
        The run directory (its ``posterior.nc`` is read).
    loaded : (InferenceData, list of str), optional
        The run's data as from ``_loo_data`` (saves reading the file twice).

    Returns
    -------
    dict
        ``elpd_loo``, ``elpd_loo_se``, ``p_loo``, ``pareto_k_max``, ``n_pareto_k_high``
        (k above ArviZ's threshold ``min(1 - 1/log10(S), 0.7)``), ``observables``,
        ``n_points`` and ``warnings`` (ArviZ's messages, kept instead of printed).
    """
    import arviz as az

    idata, names = _loo_data(Path(directory)) if loaded is None else loaded
    with warnings.catch_warnings(record=True) as caught:
        warnings.simplefilter("always")
        loo = az.loo(idata, var_name="joint", pointwise=True, reff=_relative_ess(idata))
    n_samples = idata.posterior.sizes["chain"] * idata.posterior.sizes["draw"]
    good_k = min(1 - 1 / np.log10(n_samples), 0.7)
    khat = np.asarray(loo.pareto_k)
    return {
        "elpd_loo": float(loo.elpd_loo),
        "elpd_loo_se": float(loo.se),
        "p_loo": float(loo.p_loo),
        "pareto_k_max": float(np.max(khat)),
        "n_pareto_k_high": int(np.sum(khat > good_k)),
        "observables": names,
        "n_points": int(khat.size),
        "warnings": _arviz_messages(caught),
    }


def _arviz_messages(caught: Sequence[warnings.WarningMessage]) -> list[str]:
    """First sentences of ArviZ's user warnings (Pareto k); library deprecations are dropped."""
    messages = set()
    for w in caught:
        if issubclass(w.category, UserWarning) and not issubclass(
            w.category, (DeprecationWarning, FutureWarning)
        ):
            messages.add(re.split(r"\.\s", str(w.message).strip(), maxsplit=1)[0].rstrip("."))
    return sorted(messages)


@dataclasses.dataclass
class CampaignResult:
    """What :func:`run_campaign` did and wrote.

    Attributes
    ----------
    campaign : Campaign
    statuses : dict of str to str
        Status of every member (by name) after this call.
    records : dict
        This call's attempts by member name (members skipped as finished are absent).
    table : Path
        ``campaign.csv``.
    report : Path or None
        ``report/index.html``.
    wall_time_s : float
    """

    campaign: Campaign
    statuses: dict[str, str]
    records: dict[str, dict[str, Any]]
    table: Path
    report: Path | None
    wall_time_s: float

    @property
    def counts(self) -> dict[str, int]:
        """Number of members per status."""
        out: dict[str, int] = {}
        for status in self.statuses.values():
            out[status] = out.get(status, 0) + 1
        return out


def _si_unit(summary_entry: Mapping[str, Any]) -> str:
    return summary_entry.get("unit", "1")


def campaign_table(
    members: Sequence[Member], *, root: Path, loo: bool = True
) -> tuple[list[str], list[list[Any]], dict[str, Any]]:
    """One row per member from the files on disk.

    Parameters
    ----------
    members : sequence of Member
    root : Path
        Directories are shown relative to this folder.
    loo : bool
        Compute elpd-LOO of every finished member.

    Returns
    -------
    header : list of str
        Settings, ``status``, ``converged``, ``wall_time_s``, ``steps``, ``tau_max``,
        ``rhat_max``, ``ess_bulk_min``, per parameter ``<p>_q05``, ``<p>_q50``,
        ``<p>_q95``, ``<p>_sd`` (SI unit in brackets), ``<p>_r_hat``, ``<p>_ess_bulk``,
        then ``elpd_loo``, ``elpd_loo_se``, ``p_loo``, ``pareto_k_max``,
        ``loo_warning``, ``message``, ``directory``.
    rows : list of lists
    details : dict
        By member name: ``status``, ``summary`` (or None) and ``loo`` (or None).
    """
    setting_keys = list(dict.fromkeys(k for m in members for k in m.settings))
    details: dict[str, Any] = {}
    parameters: list[str] = []
    units: dict[str, str] = {}
    for member in members:
        status, message, wall, attempts = member_status(member)
        summary = finished_summary(member) if status in FINISHED else None
        loo_result = None
        if summary is not None and loo:
            try:
                loaded = _loo_data(member.directory)
                loo_result = member_loo(member.directory, loaded=loaded)
                loo_result["_loaded"] = loaded  # reused by compare_likelihoods
            except Exception as err:  # a LOO that cannot be computed is a cell, not a crash
                loo_result = {"error": f"{type(err).__name__}: {err}"}
        if summary is not None:
            for name, entry in summary["parameters"].items():
                parameters.append(name)
                units.setdefault(name, _si_unit(entry))
        details[member.name] = {
            "status": status,
            "message": message,
            "wall_time_s": wall,
            "attempts": attempts,
            "summary": summary,
            "loo": loo_result,
        }
    parameters = _parameter_order(parameters)

    header = [
        "member",
        *setting_keys,
        "status",
        "converged",
        "attempts",
        "wall_time_s [s]",
        "steps",
        "tau_max [steps]",
        "rhat_max",
        "ess_bulk_min",
    ]
    for p in parameters:
        unit = units[p]
        header += [
            f"{p}_q05 [{unit}]",
            f"{p}_q50 [{unit}]",
            f"{p}_q95 [{unit}]",
            f"{p}_sd [{unit}]",
            f"{p}_r_hat",
            f"{p}_ess_bulk",
        ]
    header += [
        "elpd_loo",
        "elpd_loo_se",
        "p_loo",
        "pareto_k_max",
        "loo_warning",
        "message",
        "directory",
    ]

    rows = []
    for member in members:
        d = details[member.name]
        summary = d["summary"]
        row: list[Any] = [member.name, *(member.settings.get(k) for k in setting_keys), d["status"]]
        if summary is None:
            row += [None, d["attempts"], d["wall_time_s"], None, None, None, None]
            row += [None] * (6 * len(parameters))
        else:
            pars = summary["parameters"]
            rhats = [e["r_hat"] for e in pars.values() if e.get("r_hat") is not None]
            esss = [e["ess_bulk"] for e in pars.values() if e.get("ess_bulk") is not None]
            row += [
                bool(summary["converged"]),
                d["attempts"],
                d["wall_time_s"],
                summary["steps"],
                summary["tau_max"],
                max(rhats) if rhats else None,
                min(esss) if esss else None,
            ]
            for p in parameters:
                e = pars.get(p)
                row += (
                    [None] * 6
                    if e is None
                    else [e["q05"], e["q50"], e["q95"], e["sd"], e.get("r_hat"), e.get("ess_bulk")]
                )
        loo_result = d["loo"]
        if loo_result and "error" not in loo_result:
            row += [
                loo_result["elpd_loo"],
                loo_result["elpd_loo_se"],
                loo_result["p_loo"],
                loo_result["pareto_k_max"],
                "; ".join(loo_result["warnings"]),
            ]
        elif loo_result:
            row += [None, None, None, None, loo_result["error"]]
        else:
            row += [None] * 5
        row += [d["message"], os.path.relpath(member.directory, root)]
        rows.append(row)
    return header, rows, details


def _groups(members: Sequence[Member], vary: str) -> dict[tuple, list[Member]]:
    """Members that agree on every setting except ``vary``."""
    groups: dict[tuple, list[Member]] = {}
    for member in members:
        key = tuple((k, v) for k, v in member.settings.items() if k != vary)
        groups.setdefault(key, []).append(member)
    return groups


def _group_label(key: tuple) -> str:
    return ", ".join(f"{k} = {v}" for k, v in key)


def compare_likelihoods(
    members: Sequence[Member], details: Mapping[str, Any]
) -> list[dict[str, Any]]:
    """ArviZ LOO comparison of the likelihood choices within each group sharing data.

    Members that agree on dataset, design, prior and seed are compared with
    :func:`arviz.compare` (PSIS-LOO of the joint pointwise log-likelihood, stacking
    weights). Groups with fewer than two finished members, or whose members use
    different observables (so different data), are listed with a note instead.

    Returns
    -------
    list of dict
        Per group: ``group`` (label), ``rows`` (per likelihood: rank, elpd_loo, p_loo,
        elpd_diff, dse, weight, se, warning) or ``note``.
    """
    import arviz as az

    out = []
    for key, group in _groups(members, "likelihood").items():
        if len(group) < 2:
            continue
        finished = [m for m in group if details[m.name]["summary"] is not None]
        label = _group_label(key)
        if len(finished) < 2:
            out.append({"group": label, "note": "fewer than two finished members"})
            continue
        datas = {}
        observables = set()
        for m in finished:
            cached = (details[m.name].get("loo") or {}).get("_loaded")
            idata, names = cached if cached is not None else _loo_data(m.directory)
            datas[str(m.settings["likelihood"])] = idata
            observables.add(tuple(names))
        if len(observables) > 1:
            out.append(
                {
                    "group": label,
                    "note": "not comparable: the members use different observables "
                    f"{sorted(observables)}",
                }
            )
            continue
        with warnings.catch_warnings(record=True) as caught:
            warnings.simplefilter("always")
            table = az.compare(datas, ic="loo", var_name="joint")
        rows = []
        for name, r in table.iterrows():
            rows.append(
                {
                    "likelihood": name,
                    "rank": int(r["rank"]),
                    "elpd_loo": float(r["elpd_loo"]),
                    "p_loo": float(r["p_loo"]),
                    "elpd_diff": float(r["elpd_diff"]),
                    "dse": float(r["dse"]),
                    "se": float(r["se"]),
                    "weight": float(r["weight"]),
                    "warning": bool(r["warning"]),
                }
            )
        out.append({"group": label, "rows": rows, "warnings": _arviz_messages(caught)})
    return out


def prior_sensitivity(
    members: Sequence[Member], details: Mapping[str, Any], prior_order: Sequence[str]
) -> list[dict[str, Any]]:
    """How far each posterior median moves between prior files, in posterior sd.

    Within each group of members that agree on everything but the prior, the
    reference is the first prior of the campaign file; for every other prior and
    every parameter, ``shift = (median - median_ref) / sd_ref`` with ``sd_ref`` the
    reference member's posterior sd. ``|shift| < 1`` means the prior moves the
    answer by less than its own uncertainty. The same difference in units of the
    other member's posterior sd is reported too (``shifts_own``): a wide reference
    prior makes a weakly identified parameter (C1 or C2 alone, docs/paper.md §6)
    look stable in its own units although a narrow prior moves it by many of its
    sds. Fixed parameters have no shift (None).

    Returns
    -------
    list of dict
        Per group: ``group``, ``reference``, ``priors`` (the others), ``parameters``,
        ``shifts`` and ``shifts_own`` (parameter -> list of floats or None, one per
        other prior).
    """
    out = []
    for key, group in _groups(members, "prior").items():
        finished = {
            str(m.settings["prior"]): details[m.name]["summary"]
            for m in group
            if details[m.name]["summary"] is not None
        }
        order = [p for p in prior_order if p in finished]
        if len(order) < 2:
            continue
        reference, others = order[0], order[1:]
        ref = finished[reference]["parameters"]
        names = _parameter_order(n for s in finished.values() for n in s["parameters"])
        shifts: dict[str, list[float | None]] = {}
        shifts_own: dict[str, list[float | None]] = {}
        for name in names:
            row: list[float | None] = []
            own: list[float | None] = []
            for prior in others:
                entry = finished[prior]["parameters"].get(name)
                r = ref.get(name)
                if (
                    entry is None
                    or r is None
                    or r.get("fixed")
                    or entry.get("fixed")
                    or not r["sd"] > 0
                    or not entry["sd"] > 0
                ):
                    row.append(None)
                    own.append(None)
                else:
                    row.append((entry["q50"] - r["q50"]) / r["sd"])
                    own.append((entry["q50"] - r["q50"]) / entry["sd"])
            shifts[name] = row
            shifts_own[name] = own
        out.append(
            {
                "group": _group_label(key),
                "reference": reference,
                "priors": others,
                "parameters": names,
                "shifts": shifts,
                "shifts_own": shifts_own,
            }
        )
    return out


# --------------------------------------------------------------------------------------
# Report
# --------------------------------------------------------------------------------------


def _short_labels(members: Sequence[Member]) -> list[str]:
    """Row labels from the settings that differ between ``members`` (the name if none do)."""
    keys = [
        k
        for k in dict.fromkeys(k for m in members for k in m.settings)
        if len({str(m.settings.get(k)) for m in members}) > 1
    ]
    if not keys:
        return [m.name for m in members]
    return [", ".join(str(m.settings.get(k)) for k in keys) for m in members]


def _display(value: float | None, name: str, digits: int = 4) -> str:
    from bayes_tactile.reporting.plots.style import parameter_scale

    if value is None or not math.isfinite(value):
        return ""
    return f"{value * parameter_scale(name):.{digits}g}"


def write_campaign_report(
    campaign: Campaign,
    details: Mapping[str, Any],
    folder: Path,
    *,
    executor: str = "",
) -> Path:
    """Write ``folder/index.html`` (and its figures) for a campaign's current state.

    Parameters
    ----------
    campaign : Campaign
    details : mapping
        The third return value of :func:`campaign_table`.
    folder : Path
        Created if missing.
    executor : str
        Where the members ran, for the text.

    Returns
    -------
    Path
        The page.
    """
    from bayes_tactile.reporting.html import Report
    from bayes_tactile.reporting.plots.campaign import forest_plot, sensitivity_plot
    from bayes_tactile.reporting.plots.io import save_figure

    folder.mkdir(parents=True, exist_ok=True)
    members = campaign.members
    statuses = [details[m.name]["status"] for m in members]
    counts = {s: statuses.count(s) for s in dict.fromkeys(statuses)}
    report = Report(
        f"Campaign {campaign.name}",
        subtitle=campaign.description or None,
        footer=f"bayes_tactile {__version__}; campaign file {campaign.source}",
    )
    failed = [m for m in members if details[m.name]["status"] == "failed"]
    if failed:
        report.banner(
            f"{len(failed)} of {len(members)} members failed: "
            + "; ".join(f"{m.name}: {details[m.name]['message']}" for m in failed),
            title="FAILED MEMBERS",
        )
    unfinished = [m for m in members if details[m.name]["status"] in ("pending", "interrupted")]
    if unfinished:
        report.banner(
            f"{len(unfinished)} members are not finished; run the campaign again to resume them.",
            title="INCOMPLETE",
            level="warning",
        )
    not_converged = [m for m in members if details[m.name]["status"] == "not_converged"]
    if not_converged:
        report.banner(
            "Not converged (step cap reached): "
            + ", ".join(m.name for m in not_converged)
            + ". Their numbers are shown but should not be used.",
            level="warning",
        )

    overview = report.section("Members")
    overview.paragraph(
        f"{len(members)} members ({', '.join(f'{v} {k}' for k, v in counts.items())}); grid: "
        + "; ".join(
            f"{axis}: {', '.join(map(str, labels))}" for axis, labels in campaign.axes.items()
        )
        + (f". Executed on: {executor}." if executor else ".")
    )
    table_rows = []
    for m in members:
        d = details[m.name]
        s = d["summary"]
        mu0 = s["parameters"].get("mu0") if s else None
        rhat = ess = None
        if s:
            rh = [e["r_hat"] for e in s["parameters"].values() if e.get("r_hat") is not None]
            es = [e["ess_bulk"] for e in s["parameters"].values() if e.get("ess_bulk") is not None]
            rhat, ess = (max(rh) if rh else None), (min(es) if es else None)
        loo_result = d["loo"] or {}
        table_rows.append(
            [
                m.name,
                d["status"],
                round(d["wall_time_s"], 1),
                f"{_display(mu0['q50'], 'mu0')} [{_display(mu0['q05'], 'mu0')}, "
                f"{_display(mu0['q95'], 'mu0')}]"
                if mu0
                else "",
                rhat,
                ess,
                loo_result.get("elpd_loo"),
                loo_result.get("pareto_k_max"),
                d["message"][:200],
            ]
        )
    overview.table(
        table_rows,
        header=[
            "member",
            "status",
            "wall time (s)",
            "mu0 (kPa): median [90%]",
            "max R-hat",
            "min bulk ESS",
            "elpd-LOO",
            "max Pareto k",
            "message",
        ],
    )
    overview.paragraph(
        "The full table, with every parameter's quantiles in SI units, is campaign.csv."
    )

    finished = [m for m in members if details[m.name]["summary"] is not None]
    if finished:
        names = _parameter_order(
            n
            for m in finished
            for n, e in details[m.name]["summary"]["parameters"].items()
            if not e.get("fixed")
        )
        names = [n for n in names if n not in ("C10", "C01", "q_eps_r")]  # transforms of C1, C2, q
        intervals = {
            n: np.array(
                [
                    [
                        details[m.name]["summary"]["parameters"].get(n, {}).get(k, math.nan)
                        for k in ("q05", "q50", "q95")
                    ]
                    for m in finished
                ],
                dtype=float,
            )
            for n in names
        }
        fig = forest_plot(
            _short_labels(finished),
            intervals,
            groups=[str(m.settings.get("likelihood", "")) for m in finished],
        )
        files = save_figure(fig, folder / "forest")
        section = report.section("Each parameter across members")
        section.figure(
            files["png"],
            pdf=files["pdf"],
            caption=(
                "Posterior median (marker) and 90% interval (5th-95th percentile, line) of each "
                "sampled "
                "parameter and mu0 = C1 - C2, one row per finished member, colour and marker by "
                "likelihood. "
                "C1 and C2 one by one are fixed by the prior, not the data (only mu0 is; "
                "docs/paper.md §6)."
            ),
        )

    comparisons = compare_likelihoods(members, details)
    section = report.section("LOO comparison of the likelihood choices")
    section.paragraph(
        "PSIS-LOO with one displacement left out at a time: the pointwise log-likelihood of a draw "
        "is the sum over the observables measured at that displacement (force and capacitance). "
        "Members are compared only when they share dataset, design, prior and seed. elpd_diff is "
        "the "
        "difference to the best model and dse its standard error; with five data points a "
        "difference below about 2 dse says little. Pareto k above 0.7 marks a LOO estimate that "
        "cannot be trusted (often the 90 um force, docs/paper.md §8)."
    )
    if not comparisons:
        section.paragraph("No group of finished members differs in the likelihood alone.")
    for comp in comparisons:
        section.subheading(comp["group"])
        if "note" in comp:
            section.paragraph(comp["note"])
            continue
        section.table(
            [
                [
                    r["likelihood"],
                    r["rank"],
                    r["elpd_loo"],
                    r["se"],
                    r["p_loo"],
                    r["elpd_diff"],
                    r["dse"],
                    r["weight"],
                    "yes" if r["warning"] else "no",
                ]
                for r in comp["rows"]
            ],
            header=[
                "likelihood",
                "rank",
                "elpd_loo",
                "se",
                "p_loo",
                "elpd_diff",
                "dse",
                "weight",
                "Pareto k warning",
            ],
        )
        if comp["warnings"]:
            section.bullets(f"ArviZ: {w}." for w in comp["warnings"])

    sensitivities = prior_sensitivity(members, details, campaign.axes.get("prior", []))
    section = report.section("Prior sensitivity")
    section.paragraph(
        "Shift of each posterior median from the reference prior (the first in the campaign file), "
        "in units of the reference posterior sd, (median - median_ref) / sd_ref, and in units of "
        "the other member's posterior sd. |shift| < 1: the prior moves the answer by less than its "
        "uncertainty. The data fix mu0 = C1 - C2 but not C1 and C2 one by one (docs/paper.md §6): "
        "those follow the prior, so a narrow prior can move them by many of its own sds while the "
        "shift in the wide reference's sd stays small."
    )
    if not sensitivities:
        section.paragraph("No group of finished members differs in the prior alone.")
    for sens in sensitivities:
        section.subheading(f"{sens['group']} (reference prior: {sens['reference']})")
        section.table(
            [
                [
                    n,
                    *(
                        x
                        for v, w in zip(sens["shifts"][n], sens["shifts_own"][n], strict=True)
                        for x in (
                            "" if v is None else round(v, 3),
                            "" if w is None else round(w, 3),
                        )
                    ),
                ]
                for n in sens["parameters"]
            ],
            header=[
                "parameter",
                *(
                    h
                    for p in sens["priors"]
                    for h in (f"shift under {p} (reference sd)", f"shift under {p} (its sd)")
                ),
            ],
        )
        shown = [n for n in sens["parameters"] if any(v is not None for v in sens["shifts"][n])]
        if shown:
            fig = sensitivity_plot(
                shown,
                sens["priors"],
                np.array(
                    [[math.nan if v is None else v for v in sens["shifts"][n]] for n in shown],
                    dtype=float,
                ),
            )
            stem = "sensitivity-" + hashlib.sha256(sens["group"].encode()).hexdigest()[:8]
            files = save_figure(fig, folder / stem)
            section.figure(
                files["png"],
                pdf=files["pdf"],
                caption=(
                    f"Posterior median shift from the {sens['reference']} prior, in units of the "
                    "reference "
                    "posterior sd; the shaded band marks |shift| < 1."
                ),
            )

    return report.write(folder / "index.html")


def run_campaign(
    campaign: Campaign | str | Path,
    *,
    out: str | Path | None = None,
    executor: Executor | None = None,
    scheduler: str | None = None,
    workers: int | None = None,
    progress: bool = True,
    max_members: int | None = None,
    stop_after_chunks: int | None = None,
    report: bool = True,
    loo: bool = True,
) -> CampaignResult:
    """Run (or resume) a campaign and write its table and report.

    Parameters
    ----------
    campaign : Campaign or path
        A parsed campaign or its TOML file.
    out : path, optional
        Output folder (only with a path; default beside the file, named after the campaign).
    executor, scheduler, workers, progress, max_members, stop_after_chunks
        See :func:`run_members`.
    report : bool
        Write ``report/index.html``.
    loo : bool
        Compute elpd-LOO per member for the table.

    Raises
    ------
    ConfigError
        An invalid campaign file.
    bayes_tactile.io.files.LockedError
        Another process runs the same campaign folder.
    """
    if not isinstance(campaign, Campaign):
        campaign = load_campaign(campaign, out=out)
    t0 = time.perf_counter()
    started = _now()
    command = ("bayes-tactile", "campaign", campaign.source)
    with directory_lock(campaign.out):
        try:
            records = run_members(
                campaign.members,
                executor=executor,
                scheduler=scheduler,
                workers=workers,
                progress=progress,
                max_members=max_members,
                stop_after_chunks=stop_after_chunks,
                command=command,
                description=f"campaign {campaign.name}",
            )
        finally:
            # Even after an interruption the table shows where every member stands.
            header, rows, details = campaign_table(campaign.members, root=campaign.out, loo=loo)
            table = write_table(header, rows, campaign.out / "campaign.csv")
        description = (
            executor.description
            if executor is not None
            else f"dask.distributed cluster at {scheduler}"
            if scheduler
            else f"local process pool ({workers or os.cpu_count()} workers)"
        )
        page = None
        if report:
            page = write_campaign_report(
                campaign, details, campaign.out / "report", executor=description
            )
        wall = time.perf_counter() - t0
        statuses = {m.name: details[m.name]["status"] for m in campaign.members}
        atomic_write_json(
            campaign.out / "campaign.json",
            {
                "name": campaign.name,
                "source": campaign.source,
                "version": __version__,
                "started": started,
                "wall_time_s": wall,
                "executor": description,
                "members": [
                    {
                        "name": m.name,
                        "directory": os.path.relpath(m.directory, campaign.out),
                        "key": m.key,
                        "settings": dict(m.settings),
                        "status": statuses[m.name],
                        "message": details[m.name]["message"],
                    }
                    for m in campaign.members
                ],
            },
        )
    return CampaignResult(campaign, statuses, records, table, page, wall)


def write_table(header: Sequence[str], rows: Sequence[Sequence[Any]], path: Path) -> Path:
    """Write the campaign table as CSV (full precision, atomically)."""
    from bayes_tactile.reporting.html import write_table_csv

    path.parent.mkdir(parents=True, exist_ok=True)
    return write_table_csv(rows, header, path)


# --------------------------------------------------------------------------------------
# Command line
# --------------------------------------------------------------------------------------


def _positive_int(text: str) -> int:
    value = int(text)
    if value < 1:
        raise argparse.ArgumentTypeError(f"{text}: must be a positive integer")
    return value


def add_executor_arguments(parser: argparse.ArgumentParser) -> None:
    """Add the ``--scheduler``, ``--workers`` and ``--no-progress`` options (campaign, sbc)."""
    parser.add_argument(
        "--scheduler",
        default=None,
        metavar="ADDRESS",
        help="run on this dask.distributed scheduler (e.g. tcp://10.0.0.5:8786); every "
        "worker must see the output folder at the same path. Default: a local process pool",
    )
    parser.add_argument(
        "--workers",
        type=_positive_int,
        default=None,
        metavar="N",
        help="local worker processes (default: the number of CPUs); with --scheduler, "
        "the most members in flight at once",
    )
    parser.add_argument("--no-progress", action="store_true", help="no progress bar")


def _cmd_campaign(args: argparse.Namespace) -> int:
    result = run_campaign(
        args.config,
        out=args.out,
        scheduler=args.scheduler,
        workers=args.workers,
        progress=not args.no_progress,
        max_members=args.max_members,
    )
    counts = result.counts
    print(
        f"campaign {result.campaign.name}: {len(result.statuses)} members: "
        + ", ".join(f"{n} {s}" for s, n in counts.items())
        + f" ({result.wall_time_s:.1f} s)"
    )
    for name, status in result.statuses.items():
        if status == "failed":
            message = (
                result.records.get(name, {}).get("message")
                or member_status(next(m for m in result.campaign.members if m.name == name))[1]
            )
            print(f"FAILED {name}: {message}", file=sys.stderr)
    print(f"table: {result.table}")
    if result.report is not None:
        print(f"report: {result.report}")
    return 1 if counts.get("failed") else 0


def register(subparsers: Any) -> None:
    """Add the ``campaign`` subcommand."""
    parser = subparsers.add_parser(
        "campaign",
        help="a grid of runs (datasets x designs x priors x likelihoods x seeds), in parallel",
        description="Run every member of a campaign file (TOML, see runs/campaign-priors.toml) "
        "as an "
        "ordinary run, on a local process pool or a dask.distributed cluster. Running it again "
        "skips "
        "finished members, resumes interrupted ones and retries failed ones. Writes campaign.csv, "
        "campaign.json and report/index.html into the output folder. Exit status 1 if a member "
        "failed.",
    )
    parser.add_argument("config", help="campaign file (TOML)")
    parser.add_argument(
        "--out",
        default=None,
        metavar="DIR",
        help="output folder (default: beside the campaign file, named after the campaign)",
    )
    add_executor_arguments(parser)
    parser.add_argument(
        "--max-members",
        type=_positive_int,
        default=None,
        metavar="N",
        help="start at most N unfinished members now (the rest wait for the next call)",
    )
    parser.set_defaults(handler=_cmd_campaign)
