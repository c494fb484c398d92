"""SBC files: which run's pipeline is checked, how many replicates, how they are tested.

The format is described in docs/reference/compare-campaign-sbc.md. Its
``[simulate.likelihood]`` makes the simulation differ from the fit on purpose: the
tests check that SBC detects such a mismatch.
"""

from __future__ import annotations

import dataclasses
from collections.abc import Mapping
from pathlib import Path
from typing import Any

import numpy as np

from bayes_tactile.inference.likelihood import LikelihoodConfig, likelihood_from_mapping
from bayes_tactile.io.errors import ConfigError
from bayes_tactile.io.limits import RUN_MEMBER_BYTES, check_memory
from bayes_tactile.io.toml import check_keys, get_bool, get_float, get_int, get_table, read_toml
from bayes_tactile.physics.parameters import DERIVED
from bayes_tactile.workflows.campaign.config import name_and_description, read_run_document
from bayes_tactile.workflows.config import RunConfig, run_config_from_mapping

_KEYS = {"name", "description", "run", "replicates", "draws", "seed", "parameters"}
_KEYS |= {"displacements_um", "bins", "alpha", "keep_checkpoints", "sampler", "simulate"}

#: The most replicates an SBC file may ask for: every replicate is planned (truth
#: and data drawn) before any runs.
MAX_REPLICATES = 100_000


class SBCError(ConfigError):
    """An invalid SBC file (names the file, the key, the value and what is allowed)."""


@dataclasses.dataclass(frozen=True)
class SBCConfig:
    """A parsed SBC file.

    ``run_document`` is the run file under test (paths resolved, sampler overrides
    applied) and ``run`` its configuration; ``draws`` is ``L``; replicate ``n`` uses
    ``SeedSequence([seed, n])``; ``U`` (metres) are the simulated displacements.
    ``layout`` is the run's dataset when it has an absolute ``C`` column (and no
    ``displacements_um``): the simulated files then have its tests, zero readings
    and reading order, each test's true ``C0`` the mean of its zero readings (under
    ``C0``'s flat prior the other parameters' posterior does not depend on it, so
    it is not ranked).
    """

    name: str
    description: str
    source: str
    run_document: dict[str, Any]
    run: RunConfig
    run_file: str
    replicates: int
    draws: int
    seed: int
    parameters: tuple[str, ...]
    U: np.ndarray
    bins: int | None
    alpha: float
    keep_checkpoints: bool
    simulate_likelihood: LikelihoodConfig
    out: Path
    layout: Any = None

    @property
    def misspecified(self) -> bool:
        """Whether the simulation's noise model differs from the fit's on purpose."""
        return self.simulate_likelihood != self.run.likelihood


def _run_under_test(
    document: Mapping[str, Any], *, source: str, base: Path
) -> tuple[dict[str, Any], RunConfig]:
    """The run file named by ``run``, its paths resolved and ``[sampler]`` overrides applied."""
    from bayes_tactile.data.csv_reader import BUILTIN_DATASETS
    from bayes_tactile.inference.priors.files import SHIPPED_PRIORS

    run_file = document.get("run")
    if not isinstance(run_file, str) or not run_file:
        raise SBCError(f"{source}: run = {run_file!r}: give the run file under test")
    run_doc, run_base = read_run_document(base / run_file, source=f"{source}: run", error=SBCError)
    run_doc = dict(run_doc)
    for table, key, builtin in (
        ("data", "dataset", BUILTIN_DATASETS),
        ("prior", "file", SHIPPED_PRIORS),
        ("sensor", "file", ()),
    ):
        if table not in run_doc:
            continue  # an absent [sensor] stays absent (the run may have a [design])
        sub = dict(run_doc[table]) if isinstance(run_doc[table], Mapping) else {}
        if isinstance(sub.get(key), str) and sub[key] not in builtin:
            sub[key] = str((run_base / sub[key]).resolve())
        run_doc[table] = sub
    overrides = get_table(document, "sampler", source=source, error=SBCError)
    run_doc["sampler"] = {**run_doc.get("sampler", {}), **overrides}
    run_cfg = run_config_from_mapping(run_doc, source=f"{source} (run {run_file})", base=run_base)
    return run_doc, run_cfg


def _displacements(document: Mapping[str, Any], run_cfg: RunConfig, source: str) -> np.ndarray:
    """``displacements_um`` in metres (default: the run's dataset's), inside the model's domain."""
    from bayes_tactile.data.csv_reader import load_dataset
    from bayes_tactile.data.measurements import dataset_from_arrays
    from bayes_tactile.physics import model

    if "displacements_um" in document:
        values = document["displacements_um"]
        if (
            not isinstance(values, list)
            or not values
            or not all(isinstance(v, (int, float)) and not isinstance(v, bool) for v in values)
        ):
            raise SBCError(f"{source}: displacements_um = {values!r}: must be a list of numbers")
        U = np.asarray(values, dtype=float) * 1e-6
    else:
        U = load_dataset(run_cfg.dataset).U
    try:
        model.check_displacement(U, run_cfg.design.H, name=f"{source}: displacements")
        dataset_from_arrays(U, F=np.ones_like(U), dC=np.ones_like(U), name="sbc")
    except ValueError as err:
        raise SBCError(str(err)) from None
    return U


