"""``posterior.nc`` and the statistics of ``summary.json``, as the ecosystem reads them.

The file is ArviZ InferenceData (netCDF-4; docs/reference/run-directory.md): chain =
ensemble, draw = kept step x walker (step-major). Values are SI except where
:data:`FILE_UNITS` says (each variable's ``units`` and ``si_factor`` attributes).

ESS and MCSE are the ensemble sampler's
(:func:`~bayes_tactile.inference.convergence.ensemble_ess`, on every post-burn-in step;
ArviZ's own ESS sees the walkers interleaved in one chain and overstates it); R-hat is
ArviZ's rank-normalised split R-hat across the ensembles. ``log_likelihood`` and
``posterior_predictive`` are most of the file, noise to zlib: float32 and uncompressed
(``elpd_loo`` moves by about 1e-3 at 500 points against a standard error of order 10).
"""

from __future__ import annotations

import datetime
from collections.abc import Mapping, Sequence
from pathlib import Path
from typing import Any

import numpy as np

from bayes_tactile import __version__
from bayes_tactile.inference.chain_metadata import SI_UNITS
from bayes_tactile.inference.convergence import (
    ESS_METHOD,
    ensemble_bulk_tail_ess,
    ensemble_ess,
    ensemble_quantile_ess,
    rank_rhat,
)
from bayes_tactile.inference.posterior import LogPosterior, derived_quantities
from bayes_tactile.inference.sampler import SamplingResult, autocorr_times
from bayes_tactile.io import inference_data
from bayes_tactile.io.files import atomic_path
from bayes_tactile.physics import parameters
from bayes_tactile.predict import core as predict

__all__ = [
    "UNITS",
    "FILE_UNITS",
    "POINTWISE_DTYPE",
    "posterior_draws",
    "build_inference_data",
    "post_burn_values",
    "summarise",
    "ess_per_draw",
    "to_si",
    "fixed_parameters",
    "read_posterior_file",
    "write_posterior_file",
]

#: SI unit of every quantity (summary.json and the SI views of the file).
UNITS = SI_UNITS
#: Quantities stored in another unit than SI: name -> (unit, factor to SI).
FILE_UNITS: Mapping[str, tuple[str, float]] = {
    "sigma_dC": ("fF", 1e-15),
    "C0": ("pF", 1e-12),
    "C0_drift": ("fF", 1e-15),
}
#: Storage type of the groups with a value per draw and observation (module docstring).
POINTWISE_DTYPE = np.float32
#: Groups written without compression: float noise that zlib cannot shrink.
_UNCOMPRESSED = ("log_likelihood", "posterior_predictive")
_OBSERVED_UNITS = {"F": "N", "dC": "F"}
_ORDER = parameters.REPORTED
#: Dim names of the trailing axes (every observation of the data, ``obs_id``).
_DIMS = {
    "F": ["obs_id"],
    "dC": ["obs_id"],
    "U": ["obs_id"],
    "C0": ["test"],
    "C0_drift": ["test"],
    "C0_zero_mean": ["test"],
    "C_zero": ["zero_id"],
    "C_zero_test": ["zero_id"],
}
#: Derived quantities that are affine images of one parameter (eq. 15, q * eps_r): the
#: same ESS as their source.
_AFFINE_IMAGES = {"C10": "C1", "C01": "C2", "q_eps_r": "q"}
#: Derived quantities that are a parameter times +-1/2 (eq. 15): their tau is their
#: source's exactly (a power of two commutes with every rounding).
_HALVES = {"C10": "C1", "C01": "C2"}


def posterior_draws(result: SamplingResult, burn: int, thin: int) -> np.ndarray:
    """Kept draws, shape (ensembles, steps * walkers, ndim), step-major within an ensemble."""
    kept = [c.chain[burn::thin] for c in result.chains]
    return np.stack([k.reshape(-1, k.shape[-1]) for k in kept])


def _to_file(group: dict[str, np.ndarray]) -> dict[str, np.ndarray]:
    return {n: v / FILE_UNITS[n][1] if n in FILE_UNITS else v for n, v in group.items()}


