"""A finished run directory read back: summary, configuration, posterior, chains (SI).

:func:`load_run` is the one reader of what :func:`bayes_tactile.workflows.run.run`
wrote. It verifies every file against its writer's format and against the SHA-256
seal in ``summary.json`` (:func:`seal_summary`), so a damaged, edited or older-layout
file is refused with one line naming it.
"""

from __future__ import annotations

import dataclasses
import functools
import hashlib
import json
import math
import os
from collections.abc import Mapping, Sequence
from pathlib import Path
from typing import Any

import numpy as np

from bayes_tactile.data.csv_reader import load_dataset
from bayes_tactile.data.measurements import Dataset, dataset_from_arrays
from bayes_tactile.inference.draws import Draws
from bayes_tactile.inference.likelihood import LikelihoodConfig
from bayes_tactile.inference.sampler.settings import SamplerSettings
from bayes_tactile.io import inference_data
from bayes_tactile.io.errors import UserError
from bayes_tactile.physics import parameters
from bayes_tactile.physics.design import PAPER, SensorDesign, SensorSpec
from bayes_tactile.rundir import display
from bayes_tactile.rundir.posterior_file import fixed_parameters, read_posterior_file, to_si

__all__ = [
    "Run",
    "RunDirectoryError",
    "ChangedFileError",
    "load_run",
    "seal_summary",
    "resolved_config_hash",
    "file_sha256",
    "sealed_file",
    "INTEGRITY",
    "FAILED",
    "non_finite_entries",
    "without_non_finite",
    "LINEAR_PARAMETERS",
]

#: Parameters the sampler moves on their natural scale; every other sampled parameter
#: is stored in ``chain.h5`` as its logarithm (``physics.parameters``, ``scale``).
LINEAR_PARAMETERS = parameters.LINEAR

_REQUIRED = ("summary.json", "config.json", "posterior.nc")
#: The ``status`` of a run whose results hold a non-finite value (``failure`` says which).
FAILED = "failed"
#: Key of ``summary.json`` holding the hashes that tie the run's files together.
INTEGRITY = "integrity"
#: Files whose bytes ``integrity`` hashes (``summary.json`` hashes its own content).
SEALED_FILES = ("posterior.nc", "config.json")
#: Files ``integrity`` also hashes when the run wrote them: the checkpoint (the report's
#: traces and autocorrelation times) and the run file as given (shown in the report).
#: A seal without them (bayes_tactile 0.8.0 before they were sealed) leaves them unread.
SEALED_IF_PRESENT = ("chain.h5", "config.toml")
#: Keys of config.json that RunConfig.to_dict() does not produce (added by the run).
_ADDED_CONFIG_KEYS = ("config_hash", "data_sha256", "prior_sha256", "written_by")
#: Keys of config.json that describe and do not change the run (not in its hash).
_COSMETIC_CONFIG_KEYS = ("description", "sensor")


class RunDirectoryError(UserError, ValueError):
    """A run directory that is missing files or whose files disagree (names the file)."""


class ChangedFileError(RunDirectoryError):
    """A file of a finished run that is not the one the run sealed (edited, or a link)."""


