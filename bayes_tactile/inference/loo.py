"""PSIS-LOO of a posterior held in memory (DataTree or InferenceData), per observable and joint."""

from __future__ import annotations

import dataclasses
from collections.abc import Sequence
from typing import Any

import numpy as np

from bayes_tactile.io import inference_data

#: Pareto k above which a leave-one-out estimate is unreliable (Vehtari et al. 2017;
#: ArviZ uses min(1 - 1/log10(S), 0.7), which is 0.7 for S >= 2200 draws).
PARETO_K_MAX = 0.7


@dataclasses.dataclass(frozen=True)
class LooResult:
    """PSIS-LOO of one set of observations."""

    label: str
    observations: tuple[tuple[str, int], ...]
    elpd: float
    se: float
    p_loo: float
    elpd_i: np.ndarray
    pareto_k: np.ndarray
    warnings: tuple[str, ...]
    pareto_k_ensembles: np.ndarray | None = None

    def unsettled(self, threshold: float = PARETO_K_MAX) -> np.ndarray:
        """Points whose ensembles' k fall on both sides of ``threshold`` (a bool per point)."""
        k = self.pareto_k_ensembles
        if k is None:
            return np.zeros(self.pareto_k.size, dtype=bool)
        above = ~(k <= threshold)
        return np.any(above, axis=0) & ~np.all(above, axis=0)

    @property
    def n_bad(self) -> int:
        """Observations with ``k > PARETO_K_MAX``, or whose ``k`` could not be estimated."""
        return int(np.sum(~(self.pareto_k <= PARETO_K_MAX)))


def relative_ess(idata: Any) -> float | None:
    """PSIS's ``r_eff``: the run's mean ensemble ESS of the posterior mean over the draws."""
    value = idata.posterior.attrs.get("relative_ess")
    return None if value is None else float(value)


def _loo_one(
    posterior: Any, group: Any, var_name: str, label: str, observations, reff=None
) -> LooResult:
    result = inference_data.loo(posterior, group, var_name, reff)
    chains = int(posterior.sizes.get("chain", 1))
    by_ensemble = None
    if chains > 1:
        by_ensemble = np.array(
            [
                inference_data.loo(
                    posterior.isel(chain=[c]), group.isel(chain=[c]), var_name, reff
                )["pareto_k"]
                for c in range(chains)
            ]
        )
    return LooResult(
        label=label,
        observations=tuple(observations),
        elpd=result["elpd"],
        se=result["se"],
        p_loo=result["p_loo"],
        elpd_i=result["elpd_i"],
        pareto_k=result["pareto_k"],
        warnings=result["warnings"],
        pareto_k_ensembles=by_ensemble,
    )


def _names(group: Any, observables: Sequence[str] | None) -> list[str]:
    return list(observables) if observables is not None else [str(v) for v in group.data_vars]


def joint_log_likelihood(idata: Any, observables: Sequence[str] | None = None):
    """Pointwise joint log-likelihood per displacement, ``sum_obs log p(y_obs,i | theta)``."""
    group = idata.log_likelihood
    names = _names(group, observables)
    joint = group[names[0]].astype(np.float64)
    for name in names[1:]:
        joint = joint + group[name].astype(np.float64)
    return joint


def joint_loo(
    idata: Any, observables: Sequence[str] | None = None, reff: float | None = None
) -> LooResult:
    """PSIS-LOO with one displacement (every observable measured there) left out at a time."""
    names = _names(idata.log_likelihood, observables)
    joint = joint_log_likelihood(idata, names).to_dataset(name="joint")
    label = "+".join(names)
    reff = relative_ess(idata) if reff is None else reff
    observations = [(label, i) for i in range(joint.sizes["obs_id"])]
    return _loo_one(idata.posterior, joint, "joint", "joint", observations, reff)


def loo(idata: Any, observables: Sequence[str] | None = None) -> list[LooResult]:
    """PSIS-LOO per observable, then jointly per displacement (:func:`joint_loo`)."""
    group = idata.log_likelihood
    observables = _names(group, observables)
    reff = relative_ess(idata)
    results = []
    for name in observables:
        one = group[name].astype(np.float64).to_dataset(name=name)
        observations = [(name, i) for i in range(one.sizes["obs_id"])]
        results.append(_loo_one(idata.posterior, one, name, name, observations, reff))
    if len(observables) > 1:
        results.append(joint_loo(idata, observables, reff))
    return results