def _group(
    data: Mapping[str, Any], *, sampled: bool = True, coords: Mapping[str, Any], dims: Mapping
) -> Any:
    """One group as an ``xarray.Dataset`` in ``az.from_dict``'s layout and attributes.

    Sampled groups have dims ``(chain, draw, *rest)``; in the others a scalar is 0-d.
    ``rest`` dims are ``dims[var]``, else ``{var}_dim_{i}``, with coordinates
    ``coords[dim]`` or ``0 .. n - 1``.
    """
    import xarray as xr

    lead = ["chain", "draw"] if sampled else []
    variables: dict[str, Any] = {}
    values: dict[str, Any] = {}
    for name, raw in data.items():
        array = np.atleast_2d(raw) if sampled else np.asarray(raw)
        given = list(dims.get(name, []))
        names = (
            lead + given + [f"{name}_dim_{i}" for i in range(len(given), array.ndim - len(lead))]
        )
        variables[name] = (names, array)
        for dim, size in zip(names, array.shape, strict=True):
            values.setdefault(dim, np.asarray(coords[dim]) if dim in coords else np.arange(size))
    attrs = {
        "created_at": datetime.datetime.now(datetime.UTC).isoformat(),
        "arviz_version": inference_data.arviz_version(),
        "inference_library": "bayes_tactile",
        "inference_library_version": __version__,
    }
    return xr.Dataset(variables, coords=values, attrs=attrs)


def _set_units(group: Any) -> None:
    for name, var in group.data_vars.items():
        unit, factor = FILE_UNITS.get(name, (UNITS.get(name, "1"), 1.0))
        var.attrs["units"] = unit
        var.attrs["si_factor"] = factor


def _pointwise_groups(
    values: Mapping[str, np.ndarray],
    flat: np.ndarray,
    log_posterior: LogPosterior,
    rng: np.random.Generator,
    shape: tuple[int, int],
    offsets: np.ndarray | None = None,
) -> tuple[dict[str, np.ndarray], dict[str, np.ndarray]]:
    """``log_likelihood`` and ``posterior_predictive`` of every draw, float32, SI.

    ``flat``: the draws' natural parameters (draws, ndim), ``values`` the same by name;
    ``offsets`` (draws, n) each draw's baseline term of an absolute-``C`` file. One
    observable after the other (the random stream: every value of ``F``, then of
    ``dC``), the log-likelihood in the first pass, in cache-sized blocks of draws.
    """
    dataset = log_posterior.dataset
    size, n = len(flat), dataset.n
    names = log_posterior.likelihood.names()
    log_likelihood = {obs: np.empty((size, n), POINTWISE_DTYPE) for obs in names}
    predictive = {obs: np.empty((size, n), POINTWISE_DTYPE) for obs in names}
    rows = log_posterior.block_walkers
    blocks = [slice(i, min(i + rows, size)) for i in range(0, size, rows)]
    eps = np.empty((min(rows, size), n))  # the normal draws of a block
    for first, obs in zip([True, *([False] * len(names))], names, strict=False):
        noise, sigma, nu = predict.noise_parameters(values, obs, log_posterior.likelihood.get(obs))
        for block in blocks:
            part = {o: v[block] for o, v in log_likelihood.items()} if first else None
            means = log_posterior.pointwise_into(
                flat[block], part, None if offsets is None else offsets[block]
            )
            predictive[obs][block] = predict.observation_noise(
                rng,
                means[obs],
                noise.family,
                noise.noise,
                sigma[block],
                None if nu is None else nu[block],
                out=eps[: block.stop - block.start],
            )
    reshape = {obs: v.reshape(*shape, n) for obs, v in log_likelihood.items()}
    return reshape, {obs: v.reshape(*shape, n) for obs, v in predictive.items()}


