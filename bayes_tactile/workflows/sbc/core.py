"""Simulation-based calibration (SBC) of the whole calibration pipeline.

Talts, Betancourt, Simpson, Vehtari & Gelman (2018), "Validating Bayesian inference
algorithms with simulation-based calibration", arXiv:1804.06788. For replicate
``n = 1..N``:

1. draw ``theta_n`` from the prior of the run file under test;
2. simulate a dataset at the configured displacements with the likelihood's noise
   model (:func:`bayes_tactile.inference.likelihood.sample_noise`, the forward model of
   :mod:`bayes_tactile.physics.model`);
3. fit it with the full pipeline, :func:`bayes_tactile.workflows.run.run` (MAP start, K
   ensembles, run until 50 tau, burn-in and thinning by tau, so ``posterior.nc``
   holds near-independent draws);
4. thin the draws further to ``L`` evenly spaced ones and record the rank of each
   true value among them, ``r = #{draws < truth}`` in ``0..L`` (ties, which
   continuous parameters do not have, broken at random).

If the pipeline samples the posterior its model implies, every rank is uniform on
``0..L``. The replicates run as campaign members
(:func:`bayes_tactile.workflows.campaign.core.run_members`): in parallel, on a local pool or a
Dask cluster, resumable, a failing replicate recorded and the others finished.

Tests of uniformity, per parameter:

* the primary test: Pearson's chi-square on ``B`` bins of equal probability (``B``
  divides ``L + 1``, so each bin holds the same number of rank values, and the
  expected count ``N / B`` is at least 5, Cochran's rule), ``B - 1`` degrees of
  freedom; the p-values of the parameters are Holm-corrected (Holm 1979: controls
  the family-wise error for any dependence between the tests, which the parameters
  of one replicate certainly have), and a parameter is rejected when its
  corrected p-value is below ``alpha`` (1%);
* the picture: the ECDF of the fractional ranks minus the uniform CDF, with the
  simultaneous ``1 - alpha`` band of Säilynoja, Bürkner & Vehtari (2022),
  "Graphical test for discrete uniformity and its applications in goodness-of-fit
  evaluation and multiple sample comparison", Statistics and Computing 32, 32,
  computed by their simulation method for discrete ranks; an ECDF that leaves the
  band is rejected by their test at level ``alpha`` (also reported, with its
  p-value, as a second opinion);
* rank histograms with Talts et al.'s pointwise 99% binomial band per bin.

An SBC file (TOML, see ``runs/sbc-default.toml``)::

    name = "sbc-default"
    run = "paper-table1.toml"        # the run file whose pipeline is checked
    replicates = 200
    draws = 99                        # L
    seed = 2018
    # parameters = [...]              # default: the sampled parameters and mu0
    # displacements_um = [...]        # default: the run's dataset's displacements
    # bins = 20                       # default: see default_bins
    # alpha = 0.01
    # keep_checkpoints = false        # delete chain.h5 once a replicate is finished
    [sampler]                         # overrides of the run file's [sampler]
    progress = false
    [simulate.likelihood]             # optional: simulate with another noise model
    F = { family = "normal", sigma = 0.3, sigma_unit = "N" }   # (a deliberate mismatch)

``[simulate.likelihood]`` makes the simulation differ from the fit on purpose: an
SBC that is blind to such a mismatch would be worthless, so the tests check that
it is detected.

Outputs: replicate run directories under ``<out>/replicates/`` (each an ordinary run
plus ``data.csv``, the simulated dataset, and ``truth.json``), and in the report
folder ``ranks.csv``, ``sbc.json``, ``rank_histograms.png/pdf``,
``ecdf_difference.png/pdf``, ``index.html`` and ``README.md`` (a summary with the run
time).
"""

from __future__ import annotations

import argparse
import dataclasses
import datetime as _dt
import hashlib
import json
import os
import time
import tomllib
from collections.abc import Mapping, Sequence
from pathlib import Path
from typing import Any

import numpy as np
from scipy import stats

from bayes_tactile import __version__
from bayes_tactile.inference.likelihood import (
    LikelihoodConfig,
    likelihood_from_mapping,
    sample_noise,
)
from bayes_tactile.workflows.config import ConfigError, RunConfig, run_config_from_mapping

__all__ = [
    "thin_evenly",
    "rank_of_truth",
    "default_bins",
    "chi_square_uniformity",
    "holm",
    "ecdf_difference",
    "SimultaneousBand",
    "simultaneous_band",
    "ecdf_band_test",
    "uniformity_report",
    "SBCConfig",
    "load_sbc_config",
    "sbc_config_from_mapping",
    "simulate_observations",
    "dataset_csv",
    "plan_replicates",
    "replicate_ranks",
    "run_sbc",
    "SBCResult",
    "write_sbc_outputs",
    "register",
]


# --------------------------------------------------------------------------------------
# Rank statistics (pure numpy/scipy)
# --------------------------------------------------------------------------------------


def thin_evenly(draws: np.ndarray, L: int) -> np.ndarray:
    """``L`` draws evenly spaced through ``draws`` (the first and the last included).

    Parameters
    ----------
    draws : ndarray, shape (n,)
        Posterior draws of one quantity, chains concatenated (``posterior.nc`` order:
        ensemble, then step, then walker).
    L : int
        Draws to keep, ``1 <= L <= n``.

    Raises
    ------
    ValueError
        Fewer than ``L`` draws.
    """
    draws = np.asarray(draws, dtype=float).ravel()
    if L < 1 or draws.size < L:
        raise ValueError(f"{draws.size} posterior draws, fewer than the L = {L} the ranks need")
    index = np.round(np.linspace(0, draws.size - 1, L)).astype(int)
    return draws[index]


def rank_of_truth(draws: np.ndarray, truth: float, rng: np.random.Generator) -> int:
    """Count the ``draws`` below ``truth`` (``0..len(draws)``); ties broken uniformly at random."""
    draws = np.asarray(draws, dtype=float)
    below = int(np.sum(draws < truth))
    ties = int(np.sum(draws == truth))
    return below + (int(rng.integers(0, ties + 1)) if ties else 0)


