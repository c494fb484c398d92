"""When the convergence checks are made, and whether a run has converged.

Two rules (``sampler.stop``), both judged on the chain after ``origin`` (the adaptive
moves' first phase is burn-in, not part of the chain judged):

* ``"ess"`` (the default): every ensemble is longer than ``tau_factor`` (50) times its
  integrated autocorrelation time, for every parameter, the condition under which
  that estimate is reliable (emcee's documentation); and the bulk and the tail ESS
  of every sampled parameter, over exactly the draws the run would keep if it stopped
  here (:func:`~bayes_tactile.inference.sampler.kept.kept_steps`), is at least
  ``ess_target`` (400). The ESS is the one ``summary.json`` reports
  (:func:`~bayes_tactile.inference.convergence.ensemble_bulk_tail_ess`; both are
  rank-based, so the same for ``q`` as for the sampled ``log q``).
* ``"tau-stable"`` (bayes_tactile 0.6 and earlier): the same length condition, and
  the tau estimates moved by less than ``tau_rtol`` (1%) since the previous check:
  the estimate pooled over the ensembles' walkers (``tau_stability = "pooled"``) or
  every ensemble's own (``"each"``).

Why ``"ess"`` is the default: on the paper's posterior the adaptive moves' tau
estimate creeps up slowly with the chain's length (rare long stays in a curved tail),
so the 1% condition waited until 1,500-2,300 steps while the length condition held
from about 1,000, with 10-18 times the ESS a report needs. Stopping once the length
condition holds keeps the reported ESS honest: over 192 independent ensembles (two
sets of 48 seeds) the reported ESS of mu0, q, gamma and sigma_dC was 0.88-1.13 times
the one their spread shows (benchmarks/RESULTS.md, section o.).

The schedule depends on the chain alone, so a resumed run replays it exactly.
"""

from __future__ import annotations

from collections.abc import Callable

import numpy as np

from bayes_tactile.inference.convergence import ensemble_bulk_tail_ess
from bayes_tactile.inference.sampler.kept import kept_steps
from bayes_tactile.inference.sampler.settings import SamplerSettings

__all__ = ["CheckSchedule", "kept_ess"]


class CheckSchedule:
    """When to estimate tau, and whether the run has converged (the module's rules).

    tau is estimated every ``check_every`` steps (emcee's documented practice is
    every 100), except that while the chain is clearly shorter than ``tau_factor``
    times the last estimate, the estimate (an FFT over the whole chain) is skipped
    until the chain could pass. ``steps`` count from ``origin``; checks are made at
    multiples of ``check_every``.
    """

    def __init__(self, settings: SamplerSettings, origin: int = 0) -> None:
        self.settings = settings
        self.origin = origin
        self.next_check = self._block_end(origin + 1)
        self.previous: np.ndarray | None = None

    def _block_end(self, n: float) -> int:
        """The first multiple of ``check_every`` at or after step n."""
        every = self.settings.check_every
        return int(np.ceil(n / every) * every)

    def due(self, n: int) -> bool:
        """Whether tau is to be estimated after step n."""
        return n >= self.next_check

    def update(
        self,
        n: int,
        tau: np.ndarray,
        pooled: np.ndarray,
        ess: Callable[[], float] | None = None,
    ) -> bool:
        """Record the estimates after step n, set the next check; True if converged.

        ``tau`` is each ensemble's (ensembles, ndim), ``pooled`` all walkers' (ndim,);
        ``ess`` gives the smallest bulk or tail ESS of the draws kept at step n
        (:func:`kept_ess`), called only when the length condition holds; required by
        ``stop = "ess"``.
        """
        s = self.settings
        finite = bool(np.all(np.isfinite(tau)))
        long_enough = finite and bool(np.all(n - self.origin > s.tau_factor * tau))
        if s.stop == "ess":
            if ess is None:
                raise ValueError('stop = "ess" needs the ESS of the kept draws')
            converged = long_enough and ess() >= s.ess_target
        else:
            judged = pooled if s.tau_stability == "pooled" else tau
            converged = long_enough and _stable(judged, self.previous, s.tau_rtol)
            self.previous = judged
        self.next_check = n + s.check_every
        if finite:
            needed = self.origin + 0.9 * s.tau_factor * float(np.max(tau))
            if needed > self.next_check:
                self.next_check = self._block_end(needed)
        return converged


def _stable(judged: np.ndarray, previous: np.ndarray | None, rtol: float) -> bool:
    """The judged tau estimates moved by less than ``rtol`` since the previous check."""
    if previous is None or not np.all(np.isfinite(judged)):
        return False
    return bool(np.all(np.abs(judged - previous) / judged < rtol))


def kept_ess(chain: np.ndarray, n: int, tau: np.ndarray, origin: int) -> float:
    """Smallest bulk or tail ESS, over the parameters, of the draws kept at step ``n``.

    Parameters
    ----------
    chain : ndarray, shape (ensembles, >= n, walkers, ndim)
        The chains (steps beyond ``n`` are ignored).
    tau : ndarray, shape (ensembles, ndim)
        The tau estimates at step ``n``: they set the burn-in and the thinning
        (:func:`~bayes_tactile.inference.sampler.kept.kept_steps`).
    origin : int
        The first step of the chain judged.

    Returns
    -------
    float
        NaN when nothing would be kept or a parameter does not vary.
    """
    K, _, W, ndim = chain.shape
    burn, thin = kept_steps(tau, origin, n, K, W)
    if n - burn < 4 * thin:
        return float("nan")
    after = chain[:, burn:n]
    values = [
        min(ensemble_bulk_tail_ess(after[..., j].reshape(K, -1), W, thin=thin)) for j in range(ndim)
    ]
    return float(min(values))