@dataclasses.dataclass(frozen=True, eq=False, repr=False)
class Run(display.Headline):
    """A finished calibration run.

    ``summary`` and ``config`` are ``summary.json`` and ``config.json``; ``dataset`` the
    data the run was fitted to (SI, ``dC`` as ``C - C0``); ``posterior_file``
    ``posterior.nc`` read into memory (an ``xarray.DataTree``); ``messages`` what the
    loader noticed (a data file changed since the run, ...).
    """

    path: Path
    summary: Mapping[str, Any]
    config: Mapping[str, Any]
    design: SensorDesign
    likelihood: LikelihoodConfig
    dataset: Dataset
    posterior_file: Any
    messages: tuple[str, ...] = ()

    def _headline(self) -> tuple[dict[str, Any], list[tuple[str, str, str, str]]]:
        s = self.summary
        fields = {
            "name": self.name,
            "path": str(self.path),
            "status": s.get("status"),
            "converged": self.converged,
            "draws": f"{s.get('ensembles')} ensembles x {s.get('walkers')} walkers x "
            f"{s.get('steps')} steps",
        }
        return fields, display.parameter_rows(s)

    @functools.cached_property
    def idata(self) -> Any:
        """``posterior.nc`` as the installed ArviZ's type (InferenceData 0.23, DataTree 1.x)."""
        return inference_data.to_arviz(self.posterior_file)

    @property
    def name(self) -> str:
        """The run's name (from the run file)."""
        return str(self.summary.get("name") or self.config.get("name") or self.path.name)

    @property
    def sensor(self) -> SensorSpec:
        """The sensor the run calibrated: its design and name, ``source`` the run."""
        stated = self.config.get("sensor") or {}
        return SensorSpec(
            design=self.design,
            name=str(stated.get("name", "paper-20um" if self.design == PAPER else "unnamed")),
            units="um",
            eps_r_source=str(stated.get("eps_r_source", "")),
            source=f"run {self.path}",
        )

    @property
    def converged(self) -> bool:
        """Whether the sampler's convergence criterion was met (``summary.json``)."""
        return bool(self.summary.get("converged", False))

    @property
    def parameter_names(self) -> tuple[str, ...]:
        """Parameters of the posterior group, in file order, then the fixed ones."""
        names = [str(n) for n in self.posterior_file.posterior.data_vars]
        fixed = fixed_parameters(self.posterior_file)
        return tuple(names + [n for n in fixed if n not in names])

    def draws(self, names: Sequence[str] | None = None, max_draws: int | None = None) -> Draws:
        """Posterior draws, flattened over ensembles: a :class:`Draws`, ``name -> (ndraws,)``, SI.

        A fixed parameter comes as its value repeated. ``names``: default every
        variable; ``max_draws``: keep at most this many, evenly spaced.
        """
        if names is None and max_draws is None:
            return self._all_draws
        posterior = self.posterior_file
        flat = _flatten(posterior.posterior, names, max_draws, fixed_parameters(posterior))
        return Draws(flat, model=names is None)

    @functools.cached_property
    def _all_draws(self) -> Draws:
        posterior = self.posterior_file
        return Draws(_flatten(posterior.posterior, None, None, fixed_parameters(posterior)))

    def prior_draws(self, names: Sequence[str] | None = None) -> dict[str, np.ndarray]:
        """Draws of the prior stored with the run, ``{name: ndarray, shape (ndraws,)}``, SI."""
        posterior = self.posterior_file
        if "prior" not in inference_data.group_names(posterior):
            return {}
        return _flatten(posterior.prior, names, None, fixed_parameters(posterior))

    def chains(self) -> tuple[list[np.ndarray], tuple[str, ...]]:
        """Every step (steps, walkers, ndim) of every ensemble in ``chain.h5``, SI, and the names.

        Refused (:class:`RunDirectoryError`) when the file is missing, unsealed, edited,
        unreadable or not the chain behind ``posterior.nc``.
        """
        import emcee

        path = self.path / "chain.h5"
        names = tuple(self.summary["sampled"])
        if not path.is_file() and not path.is_symlink():
            raise RunDirectoryError(f"{path}: no chain file (traces need it)")
        if sealed_file(self.summary, self.path, "chain.h5") is None:
            raise RunDirectoryError(
                f"{path}: not covered by this run's seal (summary.json records no SHA-256 of "
                "it: a run of an earlier version), so it is not read; run again with --force "
                "for traces"
            )
        log_scale = np.array([n not in LINEAR_PARAMETERS for n in names])
        chains = []
        for k in range(int(self.summary["ensembles"])):
            try:
                backend = emcee.backends.HDFBackend(str(path), name=f"ensemble_{k}", read_only=True)
                raw = backend.get_chain()
            except (OSError, KeyError, AttributeError, ValueError) as err:
                raise RunDirectoryError(f"{path}: cannot read ensemble_{k} ({err})") from None
            if raw.ndim != 3 or raw.shape[2] != len(names):
                raise RunDirectoryError(
                    f"{path}: ensemble_{k} has shape {raw.shape}; "
                    f"expected (steps, walkers, {len(names)})"
                )
            with np.errstate(over="ignore"):
                chains.append(np.where(log_scale, np.exp(np.where(log_scale, raw, 0.0)), raw))
        self._check_chains(chains, names, path)
        return chains, names

    def _check_chains(self, chains: list[np.ndarray], names: tuple[str, ...], path: Path) -> None:
        burn = int(self.summary["burn_in"])
        post = self.posterior_file.posterior
        for k, chain in enumerate(chains):
            if chain.shape[0] <= burn:
                raise RunDirectoryError(
                    f"{path}: ensemble_{k} has {chain.shape[0]} steps, burn-in is {burn}"
                )
            first = chain[burn, 0]
            fixed = fixed_parameters(self.posterior_file)
            stored = np.array(
                [fixed[n] if n in fixed else float(to_si(post[n])[k, 0]) for n in names]
            )
            if not np.allclose(first, stored, rtol=1e-9, atol=0.0):
                raise RunDirectoryError(
                    f"{path}: ensemble_{k} does not match posterior.nc (first kept draw "
                    f"{dict(zip(names, first.tolist(), strict=True))} vs "
                    f"{dict(zip(names, stored.tolist(), strict=True))})"
                )


