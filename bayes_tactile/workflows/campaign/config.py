"""Campaign files: a grid of ordinary calibration runs, parsed and validated.

The format is described in docs/reference/compare-campaign-sbc.md. Members are the
product datasets x designs x priors x likelihoods x seeds, in that order; a missing
``designs`` or ``likelihoods`` is one label, ``"base"`` (the base run file's table), or
without a base ``"paper"`` (the paper's sensor) and ``"default"``. Relative paths are
relative to the file that names them; every member is validated as a
:class:`~bayes_tactile.workflows.config.RunConfig` before anything runs.
"""

from __future__ import annotations

import dataclasses
import itertools
import math
import re
from collections.abc import Iterable, Mapping, Sequence
from pathlib import Path
from typing import Any

from bayes_tactile.inference.sampler.settings import SamplerSettings
from bayes_tactile.io.limits import RUN_MEMBER_BYTES, check_memory
from bayes_tactile.io.toml import check_keys, get_table, read_toml
from bayes_tactile.workflows.campaign.members import CampaignError, Member, build_member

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


@dataclasses.dataclass(frozen=True)
class Campaign:
    """A parsed campaign: its members (under ``out / "members"``) and the labels of each axis.

    ``axes`` keeps file order; the first prior is the reference of the sensitivity table.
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
        raise CampaignError(f"{source}: {key} = {value!r}: must be a non-empty list of strings")
    if len(set(value)) != len(value):
        raise CampaignError(f"{source}: {key} = {value!r} repeats an entry")
    return value


def _labelled_tables(document: Mapping[str, Any], key: str, source: str) -> dict[str, dict] | None:
    if key not in document:
        return None
    value = document[key]
    if not isinstance(value, Mapping) or not value:
        raise CampaignError(f"{source}: [{key}] must hold at least one [{key}.LABEL] table")
    for label, table in value.items():
        if not _LABEL.match(label):
            raise CampaignError(
                f"{source}: [{key}.{label}]: a label is 1-40 letters, digits, '_' or '-', "
                "starting with a letter or digit"
            )
        if not isinstance(table, Mapping):
            raise CampaignError(f"{source}: {key}.{label} must be a table")
    return {label: dict(table) for label, table in value.items()}


def name_and_description(
    document: Mapping[str, Any], longest: int, *, source: str, error: type[Exception]
) -> tuple[str, str]:
    """The ``name`` of a campaign or SBC file (it names the output folder) and ``description``."""
    name = document.get("name")
    # Letters and digits as str.isalnum has them, then also "_", "-" and ".".
    if not isinstance(name, str) or not re.fullmatch(rf"[^\W_][\w.-]{{0,{longest - 1}}}", name):
        raise error(
            f"{source}: name = {name!r}: must be 1-{longest} letters, digits, '_', '-' or '.', "
            "starting with a letter or digit (it names the output folder)"
        )
    description = document.get("description", "")
    if not isinstance(description, str):
        raise error(f"{source}: description = {description!r}: must be a string")
    return name, description


def read_run_document(
    path: str | Path, *, source: str = "", error: type[Exception] = CampaignError
) -> tuple[dict[str, Any], Path]:
    """A run file as plain data and its folder; ``error`` (prefixed by ``source``) if unreadable."""
    path = Path(path).resolve()
    try:
        document = read_toml(path, what="run file", error=error)
    except error as err:
        raise error(f"{source}: {err}" if source else str(err)) from None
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


def _unique_labels(labels: list[str]) -> list[str]:
    seen: dict[str, int] = {}
    out = []
    for label in labels:
        seen[label] = seen.get(label, 0) + 1
        out.append(label if seen[label] == 1 else f"{label}-{seen[label]}")
    return out


def _grid(document: Mapping[str, Any], *, source: str, base: Path) -> tuple:
    """The grid axes and sampler table, the base run file's where the campaign leaves one out."""
    from bayes_tactile.data.csv_reader import BUILTIN_DATASETS
    from bayes_tactile.inference.priors.files import SHIPPED_PRIORS

    base_doc: dict[str, Any] = {}
    base_dir = base
    if "base" in document:
        base_file = document["base"]
        if not isinstance(base_file, str) or not base_file:
            raise CampaignError(f"{source}: base = {base_file!r}: must be a run file path")
        base_doc, base_dir = read_run_document(base / base_file, source=f"{source}: base")

    def base_table(key: str) -> dict[str, Any]:
        return dict(
            get_table(base_doc, key, source=f"{source}: base run file", error=CampaignError)
        )

    def inputs(axis: str, name: str, key: str, shipped: Iterable[str]) -> list[str]:
        """The ``axis`` list of the file, else the base run file's ``[name] key``."""
        given = _string_list(document, axis, source)
        if given is not None:
            return [_resolve_input(v, base, shipped) for v in given]
        if key not in base_table(name):
            raise CampaignError(
                f"{source}: give {axis} = [...] (or a base run file with [{name}] {key})"
            )
        return [_resolve_input(base_table(name)[key], base_dir, shipped)]

    datasets = inputs("datasets", "data", "dataset", BUILTIN_DATASETS)
    priors = inputs("priors", "prior", "file", SHIPPED_PRIORS)

    seeds = document.get("seeds")
    if seeds is None:
        seeds = [base_table("sampler").get("seed", SamplerSettings.seed)]
    if (
        not isinstance(seeds, list)
        or not seeds
        or not all(isinstance(s, int) and not isinstance(s, bool) and s >= 0 for s in seeds)
        or len(set(seeds)) != len(seeds)
    ):
        raise CampaignError(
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
    sampler.update(get_table(document, "sampler", source=source, error=CampaignError))
    return datasets, designs, priors, likelihoods, seeds, sampler


def campaign_from_mapping(
    document: Mapping[str, Any], *, source: str, base: Path, out: str | Path | None = None
) -> Campaign:
    """Validate a parsed campaign file (relative paths from ``base``) and build its members.

    ``out`` defaults to ``base / name``. Raises :class:`CampaignError` for an invalid
    key, :class:`~bayes_tactile.workflows.config.ConfigError` for an invalid member.
    """
    check_keys(document, _TOP_KEYS, source=source, error=CampaignError)
    name, description = name_and_description(document, 40, source=source, error=CampaignError)
    datasets, designs, priors, likelihoods, seeds, sampler = _grid(
        document, source=source, base=base
    )
    # Every member is built (its run configuration and data) before any runs.
    check_memory(
        f"{source}: members (datasets x designs x priors x likelihoods x seeds)",
        math.prod(map(len, (datasets, designs, priors, likelihoods, seeds))),
        bytes_each=RUN_MEMBER_BYTES,
        what="planned members",
        error=CampaignError,
    )
    out_dir = Path(out) if out is not None else base / name
    axes: dict[str, list[Any]] = {
        "dataset": _unique_labels([_input_label(d) for d in datasets]),
        "design": list(designs),
        "prior": _unique_labels([_input_label(p) for p in priors]),
        "likelihood": list(likelihoods),
        "seed": list(seeds),
    }
    members = []
    used_names: set[str] = set()
    for point in itertools.product(
        zip(datasets, axes["dataset"], strict=True),
        designs.items(),
        zip(priors, axes["prior"], strict=True),
        likelihoods.items(),
        seeds,
    ):
        (dataset, dataset_label), (design_label, design), (prior, prior_label) = point[:3]
        (likelihood_label, likelihood), seed = point[3:]
        labels = [dataset_label, design_label, prior_label, likelihood_label]
        member_name = _member_name([*labels, f"s{seed}"])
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
        members.append(
            build_member(
                run_doc,
                root=out_dir / "members",
                settings=dict(zip(axes, [*labels, seed], strict=True)),
                source=f"{source} (member {member_name})",
                base=base,
            )
        )
    return Campaign(name, description, source, out_dir.resolve(), tuple(members), axes)


def load_campaign(path: str | Path, *, out: str | Path | None = None) -> Campaign:
    """Read and validate a campaign file (errors as :func:`campaign_from_mapping`)."""
    path = Path(path)
    document = read_toml(path, what="campaign file", error=CampaignError)
    return campaign_from_mapping(document, source=str(path), base=path.resolve().parent, out=out)
