"""elpd-LOO of a campaign member: one displacement left out at a time.

The unit left out is one displacement. The observables measured there (force and
capacitance) are left out together, so the pointwise log-likelihood of a draw is
the sum of the observables' pointwise values, ``log p(F_i | theta) + log p(dC_i |
theta)``, and PSIS-LOO (:func:`arviz.loo`) runs on that sum.

This module is the campaign's one place for that joint LOO (:func:`member_loo`,
with :func:`joint_loo_data` preparing the data that :func:`arviz.compare` also
uses), kept apart so that it can be replaced by the package's shared joint LOO.
"""

from __future__ import annotations

import re
import warnings
from collections.abc import Sequence
from pathlib import Path
from typing import Any

import numpy as np

__all__ = ["member_loo", "joint_loo_data", "arviz_messages"]


def _joint_log_likelihood(idata):
    """Sum of the observables' pointwise log-likelihoods per draw and displacement."""
    ll = idata.log_likelihood
    names = list(ll.data_vars)
    joint = ll[names[0]]
    for name in names[1:]:
        joint = joint + ll[name]
    return joint, names


def joint_loo_data(directory: Path):
    """Read a run's InferenceData and add the joint log-likelihood as ``log_likelihood.joint``."""
    import arviz as az

    idata = az.from_netcdf(str(directory / "posterior.nc"))
    joint, names = _joint_log_likelihood(idata)
    idata.log_likelihood["joint"] = joint
    return idata, names


def _relative_ess(idata) -> float:
    """Mean relative effective sample size of the varying posterior quantities (PSIS's r_eff)."""
    import arviz as az

    post = idata.posterior
    varying = [v for v in post.data_vars if float(np.ptp(post[v].values)) > 0]
    n = post.sizes["chain"] * post.sizes["draw"]
    if not varying or post.sizes["chain"] < 2:
        return 1.0
    ess = az.ess(post, var_names=varying, method="mean")
    return float(np.mean([float(ess[v]) for v in varying]) / n)


def member_loo(
    directory: str | Path, *, loaded: tuple[Any, list[str]] | None = None
) -> dict[str, Any]:
    """PSIS-LOO of a finished run: one displacement (all its observables) left out at a time.

    Parameters
    ----------
    directory : path
        The run directory (its ``posterior.nc`` is read).
    loaded : (InferenceData, list of str), optional
        The run's data as from :func:`joint_loo_data` (saves reading the file twice).

    Returns
    -------
    dict
        ``elpd_loo``, ``elpd_loo_se``, ``p_loo``, ``pareto_k_max``, ``n_pareto_k_high``
        (k above ArviZ's threshold ``min(1 - 1/log10(S), 0.7)``), ``observables``,
        ``n_points`` and ``warnings`` (ArviZ's messages, kept instead of printed).
    """
    import arviz as az

    idata, names = joint_loo_data(Path(directory)) if loaded is None else loaded
    with warnings.catch_warnings(record=True) as caught:
        warnings.simplefilter("always")
        loo = az.loo(idata, var_name="joint", pointwise=True, reff=_relative_ess(idata))
    n_samples = idata.posterior.sizes["chain"] * idata.posterior.sizes["draw"]
    good_k = min(1 - 1 / np.log10(n_samples), 0.7)
    khat = np.asarray(loo.pareto_k)
    return {
        "elpd_loo": float(loo.elpd_loo),
        "elpd_loo_se": float(loo.se),
        "p_loo": float(loo.p_loo),
        "pareto_k_max": float(np.max(khat)),
        "n_pareto_k_high": int(np.sum(khat > good_k)),
        "observables": names,
        "n_points": int(khat.size),
        "warnings": arviz_messages(caught),
    }


def arviz_messages(caught: Sequence[warnings.WarningMessage]) -> list[str]:
    """First sentences of ArviZ's user warnings (Pareto k); library deprecations are dropped."""
    messages = set()
    for w in caught:
        if issubclass(w.category, UserWarning) and not issubclass(
            w.category, (DeprecationWarning, FutureWarning)
        ):
            messages.add(re.split(r"\.\s", str(w.message).strip(), maxsplit=1)[0].rstrip("."))
    return sorted(messages)
