"""Convergence checks of a finished run, each with its threshold and a pass/fail verdict.

Pure functions of the summary's numbers and of chain arrays (numpy only).

Thresholds, and where they come from:

* **R-hat < 1.01**: rank-normalised split R-hat across the independent ensembles
  (Vehtari, Gelman, Simpson, Carpenter & Buerkner 2021, Bayesian Analysis 16, 667).
* **Bulk and tail ESS >= 400**: the same paper's recommendation (100 per chain with
  four chains), enough for stable 5% and 95% quantiles.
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
