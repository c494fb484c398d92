"""When the convergence checks are made, and whether a run has converged."""

from __future__ import annotations

from collections.abc import Callable

import numpy as np

from bayes_tactile.inference.convergence import ensemble_bulk_tail_ess
from bayes_tactile.inference.sampler.kept import burn_and_thin, kept_steps
from bayes_tactile.inference.sampler.settings import SamplerSettings

#: Consecutive checks whose projection must fall short of the rule before a run is
#: stopped early (one estimate may be a transient of the walkers' spread).
SHORT_CHECKS = 2


class CheckSchedule:
    """When to estimate tau, and whether the run has converged (the module's rules)."""

    def __init__(self, settings: SamplerSettings, origin: int = 0) -> None:
        self.settings = settings
        self.origin = origin
        self.next_check = self._block_end(origin + 1)
        #: The step at which the length condition would hold on the last tau estimate
        #: (None before a finite estimate).
        self.expected_steps: int | None = None
        #: The smallest bulk or tail ESS of the last check that computed it (None before).
        self.last_ess: float | None = None
        #: Why the run cannot converge within ``max_steps`` (None while it can).
        self.stop_reason: str | None = None
        self._short = 0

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
        """Record the estimates after step n, set the next check; True if converged."""
        s = self.settings
        finite = bool(np.all(np.isfinite(tau)))
        long_enough = finite and bool(np.all(n - self.origin > s.tau_factor * tau))
        if long_enough:
            self.last_ess = ess()
        converged = long_enough and self.last_ess is not None and self.last_ess >= s.ess_target
        self.next_check = n + s.check_every
        if finite:
            expected = self.origin + s.tau_factor * float(np.max(tau))
            self.expected_steps = min(self._block_end(expected), s.max_steps)
            needed = self.origin + 0.9 * s.tau_factor * float(np.max(tau))
            if needed > self.next_check:
                self.next_check = self._block_end(needed)
        shortfall = None if converged or not finite else self._shortfall(n, tau, long_enough)
        self._short = self._short + 1 if shortfall else 0
        if self._short and s.stop_early:
            self.next_check = n + s.check_every  # confirmed at the next block, not skipped
        if s.stop_early and self._short >= SHORT_CHECKS and n < s.max_steps:
            self.stop_reason = (
                f"stopped early at step {n} of max_steps = {s.max_steps}: {shortfall}; the "
                "data or their units may not identify the parameters (check the echo of "
                "the data), or raise sampler.max_steps"
            )
        return converged

    def _shortfall(self, n: int, tau: np.ndarray, long_enough: bool) -> str | None:
        """Why the rule cannot be met by ``max_steps`` on the estimates at step n, or None."""
        s = self.settings
        budget = s.max_steps - self.origin
        tau_max = float(np.max(tau))
        if s.tau_factor * tau_max > budget:
            return (
                f"the largest tau is {tau_max:.0f} steps, so the length condition needs "
                f"{s.tau_factor:g} x tau = {s.tau_factor * tau_max:.0f} steps after step "
                f"{self.origin}, more than the {budget} the budget leaves"
            )
        ess = self.last_ess
        burn = burn_and_thin(tau, self.origin)[0]
        if long_enough and ess is not None and np.isfinite(ess) and n > burn:
            projected = ess * (s.max_steps - burn) / (n - burn)
            if projected < s.ess_target:
                return (
                    f"the smallest bulk or tail ESS is {ess:.0f} on the {n - burn} steps "
                    f"after the burn-in, which projects to {projected:.0f} at max_steps, "
                    f"below ess_target = {s.ess_target:g}"
                )
        return None


def kept_ess(chain: np.ndarray, n: int, tau: np.ndarray, origin: int) -> float:
    """Smallest bulk or tail ESS, over the parameters, of the draws kept at step ``n``."""
    K, _, W, ndim = chain.shape
    burn, thin = kept_steps(tau, origin, n, K, W)
    if n - burn < 4 * thin:
        return float("nan")
    after = chain[:, burn:n]
    values = [
        min(ensemble_bulk_tail_ess(after[..., j].reshape(K, -1), W, thin=thin)) for j in range(ndim)
    ]
    return float(min(values))