def build_inference_data(
    result: SamplingResult,
    log_posterior: LogPosterior,
    prior: Any,
    *,
    burn: int,
    thin: int,
    prior_draws: int,
    rng: np.random.Generator,
    every_step: Mapping[str, np.ndarray] | None = None,
) -> Any:
    """The groups of a run's ``posterior.nc`` (module docstring) as an ``xarray.DataTree``.

    ``rng`` draws the prior first, then the posterior predictive. ``every_step``:
    :func:`post_burn_values` of the run, when the caller has it.
    """
    import xarray as xr

    # The chains hold sampler coordinates (log of the positive parameters).
    draws = posterior_draws(result, burn, thin)
    K, S, D = draws.shape
    flat = log_posterior.to_natural(draws.reshape(K * S, D))
    names = log_posterior.names
    eps_r = log_posterior.design.eps_r
    fixed = dict(log_posterior.fixed)

    values = {name: flat[:, i] for i, name in enumerate(names)}
    for name, value in fixed.items():
        values[name] = np.full(K * S, value)
    values.update(derived_quantities(values, eps_r))
    posterior: dict[str, np.ndarray] = {
        n: v.reshape(K, S) for n, v in values.items() if n not in fixed
    }

    lp = np.stack([c.log_prob[burn::thin].reshape(-1) for c in result.chains])

    prior_values = prior.sample(rng, prior_draws)
    prior_values = {k: np.asarray(v, dtype=float) for k, v in prior_values.items()}
    # A parameter the run fixes is fixed in the prior group too.
    for name, value in fixed.items():
        prior_values[name] = np.full(prior_draws, value)
    prior_values.update(derived_quantities(prior_values, eps_r))
    prior_group = {k: v.reshape(1, -1) for k, v in prior_values.items() if k in posterior}
    offsets = None
    baseline = log_posterior.baseline
    if baseline is not None:
        # After the prior: each draw's baselines from their conditional given the draw.
        beta, offsets = log_posterior.baseline_draws(flat, rng)
        posterior["C0"] = baseline.C0(beta).reshape(K, S, -1)
        if baseline.p == 2:
            posterior["C0_drift"] = beta[..., 1].reshape(K, S, -1)
    # Then the predictive draws from rng (the log-likelihood draws nothing).
    log_likelihood, predictive = _pointwise_groups(
        values, flat, log_posterior, rng, (K, S), offsets
    )

    dataset = log_posterior.dataset
    observed = {obs: np.asarray(getattr(dataset, obs)) for obs in log_posterior.likelihood.names()}
    constant: dict[str, Any] = {"U": dataset.U}
    constant.update(
        {f"design_{k}": np.asarray(v) for k, v in log_posterior.design.to_dict().items()}
    )
    constant.update({name: np.asarray(float(v)) for name, v in fixed.items()})
    coords: dict[str, Any] = {"obs_id": np.arange(dataset.n)}
    if baseline is not None:
        assert dataset.zero_readings is not None  # an absolute C column has them
        coords["test"] = np.array(baseline.tests)
        constant["C0_zero_mean"] = baseline.means
        constant["C_zero"] = np.concatenate([dataset.zero_readings[t] for t in baseline.tests])
        constant["C_zero_test"] = np.repeat(
            baseline.tests, [dataset.zero_readings[t].size for t in baseline.tests]
        )
    shape: dict[str, Any] = {"coords": coords, "dims": _DIMS}
    groups = {
        "posterior": _group(_to_file(posterior), **shape),
        "posterior_predictive": _group(predictive, **shape),
        "log_likelihood": _group(log_likelihood, **shape),
        "sample_stats": _group({"lp": lp}, **shape),
        "prior": _group(_to_file(prior_group), **shape),
        "observed_data": _group(observed, sampled=False, **shape),
        "constant_data": _group(constant, sampled=False, **shape),
    }
    # As az.from_dict: a group with nothing in it is left out (the likelihood off).
    groups = {name: g for name, g in groups.items() if g.data_vars}
    if every_step is None:
        every_step = post_burn_values(result, log_posterior, burn)
    _annotate(groups, result, log_posterior, thin, every_step)
    return xr.DataTree.from_dict(groups)


def _annotate(
    groups: dict[str, Any],
    result: SamplingResult,
    log_posterior: LogPosterior,
    thin: int,
    every_step: Mapping[str, np.ndarray],
) -> None:
    """Units, the ESS, the fixed parameters and U on the groups of :func:`build_inference_data`."""
    for name in ("posterior", "prior"):
        _set_units(groups[name])
    posterior = groups["posterior"]
    posterior.attrs["walkers"] = int(result.chains[0].chain.shape[1])
    posterior.attrs["draw_order"] = "step-major: draw = kept step * walkers + walker"
    posterior.attrs["ess_method"] = ESS_METHOD
    _store_ess(posterior, len(result.chains), posterior.attrs["walkers"], thin, every_step)
    for name in log_posterior.fixed:
        groups["constant_data"][name].attrs.update(
            {"units": UNITS.get(name, "1"), "si_factor": 1.0, "fixed_parameter": 1}
        )
    groups["constant_data"]["U"].attrs["units"] = "m"
    for name, what in (
        ("C0_zero_mean", "mean of the test's zero-displacement readings of C"),
        ("C_zero", "the zero-displacement readings of C (observations of C0)"),
    ):
        if name in groups["constant_data"]:
            groups["constant_data"][name].attrs.update({"units": "F", "long_name": what})
    U = np.asarray(log_posterior.dataset.U, dtype=float)
    for name in ("observed_data", "posterior_predictive", "log_likelihood"):
        if name not in groups:
            continue  # the likelihood is off: prior recovery
        group = groups[name]
        group.coords["U"] = ("obs_id", U, {"units": "m"})
        for obs, var in group.data_vars.items():
            unit = _OBSERVED_UNITS[obs]
            var.attrs["units"] = unit if name != "log_likelihood" else f"log(1/{unit})"
    if "dC" in groups.get("observed_data", {}):
        groups["observed_data"]["dC"].attrs["long_name"] = "C - C0"


