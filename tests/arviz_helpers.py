"""The ArviZ calls of the tests, spelled for the installed ArviZ line (0.23 or 1.x).

The package's own calls go through :mod:`bayes_tactile.io.inference_data`; these are
the tests' direct uses of ArviZ (building data, plain LOO, a predictive plot), so a
test asks the same question of ArviZ on either line.
"""

from __future__ import annotations

from collections.abc import Mapping
from typing import Any

import arviz as az

from bayes_tactile.io import inference_data

#: ArviZ 1.x (arviz-base, arviz-stats, arviz-plots) is installed.
ARVIZ_1 = int(inference_data.arviz_version().split(".")[0]) >= 1


def from_dict(groups: Mapping[str, Mapping[str, Any]], **kwargs: Any) -> Any:
    """``az.from_dict`` of ``groups`` (name -> variables), as the installed ArviZ's type."""
    if ARVIZ_1:
        return az.from_dict(dict(groups), **kwargs)
    return az.from_dict(**groups, **kwargs)


def with_groups(**groups: Any) -> Any:
    """Data of the given groups (``xarray.Dataset`` or DataTree nodes) for the installed ArviZ."""
    import xarray as xr

    datasets = {
        name: g.to_dataset() if isinstance(g, xr.DataTree) else g for name, g in groups.items()
    }
    return inference_data.to_arviz(xr.DataTree.from_dict(datasets))


def loo(data: Any, var_name: str, reff: float | None = None) -> dict[str, Any]:
    """Plain ``az.loo`` (pointwise) of ``data``: ``elpd``, ``se``, ``p_loo``, ``elpd_i``, ``pareto_k``."""
    if ARVIZ_1:
        result = az.loo(data, pointwise=True, var_name=var_name, reff=reff)
        return {
            "elpd": float(result.elpd),
            "se": float(result.se),
            "p_loo": float(result.p),
            "elpd_i": result.elpd_i.values.ravel(),
            "pareto_k": result.pareto_k.values.ravel(),
        }
    result = az.loo(data, pointwise=True, var_name=var_name, reff=reff)
    return {
        "elpd": float(result["elpd_loo"]),
        "se": float(result["se"]),
        "p_loo": float(result["p_loo"]),
        "elpd_i": result["loo_i"].values.ravel(),
        "pareto_k": result["pareto_k"].values.ravel(),
    }


def plot_predictive(data: Any, var_name: str) -> None:
    """A posterior predictive plot of ``var_name`` with plain ArviZ (20 draws)."""
    if ARVIZ_1:
        az.plot_ppc_dist(data, var_names=[var_name], num_samples=20)
    else:
        az.plot_ppc(data, var_names=[var_name], num_pp_samples=20, random_seed=1)
