"""``posterior.nc`` through xarray, and the ArviZ calls whose spelling differs between ArviZ lines.

The file is an ``xarray.DataTree`` in netCDF-4 (engine h5netcdf), one group per
InferenceData group: what ArviZ 0.23 (``az.from_netcdf`` gives an ``InferenceData``)
and ArviZ 1.x (``az.from_netcdf`` gives the ``DataTree``) both read. :func:`write` and
:func:`read` use xarray alone, so the file is the same whichever ArviZ is installed.

Where the two ArviZ lines differ (:func:`to_arviz`, :func:`loo`,
:func:`quantile_ess_mcse`, :func:`pareto_k`, :func:`compare`), this module is the one
place that knows it.
"""

from __future__ import annotations

import functools
import io
import threading
import warnings
from collections.abc import Collection, Mapping
from importlib import metadata
from pathlib import Path
from typing import Any

import numpy as np


@functools.cache
def arviz_version() -> str:
    """The installed ArviZ's version (``"unknown"`` without ArviZ)."""
    try:
        return metadata.version("arviz")
    except metadata.PackageNotFoundError:
        return "unknown"


def _arviz_1() -> bool:
    major = arviz_version().split(".")[0]
    return major.isdigit() and int(major) >= 1


def group_names(tree: Any) -> list[str]:
    """Names of the groups of a ``DataTree`` or an ``InferenceData``, in order."""
    children = getattr(tree, "children", None)
    return list(children) if children is not None else list(tree.groups())


def write(groups: Mapping[str, Any], *, uncompressed: Collection[str] = ()) -> bytes:
    """The netCDF-4 bytes of ``groups`` (name -> ``xarray.Dataset``), in the order given.

    Every numeric variable is compressed with zlib, but those of the groups named in
    ``uncompressed``; floats have NaN as their fill value (xarray's default). Written
    through ``H5NetCDFStore`` under a lock of this process, so xarray looks up no
    scheduler's lock (a dask.distributed one cannot name an in-memory file).
    """
    import xarray as xr

    buffer = io.BytesIO()
    root = xr.backends.H5NetCDFStore.open(buffer, mode="w", lock=threading.Lock())
    try:
        xr.Dataset().dump_to_store(root)
        for name, group in groups.items():
            encoding = None
            if name not in uncompressed:
                encoding = {var: {"zlib": True} for var in group.variables}
            group.dump_to_store(root.get_child_store(name), encoding=encoding)
    finally:
        root.close()
    return buffer.getvalue()


def read(path: str | Path) -> Any:
    """``path`` as an ``xarray.DataTree``, every group loaded into memory, the file closed."""
    import xarray as xr

    with xr.open_datatree(path, engine="h5netcdf") as tree:
        return tree.load()


def to_arviz(tree: Any) -> Any:
    """``tree`` as the installed ArviZ's own type: ``InferenceData`` (0.23) or the tree (1.x)."""
    if _arviz_1():
        return tree
    import arviz as az

    return az.from_datatree(tree)


def as_dataset(group: Any) -> Any:
    """A DataTree node as its ``xarray.Dataset``; a Dataset as it is."""
    import xarray as xr

    return group.to_dataset() if isinstance(group, xr.DataTree) else group