def _simulation_likelihood(
    document: Mapping[str, Any], run_cfg: RunConfig, source: str
) -> LikelihoodConfig:
    """The noise model of the simulation: ``[simulate.likelihood]``, else the fit's."""
    simulate = get_table(document, "simulate", source=source, error=SBCError)
    check_keys(simulate, {"likelihood"}, source=source, table="simulate", error=SBCError)
    if "likelihood" not in simulate:
        return run_cfg.likelihood
    sim_likelihood = likelihood_from_mapping(
        simulate["likelihood"], source=f"{source} [simulate.likelihood]"
    )
    if sim_likelihood.names() != run_cfg.likelihood.names():
        raise SBCError(
            f"{source}: [simulate.likelihood] simulates {list(sim_likelihood.names())} but "
            f"the fit uses {list(run_cfg.likelihood.names())}; give the same observables"
        )
    return sim_likelihood


def _parameters(
    document: Mapping[str, Any], run_cfg: RunConfig, U: np.ndarray, sim: LikelihoodConfig, source
) -> tuple[str, ...]:
    """The parameters whose ranks are tested (default: the sampled ones and mu0)."""
    from bayes_tactile.data.measurements import dataset_from_arrays
    from bayes_tactile.inference.posterior import LogPosterior
    from bayes_tactile.inference.priors.files import load_prior

    prior = load_prior(run_cfg.prior)
    prior.require(sim.sampled_parameters(), f"{source} [simulate.likelihood]")
    dummy = dataset_from_arrays(U, F=np.ones_like(U), dC=-np.ones_like(U), name="sbc")
    sampled = LogPosterior(dummy, run_cfg.design, prior, run_cfg.likelihood).names
    default = list(sampled) + (["mu0"] if {"C1", "C2"} & set(sampled) else [])
    parameters = document.get("parameters", default)
    allowed = set(sampled) | set(DERIVED)
    if (
        not isinstance(parameters, list)
        or not parameters
        or any(not isinstance(p, str) or p not in allowed for p in parameters)
    ):
        raise SBCError(
            f"{source}: parameters = {parameters!r}: must be a list drawn from the sampled "
            f"parameters and their transforms {sorted(allowed)}"
        )
    return tuple(parameters)


def sbc_config_from_mapping(
    document: Mapping[str, Any],
    *,
    source: str,
    base: Path,
    replicates: int | None = None,
    out: str | Path | None = None,
) -> SBCConfig:
    """Validate a parsed SBC file (``replicates`` overrides the file's).

    Raises :class:`SBCError` for an invalid key, displacements outside the model's
    domain, unknown parameters or a simulation with other observables;
    :class:`~bayes_tactile.io.errors.ConfigError` for an invalid run file.
    """
    check_keys(document, _KEYS, source=source, error=SBCError)
    name, description = name_and_description(document, 60, source=source, error=SBCError)
    run_doc, run_cfg = _run_under_test(document, source=source, base=base)
    ints: dict[str, Any] = {"source": source, "error": SBCError}
    where = f"{source}: replicates" if replicates is None else f"--replicates (over {source})"
    if replicates is None:
        replicates = get_int(
            document, "replicates", default=100, minimum=1, maximum=MAX_REPLICATES, **ints
        )
    elif type(replicates) is not int or not 1 <= replicates <= MAX_REPLICATES:
        raise SBCError(f"{where} = {replicates!r}: must be an integer in [1, {MAX_REPLICATES}]")
    # Every replicate is planned (its truth, data and run configuration) before any runs.
    check_memory(
        where, replicates, bytes_each=RUN_MEMBER_BYTES, what="planned replicates", error=SBCError
    )
    L = get_int(document, "draws", default=99, minimum=1, **ints)
    seed = get_int(document, "seed", default=2018, minimum=0, **ints)
    bins = document.get("bins")
    if bins is not None and (
        isinstance(bins, bool) or not isinstance(bins, int) or bins < 2 or (L + 1) % bins
    ):
        raise SBCError(
            f"{source}: bins = {bins!r}: must be an integer >= 2 dividing draws + 1 = {L + 1}"
        )
    alpha = get_float(document, "alpha", default=0.01, **ints)
    if not 0 < alpha < 0.5:
        raise SBCError(f"{source}: alpha = {document['alpha']!r}: must be a number in (0, 0.5)")
    keep = get_bool(document, "keep_checkpoints", default=False, **ints)
    U = _displacements(document, run_cfg, source)
    sim_likelihood = _simulation_likelihood(document, run_cfg, source)
    layout = None
    if "displacements_um" not in document and "dC" in run_cfg.likelihood.names():
        from bayes_tactile.data.csv_reader import load_dataset

        dataset = load_dataset(run_cfg.dataset)
        if dataset.capacitance == "C":
            if run_cfg.likelihood.baseline.prior_sd is not None:
                raise SBCError(
                    f"{source}: the run's [likelihood.baseline] prior_sd centres C0's prior on "
                    "the data's zero readings, which a simulation cannot draw from; SBC an "
                    "absolute-C run with the flat prior"
                )
            layout = dataset
    out_dir = Path(out) if out is not None else base / name
    return SBCConfig(
        name=name,
        description=description,
        source=source,
        run_document=run_doc,
        run=run_cfg,
        run_file=str((base / document["run"]).resolve()),
        replicates=replicates,
        draws=L,
        seed=seed,
        parameters=_parameters(document, run_cfg, U, sim_likelihood, source),
        U=U,
        bins=bins,
        alpha=alpha,
        keep_checkpoints=keep,
        simulate_likelihood=sim_likelihood,
        out=out_dir.resolve(),
        layout=layout,
    )


def load_sbc_config(
    path: str | Path, *, replicates: int | None = None, out: str | Path | None = None
) -> SBCConfig:
    """Read and validate an SBC file (errors as :func:`sbc_config_from_mapping`)."""
    path = Path(path)
    document = read_toml(path, what="SBC file", error=SBCError)
    return sbc_config_from_mapping(
        document, source=str(path), base=path.resolve().parent, replicates=replicates, out=out
    )
