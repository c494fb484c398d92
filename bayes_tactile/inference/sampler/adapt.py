"""The adaptive moves: differential evolution first, then an independence proposal fitted once.

``sampler.moves = "adaptive"`` (the default) runs each ensemble in two phases:

1. **Steps 1 to** ``adapt_steps``: emcee's differential-evolution mixture
   (:func:`~bayes_tactile.inference.sampler.moves.make_moves` ``("de-snooker")``),
   which needs no knowledge of the posterior's scale. This phase is burn-in: it is
   never kept, and the convergence checks ignore it.
2. **From then on** a fixed mixture: with probability :data:`INDEPENDENCE_WEIGHT`
   an independence Metropolis-Hastings proposal for every walker, a multivariate
   Student-t (:data:`DEGREES_OF_FREEDOM`) with the mean and covariance of the
   ensemble's own second half of phase 1 (:func:`fit_independence_move`); otherwise
   the differential-evolution mixture, which keeps the chain irreducible however the
   fit turned out (a kernel mixture with one ergodic component is ergodic).

Why it is exact: the proposal is frozen at the end of phase 1, a function of that
phase alone, so phase 2 is a time-homogeneous Markov chain whose every component
leaves the posterior invariant: the independence step accepts with
``min(1, p(y) q(x) / (p(x) q(y)))`` (``factor = log q(x) - log q(y)`` in emcee's
convention), the differential-evolution steps are emcee's. Each ensemble fits its
own proposal, from its own walkers, so the ensembles stay independent and R-hat
across them keeps its meaning.

Why it is faster: on the paper's posterior the integrated autocorrelation time of
the de-snooker mixture is about 57 steps; phase 2's is about 15, so the 50-tau rule
is met after about a third of the steps (benchmarks/RESULTS.md, section n.). Where
the Gaussian shape is a poor description of the posterior (several modes, a
boundary), the independence steps are mostly rejected, tau is longer and the rule
simply waits longer: the answer stays right, only slower.

The random draws come from the ensemble's own stream (``RandomState``), so a resumed
run refits the same proposal from the stored chain and continues bit for bit.
"""

from __future__ import annotations

from typing import Any

import numpy as np

from bayes_tactile.inference.sampler.moves import RedBlueMove, make_moves

__all__ = [
    "INDEPENDENCE_WEIGHT",
    "DEGREES_OF_FREEDOM",
    "IndependenceMove",
    "fit_independence_move",
    "adapted_moves",
]

#: Probability that a step of phase 2 is an independence step for every walker.
INDEPENDENCE_WEIGHT = 0.75
#: Degrees of freedom of the Student-t proposal: tails heavier than a Gaussian's, so
#: the proposal covers a posterior somewhat wider or more skewed than its fit.
DEGREES_OF_FREEDOM = 5.0


class IndependenceMove(RedBlueMove):
    """Independence Metropolis-Hastings: a multivariate Student-t, the same for every walker.

    A red-blue move with one sub-ensemble and no shuffle, so the lockstep step runs it
    as any other: all walkers proposed at once, one uniform each for the test.

    Parameters
    ----------
    mean : ndarray, shape (ndim,)
    chol : ndarray, shape (ndim, ndim)
        Lower Cholesky factor of the proposal's scale matrix.
    df : float
        Degrees of freedom.
    """

    def __init__(self, mean: np.ndarray, chol: np.ndarray, df: float = DEGREES_OF_FREEDOM):
        super().__init__(nsplits=1, randomize_split=False)
        self.mean = np.array(mean, dtype=float)
        self.chol = np.array(chol, dtype=float)
        self.inverse = np.linalg.inv(self.chol)
        self.df = float(df)

    def log_density(self, x: np.ndarray) -> np.ndarray:
        """Log-density of the proposal at ``x`` (..., ndim), up to a constant."""
        z = (x - self.mean) @ self.inverse.T
        ndim = self.mean.size
        return -0.5 * (self.df + ndim) * np.log1p(np.einsum("...i,...i->...", z, z) / self.df)

    def get_proposal(self, s: np.ndarray, c: list[np.ndarray], random: np.random.RandomState):
        """Independent draws for the walkers ``s``; factor ``log q(s) - log q(draw)``."""
        ns, ndim = s.shape
        z = random.randn(ns, ndim)
        w = random.chisquare(self.df, ns)
        y = self.mean + (z / np.sqrt(w / self.df)[:, None]) @ self.chol.T
        return y, self.log_density(s) - self.log_density(y)


def fit_independence_move(draws: np.ndarray) -> IndependenceMove | None:
    """The Student-t proposal with the mean and covariance of ``draws`` (m, ndim).

    Returns None when the covariance is not positive definite (walkers that have not
    spread in some direction): the ensemble then keeps the differential-evolution
    moves alone, which are right, only slower.
    """
    draws = np.asarray(draws, dtype=float)
    if draws.shape[0] <= draws.shape[1] or not np.all(np.isfinite(draws)):
        return None
    mean = draws.mean(axis=0)
    covariance = np.atleast_2d(np.cov(draws, rowvar=False))
    try:
        chol = np.linalg.cholesky(covariance)
    except np.linalg.LinAlgError:
        return None
    if not np.all(np.isfinite(chol)) or np.min(np.diag(chol)) <= 0:
        return None
    return IndependenceMove(mean, chol)


def adapted_moves(chain: np.ndarray, adapt_steps: int) -> list[tuple[Any, float]]:
    """Phase 2's moves of one ensemble, from its chain (steps >= adapt_steps, walkers, ndim).

    The proposal is fitted to steps ``adapt_steps // 2`` to ``adapt_steps`` (every
    walker); without a usable fit, the differential-evolution mixture alone.
    """
    base = make_moves("de-snooker")
    move = fit_independence_move(chain[adapt_steps // 2 : adapt_steps].reshape(-1, chain.shape[-1]))
    if move is None:
        return base
    rest = 1.0 - INDEPENDENCE_WEIGHT
    return [(m, w * rest) for m, w in base] + [(move, INDEPENDENCE_WEIGHT)]
