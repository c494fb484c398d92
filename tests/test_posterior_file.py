"""posterior.nc and chain.h5 as the ecosystem reads them: plain ArviZ, emcee and h5py calls.

On the session's small run (tests/report_helpers.py: Table 1, Student-t force noise
with nu_F fixed at 4, the weakly-informative prior, which has a lognormal for nu_F).
"""

from __future__ import annotations

import json
import warnings

import arviz as az
import emcee
import h5py
import matplotlib
import numpy as np
import pytest

from bayes_tactile.data.csv_reader import load_dataset
from bayes_tactile.inference import loo as model_checking
from bayes_tactile.inference.convergence import ESS_METHOD, ensemble_ess, ensemble_mcse
from bayes_tactile.inference.posterior import LogPosterior
from bayes_tactile.inference.priors.files import load_prior
from bayes_tactile.io import inference_data
from bayes_tactile.rundir.read import load_run

from . import arviz_helpers
from .report_helpers import small_run

matplotlib.use("Agg")


@pytest.fixture(scope="module")
def directory(tmp_path_factory):
    return small_run(tmp_path_factory)


def _summary(directory):
    return json.loads((directory / "summary.json").read_text(encoding="utf-8"))


def test_fixed_parameters_are_their_fixed_values(directory):
    summary = _summary(directory)
    assert summary["fixed"] == {"nu_F": 4.0}
    idata = az.from_netcdf(directory / "posterior.nc")
    # Not a posterior variable and not drawn from the prior file's lognormal.
    assert "nu_F" not in idata.posterior and "nu_F" not in idata.prior
    assert float(idata.constant_data["nu_F"].values.ravel()[0]) == 4.0
    assert idata.constant_data["nu_F"].attrs["fixed_parameter"] == 1
    run = load_run(directory)
    assert np.all(run.prior_draws(["nu_F"])["nu_F"] == 4.0)
    assert np.all(run.draws(["nu_F"])["nu_F"] == 4.0)
    assert "prior" not in summary["parameters"].get("nu_F", {})


# ArviZ 0.23's plots call a matplotlib API that matplotlib 3.11 deprecates (a library
# matter, not this file's).
@pytest.mark.filterwarnings("ignore::matplotlib.MatplotlibDeprecationWarning")
def test_plain_arviz_reads_the_file(directory):
    summary = _summary(directory)
    idata = az.from_netcdf(directory / "posterior.nc")
    # sigma_dC in fF, so az.summary shows it; the unit and the factor to SI are attributes.
    sigma = idata.posterior["sigma_dC"]
    assert sigma.attrs["units"] == "fF" and sigma.attrs["si_factor"] == 1e-15
    table = az.summary(idata, var_names=["mu0", "sigma_dC"], kind="stats", round_to="none")
    assert table.loc["sigma_dC", "mean"] == pytest.approx(
        summary["parameters"]["sigma_dC"]["mean"] * 1e15, rel=1e-12
    )
    assert table.loc["mu0", "mean"] == pytest.approx(summary["parameters"]["mu0"]["mean"])
    assert idata.posterior["mu0"].attrs["units"] == "Pa"
    # Observed data with units and U as the coordinate.
    data = load_dataset("paper-table1")
    assert idata.observed_data["F"].attrs["units"] == "N"
    assert idata.observed_data["dC"].attrs["units"] == "F"
    np.testing.assert_array_equal(idata.observed_data["U"].values, data.U)
    assert idata.observed_data["U"].attrs["units"] == "m"
    # A new observation per draw and displacement: ArviZ's predictive plot works.
    ppc = idata.posterior_predictive
    assert ppc["F"].shape == idata.log_likelihood["F"].shape
    # The predictive mean of F at each U is near the data (the noise sd is ~0.1 N; 1 N
    # is a loose bound for five points and a fit that is not yet converged).
    assert np.all(np.abs(ppc["F"].mean(("chain", "draw")).values - data.F) < 1.0)
    arviz_helpers.plot_predictive(idata, "F")
    assert matplotlib.pyplot.get_fignums()
    az.plot_trace(idata, var_names=["mu0", "sigma_dC"])
    matplotlib.pyplot.close("all")
    # PSIS-LOO per observable.
    for obs in ("F", "dC"):
        with warnings.catch_warnings():
            # High Pareto k on five points is expected; not what is tested here.
            warnings.simplefilter("ignore", UserWarning)
            result = arviz_helpers.loo(idata, var_name=obs, reff=1.0)
        assert np.isfinite(result["elpd"])