def loo(
    posterior: Any, log_likelihood: Any, var_name: str, reff: float | None = None
) -> dict[str, Any]:
    """PSIS-LOO of ``log_likelihood[var_name]`` with the installed ArviZ.

    ``reff``: PSIS's relative efficiency (ArviZ's estimate when None). Returns
    ``elpd``, ``se``, ``p_loo``, ``elpd_i``, ``pareto_k`` and ``warnings`` (the first
    sentences of ArviZ's, and one for Pareto k that could not be estimated).
    """
    import arviz as az
    import xarray as xr

    posterior, log_likelihood = as_dataset(posterior), as_dataset(log_likelihood)
    groups = {"posterior": posterior, "log_likelihood": log_likelihood}
    data: Any
    with warnings.catch_warnings(record=True) as caught:
        warnings.simplefilter("always")
        if _arviz_1():
            data, names = xr.DataTree.from_dict(groups), ("elpd", "p", "elpd_i")
        else:
            data, names = az.InferenceData(**groups), ("elpd_loo", "p_loo", "loo_i")
        result = az.loo(data, pointwise=True, var_name=var_name, reff=reff)
    elpd, p_loo, elpd_i = (getattr(result, name) for name in names)
    messages = tuple(
        dict.fromkeys(
            str(w.message).split(". ")[0]
            for w in caught
            if not issubclass(w.category, (DeprecationWarning, FutureWarning))
        )
    )
    pareto_k = np.asarray(result.pareto_k).ravel()
    unestimated = int(np.isnan(pareto_k).sum())
    if unestimated:
        # ArviZ 1.x gives NaN, without a warning, where the largest ratios overflow.
        messages += (
            f"Estimated shape parameter of Pareto distribution could not be computed for "
            f"{unestimated} of {pareto_k.size} observations (their importance ratios "
            "overflow): their LOO estimates are unreliable",
        )
    return {
        "elpd": float(elpd),
        "se": float(result.se),
        "p_loo": float(p_loo),
        "elpd_i": np.asarray(elpd_i).ravel(),
        "pareto_k": pareto_k,
        "warnings": messages,
    }


def quantile_ess_mcse(chains: np.ndarray, probs) -> list[tuple[Any, Any]]:
    """ArviZ's ``(ess, mcse)`` of each quantile ``prob`` of ``chains`` (chain, draw, ...).

    Floats for (chain, draw) input, arrays of the trailing shape otherwise.
    """
    x = np.asarray(chains, dtype=float)
    if _arviz_1():
        import arviz_stats

        ess, mcse, data = arviz_stats.ess, arviz_stats.mcse, x
    else:
        import arviz as az

        ess, mcse = az.ess, az.mcse

    def values(result: Any) -> Any:
        out = np.asarray(result["x"] if not isinstance(result, np.ndarray | float) else result)
        return float(out) if out.ndim == 0 else out

    with warnings.catch_warnings():
        # Each walker is a chain: more chains than draws is the layout, not a mistake.
        warnings.filterwarnings("ignore", message="More chains", category=UserWarning)
        if not _arviz_1():
            data = az.convert_to_dataset({"x": x})
        return [
            (
                values(ess(data, method="quantile", prob=float(p))),
                values(mcse(data, method="quantile", prob=float(p))),
            )
            for p in probs
        ]


def pareto_k(log_weights: np.ndarray, reff: float = 1.0) -> float:
    """PSIS's Pareto k of the importance weights ``exp(log_weights)`` (one set, 1-D).

    Above 0.7 the weights cannot be trusted; a tail that cannot be fitted gives a k
    that is not finite, which a caller counts as above 0.7.
    """
    x = np.asarray(log_weights, dtype=float).ravel()
    # Shifted to a largest log-weight of 0 (the same k): the weights cannot overflow.
    x = x - np.max(x)
    if _arviz_1():
        import arviz_stats  # noqa: F401  (registers the azstats accessor)
        import xarray as xr

        ratios = xr.DataArray(-x[None, :], dims=("chain", "draw"))
        try:
            _, k = ratios.azstats.psislw(r_eff=reff)
        except ValueError:  # "All tail values are the same": no tail to fit
            return float("nan")
    else:
        import arviz as az

        _, k = az.psislw(x, reff=reff)
    return float(np.asarray(k))


def compare(datas: Mapping[str, Any], var_name: str) -> Any:
    """``az.compare`` of the runs ``datas`` (name -> tree) on ``log_likelihood[var_name]``.

    ArviZ's table with 0.23's columns (``elpd_loo``, ``p_loo``, ``warning``, ...)
    whatever the ArviZ.
    """
    import arviz as az

    if not _arviz_1():
        data = {n: to_arviz(t) for n, t in datas.items()}
        return az.compare(data, ic="loo", var_name=var_name)
    # ArviZ 1.x's compare; mypy sees the 0.23 signature on the default line.
    table = az.compare(  # type: ignore[call-arg, unused-ignore]
        dict(datas), var_name=var_name, round_to=None
    )
    table = table.rename(columns={"elpd": "elpd_loo", "p": "p_loo"})
    table["warning"] = table["diag_elpd"].astype(str).str.strip().ne("")
    return table
