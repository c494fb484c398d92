"""posterior.nc's groups built without ArviZ are ArviZ's layout, and R-hat is ArviZ's.

``rundir.groups.group`` must give what ``arviz.data.base.dict_to_dataset`` gives on the
same arrays (identical, but for the creation time); ``rundir.groups.write_netcdf`` must
write the file xarray's own writer writes of the same groups (opened in xarray:
identical; in HDF5: the same objects, dtypes, chunks, filters, fill values and
attributes, in the same order, but for the ``_NCProperties`` that names the writer);
``inference.convergence.rank_rhat`` what ``az.rhat(method="rank")`` gives (to rounding).
"""

from __future__ import annotations

import arviz as az
import h5py
import numpy as np
import pytest
import xarray as xr
from arviz.data.base import dict_to_dataset

from bayes_tactile.inference.convergence import rank_rhat
from bayes_tactile.rundir.groups import Variable, group, layout, tree, write_netcdf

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


def _annotated_groups() -> dict:
    """Every case of CASES, with what a run adds: attributes of every kind, U on obs_id."""
    groups = {
        name: layout(d, sampled=s, coords=COORDS, dims=DIMS) for name, (s, d) in CASES.items()
    }
    posterior = groups["posterior"]
    posterior.attrs.update({"walkers": 32, "relative_ess": 0.79, "draw_order": "step-major"})
    posterior["C1"].attrs.update({"units": "Pa", "si_factor": 1.0, "ess_mean": 812.5})
    groups["constant_data"]["nu_F"].attrs["fixed_parameter"] = 1
    for name in ("observed_data", "log_likelihood"):
        groups[name].coords["U"] = Variable(("obs_id",), RNG.random(5), {"units": "m"})
    groups["unnamed"].coords["w"] = Variable(("x_dim_1",), np.arange(2.0))
    # A coordinate on a dimension of its own (which then has no coordinate variable)
    # that no data variable shares: named by the group's "coordinates" attribute.
    groups["sample_stats"].coords["step"] = Variable(("kept_step",), np.arange(3))
    return groups


def _hdf5_layout(path) -> list:
    """Every HDF5 object in file order: its dtype, shape, chunks, filters, fill and attributes."""

    def value(v):
        # References (DIMENSION_LIST: one array of them per axis; REFERENCE_LIST:
        # (dataset, axis) pairs) by the path they point to.
        if isinstance(v, h5py.Reference):
            return h5py.h5r.get_name(v, handle.id).decode()
        if isinstance(v, np.ndarray) and (v.dtype.kind == "O" or v.dtype.names):
            return [value(item) for item in v.tolist()]
        if isinstance(v, (list, tuple, np.ndarray)):
            return [value(item) for item in v]
        return repr(v)

    out = []
    with h5py.File(path, "r") as handle:

        def visit(obj):
            attrs = [
                (k, obj.attrs.get_id(k).dtype.str, value(v))
                for k, v in obj.attrs.items()
                if k != "_NCProperties"
            ]
            if isinstance(obj, h5py.Dataset):
                out.append(
                    (
                        obj.name,
                        obj.dtype.str,
                        obj.shape,
                        obj.chunks,
                        obj.compression,
                        obj.compression_opts,
                        repr(obj.fillvalue),
                        obj[()].tobytes(),
                        attrs,
                    )
                )
            else:
                out.append((obj.name, attrs))
                for child in obj.values():
                    visit(child)

        visit(handle)
    return out


def test_write_netcdf_writes_what_xarray_writes(tmp_path):
    groups = _annotated_groups()
    ours, theirs = tmp_path / "ours.nc", tmp_path / "theirs.nc"
    uncompressed = ("log_likelihood",)
    write_netcdf(groups, ours, uncompressed=uncompressed)
    tree(groups).to_netcdf(
        theirs,
        engine="h5netcdf",
        encoding={
            f"/{name}": {var: {"zlib": name not in uncompressed} for var in g.variables()}
            for name, g in groups.items()
        },
    )
    with (
        xr.open_datatree(ours, engine="h5netcdf") as a,
        xr.open_datatree(theirs, engine="h5netcdf") as b,
    ):
        xr.testing.assert_identical(a, b)
        assert list(a["posterior"].variables) == list(b["posterior"].variables)
    assert _hdf5_layout(ours) == _hdf5_layout(theirs)
    with h5py.File(ours, "r") as handle:
        assert handle.attrs["_NCProperties"].decode().startswith("version=2,bayes_tactile=")
        assert handle["log_likelihood/F"].compression is None
        assert handle["posterior/C1"].compression == "gzip"
    # Plain ArviZ reads it, every group as built.
    idata = az.from_netcdf(ours)
    for name, g in groups.items():
        xr.testing.assert_identical(idata[name], tree({name: g})[name].to_dataset())


def test_write_netcdf_refuses_what_it_does_not_write(tmp_path):
    groups = {"constant_data": layout({"label": np.array(["a"])}, sampled=False)}
    with pytest.raises(TypeError, match="constant_data/label: dtype <U1"):
        write_netcdf(groups, tmp_path / "x.nc")


@pytest.mark.parametrize("shape", [(4, 1632), (4, 1001), (2, 9), (8, 50)])
def test_rank_rhat_is_arviz_rank_rhat(shape):
    rng = np.random.default_rng(shape[1])
    # Heavy tails, a shift between chains and ties (rounded values): every branch.
    x = np.round(rng.standard_t(3, size=shape) + 0.05 * np.arange(shape[0])[:, None], 2)
    assert rank_rhat(x) == pytest.approx(float(az.rhat(x, method="rank")), rel=1e-12, abs=0)
    assert np.isnan(rank_rhat(np.ones(shape)))
    assert np.isnan(rank_rhat(x[:1]))