def test_summary_ess_is_the_ensemble_estimate_over_every_step(directory):
    """summary.json's ESS is ensemble_ess of every post-burn-in step of chain.h5, read
    at the thinning; posterior.nc holds every thin-th of those steps and the run's
    relative ESS."""
    summary = _summary(directory)
    assert summary["ess_method"] == ESS_METHOD
    idata = az.from_netcdf(directory / "posterior.nc")
    walkers, burn, thin = summary["walkers"], summary["burn_in"], summary["thin"]
    assert idata.posterior.attrs["walkers"] == walkers
    sampled = summary["sampled"]
    full = []
    for k in range(summary["ensembles"]):
        backend = emcee.backends.HDFBackend(
            str(directory / "chain.h5"), name=f"ensemble_{k}", read_only=True
        )
        chain = backend.get_chain()[burn:]
        # mu0 = C1 - C2 (eq. 15); C1 and C2 are sampled as they are (no transform).
        full.append(chain[..., sampled.index("C1")] - chain[..., sampled.index("C2")])
    full = np.stack(full)  # (ensembles, steps, walkers)
    mu0 = idata.posterior["mu0"].values
    np.testing.assert_allclose(mu0, full[:, ::thin].reshape(mu0.shape), rtol=1e-12)
    p = summary["parameters"]["mu0"]
    flat = full.reshape(full.shape[0], -1)
    assert p["ess_bulk"] == pytest.approx(ensemble_ess(flat, walkers, "bulk", thin=thin))
    assert p["mcse_mean"] == pytest.approx(ensemble_mcse(flat, walkers, thin=thin))
    ratios = [q["ess_mean"] / mu0.size for q in summary["parameters"].values() if not q["fixed"]]
    assert idata.posterior.attrs["relative_ess"] == pytest.approx(min(1.0, np.mean(ratios)))


def test_chain_file_names_its_columns(directory):
    summary = _summary(directory)
    sampled = summary["sampled"]
    path = directory / "chain.h5"
    for k in range(summary["ensembles"]):
        backend = emcee.backends.HDFBackend(str(path), name=f"ensemble_{k}", read_only=True)
        assert backend.get_chain().shape == (summary["steps"], summary["walkers"], len(sampled))
    with h5py.File(path, "r") as f:
        g = f["ensemble_0"]
        assert list(g.attrs["parameters"]) == sampled
        logs = {"q", "sigma_F", "sigma_dC"}
        assert list(g.attrs["parameter_names"]) == [f"log_{n}" if n in logs else n for n in sampled]
        assert list(g.attrs["transforms"]) == ["log" if n in logs else "identity" for n in sampled]
        units = {"C1": "Pa", "C2": "Pa", "q": "1", "gamma": "1", "sigma_F": "N", "sigma_dC": "F"}
        assert list(g.attrs["units"]) == [units[n] for n in sampled]


#: float32's rounding: |fl(x) - x| <= 2**-24 |x| (round to nearest, 24-bit significand).
_F32_RTOL = 2.0**-24


def _float64_log_likelihood(run):
    """The pointwise log-likelihood recomputed in float64 from the stored posterior draws.

    What ``posterior.nc`` held before it stored float32 (the same
    ``LogPosterior.pointwise_log_likelihood`` of the same draws; sigma_dC makes a
    round trip through fF, a change of one unit in the last place).
    """
    import xarray as xr

    lp = LogPosterior(run.dataset, run.design, load_prior(run.summary["prior"]), run.likelihood)
    draws = run.draws(lp.names)
    theta = np.column_stack([draws[n] for n in lp.names])
    stored = run.idata.log_likelihood
    exact = lp.pointwise_log_likelihood(theta)
    return xr.Dataset(
        {obs: (stored[obs].dims, v.reshape(stored[obs].shape)) for obs, v in exact.items()},
        coords=stored.coords,
    )


def _elpd_bound(stored, exact) -> float:
    """How far elpd_loo can move when every pointwise value moves by at most its rounding.

    An importance-sampling LOO estimate ``-log mean_s exp(-ll_is)`` moves by at most
    ``max_s |d ll_is|`` at observation i; twice the sum over the observations leaves
    room for PSIS's smoothing of the largest ratios, which are as perturbed.
    """
    d = np.abs(np.asarray(stored, dtype=float) - np.asarray(exact, dtype=float))
    return 2.0 * float(np.sum(d.reshape(-1, d.shape[-1]).max(axis=0)))


