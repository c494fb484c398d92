"""Convergence checks of a finished run, each with its threshold and a pass/fail verdict.

Pure functions of the summary's numbers and of chain arrays (numpy; ArviZ's ESS of one
series in :func:`ensemble_ess`).

Thresholds, and where they come from:

* **R-hat < 1.01**: rank-normalised split R-hat across the independent ensembles
  (Vehtari, Gelman, Simpson, Carpenter & Buerkner 2021, Bayesian Analysis 16, 667).
* **Bulk and tail ESS >= 400**: the same paper's recommendation (100 per chain with
  four chains), enough for stable 5% and 95% quantiles. The ESS is the ensemble
  sampler's (:func:`ensemble_ess`, method :data:`ESS_METHOD`), not ArviZ's on the
  stored layout, which overstates it 1.5-2x.
* **Chain length >= tau_factor x tau** (50 by default): emcee's guidance that the
  autocorrelation-time estimate is reliable, and the chain long enough, once it is
  longer than about 50 tau (emcee documentation, "Autocorrelation analysis").
* **Acceptance fraction in [0.1, 0.7]**: the stretch move's rule of thumb is 0.2-0.5
  (Foreman-Mackey, Hogg, Lang & Goodman 2013, PASP 125, 306); the default moves here
  are differential evolution with snooker updates, which accept less often at the
  same efficiency, so the band is widened. Outside it an ensemble barely moves (below)
  or takes tiny steps (above); the R-hat, ESS and tau checks are the binding ones.
"""

from __future__ import annotations

import dataclasses
from collections.abc import Mapping, Sequence
from typing import Any

import numpy as np

from bayes_tactile.inference.autocorr import integrated_time

__all__ = [
    "ESS_METHOD",
    "ensemble_ess",
    "ensemble_mcse",
    "RHAT_MAX",
    "ESS_MIN",
    "ACCEPTANCE_RANGE",
    "DEFAULT_TAU_FACTOR",
    "Check",
    "parameter_checks",
    "acceptance_checks",
    "tau_against_length",
    "length_grid",
]

RHAT_MAX = 1.01
ESS_MIN = 400.0
ACCEPTANCE_RANGE = (0.1, 0.7)
DEFAULT_TAU_FACTOR = 50.0


#: How :func:`ensemble_ess` counts, as stated in ``summary.json`` (``ess_method``).
ESS_METHOD = (
    "ensemble: each kept step's walker average is one draw of a chain per ensemble; "
    "ArviZ's split-chain Geyer ESS of that series, scaled by var(draws) / var(walker "
    "averages) (about the number of walkers); bulk on rank-normalised draws, tail the "
    "smaller of the 5% and 95% quantile indicators"
)


def _walker_ess(values: np.ndarray) -> float:
    """ESS of the mean of ``values`` (ensembles, steps, walkers) over every draw.

    The walkers of one ensemble are neither independent chains nor interchangeable
    draws of one chain: a walker's consecutive kept steps still correlate (thinning
    by tau leaves rho(1) about exp(-2)), and in the stored layout (walkers
    interleaved, step-major) that correlation sits at lag ``walkers``, beyond where
    Geyer's truncation stops. The walker average ``g(t)`` of each step carries all of
    the ensemble's information about the mean (its variance includes any correlation
    between walkers), and its steps are a proper chain: ``Var(mean) = var(g) /
    ESS_g``, so ``ESS = ESS_g var(values) / var(g)``.
    """
    K, S, _ = values.shape
    g = values.mean(axis=2)
    var_g, var_x = float(np.var(g)), float(np.var(values))
    half = S // 2
    if half < 2 or var_g <= 0.0 or var_x <= 0.0:
        return float("nan")
    import arviz as az

    # Split chains (as ArviZ's bulk and tail ESS): a trend within an ensemble counts.
    split = np.concatenate([g[:, :half], g[:, half : 2 * half]])
    return float(az.ess(split, method="mean")) * var_x / var_g


def ensemble_ess(draws: np.ndarray, walkers: int, method: str = "bulk") -> float:
    """Effective sample size of draws of K independent ensembles of an ensemble sampler.

    Parameters
    ----------
    draws : ndarray, shape (ensembles, steps * walkers)
        Kept draws of one quantity in ``posterior.nc`` order (step-major within an
        ensemble: draw ``s * walkers + w`` is walker ``w`` at kept step ``s``).
    walkers : int
        Walkers per ensemble.
    method : {"bulk", "tail", "mean"}
        ``"mean"``: ESS of the posterior mean (MCSE = sd / sqrt(ESS)); ``"bulk"``: of
        the rank-normalised draws (Vehtari et al. 2021); ``"tail"``: the smaller of
        the ESS of the indicators of the 5% and 95% quantiles.

    Returns
    -------
    float
        Draws; NaN for a quantity that does not vary or a chain too short (fewer
        than 4 kept steps).
    """
    from scipy import special, stats

    x = np.asarray(draws, dtype=float)
    K = x.shape[0]
    if x.shape[1] % walkers:
        raise ValueError(f"{x.shape[1]} draws per ensemble is not a multiple of {walkers} walkers")
    x = x.reshape(K, -1, walkers)
    if method == "mean":
        return _walker_ess(x)
    if method == "bulk":
        # ArviZ's rank normalisation: fractional ranks over all draws, normal quantiles.
        ranks = stats.rankdata(x, axis=None).reshape(x.shape)
        z = special.ndtri((ranks - 0.375) / (x.size + 0.25))
        return _walker_ess(z)
    if method == "tail":
        lo, hi = np.quantile(x, [0.05, 0.95])
        return min(_walker_ess((x <= lo).astype(float)), _walker_ess((x <= hi).astype(float)))
    raise ValueError(f"method = {method!r}: must be 'bulk', 'tail' or 'mean'")