def _flatten(
    group: Any,
    names: Sequence[str] | None,
    max_draws: int | None,
    fixed: Mapping[str, float] | None = None,
) -> dict[str, np.ndarray]:
    """Draws of ``group`` in SI, fixed parameters repeated; a per-test variable (ndraws, tests)."""
    fixed = dict(fixed or {})
    present = [str(n) for n in group.data_vars]
    if names is None:
        names = present + [n for n in fixed if n not in present]
    names = list(names)
    missing = [n for n in names if n not in group and n not in fixed]
    if missing:
        raise KeyError(f"no {missing} among {present + list(fixed)}")
    size = int(np.prod([group.sizes[d] for d in ("chain", "draw")]))
    out = {
        str(n): to_si(group[n]).reshape(size, *group[n].shape[2:])
        if n in group
        else np.full(size, fixed[n])
        for n in names
    }
    if max_draws is not None and out:
        if max_draws < size:
            keep = np.unique(np.linspace(0, size - 1, int(max_draws)).round().astype(int))
            out = {n: v[keep] for n, v in out.items()}
    return out


def _read_json(path: Path) -> dict[str, Any]:
    try:
        data = json.loads(path.read_text(encoding="utf-8"))
    except (ValueError, OSError) as err:  # JSONDecodeError and UnicodeDecodeError are ValueErrors
        raise RunDirectoryError(
            f"{path}: not valid JSON, truncated or damaged ({type(err).__name__}: {err})"
        ) from None
    if not isinstance(data, dict):
        raise RunDirectoryError(
            f"{path}: holds a JSON {type(data).__name__}; the run writes a JSON object"
        )
    return data


def file_sha256(path: Path) -> str:
    """SHA-256 (hex) of the bytes of ``path``."""
    with open(path, "rb") as fh:
        return hashlib.file_digest(fh, "sha256").hexdigest()


def _content_sha256(summary: Mapping[str, Any]) -> str:
    """SHA-256 of the summary without its ``integrity`` (canonical JSON: sorted, compact)."""
    rest = {k: v for k, v in summary.items() if k != INTEGRITY}
    text = json.dumps(rest, sort_keys=True, separators=(",", ":"), allow_nan=False)
    return hashlib.sha256(text.encode("utf-8")).hexdigest()


def seal_summary(summary: Mapping[str, Any], directory: str | Path) -> dict[str, Any]:
    """``summary`` with ``integrity``: the SHA-256 of the sealed files' bytes and of itself."""
    directory = Path(directory)
    out = {k: v for k, v in summary.items() if k != INTEGRITY}
    seal = {name: file_sha256(directory / name) for name in SEALED_FILES}
    for name in SEALED_IF_PRESENT:
        path = directory / name
        if path.is_file() and not path.is_symlink():
            seal[name] = file_sha256(path)
    seal["summary.json"] = _content_sha256(out)
    out[INTEGRITY] = seal
    return out


def non_finite_entries(value: Any, where: str = "") -> list[str]:
    """The keys (``parameters.C1.r_hat``, ``tau[0]``) of ``value`` holding NaN or infinity."""
    if isinstance(value, float):
        return [] if math.isfinite(value) else [where or "value"]
    if isinstance(value, Mapping):
        found = []
        for key, item in value.items():
            found += non_finite_entries(item, f"{where}.{key}" if where else str(key))
        return found
    if isinstance(value, (list, tuple)):
        found = []
        for i, item in enumerate(value):
            found += non_finite_entries(item, f"{where}[{i}]")
        return found
    return []


