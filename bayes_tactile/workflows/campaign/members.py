"""Campaign members: one run each, in ``<root>/<name>-<key[:12]>``.

``key`` (:func:`member_key`) hashes the resolved configuration, the data and prior
files and the package version, so a changed input never reuses a stale result.
Campaigns and simulation-based calibration both build members with :func:`build_member`.
"""

from __future__ import annotations

import dataclasses
import hashlib
import json
from collections.abc import Mapping
from importlib import resources
from pathlib import Path
from typing import Any

from bayes_tactile import __version__
from bayes_tactile.io.errors import ConfigError
from bayes_tactile.io.files import json_or_none, safe_child
from bayes_tactile.io.toml import dumps_toml
from bayes_tactile.workflows.config import RunConfig, run_config_from_mapping

#: Statuses of a member whose run directory holds a final result.
FINISHED = ("converged", "not_converged")


class CampaignError(ConfigError):
    """An invalid campaign file or member (names the file, the key and what is allowed)."""


def input_sha256(kind: str, value: str) -> str | None:
    """SHA-256 of a dataset or prior file (``kind`` "data" or "prior": a shipped name or a path).

    None when the file cannot be read (the run itself then reports why).
    """
    from bayes_tactile.data.csv_reader import BUILTIN_DATASETS
    from bayes_tactile.inference.priors.files import PRIORS_DIR, SHIPPED_PRIORS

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

    ``config.source`` is ``directory / "run.toml"`` and ``run_file`` its text; a
    finished result is reused only when ``key`` (:func:`member_key`) matches;
    ``settings`` label the grid point (the table's first columns); ``files`` are
    written into the directory before the run (a simulated dataset).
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
    directory_name: str | None = None,
    files: tuple[tuple[str, bytes], ...] = (),
    data_sha256: str | None = None,
) -> Member:
    """Validate a run document (paths relative to ``base``) and place it in ``root``.

    The directory is ``directory_name``, default ``"<name>-<key[:12]>"``;
    ``data_sha256`` is the data's hash when they are among ``files``. Raises
    :class:`ConfigError` for an invalid document or a directory outside ``root``.
    """
    config = run_config_from_mapping(dict(document), source=source, base=base)
    data_sha = data_sha256 if data_sha256 is not None else input_sha256("data", config.dataset)
    prior_sha = input_sha256("prior", config.prior)
    key = member_key(config, data_sha, prior_sha)
    name = directory_name or f"{config.name}-{key[:12]}"
    try:
        directory = safe_child(root, name)
    except ValueError as err:
        raise CampaignError(f"{source}: {err}") from None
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
        run_file=dumps_toml(run_document),
        files=files,
    )


def _run_document(config: RunConfig) -> dict[str, Any]:
    """The resolved run as a run file (absolute paths), for ``run.toml``."""
    document: dict[str, Any] = {"name": config.name}
    if config.description:
        document["description"] = config.description
    document["data"] = {"dataset": config.dataset}
    if config.design_table:
        document["design"] = dict(config.design_table)
    document["prior"] = {"file": config.prior}
    document["likelihood"] = _likelihood_table(config)
    document["sampler"] = config.sampler.to_table()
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
        table[obs.observable_name] = entry
    if config.likelihood.discrepancy:
        table["discrepancy"] = list(config.likelihood.discrepancy)
    baseline = config.likelihood.baseline
    stated: dict[str, Any] = {"drift": baseline.drift}
    # SI values, farads, as the noise scales above.
    if baseline.zero_noise is not None:
        stated.update(zero_noise=baseline.zero_noise, zero_noise_unit="F")
    if baseline.prior_sd is not None:
        stated.update(prior_sd=baseline.prior_sd, prior_unit="F")
    table["baseline"] = stated
    return table


def finished_summary(member: Member) -> dict[str, Any] | None:
    """Return the member's ``summary.json`` if it is a finished result of exactly this member."""
    path = member.directory / "summary.json"
    summary = json_or_none(path)
    if not isinstance(summary, dict):
        return None
    matches = (
        summary.get("config_hash") == member.config.config_hash()
        and summary.get("data_sha256") == member.data_sha256
        and summary.get("prior_sha256") == member.prior_sha256
        and summary.get("versions", {}).get("bayes_tactile") == __version__
    )
    return summary if matches else None
