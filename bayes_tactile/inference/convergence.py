"""Convergence checks of a finished run, each with its threshold and a pass/fail verdict.

R-hat < 1.01 and bulk and tail ESS >= 400 (Vehtari et al. 2021), chain length >=
50 tau (emcee's guidance), acceptance in [0.1, 0.7]; their sources and why the ESS is
the ensemble sampler's own: docs/explanation/convergence.md.
"""

from __future__ import annotations

import dataclasses
from collections.abc import Mapping, Sequence
from typing import Any

import numpy as np
from scipy import special, stats

from bayes_tactile.inference.autocorr import integrated_time

RHAT_MAX = 1.01
ESS_MIN = 400.0
ACCEPTANCE_RANGE = (0.1, 0.7)
DEFAULT_TAU_FACTOR = 50.0


#: How :func:`ensemble_ess` counts, as stated in ``summary.json`` (``ess_method``).
ESS_METHOD = (
    "ensemble: the walker average of every post-burn-in step is one draw of a chain per "
    "ensemble; its autocorrelation (split chains, pooled as in ArviZ, Geyer's initial "
    "positive and monotone sequences) is estimated on every step and read at multiples "
    "of the thinning, which gives the ESS of the mean over the kept steps; scaled by "
    "var(draws) / var(walker averages) (about the number of walkers); bulk on "
    "rank-normalised draws, tail the smaller of the 5% and 95% quantile indicators"
)


def _geyer_autocorrelation(chains: np.ndarray) -> tuple[np.ndarray, int]:
    """Autocorrelation of several chains of one quantity, as ArviZ's ESS estimates it."""
    M, n = chains.shape
    x = chains - chains.mean(axis=1, keepdims=True)
    f = np.fft.rfft(x, n=2 * n)
    acov = (np.fft.irfft(f * np.conj(f), n=2 * n)[:, :n] / n).mean(axis=0)
    mean_var = float(acov[0]) * n / (n - 1.0)
    var_plus = mean_var * (n - 1.0) / n
    if M > 1:
        var_plus += float(chains.mean(axis=1).var(ddof=1))
    raw = 1.0 - (mean_var - acov) / var_plus
    rho = np.zeros(n)
    rho[0], rho[1] = 1.0, raw[1]
    even, odd, t = 1.0, raw[1], 1
    while t < n - 3 and even + odd > 0.0:
        even, odd = raw[t + 1], raw[t + 2]
        if even + odd >= 0.0:
            rho[t + 1], rho[t + 2] = even, odd
        t += 2
    max_t = t - 2
    if even > 0.0:
        rho[max_t + 1] = even
    t = 1
    while t <= max_t - 2:
        if rho[t + 1] + rho[t + 2] > rho[t - 1] + rho[t]:
            rho[t + 1] = rho[t + 2] = (rho[t - 1] + rho[t]) / 2.0
        t += 2
    return rho, max_t