def without_non_finite(value: Any) -> Any:
    """``value`` with every NaN or infinity replaced by None (JSON ``null``)."""
    if isinstance(value, float):
        return value if math.isfinite(value) else None
    if isinstance(value, Mapping):
        return {key: without_non_finite(item) for key, item in value.items()}
    if isinstance(value, (list, tuple)):
        return [without_non_finite(item) for item in value]
    return value


def resolved_config_hash(config: Mapping[str, Any]) -> str:
    """The configuration hash of a ``config.json`` (as ``RunConfig.config_hash`` computes it)."""
    skip = (*_ADDED_CONFIG_KEYS, *_COSMETIC_CONFIG_KEYS)
    data = {k: v for k, v in config.items() if k not in skip}
    data["sampler"] = {k: v for k, v in data["sampler"].items() if k != "progress"}
    return hashlib.sha256(json.dumps(data, sort_keys=True).encode()).hexdigest()


def _is_int(value: Any, low: int) -> bool:
    return isinstance(value, int) and not isinstance(value, bool) and value >= low


def _is_strings(value: Any) -> bool:
    return isinstance(value, list) and all(isinstance(item, str) for item in value)


def _is_number(value: Any) -> bool:
    return isinstance(value, (int, float)) and not isinstance(value, bool) and math.isfinite(value)


def _check_summary(summary: Mapping[str, Any], path: Path) -> None:
    """Refuse a summary.json that is not in the run writer's format (names the key)."""

    def bad(key: str, allowed: str) -> RunDirectoryError:
        shown = repr(summary.get(key, "<missing>"))
        shown = shown if len(shown) <= 60 else shown[:57] + "..."
        return RunDirectoryError(f"{path}: {key} = {shown}; the run writes {allowed}")

    if not isinstance(summary.get("status"), str):
        raise bad("status", "a string")
    if summary["status"] == FAILED:
        raise RunDirectoryError(
            f"{path}: the run failed ({summary.get('failure', 'no reason recorded')}); it has "
            "no results to read: change the run file and run again with --force"
        )
    if not isinstance(summary.get("converged"), bool):
        raise bad("converged", "true or false")
    for key, low in (("ensembles", 1), ("walkers", 2), ("steps", 1), ("burn_in", 0), ("thin", 1)):
        if not _is_int(summary.get(key), low):
            raise bad(key, f"an integer >= {low}")
    if not (_is_strings(summary.get("sampled")) and summary["sampled"]):
        raise bad("sampled", "a list of parameter names")
    for key in ("name", "config_hash"):
        if not isinstance(summary.get(key), str):
            raise bad(key, "a string")
    parameters = summary.get("parameters")
    if not (isinstance(parameters, dict) and parameters):
        raise bad("parameters", "an object of per-parameter statistics")
    for name, entry in parameters.items():
        if not isinstance(entry, dict):
            raise RunDirectoryError(
                f"{path}: parameters.{name} is not an object of statistics (mean, q05, q50, ...)"
            )
        for stat in ("mean", "sd", "q05", "q50", "q95"):
            if not _is_number(entry.get(stat)):
                raise RunDirectoryError(
                    f"{path}: parameters.{name}.{stat} = {entry.get(stat, '<missing>')!r}; the "
                    "run writes a finite number"
                )
        if not isinstance(entry.get("unit"), str):
            raise RunDirectoryError(f"{path}: parameters.{name}.unit is not a string")
    missing = [n for n in summary["sampled"] if n not in parameters]
    if missing:
        raise RunDirectoryError(f"{path}: sampled parameters {missing} have no statistics")
    if "messages" in summary and not _is_strings(summary["messages"]):
        raise bad("messages", "a list of strings")


def _old_layout(path: Path, what: str, version: str) -> RunDirectoryError:
    """The refusal of a run directory of an older layout: its version and what to do."""
    return RunDirectoryError(
        f"{path}: {what}: a run directory of bayes_tactile {version}, whose layout this "
        "version does not read; run it again with this version "
        "(bayes-tactile run RUN_FILE --force)"
    )


