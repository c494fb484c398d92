"""Tests of the uniformity of SBC ranks, and the fewest replicates that can test it.

Per parameter, Pearson's chi-square on ``B`` equal-probability bins (``B`` divides
``L + 1``), the p-values Holm-corrected (Holm 1979: the family-wise error under any
dependence between the parameters of one replicate), a parameter rejected below
``alpha``; and as a second opinion the simultaneous ``1 - alpha`` ECDF band of
Säilynoja, Bürkner & Vehtari (2022), Statistics and Computing 32, 32, by their
simulation method for discrete ranks.

A test that does not reject says nothing when it could not have rejected (30
replicates find a posterior 1.5 times too narrow about one time in ten): below
:func:`minimum_replicates` no parameter is called uniform and the SBC is not called
calibrated; a rejection still counts.
"""

from __future__ import annotations

import dataclasses
import functools
from collections.abc import Mapping, Sequence
from typing import Any

import numpy as np
from scipy import stats

#: The miscalibration the fewest replicates are sized against: a posterior whose
#: sd is this many times too small.
MISCALIBRATION_SD_RATIO = 1.5
#: The power the chi-square test must have against it.
MINIMUM_POWER = 0.5


def default_bins(n_replicates: int, L: int, *, max_bins: int = 20) -> int:
    """Bins of the chi-square test: the largest divisor of ``L + 1`` with ``N / B >= 5``, <= 20.

    At least 5 expected per bin keeps the chi-square approximation good (Cochran 1954).
    """
    limit = max(2, min(max_bins, n_replicates // 5))
    divisors = [b for b in range(2, L + 2) if (L + 1) % b == 0 and b <= limit]
    return max(divisors) if divisors else 2


def chi_square_uniformity(ranks: np.ndarray, L: int, bins: int) -> tuple[float, int, float]:
    """Pearson's chi-square test of uniformity of ``ranks`` on ``0..L``: (statistic, df, p).

    ``bins`` must divide ``L + 1`` (equal-probability bins), else ValueError, as for a
    rank outside ``0..L``.
    """
    ranks = np.asarray(ranks)
    if (L + 1) % bins:
        raise ValueError(f"bins = {bins} does not divide L + 1 = {L + 1}")
    if ranks.size == 0 or ranks.min() < 0 or ranks.max() > L:
        raise ValueError(f"ranks must lie in 0..{L}")
    counts = np.bincount(ranks // ((L + 1) // bins), minlength=bins)
    expected = ranks.size / bins
    statistic = float(np.sum((counts - expected) ** 2) / expected)
    return statistic, bins - 1, float(stats.chi2.sf(statistic, bins - 1))


def holm(p_values: Sequence[float]) -> np.ndarray:
    """Holm's step-down adjusted p-values (family-wise error control under any dependence)."""
    p = np.asarray(p_values, dtype=float)
    order = np.argsort(p)
    adjusted = np.empty(p.size)
    adjusted[order] = np.minimum(
        1.0, np.maximum.accumulate((p.size - np.arange(p.size)) * p[order])
    )
    return adjusted


def _min_two_sided(counts: np.ndarray, n: int, z: np.ndarray) -> np.ndarray:
    """Smallest two-sided binomial tail probability over the evaluation points (last axis)."""
    lower = stats.binom.cdf(counts, n, z)
    upper = stats.binom.sf(counts - 1, n, z)
    return np.minimum(1.0, 2.0 * np.minimum(lower, upper)).min(axis=-1)


@dataclasses.dataclass(frozen=True)
class SimultaneousBand:
    """A simultaneous ``1 - alpha`` band for the ECDF of ``n`` uniform ranks on ``0..L``.

    ``lower`` and ``upper`` bound the count of ranks below ``i`` at ``z = i / (L + 1)``:
    the central ``1 - gamma`` binomial interval at every point. ``simulated`` holds the
    smallest pointwise two-sided tail probability of each simulated uniform sample
    (the null distribution of the test statistic).
    """

    z: np.ndarray
    lower: np.ndarray
    upper: np.ndarray
    gamma: float
    simulated: np.ndarray
    n: int
    L: int
    alpha: float


def simultaneous_band(
    n: int, L: int, alpha: float, rng: np.random.Generator, *, simulations: int = 10_000
) -> SimultaneousBand:
    """The simultaneous ECDF band of Säilynoja, Bürkner & Vehtari (2022), by simulation.

    For each of ``simulations`` uniform samples, the smallest over ``z_i`` of the
    two-sided binomial tail probability ``2 min(F(k_i), 1 - F(k_i - 1))`` of its
    ECDF; their ``alpha`` quantile is the pointwise level ``gamma`` (the neighbouring
    value below when ties make the quantile ambiguous, as in their reference code).
    """
    K = L + 1
    z = np.arange(1, K) / K
    counts = np.cumsum(rng.multinomial(n, np.full(K, 1.0 / K), size=simulations), axis=1)[:, :-1]
    simulated = _min_two_sided(counts, n, z)
    gamma = float(np.quantile(simulated, alpha))
    if gamma == float(np.quantile(simulated, min(1.0, alpha + 0.001))) and np.any(
        simulated < gamma
    ):
        gamma = float(np.max(simulated[simulated < gamma]))
    lower = stats.binom.ppf(gamma / 2, n, z)
    upper = stats.binom.ppf(1 - gamma / 2, n, z)
    return SimultaneousBand(z, lower, upper, gamma, simulated, n, L, alpha)


def ecdf_band_test(ranks: np.ndarray, band: SimultaneousBand) -> tuple[bool, float]:
    """Whether the ECDF of ``ranks`` stays inside ``band``, and the test's simulated p-value."""
    ranks = np.asarray(ranks)
    counts = np.cumsum(np.bincount(ranks, minlength=band.L + 1))[:-1]
    inside = bool(np.all((counts >= band.lower) & (counts <= band.upper)))
    observed = float(_min_two_sided(counts[None, :], ranks.size, band.z)[0])
    return inside, float(np.mean(band.simulated <= observed))


def narrow_posterior_rank_probabilities(L: int, ratio: float) -> np.ndarray:
    """Law of the rank of the truth among ``L`` draws of a posterior ``ratio`` times too narrow.

    With the correct posterior Normal(m, s^2), the truth is ``m + s Z``, ``Z ~ N(0, 1)``;
    a draw of Normal(m, (s / ratio)^2) falls below it with probability
    ``Phi(ratio Z)``, so ``P(rank = j) = E_Z[Binomial(j; L, Phi(ratio Z))]``, here by
    quadrature over ``Z`` (4001 points on [-8, 8]; the mass outside is below 1e-15).
    """
    z = np.linspace(-8.0, 8.0, 4001)
    weight = stats.norm.pdf(z)
    weight /= weight.sum()
    j = np.arange(L + 1)[:, None]
    return stats.binom.pmf(j, L, stats.norm.cdf(ratio * z)[None, :]) @ weight


def _bin_probabilities(L: int, bins: int, ratio: float) -> np.ndarray:
    return narrow_posterior_rank_probabilities(L, ratio).reshape(bins, -1).sum(axis=1)


def chi_square_power(
    n: int,
    L: int,
    bins: int,
    level: float,
    ratio: float = MISCALIBRATION_SD_RATIO,
    *,
    simulations: int = 20_000,
    seed: int = 0,
) -> float:
    """Power of :func:`chi_square_uniformity` at ``level`` against a too narrow posterior.

    ``n`` replicates, a posterior ``ratio`` times too narrow. The bin counts are
    Multinomial(n, p), ``p`` from :func:`narrow_posterior_rank_probabilities`; the
    power is the fraction of ``simulations`` count vectors rejected (Monte Carlo error
    at most ``0.5 / sqrt(simulations)``). The non-central chi-square law overstates it here
    (51% where the simulation finds 46%, at 69 replicates, L = 19, 10 bins).
    """
    return _simulated_power(n, _bin_probabilities(L, bins, ratio), level, simulations, seed)


def _simulated_power(
    n: int, p: np.ndarray, level: float, simulations: int = 20_000, seed: int = 0
) -> float:
    bins = p.size
    rng = np.random.default_rng(seed)
    # Multinomial(n, p) counts, drawn as successive conditional binomials.
    counts = np.empty((simulations, bins))
    left = np.full(simulations, n)
    mass = 1.0
    for b in range(bins - 1):
        counts[:, b] = rng.binomial(left, min(1.0, p[b] / mass)) if mass > 0 else 0
        left = left - counts[:, b].astype(int)
        mass -= p[b]
    counts[:, -1] = left
    expected = n / bins
    statistic = np.sum((counts - expected) ** 2, axis=1) / expected
    # p-value < level exactly when the statistic exceeds the critical value.
    return float(np.mean(statistic > stats.chi2.isf(level, bins - 1)))


@functools.lru_cache(maxsize=64)
def minimum_replicates(
    L: int,
    *,
    alpha: float,
    n_parameters: int,
    bins: int | None = None,
    ratio: float = MISCALIBRATION_SD_RATIO,
    power: float = MINIMUM_POWER,
    limit: int = 10_000,
) -> int | None:
    """The fewest replicates at which the SBC's test can tell a too narrow posterior.

    When one of ``P = n_parameters`` parameters is miscalibrated, Holm's procedure
    rejects it when its p-value is below ``alpha / P`` (the others', near-uniform,
    are larger with high probability), so this is the smallest ``n`` at which
    :func:`chi_square_power` at level ``alpha / P``, with the report's bins, reaches
    ``power``. For the defaults and alpha = 1%: L = 19, one parameter: 72; L = 99,
    seven parameters: 84. None when no ``n`` up to ``limit`` suffices (two bins
    cannot see a symmetric miscalibration; ``L + 1`` may have no divisor up to 20).
    """
    level = alpha / max(1, n_parameters)
    ranks = narrow_posterior_rank_probabilities(L, ratio)

    def enough(n: int) -> bool:
        b = bins or default_bins(n, L)
        if (L + 1) % b:
            return False  # no equal-probability bins: the chi-square test cannot run
        return _simulated_power(n, ranks.reshape(b, -1).sum(axis=1), level) >= power

    # The power grows with n (more replicates, and more bins by default), so the
    # smallest sufficient n is found by bisection.
    if not enough(limit):
        return None
    low, high = 1, limit  # enough(high); not enough(low) (one replicate tests nothing)
    while high - low > 1:
        middle = (low + high) // 2
        low, high = (low, middle) if enough(middle) else (middle, high)
    return high


def uniformity_report(
    ranks: Mapping[str, np.ndarray],
    L: int,
    *,
    alpha: float = 0.01,
    bins: int | None = None,
    rng: np.random.Generator,
    simulations: int = 10_000,
) -> dict[str, Any]:
    """Every test of every parameter and the decision, as plain data.

    ``alpha`` is the family-wise level (after Holm's correction) and the band's.
    Returns ``n``, ``L``, ``bins``, ``alpha``, ``min_replicates``,
    ``enough_replicates``, ``verdict`` (``"calibrated"``, ``"miscalibrated"`` or
    ``"too few replicates"``), ``calibrated``, ``band`` and per parameter ``chi2``,
    ``df``, ``p``, ``p_holm``, ``rejected``, ``decision`` (``"rejected"``,
    ``"uniform"`` or ``"too few to test"``), ``ecdf_inside_band``, ``ecdf_p`` and
    ``counts`` (per bin).
    """
    names = list(ranks)
    n = len(next(iter(ranks.values()))) if names else 0
    if n == 0:
        raise ValueError("no ranks: no replicate has finished")
    # The bins for every number of replicates: the given ones, else the default's.
    needed = minimum_replicates(L, alpha=alpha, n_parameters=len(names), bins=bins)
    bins = bins or default_bins(n, L)
    band = simultaneous_band(n, L, alpha, rng, simulations=simulations)
    per: dict[str, dict[str, Any]] = {}
    for name in names:
        r = np.asarray(ranks[name], dtype=int)
        chi2, df, p = chi_square_uniformity(r, L, bins)
        inside, p_ecdf = ecdf_band_test(r, band)
        per[name] = {
            "chi2": chi2,
            "df": df,
            "p": p,
            "ecdf_inside_band": inside,
            "ecdf_p": p_ecdf,
            "counts": np.bincount(r // ((L + 1) // bins), minlength=bins).tolist(),
        }
    enough = needed is not None and n >= needed
    adjusted = holm([per[name]["p"] for name in names])
    for name, p_holm in zip(names, adjusted, strict=True):
        rejected = bool(p_holm < alpha)
        per[name]["p_holm"] = float(p_holm)
        per[name]["rejected"] = rejected
        per[name]["decision"] = (
            "rejected" if rejected else "uniform" if enough else "too few to test"
        )
    any_rejected = any(v["rejected"] for v in per.values())
    return {
        "n": n,
        "L": L,
        "bins": bins,
        "alpha": alpha,
        "min_replicates": needed,
        "enough_replicates": enough,
        "miscalibration_sd_ratio": MISCALIBRATION_SD_RATIO,
        "minimum_power": MINIMUM_POWER,
        "verdict": (
            "miscalibrated" if any_rejected else "calibrated" if enough else "too few replicates"
        ),
        "calibrated": enough and not any_rejected,
        "band": {
            "z": band.z.tolist(),
            "lower": band.lower.tolist(),
            "upper": band.upper.tolist(),
            "gamma": band.gamma,
            "simulations": simulations,
        },
        "parameters": per,
    }
