"""The adaptive moves: differential evolution first, then an independence proposal fitted once.

``sampler.moves = "adaptive"`` (the default) runs each ensemble in two phases:

1. **Steps 1 to** ``adapt_steps``: emcee's differential-evolution mixture
   (:func:`~bayes_tactile.inference.sampler.moves.make_moves` ``("de-snooker")``),
   which needs no knowledge of the posterior's scale. This phase is burn-in: it is
   never kept, and the convergence checks ignore it.
2. **From then on** the moves of :data:`CYCLE`, repeated: three steps in four an
   independence Metropolis-Hastings proposal for every walker, a multivariate
   Student-t (:data:`DEGREES_OF_FREEDOM`) with the mean and covariance of the
   ensemble's own second half of phase 1 (:func:`fit_independence_move`), mixed with
   a wider copy of itself (:data:`WIDE_WEIGHT`, :data:`WIDE_SCALE`); every
   fourth step emcee's differential-evolution move (every fifth of those its snooker
   move), which keeps the chain irreducible however the fit turned out.

Why it is exact: the proposal is frozen at the end of phase 1, a function of that
phase alone, and every move of the cycle leaves the posterior invariant: the
independence step accepts with ``min(1, p(y) q(x) / (p(x) q(y)))`` (``factor = log
q(x) - log q(y)`` in emcee's convention), the differential-evolution steps are
emcee's. A fixed cycle of invariant kernels is invariant, so phase 2 samples the
posterior (the moves of a step are the same for every ensemble and follow from the
step number alone, so a resumed run makes the same ones). Each ensemble fits its own
proposal, from its own walkers, and draws from its own stream, so the ensembles stay
independent and R-hat across them keeps its meaning.

Why it is faster: on the paper's posterior the integrated autocorrelation time of the
de-snooker mixture is about 57 steps, phase 2's about 15-20 (benchmarks/RESULTS.md,
section n.); and an independence step costs one log-posterior call for all
ensembles' walkers together, against two (four for snooker) for the red-blue moves.
Where the Student-t is a poor description of the posterior (several modes, a
boundary), the independence steps are mostly rejected, tau is longer and the
convergence rule waits longer: the answer stays right, only slower.

The random draws come from each ensemble's own stream (``RandomState``), so a resumed
run refits the same proposal from the stored chain and continues bit for bit.
"""

from __future__ import annotations

from collections.abc import Callable

import numpy as np

from bayes_tactile.inference.sampler.moves import RedBlueMove, evaluate

__all__ = [
    "CYCLE",
    "DEGREES_OF_FREEDOM",
    "WIDE_WEIGHT",
    "WIDE_SCALE",
    "IndependenceMove",
    "fit_independence_move",
    "fit_proposals",
    "Proposals",
    "cycle_move",
]

#: Phase 2's moves, step after step, repeated: ``"t"`` the independence step, ``"de"``
#: emcee's DEMove, ``"snooker"`` its DESnookerMove (75%, 20% and 5% of the steps).
CYCLE = ("t", "t", "t", "de") * 4 + ("t", "t", "t", "snooker")
#: Degrees of freedom of the Student-t proposal: tails heavier than a Gaussian's, so
#: the proposal covers a posterior somewhat wider or more skewed than its fit.
DEGREES_OF_FREEDOM = 5.0
#: The proposal is a defensive mixture (Hesterberg 1995): with probability
#: :data:`WIDE_WEIGHT` the draw comes from the same Student-t :data:`WIDE_SCALE` times
#: as wide. That bounds the importance weight p/q in the posterior's tails, where a
#: single fitted t leaves walkers stuck for hundreds of steps (on the paper's
#: posterior, a curved (q, gamma, sigma_dC) tail): such rare long stays are what the
#: ESS estimate cannot see. Without the wide part the reported ESS of q and gamma was
#: 1.14-1.59 times the one measured over the 192 independent ensembles of 48 seeds
#: (two sets of seeds); with it 0.88-1.25 times for every quantity checked (two sets),
#: as with the de-snooker moves (0.93-1.16; benchmarks/RESULTS.md, sections l., n.).
WIDE_WEIGHT = 0.3
#: How much wider the wide component of the proposal is than the fitted t (its scale
#: matrix times the square of this).
WIDE_SCALE = 2.5


