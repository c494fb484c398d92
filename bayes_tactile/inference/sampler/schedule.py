"""When the convergence checks are made, and whether a run has converged.

The rule (``sampler.stop = "ess"``), judged on the chain after ``origin`` (the adaptive
moves' first phase is burn-in, not part of the chain judged): every ensemble is
longer than ``tau_factor`` (50) times its integrated autocorrelation time, for every
parameter, the condition under which that estimate is reliable (emcee's
documentation); and the bulk and the tail ESS of every sampled parameter, over
exactly the draws the run would keep if it stopped here
(:func:`~bayes_tactile.inference.sampler.kept.kept_steps`), is at least
``ess_target`` (400). The ESS is the one ``summary.json`` reports
(:func:`~bayes_tactile.inference.convergence.ensemble_bulk_tail_ess`; both are
rank-based, so the same for ``q`` as for the sampled ``log q``). How the reported
ESS compares with the spread of independent ensembles: benchmarks/RESULTS.md,
section o.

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
        #: The step at which the length condition would hold on the last tau estimate
        #: (None before a finite estimate).
        self.expected_steps: int | None = None
        #: The smallest bulk or tail ESS of the last check that computed it (None before).
        self.last_ess: float | None = None

    def describe(self) -> str:
        """What the rule waits for, in a few words (for a progress display)."""
        s = self.settings
        if self.last_ess is not None:
            return f"ESS {self.last_ess:.0f} of {s.ess_target:g}"
        if self.expected_steps is not None:
            return f"tau: about {self.expected_steps} steps needed"
        return "sampling"

    def _block_end(self, n: float) -> int:
        """The first multiple of ``check_every`` at or after step n."""
        every = self.settings.check_every
        return int(np.ceil(n / every) * every)

    def due(self, n: int) -> bool:
        """Whether tau is to be estimated after step n."""
        return n >= self.next_check

    def update(self, n: int, tau: np.ndarray, ess: Callable[[], float]) -> bool:
        """Record the estimates after step n, set the next check; True if converged.

        ``tau`` is each ensemble's (ensembles, ndim); ``ess`` gives the smallest bulk or
        tail ESS of the draws kept at step n (:func:`kept_ess`), called only when the
        length condition holds.
        """
        s = self.settings
        finite = bool(np.all(np.isfinite(tau)))
        long_enough = finite and bool(np.all(n - self.origin > s.tau_factor * tau))
        if long_enough:
            self.last_ess = ess()
        converged = long_enough and self.last_ess >= s.ess_target
        self.next_check = n + s.check_every
        if finite:
            expected = self.origin + s.tau_factor * float(np.max(tau))
            self.expected_steps = min(self._block_end(expected), s.max_steps)
            needed = self.origin + 0.9 * s.tau_factor * float(np.max(tau))
            if needed > self.next_check:
                self.next_check = self._block_end(needed)
        return converged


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