def _check_integrity(summary: Mapping[str, Any], root: Path) -> None:
    """Compare the hashes in summary.json with the files."""
    seal = summary.get(INTEGRITY)
    if seal is None:
        raise _old_layout(root / "summary.json", "no file hashes", "0.2")
    names = ("summary.json", *SEALED_FILES)
    if not (isinstance(seal, dict) and all(isinstance(seal.get(n), str) for n in names)):
        raise RunDirectoryError(
            f"{root / 'summary.json'}: {INTEGRITY} is damaged; the run writes the SHA-256 of "
            f"{list(names)}"
        )
    if _content_sha256(summary) != seal["summary.json"]:
        raise RunDirectoryError(
            f"{root / 'summary.json'}: edited since the run wrote it (its content no longer has "
            f"the SHA-256 {seal['summary.json'][:12]}... recorded in it); its numbers cannot be "
            "trusted: run again with --force"
        )
    for name in SEALED_FILES:
        actual = file_sha256(root / name)
        if actual != seal[name]:
            raise RunDirectoryError(
                f"{root / name}: changed since the run wrote it (SHA-256 {actual[:12]}..., "
                f"summary.json records {seal[name][:12]}...); run again with --force"
            )
    sealed_file(summary, root, "config.toml")


def sealed_file(summary: Mapping[str, Any], root: Path, name: str) -> Path | None:
    """``root / name`` if it is the file the run sealed; None if it is absent or unsealed.

    Raises :class:`ChangedFileError` for a symbolic link or bytes the run did not seal.
    """
    path = root / name
    if path.is_symlink():
        raise ChangedFileError(
            f"{path}: a symbolic link, not the file the run wrote; it is not read (move it "
            "away, or run again with --force)"
        )
    expected = summary.get(INTEGRITY, {}).get(name)
    if not path.is_file() or not isinstance(expected, str):
        return None
    actual = file_sha256(path)
    if actual != expected:
        raise ChangedFileError(
            f"{path}: changed since the run wrote it (SHA-256 {actual[:12]}..., summary.json "
            f"records {expected[:12]}...); it is not read: run again with --force"
        )
    return path


#: Keys of the retired tau-stable stopping rule, which finished runs may record.
_RETIRED_SAMPLER_KEYS = ("tau_rtol", "tau_stability")


def _check_config(config: Mapping[str, Any], path: Path) -> tuple[SensorDesign, LikelihoodConfig]:
    """Refuse a config.json whose design, likelihood or sampler the package would refuse."""
    for key in ("name", "dataset", "prior", "config_hash"):
        if not isinstance(config.get(key), str):
            shown = repr(config.get(key, "<missing>"))[:60]
            raise RunDirectoryError(f"{path}: {key} = {shown}; the run writes a string")
    tables = {}
    for key in ("design", "likelihood", "sampler"):
        if not isinstance(config.get(key), dict):
            raise RunDirectoryError(f"{path}: [{key}] is missing or not a table")
        tables[key] = config[key]
    try:
        design = SensorDesign(**tables["design"])
    except (TypeError, ValueError) as err:
        raise RunDirectoryError(f"{path}: [design] is not usable ({err})") from None
    likelihood = _likelihood(tables["likelihood"], path)
    if "stop" not in tables["sampler"]:
        raise _old_layout(path, "[sampler] records no stop rule", "0.6 or earlier")
    # A retired stop = "tau-stable" (and its keys): the other settings checked under "ess".
    sampler = {k: v for k, v in tables["sampler"].items() if k not in _RETIRED_SAMPLER_KEYS}
    if sampler["stop"] == "tau-stable":
        sampler["stop"] = "ess"
    try:
        SamplerSettings(**sampler)
    except (TypeError, ValueError) as err:
        raise RunDirectoryError(f"{path}: [sampler] is not usable ({err})") from None
    return design, likelihood


def _check_posterior(posterior: Any, summary: Mapping[str, Any], path: Path) -> None:
    """Refuse a posterior.nc without what the loader's users read."""
    groups = set(inference_data.group_names(posterior))
    for group in ("posterior", "observed_data", "constant_data"):
        if group not in groups:
            raise RunDirectoryError(f"{path}: no {group} group (the run writes one)")
    if "U" not in posterior.constant_data:
        raise RunDirectoryError(f"{path}: constant_data has no displacements U")
    post = posterior.posterior
    missing = [n for n in summary["sampled"] if n not in post]
    if missing:
        raise RunDirectoryError(
            f"{path}: the sampled parameters {missing} are missing from the posterior group "
            f"(it holds {[str(n) for n in post.data_vars]})"
        )
    chains = int(post.sizes.get("chain", 0))
    if chains != summary["ensembles"] or int(post.sizes.get("draw", 0)) < 1:
        raise RunDirectoryError(
            f"{path}: the posterior holds {chains} chains of {int(post.sizes.get('draw', 0))} "
            f"draws; summary.json records {summary['ensembles']} ensembles"
        )
    varies = any(np.ptp(post[n].values) > 0 for n in post.data_vars)
    if varies and "relative_ess" not in post.attrs:
        raise _old_layout(path, "the posterior has no relative_ess", "0.3 or earlier")