class IndependenceMove(RedBlueMove):
    """Independence Metropolis-Hastings from the defensive Student-t mixture, for every walker.

    A red-blue move with one sub-ensemble and no shuffle (so emcee, or the lockstep
    step, can run it as any other). Its arithmetic is :class:`Proposals`' for one
    ensemble, so one ensemble's step equals its part of :meth:`Proposals.step`
    bit for bit.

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
        self.df = float(df)
        self.stacked = Proposals([self])

    def log_density(self, x: np.ndarray) -> np.ndarray:
        """Log-density of the proposal at ``x`` (walkers, ndim), up to a constant."""
        return self.stacked.log_density(x[None])[0]

    def get_proposal(self, s: np.ndarray, c: list[np.ndarray], random: np.random.RandomState):
        """Independent draws for the walkers ``s``; factor ``log q(s) - log q(draw)``."""
        y, log_q = self.stacked.propose(s.shape[0], [random])
        return y[0], self.log_density(s) - log_q[0]


class Proposals:
    """The independence proposals of K ensembles, stacked: one step of all at once.

    Keeps the proposal's log-density at the current walkers (:meth:`step` updates it;
    :meth:`forget` after any other move changed the walkers).
    """

    def __init__(self, moves: list[IndependenceMove]) -> None:
        self.moves = moves
        self.mean = np.stack([m.mean for m in moves])[:, None, :]  # (K, 1, ndim)
        self.chol_t = np.stack([m.chol.T for m in moves])  # (K, ndim, ndim)
        self.inverse_t = np.stack([np.linalg.inv(m.chol).T for m in moves])
        self.df = moves[0].df
        self.current: np.ndarray | None = None

    def log_density(self, x: np.ndarray) -> np.ndarray:
        """Log-density (K, walkers), up to a constant, of ``x[k]`` (K, walkers, ndim).

        The mixture ``(1 - WIDE_WEIGHT) t(x) + WIDE_WEIGHT t_wide(x)``, both Student-t
        with the fitted mean, the wide one with its scale times :data:`WIDE_SCALE`.
        """
        z = (x - self.mean) @ self.inverse_t
        r2 = np.einsum("...i,...i->...", z, z) / self.df
        ndim = self.mean.shape[-1]
        power = -0.5 * (self.df + ndim)
        narrow = power * np.log1p(r2)
        wide = power * np.log1p(r2 / WIDE_SCALE**2) - ndim * np.log(WIDE_SCALE)
        return np.logaddexp(np.log1p(-WIDE_WEIGHT) + narrow, np.log(WIDE_WEIGHT) + wide)

    def propose(
        self, walkers: int, randoms: list[np.random.RandomState]
    ) -> tuple[np.ndarray, np.ndarray]:
        """Draws (K, walkers, ndim), each ensemble's from its stream, and their log-densities.

        Per walker, in each stream's order: ``ndim`` normals, one chi-square (the t's
        scale) and one uniform (the wide component below :data:`WIDE_WEIGHT`).
        """
        ndim = self.mean.shape[-1]
        z = np.array([r.randn(walkers, ndim) for r in randoms])
        w = np.array([r.chisquare(self.df, walkers) for r in randoms])
        wide = np.array([r.rand(walkers) for r in randoms]) < WIDE_WEIGHT
        scale = np.where(wide, WIDE_SCALE, 1.0) / np.sqrt(w / self.df)
        y = self.mean + (z * scale[..., None]) @ self.chol_t
        return y, self.log_density(y)

    def forget(self) -> None:
        """The walkers were moved by another move: recompute the log-density when needed."""
        self.current = None

    def step(
        self,
        randoms: list[np.random.RandomState],
        log_posterior: Callable[[np.ndarray], np.ndarray],
        accepted: np.ndarray,
        coords: np.ndarray,
        log_prob: np.ndarray,
    ) -> None:
        """One independence Metropolis-Hastings step of every walker of every ensemble.

        Per ensemble, from its stream: the proposal's draws (:meth:`propose`), then,
        after one log-posterior call for all proposals, one uniform per walker for the
        test ``factor + lp_new - lp_old > log(u)`` (the red-blue moves' test, in the
        same order of operations).

        Parameters
        ----------
        randoms : one RandomState per ensemble
        accepted : ndarray of bool, shape (ensembles, walkers)
            Receives this step's acceptances.
        coords : ndarray, shape (ensembles, walkers, ndim)
        log_prob : ndarray, shape (ensembles, walkers)
            Updated in place.
        """
        K, W, ndim = coords.shape
        q, log_q = self.propose(W, randoms)
        if self.current is None:
            self.current = self.log_density(coords)
        factors = self.current - log_q
        new_log_prob = evaluate(log_posterior, q.reshape(K * W, ndim)).reshape(K, W)
        log_u = np.log(np.array([r.rand(W) for r in randoms]))
        accept = factors + new_log_prob - log_prob > log_u
        accepted[:] = accept
        coords[accept] = q[accept]
        log_prob[accept] = new_log_prob[accept]
        self.current[accept] = log_q[accept]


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


def fit_proposals(chains: np.ndarray, adapt_steps: int) -> Proposals | None:
    """Each ensemble's proposal, from its chain (ensembles, steps >= adapt_steps, walkers, ndim).

    Fitted to steps ``adapt_steps // 2`` to ``adapt_steps`` of every walker. None when
    any ensemble's fit fails (:func:`fit_independence_move`): phase 2 then makes a
    differential-evolution step wherever :data:`CYCLE` has an independence step, for
    every ensemble, which is right, only slower.
    """
    ndim = chains.shape[-1]
    fits = [
        fit_independence_move(c[adapt_steps // 2 : adapt_steps].reshape(-1, ndim)) for c in chains
    ]
    return None if any(f is None for f in fits) else Proposals(fits)


def cycle_move(step: int) -> str:
    """The move of phase 2's step ``step`` (0 for its first): an entry of :data:`CYCLE`."""
    return CYCLE[step % len(CYCLE)]
