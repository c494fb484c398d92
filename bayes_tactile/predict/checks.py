"""Posterior predictive checks per observation.

For each measured value a new observation at the same displacement is drawn from
every posterior draw (with that draw's noise, :mod:`bayes_tactile.inference.noise`);
the report gives its central interval and the two-sided tail probability
``2 min(P(y_rep <= y), P(y_rep >= y))``. Small values mark observations the fitted
model finds surprising; with ten observations one value below 0.1 is expected by
chance. No files and no plotting.
"""

from __future__ import annotations

import dataclasses
from collections.abc import Mapping, Sequence
from typing import Any

import numpy as np

from bayes_tactile.data.measurements import Dataset
from bayes_tactile.inference.draws import Draws
from bayes_tactile.inference.noise import noise_parameters
from bayes_tactile.physics.design import SensorDesign
from bayes_tactile.predict.bands import check_level, new_observations
from bayes_tactile.predict.curves import curves

__all__ = ["ObservationCheck", "predictive_checks", "tail_probability"]


def tail_probability(samples: np.ndarray, observed: np.ndarray) -> np.ndarray:
    """Two-sided tail probability ``min(1, 2 min(P(y_rep <= y), P(y_rep >= y)))`` per column."""
    samples = np.asarray(samples, dtype=float)
    observed = np.asarray(observed, dtype=float)
    below = np.mean(samples <= observed, axis=0)
    above = np.mean(samples >= observed, axis=0)
    return np.minimum(1.0, 2.0 * np.minimum(below, above))


@dataclasses.dataclass(frozen=True)
class ObservationCheck:
    """The posterior predictive check of one measured value (SI units).

    ``observable`` is ``"F"`` (newtons) or ``"dC"`` (farads, ``C - C0``).
    ``residual`` is the observation minus the posterior median of the mean curve;
    ``lower``/``median``/``upper`` describe a new observation at the same U.
    """

    observable: str
    index: int
    U: float
    observed: float
    mean_median: float
    residual: float
    lower: float
    median: float
    upper: float
    tail_probability: float


def predictive_checks(
    draws: Mapping[str, Any],
    design: SensorDesign,
    dataset: Dataset,
    rng: np.random.Generator,
    likelihood: Any = None,
    *,
    observables: Sequence[str] | None = None,
    level: float = 0.90,
    new_per_draw: int = 4,
) -> list[ObservationCheck]:
    """Posterior predictive check of every measured value, observable by observable.

    ``observables``: default those the dataset has; ``new_per_draw`` new observations
    per draw smooth the tail probabilities.
    """
    level = check_level(level)
    observables = tuple(observables) if observables is not None else dataset.observables()
    draws = Draws.of(draws)
    F, dC = curves(draws, design, dataset.U)
    out = []
    for name in observables:
        y = getattr(dataset, name)
        if y is None:
            raise ValueError(f"{dataset.name}: no {name} data to check")
        mean = F if name == "F" else dC
        noise, sigma, nu = noise_parameters(draws, name, likelihood)
        new = new_observations(rng, mean, noise, sigma, nu, new_per_draw)
        lo, med, hi = np.quantile(new, [0.5 - level / 2, 0.5, 0.5 + level / 2], axis=0)
        centre = np.median(mean, axis=0)
        p = tail_probability(new, y)
        for i in range(dataset.n):
            out.append(
                ObservationCheck(
                    observable=name,
                    index=i,
                    U=float(dataset.U[i]),
                    observed=float(y[i]),
                    mean_median=float(centre[i]),
                    residual=float(y[i] - centre[i]),
                    lower=float(lo[i]),
                    median=float(med[i]),
                    upper=float(hi[i]),
                    tail_probability=float(p[i]),
                )
            )
    return out