def _stats(x: np.ndarray) -> dict[str, float]:
    # An overflow gives inf or NaN silently: the run then fails naming the statistic.
    with np.errstate(over="ignore", invalid="ignore"):
        return {
            "mean": float(np.mean(x)),
            "sd": float(np.std(x, ddof=1)),
            "q05": float(np.quantile(x, 0.05)),
            "q50": float(np.quantile(x, 0.5)),
            "q95": float(np.quantile(x, 0.95)),
        }


#: The reported quantiles (``q05``, ``q50``, ``q95`` of :func:`_stats`).
QUANTILES = (0.05, 0.5, 0.95)


def quantile_diagnostics(
    draws: np.ndarray, walkers: int, *, thin: int = 1
) -> dict[str, dict[str, Any]]:
    """``{"q05": {"ess", "mcse"}, ...}`` of one quantity's every post-burn-in step.

    ``draws`` (ensembles, steps * walkers), of which every ``thin``-th step is kept (as
    in ``posterior.nc``). ``ess``: the ensemble sampler's ESS of the indicator below the
    kept draws' quantile; ``mcse``: ArviZ's quantile MCSE of the kept draws (each walker
    a chain) scaled by ``sqrt(ess_arviz / ess)``, as ArviZ's ESS counts an ensemble's
    walkers as independent. Draws of shape (quantities, ensembles, steps * walkers)
    give arrays, one value per quantity.
    """
    x = np.asarray(draws, dtype=float)
    steps = x[None] if x.ndim == 2 else x
    kept = steps.reshape(*steps.shape[:2], -1, walkers)[:, :, ::thin]
    chains = np.stack([_by_walker_chains(q.reshape(q.shape[0], -1), walkers) for q in kept], -1)
    out = {}
    results = inference_data.quantile_ess_mcse(chains, QUANTILES)
    for p, (arviz_ess, arviz_mcse) in zip(QUANTILES, results, strict=True):
        values = np.quantile(kept.reshape(len(kept), -1), p, axis=1)
        pairs = zip(steps, values, strict=True)
        ess = np.array([ensemble_quantile_ess(q, walkers, v, thin=thin) for q, v in pairs])
        mcse = np.asarray(arviz_mcse) * np.sqrt(np.asarray(arviz_ess) / ess)
        key = f"q{round(100 * p):02d}"
        out[key] = {"ess": ess, "mcse": mcse} if x.ndim == 3 else {"ess": ess[0], "mcse": mcse[0]}
    return out


def _by_walker_chains(draws: np.ndarray, walkers: int) -> np.ndarray:
    """(ensembles, steps * walkers) step-major to (ensembles * walkers, steps)."""
    K = draws.shape[0]
    return draws.reshape(K, -1, walkers).transpose(0, 2, 1).reshape(K * walkers, -1)


def post_burn_values(
    result: SamplingResult, log_posterior: LogPosterior, burn: int
) -> dict[str, np.ndarray]:
    """Every post-burn-in step of every quantity, (ensembles, steps, walkers), SI.

    Sampled, fixed and derived quantities: what the run's ESS and tau are estimated on.
    """
    # One ensemble at a time: smaller temporaries, the same numbers.
    natural = np.stack([log_posterior.to_natural(c.chain[burn:]) for c in result.chains])
    values = {n: natural[..., i] for i, n in enumerate(log_posterior.names)}
    for name, value in log_posterior.fixed.items():
        values[name] = np.full(natural.shape[:3], float(value))
    values.update(derived_quantities(values, log_posterior.design.eps_r))
    return values


