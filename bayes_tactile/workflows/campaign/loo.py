"""elpd-LOO of a campaign member: one displacement left out at a time.

The unit left out is one displacement. The observables measured there (force and
capacitance) are left out together, so the pointwise log-likelihood of a draw is
the sum of the observables' pointwise values, ``log p(F_i | theta) + log p(dC_i |
theta)``, and PSIS-LOO (:func:`arviz.loo`) runs on that sum.

The definition is the package's one joint LOO,
:func:`bayes_tactile.inference.loo.joint_loo` (the report uses it too);
this module shapes it into the campaign's table and prepares the data
:func:`arviz.compare` uses.
"""

from __future__ import annotations

import re
import warnings
from collections.abc import Sequence
from pathlib import Path
from typing import Any

import numpy as np

from bayes_tactile.inference import loo as model_checking
from bayes_tactile.io import inference_data


def joint_loo_data(directory: Path):
    """A run's ``posterior.nc`` (a DataTree) with the joint log-likelihood ``log_likelihood.joint``.

    The joint is :func:`bayes_tactile.inference.loo.joint_log_likelihood`
    (one displacement, every observable measured there), as :func:`arviz.compare` needs it.
    """
    idata = inference_data.read(directory / "posterior.nc")
    names = [str(v) for v in idata.log_likelihood.data_vars]
    idata.log_likelihood["joint"] = model_checking.joint_log_likelihood(idata, names)
    return idata, names


def member_loo(
    directory: str | Path, *, loaded: tuple[Any, list[str]] | None = None
) -> dict[str, Any]:
    """PSIS-LOO of a finished run: the package's one joint LOO (one displacement at a time).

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
    idata, names = joint_loo_data(Path(directory)) if loaded is None else loaded
    loo = model_checking.joint_loo(idata, names)
    n_samples = idata.posterior.sizes["chain"] * idata.posterior.sizes["draw"]
    good_k = min(1 - 1 / np.log10(n_samples), 0.7)
    khat = np.asarray(loo.pareto_k)
    return {
        "elpd_loo": float(loo.elpd),
        "elpd_loo_se": float(loo.se),
        "p_loo": float(loo.p_loo),
        "pareto_k_max": float(np.max(khat)),
        "n_pareto_k_high": int(np.sum(khat > good_k)),
        "observables": names,
        "n_points": int(khat.size),
        "warnings": sorted(loo.warnings),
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