def test_pointwise_groups_are_float32_and_loo_agrees_with_float64(directory):
    run = load_run(directory)
    idata = run.idata
    exact = _float64_log_likelihood(run)
    with h5py.File(directory / "posterior.nc", "r") as f:
        for group in ("log_likelihood", "posterior_predictive"):
            for obs in ("F", "dC"):
                # float32, uncompressed (their values are incompressible noise to zlib).
                assert f[group][obs].dtype == np.float32 and f[group][obs].compression is None
        assert f["posterior"]["C1"].dtype == np.float64
        assert f["posterior"]["C1"].compression == "gzip"
    for obs in ("F", "dC"):
        stored = idata.log_likelihood[obs].values
        # The stored values are the float64 ones rounded (atol: the fF round trip).
        np.testing.assert_allclose(stored, exact[obs].values, rtol=_F32_RTOL, atol=1e-12)
    # The package's LOO (in float64 from the stored values) against today's, computed
    # on the float64 values: within the bound the rounding allows.

    in_float64 = arviz_helpers.with_groups(posterior=idata.posterior, log_likelihood=exact)
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", UserWarning)  # high k on five points
        ours = model_checking.loo(idata)
        today = model_checking.loo(in_float64)
    for a, b in zip(ours, today, strict=True):
        obs = ["F", "dC"] if a.label == "joint" else [a.label]
        bound = sum(_elpd_bound(idata.log_likelihood[o], exact[o]) for o in obs)
        assert bound < 1e-3  # rounding of values of magnitude < 100 (log(1/F) ~ 36)
        assert abs(a.elpd - b.elpd) <= bound
        # p_loo = lppd - elpd_loo: lppd moves by at most the same bound.
        assert abs(a.p_loo - b.p_loo) <= 2 * bound
        # se = sqrt(n var(elpd_i)): each elpd_i moves by at most the bound.
        assert abs(a.se - b.se) <= np.sqrt(a.elpd_i.size) * bound
        np.testing.assert_allclose(a.elpd_i, b.elpd_i, rtol=0, atol=bound)
        # Pareto k is a fit to the largest ratios: 0.01 is far below its Monte Carlo
        # error and the 0.7 threshold (3e-3 observed at 500 points, 11,000 draws).
        np.testing.assert_allclose(a.pareto_k, b.pareto_k, rtol=0, atol=0.01)
    # Plain ArviZ on the file computes in float32: the same within the bound plus a
    # float32 pairwise sum over the S draws (relative 2**-24 log2(S) of each term).
    S = idata.posterior.sizes["chain"] * idata.posterior.sizes["draw"]
    for obs, b in zip(("F", "dC"), today[:2], strict=True):
        with warnings.catch_warnings():
            warnings.simplefilter("ignore", UserWarning)
            plain = arviz_helpers.loo(idata, obs, reff=model_checking.relative_ess(idata))
        scale = float(np.abs(exact[obs]).max())
        sum_error = exact[obs].sizes["obs_id"] * _F32_RTOL * np.log2(S) * (scale + 1.0)
        bound = _elpd_bound(idata.log_likelihood[obs], exact[obs]) + 2 * sum_error
        assert abs(plain["elpd"] - b.elpd) <= bound


def test_load_run_reads_what_arviz_reads(directory):
    # load_run reads posterior.nc with xarray (a DataTree); every group, data variable,
    # value, dimension and attribute is what plain ArviZ reads from the file.
    idata = az.from_netcdf(directory / "posterior.nc")
    run = load_run(directory)
    tree = run.posterior_file
    names = inference_data.group_names(idata)
    assert inference_data.group_names(tree) == names
    for name in names:
        group, expected = tree[name], idata[name]
        assert list(group.data_vars) == [str(n) for n in expected.data_vars]
        assert dict(group.sizes) == dict(expected.sizes)
        assert group.attrs == expected.attrs
        for variable in expected.data_vars:
            assert np.array_equal(group[variable].values, expected[variable].values, equal_nan=True)
            assert group[variable].attrs == expected[variable].attrs
    # Run.idata: the installed ArviZ's own type, on the same arrays, made on first use.
    assert "idata" not in vars(run)
    assert type(run.idata) is type(idata)
    np.testing.assert_array_equal(run.idata.posterior["mu0"].values, tree.posterior["mu0"].values)