def _tau(values: np.ndarray) -> float:
    """Tau of one quantity (ensembles, steps, walkers): the largest over the ensembles, steps."""
    if np.ptp(values) <= 0:
        return 0.0
    return max(float(autocorr_times(v[..., None])[0]) for v in values)


def _identifiability(post: Mapping[str, np.ndarray], prior: Mapping[str, np.ndarray]) -> dict:
    out: dict[str, Any] = {}
    for label, sign in (("C1_minus_C2", -1.0), ("C1_plus_C2", 1.0)):
        post_x = post["C1"].ravel() + sign * post["C2"].ravel()
        prior_x = prior["C1"].ravel() + sign * prior["C2"].ravel()
        vp, vr = float(np.var(post_x, ddof=1)), float(np.var(prior_x, ddof=1))
        out[label] = {
            "posterior_sd": vp**0.5,
            "prior_sd": vr**0.5,
            "contraction": 1.0 - vp / vr if vr > 0 and vp > 0 else None,
        }
    c_minus = out["C1_minus_C2"]["contraction"]
    c_plus = out["C1_plus_C2"]["contraction"]
    if c_minus is None or c_plus is None:
        out["statement"] = (
            "C1 or C2 is fixed by the prior, so the C1 - C2 ridge is not explored in this run."
        )
    else:
        out["statement"] = (
            "The force data determine mu0 = C1 - C2 (prior-to-posterior contraction "
            f"{c_minus:.2f}); C1 + C2 is not seen by the model (eq. 10 depends on mu0 alone and "
            f"the kinematics on U/H alone), so it follows the prior (contraction {c_plus:.2f}): "
            "C1 and C2 one by one are known only through the prior."
        )
    return out