def _read_posterior(path: Path) -> Any:
    """posterior.nc read in full (a damaged compressed chunk is found here, named)."""
    try:
        return read_posterior_file(path)
    except Exception as err:  # h5py and xarray raise OSError, ValueError, RuntimeError, ...
        raise RunDirectoryError(
            f"{path}: cannot read ({type(err).__name__}: {err})".splitlines()[0]
        ) from None


def _likelihood(table: Mapping[str, Any], source: Path) -> LikelihoodConfig:
    try:
        return LikelihoodConfig.from_dict(table)
    except (TypeError, ValueError) as err:
        raise RunDirectoryError(
            f"{source}: likelihood is not in the run writer's format ({err})"
        ) from None


def _dataset(
    config: Mapping[str, Any], summary: Mapping[str, Any], posterior: Any, messages: list[str]
) -> Dataset:
    """Return the fitted data: the data file when unchanged, else the arrays in posterior.nc."""
    name = str(config.get("dataset", "data"))
    expected = summary.get("data_sha256")
    try:
        dataset = load_dataset(name)
    except (ValueError, OSError) as err:
        messages.append(
            f"data file {name} cannot be read now ({err}); using the data stored in posterior.nc"
        )
    else:
        if expected is None or dataset.sha256 == expected:
            return dataset
        messages.append(
            f"data file {name} changed since the run (sha256 {dataset.sha256[:12]}... vs "
            f"{str(expected)[:12]}...); using the data stored in posterior.nc"
        )
    observed = posterior.observed_data
    U = np.asarray(posterior.constant_data["U"].values, dtype=float)
    columns = {k: np.asarray(observed[k].values, dtype=float) for k in ("F", "dC") if k in observed}
    return dataset_from_arrays(U, columns.get("F"), columns.get("dC"), name=Path(name).stem)


def load_run(path: str | os.PathLike[str]) -> Run:
    """Read and verify a finished run directory written by ``bayes-tactile run``.

    Raises
    ------
    RunDirectoryError
        (a ``ValueError``) the directory does not exist or lacks ``summary.json``,
        ``config.json`` or ``posterior.nc`` (an unfinished run has no summary), or a
        file is unreadable, not in its writer's format, or edited since the run (its
        hash); the message names the file.
    """
    root = Path(path)
    if not root.is_dir():
        raise RunDirectoryError(f"{root}: no such run directory")
    for name in _REQUIRED:
        if not (root / name).is_file():
            hint = (
                " (the run has not finished: run it again to resume)"
                if name == "summary.json"
                else ""
            )
            raise RunDirectoryError(f"{root}: missing {name}{hint}")
    summary = _read_json(root / "summary.json")
    _check_summary(summary, root / "summary.json")
    _check_integrity(summary, root)
    config = _read_json(root / "config.json")
    design, likelihood = _check_config(config, root / "config.json")
    try:
        recomputed = resolved_config_hash(config)
    except (TypeError, KeyError, AttributeError, ValueError):
        recomputed = None
    if not (summary["config_hash"] == config["config_hash"] == recomputed):
        raise RunDirectoryError(
            f"{root / 'config.json'}: not the configuration of this run (its content hashes "
            f"to {str(recomputed)[:12]}..., it records {config['config_hash'][:12]}..., "
            f"summary.json {summary['config_hash'][:12]}...); run again with --force"
        )
    posterior = _read_posterior(root / "posterior.nc")
    _check_posterior(posterior, summary, root / "posterior.nc")
    messages: list[str] = []
    dataset = _dataset(config, summary, posterior, messages)
    return Run(
        path=root,
        summary=summary,
        config=config,
        design=design,
        likelihood=likelihood,
        dataset=dataset,
        posterior_file=posterior,
        messages=tuple(messages),
    )