def ensemble_mcse(draws: np.ndarray, walkers: int) -> float:
    """Monte Carlo standard error of the posterior mean, ``sd / sqrt(ESS_mean)``.

    Same arguments and units as the draws; see :func:`ensemble_ess`.
    """
    x = np.asarray(draws, dtype=float)
    return float(np.std(x, ddof=1) / np.sqrt(ensemble_ess(x, walkers, "mean")))


@dataclasses.dataclass(frozen=True)
class Check:
    """One diagnostic of one quantity.

    Attributes
    ----------
    quantity : str
        Parameter name or ``"ensemble 1"``.
    diagnostic : str
        ``"R-hat"``, ``"ESS bulk"``, ``"ESS tail"``, ``"steps / tau"``, ``"acceptance"``.
    value : float or None
        None when not applicable (a fixed parameter).
    threshold : str
        The rule, e.g. ``"< 1.01"``.
    passed : bool or None
        None when not applicable.
    """

    quantity: str
    diagnostic: str
    value: float | None
    threshold: str
    passed: bool | None


def _number(value: Any) -> float | None:
    if value is None:
        return None
    value = float(value)
    return value if np.isfinite(value) else None


def parameter_checks(
    summary: Mapping[str, Any], tau_factor: float = DEFAULT_TAU_FACTOR
) -> list[list[Check]]:
    """R-hat, bulk and tail ESS and steps / tau of every parameter in a run summary.

    Parameters
    ----------
    summary : mapping
        ``summary.json`` of a run: ``parameters[NAME]`` with ``r_hat``, ``ess_bulk``,
        ``ess_tail``, ``tau`` and ``fixed``; ``steps``.
    tau_factor : float
        Required chain length in units of tau.

    Returns
    -------
    list of list of Check
        One row (R-hat, ESS bulk, ESS tail, steps / tau) per parameter; every entry
        of a fixed parameter is not applicable.
    """
    steps = float(summary["steps"])
    rows = []
    for name, p in summary["parameters"].items():
        fixed = bool(p.get("fixed", False))
        rhat, bulk, tail = (_number(p.get(k)) for k in ("r_hat", "ess_bulk", "ess_tail"))
        tau = _number(p.get("tau"))
        ratio = steps / tau if tau and tau > 0 and not fixed else None

        def verdict(value: float | None, ok: bool, fixed: bool = fixed) -> bool | None:
            return None if fixed or value is None else bool(ok)

        rows.append(
            [
                Check(
                    name,
                    "R-hat",
                    None if fixed else rhat,
                    f"< {RHAT_MAX:g}",
                    verdict(rhat, rhat is not None and rhat < RHAT_MAX),
                ),
                Check(
                    name,
                    "ESS bulk",
                    None if fixed else bulk,
                    f">= {ESS_MIN:g}",
                    verdict(bulk, bulk is not None and bulk >= ESS_MIN),
                ),
                Check(
                    name,
                    "ESS tail",
                    None if fixed else tail,
                    f">= {ESS_MIN:g}",
                    verdict(tail, tail is not None and tail >= ESS_MIN),
                ),
                Check(
                    name,
                    "steps / tau",
                    ratio,
                    f">= {tau_factor:g}",
                    verdict(ratio, ratio is not None and ratio >= tau_factor),
                ),
            ]
        )
    return rows


def acceptance_checks(
    fractions: Sequence[float], bounds: tuple[float, float] = ACCEPTANCE_RANGE
) -> list[Check]:
    """One check per ensemble: its mean acceptance fraction inside ``bounds``."""
    lo, hi = bounds
    return [
        Check(
            f"ensemble {k + 1}", "acceptance", float(a), f"in [{lo:g}, {hi:g}]", bool(lo <= a <= hi)
        )
        for k, a in enumerate(fractions)
    ]


def length_grid(steps: int, first: int = 100, points: int = 12) -> np.ndarray:
    """Chain lengths for a tau-against-length plot: geometric from ``first`` to ``steps``.

    Returns
    -------
    ndarray of int, shape (m,)
        Distinct, increasing, ending at ``steps``; just ``[steps]`` for a short chain.
    """
    if steps <= first:
        return np.array([int(steps)])
    grid = np.geomspace(first, steps, points).round().astype(int)
    return np.unique(np.append(grid, steps))


def tau_against_length(chains: Sequence[np.ndarray], lengths: Sequence[int]) -> np.ndarray:
    """Integrated autocorrelation time on the first ``N`` steps, for each ``N``.

    Parameters
    ----------
    chains : sequence of ndarray, shape (steps, walkers, ndim)
        One per ensemble.
    lengths : sequence of int
        Chain lengths N (steps per walker), each at most the shortest chain.

    Returns
    -------
    ndarray, shape (m, ndim), steps
        The largest estimate over the ensembles at each length (emcee's estimator,
        :func:`bayes_tactile.inference.autocorr.integrated_time`).

    Raises
    ------
    ValueError
        A length beyond the chains or below 2.
    """
    shortest = min(c.shape[0] for c in chains)
    out = []
    for n in lengths:
        n = int(n)
        if not 2 <= n <= shortest:
            raise ValueError(f"chain length {n} outside [2, {shortest}]")
        out.append(np.max([integrated_time(c[:n]) for c in chains], axis=0))
    return np.asarray(out)