def summarise(
    idata,
    result: SamplingResult,
    log_posterior: LogPosterior,
    *,
    burn: int,
    thin: int,
    every_step: Mapping[str, np.ndarray] | None = None,
) -> dict[str, Any]:
    """Per-parameter statistics, diagnostics and identifiability, as plain data (SI).

    The ESS and MCSE are the ensemble sampler's, estimated on every post-burn-in step;
    ``r_hat`` is across the ensembles. ``idata``: :func:`build_inference_data`'s tree or
    an ArviZ ``InferenceData``; ``every_step``: :func:`post_burn_values`, if at hand.
    """
    post_group = inference_data.as_dataset(idata["posterior"])
    prior_group = inference_data.as_dataset(idata["prior"])
    K, S = post_group.sizes["chain"], post_group.sizes["draw"]
    walkers = int(result.chains[0].chain.shape[1])
    fixed = {k: float(v) for k, v in log_posterior.fixed.items()}
    post = {str(n): to_si(post_group[n]) for n in post_group.data_vars if n not in _PER_TEST}
    post.update({n: np.full((K, S), v) for n, v in fixed.items()})
    prior = {str(n): to_si(prior_group[n]) for n in prior_group.data_vars}
    prior.update({n: np.full(next(iter(prior.values())).shape, v) for n, v in fixed.items()})

    names = [n for n in _ORDER if n in post]
    names += [n for n in log_posterior.names if n not in names]
    # Diagnostics of quantities that vary (fixed parameters are constants).
    varying = [n for n in names if n not in fixed and np.ptp(post[n]) > 0]
    rhat = {n: rank_rhat(np.asarray(post_group[n].values, dtype=float)) for n in varying}
    if every_step is None:
        every_step = post_burn_values(result, log_posterior, burn)

    cache: dict[str, tuple[float, float, float]] = {}

    def ess_of(name: str) -> tuple[float, float, float]:
        """Bulk, tail and mean ESS; an affine image's are its source's (same ranks)."""
        source = _AFFINE_IMAGES.get(name, name)
        if source not in varying:
            source = name
        if source not in cache:
            full = every_step[source].reshape(K, -1)
            bulk, tail = ensemble_bulk_tail_ess(full, walkers, thin=thin)
            mean = post_group[source].attrs.get("ess_mean")
            if mean is None:  # a quantity the file does not hold
                mean = ensemble_ess(full, walkers, "mean", thin=thin)
            cache[source] = (bulk, tail, float(mean))
        return cache[source]

    taus: dict[str, float] = {}

    def tau_of(name: str) -> float:
        """Tau; a power-of-two multiple's is its source's (the same number, bit for bit)."""
        source = _HALVES.get(name, name)
        if source not in taus:
            taus[source] = _tau(every_step[source])
        return taus[source]

    # Every varying quantity's quantile ESS and MCSE in one ArviZ call per quantile (SI).
    quantiles = (
        quantile_diagnostics(
            np.stack([every_step[n].reshape(K, -1) for n in varying]), walkers, thin=thin
        )
        if varying
        else {}
    )
    parameters = {}
    for name in names:
        is_fixed = name not in varying
        r_hat = None if is_fixed else float(rhat[name])
        ess = (None, None, None) if is_fixed else ess_of(name)
        unit = UNITS.get(name, "1")
        entry = _entry(_stats(post[name].ravel()), r_hat, ess, tau_of(name), unit, is_fixed)
        if not is_fixed:
            j = varying.index(name)
            entry["quantile_mcse"] = {
                key: {k: float(v[j]) for k, v in q.items()} for key, q in quantiles.items()
            }
        if name in prior and name not in fixed:
            entry["prior"] = _stats(prior[name].ravel())
        parameters[name] = entry

    for name in _PER_TEST:
        if name in post_group.data_vars:
            parameters.update(_per_test_entries(post_group[name], walkers, thin))
    acceptance = result.acceptance_fraction()
    return {
        "converged": bool(result.converged),
        "status": result.status,
        # Why the sampler stopped before max_steps without converging, or null.
        "stop_reason": result.stop_reason,
        "parameters": parameters,
        "ess_method": ESS_METHOD,
        "identifiability": _identifiability(post, prior),
        "acceptance_fraction": float(np.mean(acceptance)),
        "acceptance_fraction_per_ensemble": [float(a) for a in acceptance],
        "steps": int(result.steps),
        "ensembles": len(result.chains),
        "walkers": walkers,
        "burn_in": int(burn),
        # The adaptive moves' first phase (0 for other moves).
        "first_phase_steps": int(result.origin),
        # The independence proposal's Pareto k per ensemble (null if not estimated).
        "proposal_pareto_k": None
        if result.proposal_k is None
        else [float(k) if np.isfinite(k) else None for k in result.proposal_k],
        "proposal_mode": result.proposal_mode,
        "thin": int(thin),
        "draws_per_ensemble": int(S),
        "tau_max": float(np.max(result.tau)),
        # A check whose window holds a walker that never moved has no tau: null.
        "tau_history": [
            {"steps": int(n), "tau_max": float(np.max(t)) if np.all(np.isfinite(t)) else None}
            for n, t in result.tau_history
        ],
        "theta_map": dict(
            zip(
                log_posterior.names,
                map(float, log_posterior.to_natural(result.theta_map)),
                strict=True,
            )
        ),
        "sampled": list(log_posterior.names),
        "fixed": fixed,
        "likelihood": log_posterior.likelihood.to_dict(),
        **_baseline_summary(log_posterior),
    }


def _baseline_summary(log_posterior: LogPosterior) -> dict[str, Any]:
    """``{"baseline": ...}`` of an absolute-``C`` run: how C0 is treated, the zero readings."""
    baseline = log_posterior.baseline
    if baseline is None:
        return {}
    dataset = log_posterior.dataset
    assert dataset.zero_readings is not None  # an absolute C column has them
    return {
        "baseline": {
            "treatment": baseline.config.describe(),
            **baseline.config.to_dict(),
            "zero_readings": {
                str(t): [float(c) for c in dataset.zero_readings[t]] for t in baseline.tests
            },
        }
    }


#: Variables with one value per test (dim ``test``): summarised per test as ``C0[t]``.
_PER_TEST = parameters.BASELINE


