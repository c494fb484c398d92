"""PSIS-LOO of a posterior held in memory (a DataTree or InferenceData): per observable and jointly.

No files and no plotting. The posterior predictive checks per observation are in
:mod:`bayes_tactile.predict.checks`.

* :func:`loo`: Pareto-smoothed importance-sampling leave-one-out cross-validation
  (Vehtari, Gelman & Gabry 2017, Statistics and Computing 27, 1413) through ArviZ,
  per observable and jointly (:func:`joint_loo`). A Pareto ``k`` above 0.7 means
  the observation is so influential that its leave-one-out estimate is unreliable.
  ``elpd`` values carry the units of the densities (1/N for the force, 1/F for the
  capacitance change): compare them only between runs on the same data.
* :func:`joint_loo`: the one joint LOO of this package. The unit left out is a
  displacement: pointwise ``log p(F_i, dC_i | theta) = log p(F_i | theta) + log
  p(dC_i | theta)`` (the noises are independent given the parameters). A change of
  unit (N to mN, F to fF) adds the same constant to every pointwise value, so the
  standard error, ``p_loo`` and the Pareto k do not depend on the units; only
  ``elpd`` shifts, by ``n`` times that constant. Concatenating the observables
  instead (2n points, forces per newton next to capacitances per farad) gives a
  standard error that is mostly the gap between the two unit systems.
* PSIS's relative efficiency ``r_eff`` is the ensemble sampler's ESS over the
  draws (:func:`relative_ess`), not ArviZ's on the interleaved layout.
* How settled each point's Pareto k label is: the k of each point in each
  independent ensemble (chain) alone, :attr:`LooResult.pareto_k_ensembles`. A point
  whose ensembles fall on both sides of :data:`PARETO_K_MAX` has a label decided by
  the Monte Carlo error, not by the data (:meth:`LooResult.unsettled`).
* The computation is in float64 whatever the stored type (``posterior.nc`` keeps the
  pointwise values in float32, :mod:`bayes_tactile.rundir.posterior_file`): ArviZ
  would otherwise smooth and sum in float32.
"""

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
    """PSIS-LOO of one set of observations.

    Attributes
    ----------
    label : str
        ``"F"``, ``"dC"`` or ``"joint"``.
    observations : tuple of (str, int)
        (observable, index in the data) of each pointwise entry; for the joint
        result the observable is ``"+".join(observables)`` (one displacement).
    elpd : float
        Expected log pointwise predictive density, summed.
    se : float
        Its standard error.
    p_loo : float
        Effective number of parameters.
    elpd_i : ndarray, shape (n,)
    pareto_k : ndarray, shape (n,)
    warnings : tuple of str
        What ArviZ warned about (high k, ...).
    pareto_k_ensembles : ndarray, shape (ensembles, n), or None
        The Pareto k of each point from each ensemble's draws alone (None for a
        single ensemble): the spread of a point's k between independent samplers.
    """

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
        """Points whose ensembles' k fall on both sides of ``threshold`` (a bool per point).

        Their good/bad label is within the Monte Carlo error of k; False everywhere
        with a single ensemble (nothing to compare).
        """
        k = self.pareto_k_ensembles
        if k is None:
            return np.zeros(self.pareto_k.size, dtype=bool)
        above = ~(k <= threshold)
        return np.any(above, axis=0) & ~np.all(above, axis=0)

    @property
    def n_bad(self) -> int:
        """Observations with ``k > PARETO_K_MAX``, or whose ``k`` could not be estimated.

        ArviZ 1.x gives NaN where the largest importance ratios overflow (one draw's
        log-likelihood thousands above the rest); its estimate is then as unreliable
        as one with a high ``k``.
        """
        return int(np.sum(~(self.pareto_k <= PARETO_K_MAX)))


def relative_ess(idata: Any) -> float | None:
    """PSIS's ``r_eff``: the run's mean ensemble ESS of the posterior mean over the draws.

    The posterior's ``relative_ess`` attribute (from every post-burn-in step,
    :mod:`bayes_tactile.rundir.posterior_file`); None (ArviZ's own estimate) for a
    posterior without it.
    """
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


def joint_log_likelihood(idata: Any, observables: Sequence[str] | None = None):
    """Pointwise joint log-likelihood per displacement, ``sum_obs log p(y_obs,i | theta)``.

    Returns
    -------
    xarray.DataArray, shape (chain, draw, obs_id)
        In log(1 / (N F)) for F and dC; float64.
    """
    group = idata.log_likelihood
    names = list(observables) if observables is not None else [str(v) for v in group.data_vars]
    joint = group[names[0]].astype(np.float64)
    for name in names[1:]:
        joint = joint + group[name].astype(np.float64)
    return joint


def joint_loo(
    idata: Any, observables: Sequence[str] | None = None, reff: float | None = None
) -> LooResult:
    """PSIS-LOO with one displacement (every observable measured there) left out at a time.

    Parameters
    ----------
    idata : xarray.DataTree or arviz.InferenceData
        ``posterior`` and ``log_likelihood`` (variables ``F``, ``dC`` on ``obs_id``).
    observables : sequence of str, optional
        Default: every variable of the log-likelihood group.
    reff : float, optional
        PSIS relative efficiency; default :func:`relative_ess`.

    Returns
    -------
    LooResult
        Label ``"joint"``; its ``se``, ``p_loo`` and ``pareto_k`` do not depend on the
        units of the observables (module docstring).
    """
    names = (
        list(observables)
        if observables is not None
        else [str(v) for v in idata.log_likelihood.data_vars]
    )
    joint = joint_log_likelihood(idata, names).to_dataset(name="joint")
    n = joint.sizes["obs_id"]
    label = "+".join(names)
    reff = relative_ess(idata) if reff is None else reff
    observations = [(label, i) for i in range(n)]
    return _loo_one(idata.posterior, joint, "joint", "joint", observations, reff)


def loo(idata: Any, observables: Sequence[str] | None = None) -> list[LooResult]:
    """PSIS-LOO per observable, then jointly per displacement (:func:`joint_loo`).

    Parameters
    ----------
    idata : xarray.DataTree or arviz.InferenceData
        With ``posterior`` and ``log_likelihood`` groups (variables ``F``, ``dC``,
        dimension ``obs_id``).
    observables : sequence of str, optional
        Default: every variable of the log-likelihood group.

    Returns
    -------
    list of LooResult
        One per observable, then ``"joint"`` when there are two or more.
    """
    group = idata.log_likelihood
    observables = (
        list(observables) if observables is not None else [str(v) for v in group.data_vars]
    )
    reff = relative_ess(idata)
    results = []
    for name in observables:
        one = group[name].astype(np.float64).to_dataset(name=name)
        n = one.sizes["obs_id"]
        observations = [(name, i) for i in range(n)]
        results.append(_loo_one(idata.posterior, one, name, name, observations, reff))
    if len(observables) > 1:
        results.append(joint_loo(idata, observables, reff))
    return results
