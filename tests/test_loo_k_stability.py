"""How settled each point's Pareto k label is: its k in each independent ensemble alone.

Two points of a synthetic log-likelihood over 8 chains of 1,000 draws: the importance
ratios ``1 / p(y_i | theta_s)`` of point 0 are ``1 + `` generalised Pareto with shape
0.7 (the true k sits on the threshold), those of point 1 log-normal with a small
spread (k far below it). k from 1,000 draws has a sampling sd near 0.1, so each
chain's k of point 0 falls on either side of 0.7 with probability near 1/2: all eight
on one side has probability about 2 / 2**8 < 1%. Point 1's k is below 0.3 in every
chain with probability > 0.999 (its sd at this spread is below 0.1).
"""

import numpy as np
import xarray as xr
from scipy import stats

from bayes_tactile.inference.loo import PARETO_K_MAX, loo


def _idata():
    rng = np.random.default_rng(5)
    chains, draws = 8, 1000
    ratio0 = 1.0 + stats.genpareto.rvs(0.7, size=(chains, draws), random_state=rng)
    ratio1 = np.exp(0.1 * rng.standard_normal((chains, draws)))
    ll = np.stack([-np.log(ratio0), -np.log(ratio1)], axis=-1)
    posterior = xr.Dataset({"a": (("chain", "draw"), rng.standard_normal((chains, draws)))})
    log_likelihood = xr.Dataset({"F": (("chain", "draw", "obs_id"), ll)})
    return xr.DataTree.from_dict({"posterior": posterior, "log_likelihood": log_likelihood})


def test_pareto_k_per_ensemble_names_a_label_the_error_decides():
    (result,) = loo(_idata())
    k = result.pareto_k_ensembles
    assert k.shape == (8, 2)
    assert np.any(k[:, 0] > PARETO_K_MAX) and np.any(k[:, 0] <= PARETO_K_MAX)
    assert np.all(k[:, 1] < 0.3)
    assert result.unsettled().tolist() == [True, False]