def _per_test_entries(variable: Any, walkers: int, thin: int) -> dict[str, dict[str, Any]]:
    """``{"C0[t]": statistics}`` of a per-test variable, SI, diagnosed on the kept draws."""
    out = {}
    values = to_si(variable)
    K, S = values.shape[:2]
    for j, test in enumerate(np.asarray(variable["test"].values)):
        stats = _stats(values[..., j].ravel())
        # Diagnostics (shift invariant) on the offset from the mean: no precision lost.
        x = values[..., j] - stats["mean"]
        bulk, tail = ensemble_bulk_tail_ess(x, walkers, thin=1)
        mean = ensemble_ess(x, walkers, "mean", thin=1)
        ess = (_finite(bulk), _finite(tail), _finite(mean))
        tau = _finite(_tau(x.reshape(K, S // walkers, walkers)) * thin)
        entry = _entry(stats, _finite(rank_rhat(x)), ess, tau, UNITS.get(variable.name, "1"), False)
        out[f"{variable.name}[{int(test)}]"] = {**entry, "test": int(test)}
    return out


def _finite(value: float) -> float | None:
    # Too few kept steps (a short run) give no estimate: null, as in JSON.
    value = float(value)
    return value if np.isfinite(value) else None


def _entry(stats: dict[str, float], r_hat, ess, tau, unit: str, fixed: bool) -> dict[str, Any]:
    """A ``summary.json`` entry: ``stats``, then the diagnostics (``ess``: bulk, tail, mean)."""
    bulk, tail, mean = ess
    mcse = None if mean is None else stats["sd"] / float(np.sqrt(mean))
    diagnostics = {"r_hat": r_hat, "ess_bulk": bulk, "ess_tail": tail, "ess_mean": mean}
    return {**stats, **diagnostics, "mcse_mean": mcse, "tau": tau, "unit": unit, "fixed": fixed}


def _per_draw(ess: Sequence[float], n: int) -> tuple[float, float] | None:
    """(mean, smallest) of ``ess / n`` over the finite values, each capped at 1."""
    ratios = [e / n for e in ess if e is not None and np.isfinite(e)]
    if not ratios:
        return None
    return min(1.0, float(np.mean(ratios))), min(1.0, float(np.min(ratios)))


def ess_per_draw(summary: Mapping[str, Any]) -> tuple[float, float] | None:
    """The run's ESS of the mean per kept draw from ``summary.json``: (mean, smallest), or None."""
    n = summary["ensembles"] * summary["draws_per_ensemble"]
    return _per_draw(
        [
            p.get("ess_mean")
            for p in summary["parameters"].values()
            if not p.get("fixed") and "test" not in p  # a test's C0 is drawn, not sampled
        ],
        n,
    )


def _store_ess(
    posterior: Any, K: int, walkers: int, thin: int, every_step: Mapping[str, np.ndarray]
) -> None:
    """Each varying variable's ``ess_mean`` attribute, and the group's ``relative_ess``.

    ``relative_ess`` is the mean of ``ess_mean / draws`` (PSIS's ``r_eff``),
    ``relative_ess_min`` the smallest.
    """
    ess = {}
    for name, var in posterior.data_vars.items():
        # The baselines are drawn per kept draw, not chained.
        if name not in _PER_TEST and np.ptp(var.values) > 0:
            ess[name] = ensemble_ess(every_step[name].reshape(K, -1), walkers, "mean", thin=thin)
            var.attrs["ess_mean"] = float(ess[name])
    ratios = _per_draw(list(ess.values()), K * posterior.sizes["draw"])
    if ratios is not None:
        posterior.attrs["relative_ess"], posterior.attrs["relative_ess_min"] = ratios


def write_posterior_file(tree: Any, path: Path) -> None:
    """Write the tree of :func:`build_inference_data` to ``path`` atomically.

    Built in memory and written in one plain write, so a full disk is an
    :class:`~bayes_tactile.io.files.OutputError` naming the file.
    """
    groups = {name: tree[name].to_dataset() for name in inference_data.group_names(tree)}
    data = inference_data.write(groups, uncompressed=_UNCOMPRESSED)
    with atomic_path(path) as tmp, open(tmp, "wb") as fh:
        fh.write(data)


def read_posterior_file(path: str | Path) -> Any:
    """A ``posterior.nc`` as an ``xarray.DataTree``, loaded in full."""
    return inference_data.read(path)


def to_si(variable: Any) -> np.ndarray:
    """Values of a ``posterior.nc`` variable (an xarray ``DataArray``) in SI."""
    return np.asarray(variable.values, dtype=float) * float(variable.attrs.get("si_factor", 1.0))


def fixed_parameters(posterior: Any) -> dict[str, float]:
    """The fixed parameters stored in ``constant_data`` of a ``posterior.nc`` (SI)."""
    if "constant_data" not in inference_data.group_names(posterior):
        return {}
    group = posterior["constant_data"]
    return {
        str(n): float(to_si(group[n]).ravel()[0])
        for n in group.data_vars
        if group[n].attrs.get("fixed_parameter")
    }
