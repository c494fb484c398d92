"""posterior.nc's groups built without ArviZ are ArviZ's layout, and R-hat is ArviZ's.

``rundir.groups.group`` must give what ``arviz.data.base.dict_to_dataset`` gives on the
same arrays (identical, but for the creation time), and
``inference.convergence.rank_rhat`` what ``az.rhat(method="rank")`` gives (to rounding).
"""

from __future__ import annotations

import arviz as az
import numpy as np
import pytest
import xarray as xr
from arviz.data.base import dict_to_dataset

from bayes_tactile.inference.convergence import rank_rhat
from bayes_tactile.rundir.groups import group, tree

RNG = np.random.default_rng(7)
COORDS = {"obs_id": np.arange(5)}
DIMS = {"F": ["obs_id"], "dC": ["obs_id"], "U": ["obs_id"]}
CASES = {
    "posterior": (True, {"C1": RNG.normal(size=(4, 30)), "q": RNG.random((4, 30))}),
    "prior": (True, {"C1": RNG.normal(size=(1, 40))}),
    "log_likelihood": (
        True,
        {"F": RNG.normal(size=(4, 30, 5)).astype(np.float32), "dC": RNG.normal(size=(4, 30, 5))},
    ),
    "sample_stats": (True, {"lp": RNG.normal(size=(4, 30))}),
    "observed_data": (False, {"F": RNG.random(5), "dC": RNG.random(5)}),
    "constant_data": (
        False,
        {"U": RNG.random(5), "design_H": np.asarray(1.2e-3), "nu_F": np.asarray(4.0)},
    ),
    "unnamed": (True, {"x": RNG.normal(size=(2, 10, 3, 2))}),
}


def _without_time(ds: xr.Dataset) -> xr.Dataset:
    ds = ds.copy()
    ds.attrs.pop("created_at")
    return ds


@pytest.mark.parametrize("name", CASES)
def test_each_group_is_what_arviz_builds(name):
    sampled, data = CASES[name]
    ours = group(data, sampled=sampled, coords=COORDS, dims=DIMS)
    default_dims = None if sampled else []
    theirs = dict_to_dataset(data, coords=COORDS, dims=DIMS, default_dims=default_dims)
    xr.testing.assert_identical(_without_time(ours), _without_time(theirs))
    assert ours.attrs["created_at"].endswith("+00:00")


def test_the_tree_reads_back_with_plain_arviz(tmp_path):
    groups = {name: group(d, sampled=s, coords=COORDS, dims=DIMS) for name, (s, d) in CASES.items()}
    path = tmp_path / "groups.nc"
    tree(groups).to_netcdf(path, engine="h5netcdf")
    idata = az.from_netcdf(path)
    assert sorted(idata.groups()) == sorted(groups)  # ArviZ orders them its own way
    for name, ds in groups.items():
        xr.testing.assert_identical(idata[name], ds)


@pytest.mark.parametrize("shape", [(4, 1632), (4, 1001), (2, 9), (8, 50)])
def test_rank_rhat_is_arviz_rank_rhat(shape):
    rng = np.random.default_rng(shape[1])
    # Heavy tails, a shift between chains and ties (rounded values): every branch.
    x = np.round(rng.standard_t(3, size=shape) + 0.05 * np.arange(shape[0])[:, None], 2)
    assert rank_rhat(x) == pytest.approx(float(az.rhat(x, method="rank")), rel=1e-12, abs=0)
    assert np.isnan(rank_rhat(np.ones(shape)))
    assert np.isnan(rank_rhat(x[:1]))