def default_bins(n_replicates: int, L: int, *, max_bins: int = 20) -> int:
    """Bins of the chi-square test: the largest divisor of ``L + 1`` with ``N / B >= 5``, <= 20.

    Equal bins of whole rank values have equal probability under uniformity;
    an expected count of at least 5 per bin keeps the chi-square approximation
    good (Cochran 1954). At least 2 bins.
    """
    limit = max(2, min(max_bins, n_replicates // 5))
    divisors = [b for b in range(2, L + 2) if (L + 1) % b == 0 and b <= limit]
    return max(divisors) if divisors else 2


def chi_square_uniformity(ranks: np.ndarray, L: int, bins: int) -> tuple[float, int, float]:
    """Pearson's chi-square test of discrete uniformity of ``ranks`` on ``0..L``.

    Parameters
    ----------
    ranks : ndarray of int, shape (N,)
    L : int
    bins : int
        Must divide ``L + 1`` (equal-probability bins).

    Returns
    -------
    (statistic, degrees of freedom, p-value)

    Raises
    ------
    ValueError
        ``bins`` does not divide ``L + 1``, or a rank outside ``0..L``.
    """
    ranks = np.asarray(ranks)
    if (L + 1) % bins:
        raise ValueError(f"bins = {bins} does not divide L + 1 = {L + 1}")
    if ranks.size == 0 or ranks.min() < 0 or ranks.max() > L:
        raise ValueError(f"ranks must lie in 0..{L}")
    counts = np.bincount(ranks // ((L + 1) // bins), minlength=bins)
    expected = ranks.size / bins
    statistic = float(np.sum((counts - expected) ** 2) / expected)
    return statistic, bins - 1, float(stats.chi2.sf(statistic, bins - 1))


def holm(p_values: Sequence[float]) -> np.ndarray:
    """Holm's step-down adjusted p-values (family-wise error control under any dependence)."""
    p = np.asarray(p_values, dtype=float)
    m = p.size
    order = np.argsort(p)
    adjusted = np.empty(m)
    running = 0.0
    for k, i in enumerate(order):
        running = max(running, (m - k) * p[i])
        adjusted[i] = min(1.0, running)
    return adjusted


def ecdf_difference(ranks: np.ndarray, L: int) -> tuple[np.ndarray, np.ndarray]:
    """ECDF of the fractional ranks minus the uniform CDF, at ``z_i = i / (L + 1)``, ``i = 1..L``.

    ``ECDF(z_i)`` is the fraction of ranks below ``i``; under uniformity
    ``N ECDF(z_i)`` is Binomial(N, z_i).

    Returns
    -------
    z : ndarray, shape (L,)
    difference : ndarray, shape (L,)
    """
    ranks = np.asarray(ranks)
    z = np.arange(1, L + 1) / (L + 1)
    counts = np.cumsum(np.bincount(ranks, minlength=L + 1))[:-1]
    return z, counts / ranks.size - z


def _min_two_sided(counts: np.ndarray, n: int, z: np.ndarray) -> np.ndarray:
    """Smallest two-sided binomial tail probability over the evaluation points (last axis)."""
    lower = stats.binom.cdf(counts, n, z)
    upper = stats.binom.sf(counts - 1, n, z)
    return np.minimum(1.0, 2.0 * np.minimum(lower, upper)).min(axis=-1)


@dataclasses.dataclass(frozen=True)
class SimultaneousBand:
    """A simultaneous ``1 - alpha`` band for the ECDF of ``n`` uniform ranks on ``0..L``.

    Attributes
    ----------
    z : ndarray, shape (L,)
        Evaluation points ``i / (L + 1)``.
    lower, upper : ndarray, shape (L,)
        Band on the count of ranks below ``i`` (divide by ``n`` for the ECDF).
    gamma : float
        The adjusted pointwise level: the band is the central ``1 - gamma`` binomial
        interval at every point.
    simulated : ndarray
        The smallest pointwise two-sided tail probability of each simulated sample
        (the null distribution of the test statistic).
    n, L : int
    alpha : float
    """

    z: np.ndarray
    lower: np.ndarray
    upper: np.ndarray
    gamma: float
    simulated: np.ndarray
    n: int
    L: int
    alpha: float


def simultaneous_band(
    n: int, L: int, alpha: float, rng: np.random.Generator, *, simulations: int = 10_000
) -> SimultaneousBand:
    """Compute the simultaneous ECDF band of Säilynoja, Bürkner & Vehtari (2022) by simulation.

    Draw ``simulations`` samples of ``n`` ranks uniform on ``0..L``; for each, the
    smallest over ``z_i`` of the two-sided binomial tail probability of its ECDF,
    ``2 min(F(k_i), 1 - F(k_i - 1))`` with ``F`` the Binomial(n, z_i) CDF. The
    ``alpha`` quantile of those minima is the adjusted level ``gamma`` (the larger
    neighbouring value when ties make the quantile ambiguous, as in their
    reference implementation); the band is then the central ``1 - gamma`` binomial
    interval at every point, and a uniform sample leaves it with probability about
    ``alpha``.
    """
    K = L + 1
    z = np.arange(1, K) / K
    counts = np.cumsum(rng.multinomial(n, np.full(K, 1.0 / K), size=simulations), axis=1)[:, :-1]
    simulated = _min_two_sided(counts, n, z)
    gamma = float(np.quantile(simulated, alpha))
    if gamma == float(np.quantile(simulated, min(1.0, alpha + 0.001))) and np.any(
        simulated < gamma
    ):
        gamma = float(np.max(simulated[simulated < gamma]))
    lower = stats.binom.ppf(gamma / 2, n, z)
    upper = stats.binom.ppf(1 - gamma / 2, n, z)
    return SimultaneousBand(z, lower, upper, gamma, simulated, n, L, alpha)


def ecdf_band_test(ranks: np.ndarray, band: SimultaneousBand) -> tuple[bool, float]:
    """Whether the ECDF of ``ranks`` stays inside ``band``, and the test's simulated p-value.

    The p-value is the fraction of simulated uniform samples whose smallest pointwise
    tail probability is at most that of ``ranks``.
    """
    ranks = np.asarray(ranks)
    counts = np.cumsum(np.bincount(ranks, minlength=band.L + 1))[:-1]
    inside = bool(np.all((counts >= band.lower) & (counts <= band.upper)))
    observed = float(_min_two_sided(counts[None, :], ranks.size, band.z)[0])
    return inside, float(np.mean(band.simulated <= observed))


def uniformity_report(
    ranks: Mapping[str, np.ndarray],
    L: int,
    *,
    alpha: float = 0.01,
    bins: int | None = None,
    rng: np.random.Generator,
    simulations: int = 10_000,
) -> dict[str, Any]:
    """Every test of every parameter, as plain data.

    Parameters
    ----------
    ranks : mapping of str to ndarray of int, each shape (N,)
    L : int
    alpha : float
        Family-wise level of the decision (after Holm's correction), and the level of
        the simultaneous ECDF band.
    bins : int, optional
        Chi-square bins (default :func:`default_bins`).
    rng : numpy.random.Generator
        For the band's simulation.
    simulations : int

    Returns
    -------
    dict
        ``n``, ``L``, ``bins``, ``alpha``, ``calibrated`` (no parameter rejected),
        ``band`` (z, lower, upper counts, gamma) and per parameter: ``chi2``, ``df``,
        ``p``, ``p_holm``, ``rejected``, ``ecdf_inside_band``, ``ecdf_p``, ``counts``
        (per bin).
    """
    names = list(ranks)
    n = len(next(iter(ranks.values()))) if names else 0
    if n == 0:
        raise ValueError("no ranks: no replicate has finished")
    bins = bins or default_bins(n, L)
    band = simultaneous_band(n, L, alpha, rng, simulations=simulations)
    per = {}
    for name in names:
        r = np.asarray(ranks[name], dtype=int)
        chi2, df, p = chi_square_uniformity(r, L, bins)
        inside, p_ecdf = ecdf_band_test(r, band)
        per[name] = {
            "chi2": chi2,
            "df": df,
            "p": p,
            "ecdf_inside_band": inside,
            "ecdf_p": p_ecdf,
            "counts": np.bincount(r // ((L + 1) // bins), minlength=bins).tolist(),
        }
    adjusted = holm([per[name]["p"] for name in names])
    for name, p_holm in zip(names, adjusted, strict=True):
        per[name]["p_holm"] = float(p_holm)
        per[name]["rejected"] = bool(p_holm < alpha)
    return {
        "n": n,
        "L": L,
        "bins": bins,
        "alpha": alpha,
        "calibrated": not any(v["rejected"] for v in per.values()),
        "band": {
            "z": band.z.tolist(),
            "lower": band.lower.tolist(),
            "upper": band.upper.tolist(),
            "gamma": band.gamma,
            "simulations": simulations,
        },
        "parameters": per,
    }


# --------------------------------------------------------------------------------------
# SBC files
# --------------------------------------------------------------------------------------

_KEYS = {
    "name",
    "description",
    "run",
    "replicates",
    "draws",
    "seed",
    "parameters",
    "displacements_um",
    "bins",
    "alpha",
    "keep_checkpoints",
    "sampler",
    "simulate",
}


@dataclasses.dataclass(frozen=True)
class SBCConfig:
    """A parsed SBC file.

    Attributes
    ----------
    name, description, source : str
    run_document : dict
        The run file under test (paths resolved), sampler overrides applied.
    run_file : str
        Its path.
    run : RunConfig
        Its validated configuration (the data are the run's own dataset).
    replicates : int
    draws : int
        ``L``, posterior draws the rank is computed among.
    seed : int
        Root of the replicates' streams (``SeedSequence([seed, n])``).
    parameters : tuple of str
    U : ndarray, shape (m,), metres
        Displacements of the simulated datasets.
    bins : int or None
    alpha : float
    keep_checkpoints : bool
    simulate_likelihood : LikelihoodConfig
        The noise model of the simulation (the fit's unless ``[simulate.likelihood]``).
    out : Path
        Output folder.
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

    @property
    def misspecified(self) -> bool:
        """Whether the simulation's noise model differs from the fit's on purpose."""
        return self.simulate_likelihood != self.run.likelihood


def _int(document: Mapping[str, Any], key: str, default: int, low: int, source: str) -> int:
    value = document.get(key, default)
    if isinstance(value, bool) or not isinstance(value, int) or value < low:
        raise ConfigError(f"{source}: {key} = {value!r}: must be an integer >= {low}")
    return value


def sbc_config_from_mapping(
    document: Mapping[str, Any],
    *,
    source: str,
    base: Path,
    replicates: int | None = None,
    out: str | Path | None = None,
) -> SBCConfig:
    """Validate a parsed SBC file.

    Raises
    ------
    ConfigError
        Unknown or ill-typed keys, an invalid run file, displacements outside the
        model's domain, unknown parameters, a simulation with other observables.
    """
    from bayes_tactile.data.dataset import BUILTIN_DATASETS, dataset_from_arrays, load_dataset
    from bayes_tactile.inference.posterior import LogPosterior
    from bayes_tactile.inference.priors import SHIPPED_PRIORS, load_prior
    from bayes_tactile.physics import model
    from bayes_tactile.workflows.campaign.core import read_run_document

    unknown = sorted(set(document) - _KEYS)
    if unknown:
        raise ConfigError(f"{source}: unknown key(s) {unknown}; allowed: {sorted(_KEYS)}")
    name = document.get("name")
    if (
        not isinstance(name, str)
        or not name
        or not name[0].isalnum()
        or not all(c.isalnum() or c in "_-." for c in name)
        or len(name) > 60
    ):
        raise ConfigError(
            f"{source}: name = {name!r}: 1-60 letters, digits, '_', '-', '.', starting with "
            "a letter or digit (it names the output folder)"
        )
    description = document.get("description", "")
    if not isinstance(description, str):
        raise ConfigError(f"{source}: description must be a string")
    if not isinstance(document.get("run"), str):
        raise ConfigError(f"{source}: run = {document.get('run')!r}: give the run file under test")
    run_doc, run_base = read_run_document(base / document["run"], source=f"{source}: run")
    run_doc = dict(run_doc)
    for table, key, builtin in (
        ("data", "dataset", BUILTIN_DATASETS),
        ("prior", "file", SHIPPED_PRIORS),
    ):
        sub = dict(run_doc.get(table, {})) if isinstance(run_doc.get(table, {}), Mapping) else {}
        if isinstance(sub.get(key), str) and sub[key] not in builtin:
            sub[key] = str((run_base / sub[key]).resolve())
        run_doc[table] = sub
    overrides = document.get("sampler", {})
    if not isinstance(overrides, Mapping):
        raise ConfigError(f"{source}: [sampler] must be a table")
    run_doc["sampler"] = {**run_doc.get("sampler", {}), **overrides}
    run_source = f"{source} (run {document['run']})"
    run_cfg = run_config_from_mapping(run_doc, source=run_source, base=run_base)

    n = replicates if replicates is not None else _int(document, "replicates", 100, 1, source)
    if isinstance(n, bool) or not isinstance(n, int) or n < 1:
        raise ConfigError(f"{source}: replicates = {n!r}: must be a positive integer")
    L = _int(document, "draws", 99, 1, source)
    seed = _int(document, "seed", 2018, 0, source)
    bins = document.get("bins")
    if bins is not None and (
        isinstance(bins, bool) or not isinstance(bins, int) or bins < 2 or (L + 1) % bins
    ):
        raise ConfigError(
            f"{source}: bins = {bins!r}: must be an integer >= 2 dividing draws + 1 = {L + 1}"
        )
    alpha = document.get("alpha", 0.01)
    if isinstance(alpha, bool) or not isinstance(alpha, (int, float)) or not 0 < alpha < 0.5:
        raise ConfigError(f"{source}: alpha = {alpha!r}: must be a number in (0, 0.5)")
    keep = document.get("keep_checkpoints", False)
    if not isinstance(keep, bool):
        raise ConfigError(f"{source}: keep_checkpoints = {keep!r}: must be true or false")

    if "displacements_um" in document:
        values = document["displacements_um"]
        if (
            not isinstance(values, list)
            or not values
            or not all(isinstance(v, (int, float)) and not isinstance(v, bool) for v in values)
        ):
            raise ConfigError(f"{source}: displacements_um = {values!r}: must be a list of numbers")
        U = np.asarray(values, dtype=float) * 1e-6
    else:
        U = load_dataset(run_cfg.dataset).U
    try:
        model.check_displacement(U, run_cfg.design.H, name=f"{source}: displacements")
        dataset_from_arrays(U, F=np.ones_like(U), dC=np.ones_like(U), name="sbc")
    except ValueError as err:
        raise ConfigError(str(err)) from None

    simulate = document.get("simulate", {})
    if not isinstance(simulate, Mapping) or set(simulate) - {"likelihood"}:
        raise ConfigError(f"{source}: [simulate] may only hold a [simulate.likelihood] table")
    if "likelihood" in simulate:
        sim_likelihood = likelihood_from_mapping(
            simulate["likelihood"], source=f"{source} [simulate.likelihood]"
        )
        if sim_likelihood.names() != run_cfg.likelihood.names():
            raise ConfigError(
                f"{source}: [simulate.likelihood] simulates {list(sim_likelihood.names())} but "
                "the fit uses "
                f"{list(run_cfg.likelihood.names())}; give the same observables"
            )
    else:
        sim_likelihood = run_cfg.likelihood

    prior = load_prior(run_cfg.prior)
    prior.require(sim_likelihood.sampled_parameters(), f"{source} [simulate.likelihood]")
    dummy = dataset_from_arrays(U, F=np.ones_like(U), dC=-np.ones_like(U), name="sbc")
    sampled = LogPosterior(dummy, run_cfg.design, prior, run_cfg.likelihood).names
    default = list(sampled) + (["mu0"] if {"C1", "C2"} & set(sampled) else [])
    parameters = document.get("parameters", default)
    allowed = set(sampled) | {"mu0", "C10", "C01", "q_eps_r"}
    if (
        not isinstance(parameters, list)
        or not parameters
        or any(p not in allowed for p in parameters)
    ):
        raise ConfigError(
            f"{source}: parameters = {parameters!r}: must be a list drawn from the sampled "
            "parameters and "
            f"their transforms {sorted(allowed)}"
        )
    out_dir = Path(out) if out is not None else base / name
    return SBCConfig(
        name=name,
        description=description,
        source=source,
        run_document=run_doc,
        run=run_cfg,
        run_file=str((base / document["run"]).resolve()),
        replicates=n,
        draws=L,
        seed=seed,
        parameters=tuple(parameters),
        U=U,
        bins=bins,
        alpha=float(alpha),
        keep_checkpoints=keep,
        simulate_likelihood=sim_likelihood,
        out=out_dir.resolve(),
    )


def load_sbc_config(
    path: str | Path, *, replicates: int | None = None, out: str | Path | None = None
) -> SBCConfig:
    """Read and validate an SBC file (``replicates`` overrides the file's).

    Raises
    ------
    ConfigError
        Missing file, invalid TOML, or any invalid key.
    """
    path = Path(path)
    try:
        document = tomllib.loads(path.read_text(encoding="utf-8"))
    except FileNotFoundError:
        raise ConfigError(f"{path}: SBC file not found") from None
    except (OSError, UnicodeDecodeError, tomllib.TOMLDecodeError) as err:
        raise ConfigError(f"{path}: cannot read SBC file ({err})") from None
    return sbc_config_from_mapping(
        document, source=str(path), base=path.resolve().parent, replicates=replicates, out=out
    )


# --------------------------------------------------------------------------------------
# Simulation and replicates
# --------------------------------------------------------------------------------------


def simulate_observations(
    rng: np.random.Generator,
    truth: Mapping[str, float],
    U: np.ndarray,
    design: Any,
    likelihood: LikelihoodConfig,
) -> dict[str, np.ndarray]:
    """One dataset from the generative model: forward model plus the likelihood's noise.

    Parameters
    ----------
    rng : numpy.random.Generator
    truth : mapping of str to float, SI
        ``C1``, ``C2``, ``q``, ``gamma`` and the noise parameters the likelihood samples.
    U : ndarray, shape (m,), metres
    design : SensorDesign
    likelihood : LikelihoodConfig
        Noise model per observable (fixed sigma and nu are taken from it).

    Returns
    -------
    dict of str to ndarray, shape (m,)
        ``F`` in newtons (eq. 10) and ``dC = C - C0`` in farads (eq. 12), as used.
    """
    from bayes_tactile.physics import model

    means = {
        "F": lambda: model.contact_force(U, truth["C1"] - truth["C2"], design),
        "dC": lambda: model.capacitance_change(U, truth["q"], truth["gamma"], design),
    }
    out = {}
    for obs in likelihood.observables:
        mean = np.asarray(means[obs.observable](), dtype=float)
        sigma = obs.sigma if obs.sigma is not None else truth[obs.sigma_name]
        nu = None
        if obs.family == "student_t":
            nu = truth[obs.nu_name] if obs.nu_sampled else obs.nu
        out[obs.observable] = sample_noise(rng, mean, obs.family, obs.noise, sigma, nu)
    return out


def dataset_csv(
    U: np.ndarray, observations: Mapping[str, np.ndarray], metadata: Mapping[str, str]
) -> bytes:
    """Write a dataset file: SI units, full precision, ``dC`` as ``C - C0``; read back exactly."""
    units = {"F": "N", "dC": "F"}
    names = [n for n in ("F", "dC") if n in observations]
    lines = [f"# {k}: {v}" for k, v in metadata.items()]
    lines.append("# dC_convention: C - C0")
    lines.append(",".join(["U [m]", *(f"{n} [{units[n]}]" for n in names)]))
    for i, u in enumerate(U):
        lines.append(",".join([repr(float(u)), *(repr(float(observations[n][i])) for n in names)]))
    return ("\n".join(lines) + "\n").encode()


@dataclasses.dataclass(frozen=True)
class Replicate:
    """One SBC replicate: its campaign member, the true values and the tie-break seed."""

    index: int
    member: Any
    truth: dict[str, float]


def plan_replicates(cfg: SBCConfig) -> list[Replicate]:
    """Draw every replicate's truth and dataset, and build its member (nothing runs).

    Replicate ``n`` uses ``SeedSequence([seed, n])``: its first child draws the truth
    and the noise, its second seeds the sampler, so replicates are independent of
    one another and of how many there are.
    """
    from bayes_tactile.inference.posterior import derived_quantities
    from bayes_tactile.inference.priors import load_prior
    from bayes_tactile.workflows.campaign.core import build_member, input_sha256

    prior = load_prior(cfg.run.prior)
    prior_sha = input_sha256("prior", cfg.run.prior)
    root = cfg.out / "replicates"
    template = {
        k: v for k, v in cfg.run_document.items() if k not in ("name", "description", "data")
    }
    replicates = []
    for n in range(cfg.replicates):
        simulation, fit = np.random.SeedSequence([cfg.seed, n]).spawn(2)
        rng = np.random.default_rng(simulation)
        draw = prior.sample(rng, 1)
        truth = {k: float(v[0]) for k, v in draw.items()}
        truth.update(
            {k: float(v) for k, v in derived_quantities(truth, cfg.run.design.eps_r).items()}
        )
        observations = simulate_observations(
            rng, truth, cfg.U, cfg.run.design, cfg.simulate_likelihood
        )
        data = dataset_csv(
            cfg.U,
            observations,
            {
                "name": f"{cfg.name}-rep{n:04d}",
                "source": f"simulated by SBC {cfg.name}, replicate {n}",
            },
        )
        data_sha = hashlib.sha256(data).hexdigest()
        sampler_seed = int(fit.generate_state(1, dtype=np.uint32)[0])
        document = {
            **template,
            "name": f"{cfg.name}-rep{n:04d}",
            "description": f"SBC {cfg.name} replicate {n}",
            "sampler": {**template.get("sampler", {}), "seed": sampler_seed},
        }
        identity = hashlib.sha256(
            json.dumps(
                {
                    "document": document,
                    "data": data_sha,
                    "prior": prior_sha,
                    "version": __version__,
                },
                sort_keys=True,
                default=str,
            ).encode()
        ).hexdigest()
        directory_name = f"rep{n:04d}-{identity[:12]}"
        document["data"] = {"dataset": str(root / directory_name / "data.csv")}
        truth_json = json.dumps(
            {"replicate": n, "seed": [cfg.seed, n], "sampler_seed": sampler_seed, "truth": truth},
            indent=2,
        ).encode()
        member = build_member(
            document,
            root=root,
            settings={"replicate": n, "sampler_seed": sampler_seed},
            source=f"{cfg.source} (replicate {n})",
            base=root,
            directory_name=lambda _cfg, _key, name=directory_name: name,
            files=(("data.csv", data), ("truth.json", truth_json)),
            data_sha256=data_sha,
        )
        replicates.append(Replicate(n, member, truth))
    return replicates


def replicate_ranks(
    directory: Path,
    truth: Mapping[str, float],
    parameters: Sequence[str],
    L: int,
    rng: np.random.Generator,
) -> tuple[dict[str, int], int]:
    """Ranks of the true values among ``L`` evenly thinned posterior draws of a finished replicate.

    Returns
    -------
    ranks : dict of str to int
    available : int
        Posterior draws in ``posterior.nc`` before the thinning to ``L``.

    Raises
    ------
    ValueError
        Fewer than ``L`` draws.
    """
    import h5py

    # posterior.nc is netCDF-4, that is HDF5: one dataset (chain, draw) per variable in
    # the group "posterior". Reading it with h5py is ten times faster than xarray.
    with h5py.File(directory / "posterior.nc", "r") as f:
        # A variable stored in another unit than SI (sigma_dC in fF) says its factor.
        values = {
            p: np.asarray(f["posterior"][p][()], dtype=float).ravel()
            * float(np.ravel(f["posterior"][p].attrs.get("si_factor", 1.0))[0])
            for p in parameters
        }
    available = int(next(iter(values.values())).size)
    return {
        p: rank_of_truth(thin_evenly(values[p], L), truth[p], rng) for p in parameters
    }, available


# --------------------------------------------------------------------------------------
# Running an SBC
# --------------------------------------------------------------------------------------


@dataclasses.dataclass
class SBCResult:
    """What :func:`run_sbc` found.

    Attributes
    ----------
    config : SBCConfig
    rows : list of dict
        Per replicate: index, status, wall time, draws available, truth and rank per parameter.
    ranks : dict of str to ndarray
        Ranks of the finished replicates, per parameter.
    report : dict or None
        :func:`uniformity_report` (None when no replicate has finished).
    wall_time_s : float
        This call.
    counts : dict of str to int
        Replicates per status.
    outputs : dict of str to Path
        Files written.
    """

    config: SBCConfig
    rows: list[dict[str, Any]]
    ranks: dict[str, np.ndarray]
    report: dict[str, Any] | None
    wall_time_s: float
    counts: dict[str, int]
    outputs: dict[str, Path]

    @property
    def complete(self) -> bool:
        """Every replicate has a finished fit."""
        return (
            self.counts.get("converged", 0) + self.counts.get("not_converged", 0)
            == self.config.replicates
        )


def run_sbc(
    config: SBCConfig | str | Path,
    *,
    replicates: int | None = None,
    out: str | Path | None = None,
    report_dir: str | Path | None = None,
    executor: Any = None,
    scheduler: str | None = None,
    workers: int | None = None,
    progress: bool = True,
    max_members: int | None = None,
    command: Sequence[str] | None = None,
    run: bool = True,
) -> SBCResult:
    """Run (or resume) an SBC and write its results.

    Parameters
    ----------
    config : SBCConfig or path
    replicates : int, optional
        Override the file's number of replicates (only with a path).
    out : path, optional
        Output folder (only with a path).
    report_dir : path, optional
        Where the result files go (default ``<out>/report``).
    executor, scheduler, workers, progress, max_members
        See :func:`bayes_tactile.workflows.campaign.core.run_members`.
    command : sequence of str, optional
        The command line to record in the summary.
    run : bool
        Run the unfinished replicates; False only analyses the finished ones (also
        while another process runs the rest).

    Raises
    ------
    ConfigError
        An invalid SBC or run file.
    bayes_tactile.io.files.LockedError
        Another process runs the same SBC folder.
    """
    from bayes_tactile.io.files import directory_lock
    from bayes_tactile.workflows.campaign.core import FINISHED, member_status, run_members

    cfg = (
        config
        if isinstance(config, SBCConfig)
        else load_sbc_config(config, replicates=replicates, out=out)
    )
    t0 = time.perf_counter()
    started = _dt.datetime.now(_dt.UTC).isoformat(timespec="seconds")
    plan = plan_replicates(cfg)
    if run:
        with directory_lock(cfg.out):
            run_members(
                [r.member for r in plan],
                executor=executor,
                scheduler=scheduler,
                workers=workers,
                progress=progress,
                max_members=max_members,
                command=("bayes-tactile", "sbc", cfg.source),
                keep_checkpoint=cfg.keep_checkpoints,
                description=f"sbc {cfg.name}",
            )
    # The analysis reads finished replicates only (their files are written atomically),
    # so it needs no lock and may run while another process works on the rest.
    rows = []
    ranks: dict[str, list[int]] = {p: [] for p in cfg.parameters}
    counts: dict[str, int] = {}
    replicate_wall = 0.0
    for r in plan:
        status, message, wall, attempts = member_status(r.member)
        replicate_wall += wall
        row: dict[str, Any] = {
            "replicate": r.index,
            "status": status,
            "wall_time_s": wall,
            "attempts": attempts,
            "draws_available": None,
            "message": message,
            "directory": os.path.relpath(r.member.directory, cfg.out),
        }
        for p in cfg.parameters:
            row[f"truth_{p}"] = r.truth[p]
            row[f"rank_{p}"] = None
        if status in FINISHED:
            tie_rng = np.random.default_rng(np.random.SeedSequence([cfg.seed, r.index, 2]))
            try:
                found, available = replicate_ranks(
                    r.member.directory, r.truth, cfg.parameters, cfg.draws, tie_rng
                )
            except (OSError, ValueError, KeyError) as err:
                status = row["status"] = "failed"
                row["message"] = f"ranks: {type(err).__name__}: {err}"
            else:
                row["draws_available"] = available
                for p, rank in found.items():
                    row[f"rank_{p}"] = rank
                    ranks[p].append(rank)
        counts[status] = counts.get(status, 0) + 1
        rows.append(row)
    rank_arrays = {p: np.asarray(v, dtype=int) for p, v in ranks.items()}
    report = None
    if rows and any(len(v) for v in rank_arrays.values()):
        report = uniformity_report(
            rank_arrays,
            cfg.draws,
            alpha=cfg.alpha,
            bins=cfg.bins,
            rng=np.random.default_rng(np.random.SeedSequence([cfg.seed, 2**31])),
        )
    wall = time.perf_counter() - t0
    result = SBCResult(cfg, rows, rank_arrays, report, wall, counts, {})
    folder = Path(report_dir) if report_dir is not None else cfg.out / "report"
    result.outputs = write_sbc_outputs(
        result,
        folder,
        started=started,
        replicate_wall_time_s=replicate_wall,
        span=_fit_span([r.member.directory for r in plan]),
        command=list(command) if command is not None else ["bayes-tactile", "sbc", cfg.source],
    )
    return result


def _fit_span(directories: Sequence[Path]) -> tuple[str | None, str | None, float]:
    """First start, last end and elapsed seconds of the fits (all calls), from ``member.json``."""
    starts, ends = [], []
    for directory in directories:
        try:
            attempts = json.loads((directory / "member.json").read_text(encoding="utf-8"))[
                "attempts"
            ]
        except (OSError, ValueError, KeyError):
            continue
        for a in attempts:
            start = _dt.datetime.fromisoformat(a["started"])
            starts.append(start)
            ends.append(start + _dt.timedelta(seconds=float(a.get("wall_time_s", 0.0))))
    if not starts:
        return None, None, 0.0
    first, last = min(starts), max(ends)
    iso = "seconds"
    return (
        first.isoformat(timespec=iso),
        last.isoformat(timespec=iso),
        (last - first).total_seconds(),
    )


def _git_commit(path: Path) -> str | None:
    import subprocess

    try:
        out = subprocess.run(
            ["git", "-C", str(path), "rev-parse", "HEAD"],
            capture_output=True,
            text=True,
            timeout=10,
            check=False,
        )
    except (OSError, subprocess.SubprocessError):
        return None
    return out.stdout.strip() or None if out.returncode == 0 else None


def _write_ranks_csv(rows: list[dict[str, Any]], path: Path) -> Path:
    from bayes_tactile.reporting.html import write_table_csv

    header = list(rows[0]) if rows else ["replicate"]
    return write_table_csv([[row[h] for h in header] for row in rows], header, path)


def write_sbc_outputs(
    result: SBCResult,
    folder: str | Path,
    *,
    started: str,
    replicate_wall_time_s: float,
    command: Sequence[str],
    span: tuple[str | None, str | None, float] = (None, None, 0.0),
) -> dict[str, Path]:
    """Write ``ranks.csv``, ``sbc.json``, the figures, ``index.html`` and ``README.md``.

    Parameters
    ----------
    result : SBCResult
    folder : path
    started : str
        When this call started (ISO 8601).
    replicate_wall_time_s : float
        Wall time of every fit, added up over calls and workers.
    command : sequence of str
    span : (str, str, float)
        First fit's start, last fit's end and the seconds between (all calls).

    Returns
    -------
    dict of str to Path
    """
    from bayes_tactile.io.files import atomic_write_json, atomic_write_text
    from bayes_tactile.reporting.html import Mark, Report
    from bayes_tactile.reporting.plots.io import save_figure
    from bayes_tactile.reporting.plots.sbc import ecdf_difference_plot, rank_histograms

    cfg = result.config
    folder = Path(folder)
    folder.mkdir(parents=True, exist_ok=True)
    outputs = {"ranks": _write_ranks_csv(result.rows, folder / "ranks.csv")}
    finished_at = _dt.datetime.now(_dt.UTC).isoformat(timespec="seconds")
    commit = _git_commit(Path(__file__).resolve().parent)
    summary = {
        "name": cfg.name,
        "source": cfg.source,
        "description": cfg.description,
        "command": list(command),
        "version": __version__,
        "git_commit": commit,
        "started": started,
        "finished": finished_at,
        "wall_time_s": result.wall_time_s,
        "replicate_wall_time_s_total": replicate_wall_time_s,
        "fits_first_start": span[0],
        "fits_last_end": span[1],
        "fits_elapsed_s": span[2],
        "replicates": cfg.replicates,
        "draws_L": cfg.draws,
        "seed": cfg.seed,
        "counts": result.counts,
        "complete": result.complete,
        "misspecified_simulation": cfg.misspecified,
        "run": cfg.run.to_dict(),
        "simulate_likelihood": cfg.simulate_likelihood.to_dict(),
        "displacements_m": cfg.U.tolist(),
        "parameters": list(cfg.parameters),
        "uniformity": result.report,
    }
    outputs["summary"] = folder / "sbc.json"
    atomic_write_json(outputs["summary"], summary)

    report = Report(
        f"Simulation-based calibration: {cfg.name}",
        subtitle=cfg.description or None,
        footer=f"bayes_tactile {__version__}" + (f", commit {commit[:12]}" if commit else ""),
    )
    u = result.report
    if not result.complete:
        report.banner(
            f"Incomplete: {result.counts}. The tests use the {u['n'] if u else 0} finished "
            "replicates; "
            "run the command again to finish the others.",
            title="INCOMPLETE",
            level="warning",
        )
    if cfg.misspecified:
        report.banner(
            "The data are simulated with a different noise model from the fit's "
            "([simulate.likelihood]): a deliberate mismatch, which SBC should detect.",
            title="DELIBERATE MISMATCH",
            level="info",
        )
    if u is not None and not u["calibrated"]:
        rejected = [p for p, v in u["parameters"].items() if v["rejected"]]
        report.banner(
            f"Ranks not uniform for {', '.join(rejected)} (Holm-corrected chi-square, "
            f"level {cfg.alpha:g}).",
            title="MISCALIBRATED",
        )
    setup = report.section("Set-up")
    setup.paragraph(
        f"{cfg.replicates} replicates: truth from the prior {cfg.run.prior}, data simulated at "
        f"{len(cfg.U)} displacements ({', '.join(f'{x * 1e6:g}' for x in cfg.U)} um) with "
        + "; ".join(o.describe() for o in cfg.simulate_likelihood.observables)
        + ", then the full sampler ("
        + f"{cfg.run.sampler.ensembles} ensembles x {cfg.run.sampler.walkers} "
        f"walkers, until {cfg.run.sampler.tau_factor:g} tau or {cfg.run.sampler.max_steps} steps; "
        "draws "
        f"thinned by tau) and the rank of each true value among L = {cfg.draws} evenly spaced "
        "posterior draws."
    )
    setup.table([[k, v] for k, v in result.counts.items()], header=["replicate status", "count"])
    setup.paragraph(
        f"Run time: the fits ran from {span[0]} to {span[1]} ({span[2] / 3600:.2f} h elapsed; "
        f"{replicate_wall_time_s / 3600:.2f} h of fits added over workers); this call took "
        f"{result.wall_time_s:.0f} s. Command: {' '.join(command)}"
    )
    if u is not None:
        tests = report.section("Uniformity tests")
        tests.paragraph(
            f"Pearson chi-square on {u['bins']} equal-probability bins of the ranks ({u['n']} "
            "replicates, "
            f"expected {u['n'] / u['bins']:.1f} per bin), Holm-corrected over the "
            f"{len(u['parameters'])} "
            f"parameters; reject at {u['alpha']:g}. Second opinion: the simultaneous "
            f"{1 - u['alpha']:.0%} ECDF "
            "band of Säilynoja, Bürkner & Vehtari (2022), simulation method."
        )
        tests.table(
            [
                [
                    p,
                    v["chi2"],
                    v["df"],
                    v["p"],
                    v["p_holm"],
                    Mark(not v["rejected"], "uniform" if not v["rejected"] else "rejected"),
                    Mark(v["ecdf_inside_band"], f"p = {v['ecdf_p']:.3g}"),
                ]
                for p, v in u["parameters"].items()
            ],
            header=[
                "parameter",
                "chi-square",
                "df",
                "p",
                "p (Holm)",
                "decision",
                "ECDF inside band",
            ],
        )
        fig = rank_histograms(result.ranks, cfg.draws, u["bins"])
        files = save_figure(fig, folder / "rank_histograms")
        outputs["rank_histograms"] = files["png"]
        tests.figure(
            files["png"],
            pdf=files["pdf"],
            caption=(
                f"Rank histograms ({u['bins']} bins). Grey band: the pointwise 99% interval of a "
                "bin count under "
                "uniformity, Binomial(N, 1/B) (Talts et al. 2018). A U shape means too narrow "
                "posteriors, a "
                "hump too wide ones, a slope a bias."
            ),
        )
        fig = ecdf_difference_plot(result.ranks, cfg.draws, u["band"])
        files = save_figure(fig, folder / "ecdf_difference")
        outputs["ecdf_difference"] = files["png"]
        tests.figure(
            files["png"],
            pdf=files["pdf"],
            caption=(
                "ECDF of the fractional ranks minus the uniform CDF, with the simultaneous "
                f"{1 - u['alpha']:.0%} "
                "band (Säilynoja, Bürkner & Vehtari 2022): a uniform sample stays inside "
                "everywhere with "
                f"probability {1 - u['alpha']:.0%}."
            ),
        )
    outputs["report"] = report.write(folder / "index.html")

    lines = [
        f"# SBC result: {cfg.name}",
        "",
        f"- command: `{' '.join(command)}`",
        f"- finished: {finished_at} (started {started}); bayes_tactile {__version__}"
        + (f", commit `{commit}`" if commit else ""),
        f"- run time: fits from {span[0]} to {span[1]}, {span[2] / 3600:.2f} h elapsed "
        f"({replicate_wall_time_s / 3600:.2f} h of fits added over workers); this call "
        f"{result.wall_time_s:.0f} s",
        f"- replicates: {cfg.replicates} "
        f"({', '.join(f'{v} {k}' for k, v in result.counts.items())}); "
        f"L = {cfg.draws} draws per rank; seed {cfg.seed}",
        f"- run file under test: {cfg.run_file}; prior {cfg.run.prior}",
    ]
    if cfg.misspecified:
        lines.append(
            "- deliberate mismatch: data simulated with another noise model than the fit's"
        )
    if u is not None:
        lines += [
            "",
            f"Chi-square on {u['bins']} bins, Holm-corrected, level {u['alpha']:g}: "
            + ("**no parameter rejected**" if u["calibrated"] else "**miscalibrated**")
            + ".",
            "",
            "| parameter | chi-square | df | p | p (Holm) | decision | ECDF in band (p) |",
            "|---|---|---|---|---|---|---|",
        ]
        for p, v in u["parameters"].items():
            lines.append(
                f"| {p} | {v['chi2']:.2f} | {v['df']} | {v['p']:.3g} | {v['p_holm']:.3g} | "
                f"{'rejected' if v['rejected'] else 'uniform'} | "
                f"{'yes' if v['ecdf_inside_band'] else 'no'} ({v['ecdf_p']:.3g}) |"
            )
    lines += [
        "",
        "Files: ranks.csv (truth and rank per replicate), sbc.json (everything above), "
        "rank_histograms.png/pdf, ecdf_difference.png/pdf, index.html.",
        "",
    ]
    outputs["readme"] = folder / "README.md"
    atomic_write_text(outputs["readme"], "\n".join(lines))
    return outputs


# --------------------------------------------------------------------------------------
# Command line
# --------------------------------------------------------------------------------------


def _cmd_sbc(args: argparse.Namespace) -> int:
    command = ["bayes-tactile", "sbc", args.config]
    for flag, value in (
        ("--replicates", args.replicates),
        ("--out", args.out),
        ("--report", args.report),
        ("--scheduler", args.scheduler),
        ("--workers", args.workers),
    ):
        if value is not None:
            command += [flag, str(value)]
    result = run_sbc(
        args.config,
        replicates=args.replicates,
        out=args.out,
        report_dir=args.report,
        scheduler=args.scheduler,
        workers=args.workers,
        progress=not args.no_progress,
        max_members=args.max_members,
        run=not args.no_run,
        command=command,
    )
    u = result.report
    print(
        f"sbc {result.config.name}: {result.config.replicates} replicates: "
        + ", ".join(f"{n} {s}" for s, n in result.counts.items())
        + f" ({result.wall_time_s:.0f} s)"
    )
    if u is not None:
        for p, v in u["parameters"].items():
            print(
                f"  {p:10s} chi2 = {v['chi2']:7.2f} (df {v['df']}), p = {v['p']:.3g}, Holm p = "
                f"{v['p_holm']:.3g}"
                f"  {'REJECTED' if v['rejected'] else 'uniform'}"
            )
        print(
            "calibrated" if u["calibrated"] else "MISCALIBRATED",
            f"(level {u['alpha']:g}, Holm-corrected)",
        )
    print(f"results: {result.outputs['readme'].parent}")
    return 0 if (u is not None and u["calibrated"] and result.complete) else 1


def register(subparsers: Any) -> None:
    """Add the ``sbc`` subcommand."""
    from bayes_tactile.workflows.campaign.core import _positive_int, add_executor_arguments

    parser = subparsers.add_parser(
        "sbc",
        help="simulation-based calibration of the whole pipeline (Talts et al. 2018)",
        description="Draw parameters from the prior of a run file, simulate datasets with its "
        "likelihood, fit "
        "each with the full sampler and test the ranks of the true values for uniformity "
        "(chi-square with "
        "Holm's correction; ECDF bands of Säilynoja et al. 2022). Replicates run as a resumable "
        "campaign. "
        "Exit status 0 when every replicate finished and no parameter is rejected, else 1.",
    )
    parser.add_argument("config", help="SBC file (TOML, see runs/sbc-default.toml)")
    parser.add_argument(
        "--replicates",
        type=_positive_int,
        default=None,
        metavar="N",
        help="number of replicates (default: the file's)",
    )
    parser.add_argument(
        "--out",
        default=None,
        metavar="DIR",
        help="folder of the replicate runs (default: beside the SBC file, named after it)",
    )
    parser.add_argument(
        "--report",
        default=None,
        metavar="DIR",
        help="folder of the result files (default: OUT/report), e.g. reports/sbc",
    )
    add_executor_arguments(parser)
    parser.add_argument(
        "--max-members",
        type=_positive_int,
        default=None,
        metavar="N",
        help="start at most N unfinished replicates now",
    )
    parser.add_argument(
        "--no-run",
        action="store_true",
        help="only analyse the finished replicates (also while another process runs the rest)",
    )
    parser.set_defaults(handler=_cmd_sbc)