def _walker_ess(values: np.ndarray, thin: int = 1) -> float:
    """ESS of the mean of ``values[:, ::thin]`` over every kept draw."""
    K, S, _ = values.shape
    g = values.mean(axis=2)
    var_g, var_x = float(np.var(g)), float(np.var(values))
    half = S // 2
    n_kept = -(-S // thin)
    if half < 4 or n_kept < 2 or var_g <= 0.0 or var_x <= 0.0:
        return float("nan")
    # Split chains (as ArviZ's bulk and tail ESS): a trend within an ensemble counts.
    # ArviZ's halves: the first and the last (an odd middle step left out).
    rho, max_t = _geyer_autocorrelation(np.concatenate([g[:, :half], g[:, S - half :]]))
    # Lags k * thin within the truncation; ArviZ's last, once-counted term where it falls.
    lags = np.arange(thin, max_t + 1, thin)
    tau = (
        1.0 + 2.0 * float(np.sum(rho[lags])) + (rho[max_t + 1] if (max_t + 1) % thin == 0 else 0.0)
    )
    tau = max(tau, 1.0 / np.log10(K * n_kept))
    return K * n_kept / tau * var_x / var_g


def _count_below(ordered: np.ndarray, x: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """``searchsorted(ordered, x, "left") + searchsorted(ordered, x, "right")``, shape of ``x``."""
    flat = x.ravel()
    order = np.argsort(flat)
    ascending = flat[order]
    n = flat.size
    falls = np.concatenate(
        [np.searchsorted(ascending, ordered, "left"), np.searchsorted(ascending, ordered, "right")]
    )
    falls = np.bincount(falls, minlength=n + 1)[:n]
    counts = np.empty(n, dtype=np.intp)
    counts[order] = np.cumsum(falls)
    return counts.reshape(x.shape), ascending


def _by_walker(draws: np.ndarray, walkers: int) -> np.ndarray:
    """(ensembles, steps * walkers) step-major draws as (ensembles, steps, walkers), float."""
    x = np.asarray(draws, dtype=float)
    if x.shape[1] % walkers:
        raise ValueError(f"{x.shape[1]} draws per ensemble is not a multiple of {walkers} walkers")
    return x.reshape(x.shape[0], -1, walkers)


def ensemble_ess(draws: np.ndarray, walkers: int, method: str = "bulk", *, thin: int = 1) -> float:
    """Effective sample size of draws of K independent ensembles of an ensemble sampler."""
    x = _by_walker(draws, walkers)
    if method == "mean":
        return _walker_ess(x, thin)
    if method == "bulk":
        return _bulk(x, thin)[0]
    if method == "tail":
        return _tail(x, np.quantile(x, [0.05, 0.95]), thin)
    raise ValueError(f"method = {method!r}: must be 'bulk', 'tail' or 'mean'")


def _bulk(x: np.ndarray, thin: int) -> tuple[float, np.ndarray]:
    """Bulk ESS of ``x`` (ensembles, steps, walkers), and ``x`` sorted (flat)."""
    # ArviZ's rank normalisation, the ranks within the kept draws (exactly ArviZ's
    # without thinning), the steps in between placed among them.
    kept = np.sort(x[:, ::thin], axis=None)
    # A rank is one of 2 * kept.size + 1 half-integers: their quantiles, looked up.
    counts = np.arange(2 * kept.size + 1)
    quantiles = special.ndtri(((counts + 1) / 2 - 0.375) / (kept.size + 0.25))
    below, ascending = _count_below(kept, x)
    return _walker_ess(quantiles[below], thin), ascending


def _tail(x: np.ndarray, quantiles: np.ndarray, thin: int) -> float:
    """Tail ESS of ``x`` (ensembles, steps, walkers) given its 5% and 95% quantiles."""
    lo, hi = quantiles
    return min(
        _walker_ess((x <= lo).astype(float), thin), _walker_ess((x <= hi).astype(float), thin)
    )


def ensemble_bulk_tail_ess(
    draws: np.ndarray, walkers: int, *, thin: int = 1
) -> tuple[float, float]:
    """``ensemble_ess(draws, walkers, "bulk")`` and ``"tail"``, the same numbers, from one sort."""
    x = _by_walker(draws, walkers)
    bulk, ascending = _bulk(x, thin)
    return bulk, _tail(x, np.quantile(ascending, [0.05, 0.95]), thin)


def _z_scale(x: np.ndarray) -> np.ndarray:
    return special.ndtri((stats.rankdata(x, axis=None).reshape(x.shape) - 0.375) / (x.size + 0.25))


def _rhat_of(x: np.ndarray) -> float:
    n = x.shape[1]
    between = n * float(np.var(x.mean(axis=1), ddof=1))
    within = float(np.mean(np.var(x, axis=1, ddof=1)))
    return float(np.sqrt((between / within + n - 1) / n))


def rank_rhat(chains: np.ndarray) -> float:
    """Rank-normalised split R-hat of one quantity across independent chains."""
    x = np.asarray(chains, dtype=float)
    if x.ndim != 2 or x.shape[0] < 2 or x.shape[1] < 4 or not np.all(np.isfinite(x)):
        return float("nan")
    if float(np.ptp(x)) == 0.0:
        return float("nan")
    half = x.shape[1] // 2
    split = np.concatenate([x[:, :half], x[:, x.shape[1] - half :]])
    folded = np.abs(split - np.median(split))
    return max(_rhat_of(_z_scale(split)), _rhat_of(_z_scale(folded)))


def ensemble_quantile_ess(draws: np.ndarray, walkers: int, value: float, *, thin: int = 1) -> float:
    """ESS of the quantile at ``value``: :func:`ensemble_ess` of the indicator ``draws <= value``.

    The ESS of the ``p`` quantile is that of the mean of its indicator (Vehtari et al.
    2021, section 4.3); the tail ESS is the smaller of the 5% and 95% quantiles'.
    Arguments as :func:`ensemble_ess`.
    """
    return _walker_ess((_by_walker(draws, walkers) <= value).astype(float), thin)


def ensemble_mcse(draws: np.ndarray, walkers: int, *, thin: int = 1) -> float:
    """Monte Carlo standard error of the mean of the kept draws, ``sd / sqrt(ESS_mean)``."""
    x = np.asarray(draws, dtype=float)
    K = x.shape[0]
    kept = x.reshape(K, -1, walkers)[:, ::thin]
    return float(np.std(kept, ddof=1) / np.sqrt(ensemble_ess(x, walkers, "mean", thin=thin)))


@dataclasses.dataclass(frozen=True)
class Check:
    """One diagnostic of one quantity."""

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
    """R-hat, bulk and tail ESS and steps / tau of every parameter in a run summary."""
    steps = float(summary["steps"])
    rules = (
        ("R-hat", f"< {RHAT_MAX:g}", lambda v: v < RHAT_MAX),
        ("ESS bulk", f">= {ESS_MIN:g}", lambda v: v >= ESS_MIN),
        ("ESS tail", f">= {ESS_MIN:g}", lambda v: v >= ESS_MIN),
        ("steps / tau", f">= {tau_factor:g}", lambda v: v >= tau_factor),
    )
    rows = []
    for name, p in summary["parameters"].items():
        fixed = bool(p.get("fixed", False))
        rhat, bulk, tail, tau = (
            _number(p.get(k)) for k in ("r_hat", "ess_bulk", "ess_tail", "tau")
        )
        ratio = steps / tau if tau and tau > 0 and not fixed else None
        values = (None if fixed else rhat, None if fixed else bulk, None if fixed else tail, ratio)
        rows.append(
            [
                Check(
                    name, diagnostic, value, threshold, None if value is None else bool(ok(value))
                )
                for (diagnostic, threshold, ok), value in zip(rules, values, strict=True)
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
    """Chain lengths for a tau-against-length plot: geometric from ``first`` to ``steps``."""
    if steps <= first:
        return np.array([int(steps)])
    grid = np.geomspace(first, steps, points).round().astype(int)
    return np.unique(np.append(grid, steps))


def tau_against_length(
    chains: Sequence[np.ndarray], lengths: Sequence[int] | np.ndarray, start: int = 0
) -> np.ndarray:
    """Integrated autocorrelation time on the first ``N`` steps from ``start``, for each ``N``."""
    shortest = min(c.shape[0] for c in chains) - int(start)
    out = []
    for n in lengths:
        n = int(n)
        if not 2 <= n <= shortest:
            raise ValueError(f"chain length {n} outside [2, {shortest}]")
        out.append(np.max([integrated_time(c[start : start + n]) for c in chains], axis=0))
    return np.asarray(out)
