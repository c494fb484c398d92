"""The adaptive moves: differential evolution first, then an independence proposal fitted once.

Phase 1 (burn-in, never kept) runs differential evolution with snooker; phase 2 mixes
an independence Student-t proposal per ensemble, frozen at the end of phase 1, with
differential evolution and snooker. Every kernel of the mixture leaves the posterior
invariant, so phase 2 samples it exactly. Where the proposal's Pareto k
(:func:`proposal_pareto_k`) shows tails lighter than the posterior's, phase 2 gives
more weight, or all of it, to differential evolution (:func:`proposal_mode`).
"""

from __future__ import annotations

import numpy as np
from emcee.moves import MHMove, Move

from bayes_tactile.inference.sampler.moves import DEBlocks, SnookerBlocks

#: Pareto k of the proposal's importance weights above which phase 2 does without it.
PROPOSAL_K_MAX = 0.7
#: Pareto k above which the proposal's weights have no finite variance (k >= 1/2):
#: phase 2 then mixes in more differential evolution, :data:`MIXED_WEIGHTS`.
PROPOSAL_K_GOOD = 0.5
#: Phase 2's weights when ``PROPOSAL_K_GOOD < k <= PROPOSAL_K_MAX``: the
#: differential-evolution moves, which follow the walkers into a tail, half the steps.
MIXED_WEIGHTS = {"t": 0.4, "de": 0.5, "snooker": 0.1}

#: Weights of phase 2's moves: the independence step, differential evolution
#: (:class:`~bayes_tactile.inference.sampler.moves.DEBlocks`) and snooker
#: (:class:`~bayes_tactile.inference.sampler.moves.SnookerBlocks`).
PHASE_2_WEIGHTS = {"t": 0.75, "de": 0.2, "snooker": 0.05}
#: Degrees of freedom of the Student-t proposal: tails heavier than a Gaussian's, so
#: the proposal covers a posterior somewhat wider or more skewed than its fit.
DEGREES_OF_FREEDOM = 5.0
#: The proposal is a defensive mixture (Hesterberg 1995): with probability
#: :data:`WIDE_WEIGHT` the draw comes from the same Student-t :data:`WIDE_SCALE` times
#: as wide, which bounds the importance weight p/q in the posterior's tails.
WIDE_WEIGHT = 0.3
#: How much wider the wide component of the proposal is than the fitted t (its scale
#: matrix times the square of this).
WIDE_SCALE = 2.5


class IndependenceMove(MHMove):
    """Independence Metropolis-Hastings from a defensive Student-t mixture per ensemble."""

    def __init__(
        self,
        mean: np.ndarray,
        chol: np.ndarray,
        df: float = DEGREES_OF_FREEDOM,
        accepted: np.ndarray | None = None,
    ) -> None:
        self.mean = np.atleast_2d(np.asarray(mean, dtype=float))
        ndim = self.mean.shape[-1]
        self.chol = np.asarray(chol, dtype=float).reshape(-1, ndim, ndim)
        self.inverse_t = np.linalg.inv(self.chol).transpose(0, 2, 1)
        self.df = float(df)
        self.accepted = accepted
        super().__init__(self.get_proposal, ndim=ndim)

    def _blocks(self, x: np.ndarray) -> np.ndarray:
        return x.reshape(self.mean.shape[0], -1, self.mean.shape[1])

    def log_density(self, x: np.ndarray) -> np.ndarray:
        """Log-density, up to a constant, of each walker's proposal at ``x`` (K * W, ndim)."""
        z = (self._blocks(x) - self.mean[:, None]) @ self.inverse_t
        r2 = np.einsum("...i,...i->...", z, z) / self.df
        ndim = self.mean.shape[-1]
        power = -0.5 * (self.df + ndim)
        narrow = power * np.log1p(r2)
        wide = power * np.log1p(r2 / WIDE_SCALE**2) - ndim * np.log(WIDE_SCALE)
        mixture = np.logaddexp(np.log1p(-WIDE_WEIGHT) + narrow, np.log(WIDE_WEIGHT) + wide)
        return mixture.reshape(-1)

    def get_proposal(
        self, coords: np.ndarray, random: np.random.RandomState
    ) -> tuple[np.ndarray, np.ndarray]:
        """Draws for the walkers ``coords`` (K * W, ndim); factors ``log q(x) - log q(y)``."""
        shape = self._blocks(coords).shape
        z = random.randn(*shape)
        w = random.chisquare(self.df, shape[:2])
        wide = random.rand(*shape[:2]) < WIDE_WEIGHT
        scale = np.where(wide, WIDE_SCALE, 1.0) / np.sqrt(w / self.df)
        y = self.mean[:, None] + (z * scale[..., None]) @ self.chol.transpose(0, 2, 1)
        y = y.reshape(coords.shape)
        return y, self.log_density(coords) - self.log_density(y)

    def propose(self, model, state):
        """Propose as ``MHMove.propose`` does, counting the acceptances."""
        state, accepted = super().propose(model, state)
        if self.accepted is not None:
            self.accepted += accepted
        return state, accepted


def fit_independence_move(draws: np.ndarray) -> tuple[np.ndarray, np.ndarray] | None:
    """Mean and Cholesky factor of the covariance of ``draws`` (m, ndim)."""
    draws = np.asarray(draws, dtype=float)
    if draws.shape[0] <= draws.shape[1] or not np.all(np.isfinite(draws)):
        return None
    covariance = np.atleast_2d(np.cov(draws, rowvar=False))
    try:
        chol = np.linalg.cholesky(covariance)
    except np.linalg.LinAlgError:
        return None
    if not np.all(np.isfinite(chol)) or np.min(np.diag(chol)) <= 0:
        return None
    return draws.mean(axis=0), chol


def fit_proposals(
    chains: np.ndarray, adapt_steps: int, accepted: np.ndarray | None = None
) -> IndependenceMove | None:
    """Each ensemble's proposal, from its chain (ensembles, steps >= adapt_steps, walkers, ndim)."""
    ndim = chains.shape[-1]
    fits = [
        fit_independence_move(c[adapt_steps // 2 : adapt_steps].reshape(-1, ndim)) for c in chains
    ]
    pairs = [f for f in fits if f is not None]
    if len(pairs) < len(fits):
        return None
    return IndependenceMove(
        np.stack([m for m, _ in pairs]), np.stack([c for _, c in pairs]), accepted=accepted
    )


def proposal_pareto_k(
    proposal: IndependenceMove, chains: np.ndarray, log_prob: np.ndarray, adapt_steps: int
) -> np.ndarray:
    """Each ensemble's Pareto k of ``log p(x) - log q(x)`` over the draws its proposal fits."""
    from bayes_tactile.io.inference_data import pareto_k

    K, _, W, ndim = chains.shape
    x = chains[:, adapt_steps // 2 : adapt_steps]
    lp = log_prob[:, adapt_steps // 2 : adapt_steps].reshape(K, -1)
    # log_density takes walker-major blocks (K * n, ndim): ensemble k's rows together.
    lq = proposal.log_density(x.reshape(-1, ndim)).reshape(K, -1)
    return np.array([pareto_k(lp[k] - lq[k]) for k in range(K)])


def proposal_mode(k: np.ndarray | None) -> str:
    """``"independence"``, ``"mixed"`` or ``"differential evolution"`` for the largest ``k``."""
    if k is None or np.any(~(k <= PROPOSAL_K_MAX)):
        return "differential evolution"
    return "mixed" if np.any(k > PROPOSAL_K_GOOD) else "independence"


def second_phase_moves(
    proposal: IndependenceMove | None,
    ensembles: int,
    accepted: np.ndarray | None = None,
    mode: str = "independence",
) -> list[tuple[Move, float]]:
    """Phase 2's ``(move, weight)`` list: :data:`PHASE_2_WEIGHTS`, or :data:`MIXED_WEIGHTS`."""
    de = DEBlocks(ensembles, accepted=accepted)
    snooker = SnookerBlocks(ensembles, accepted=accepted)
    if proposal is None or mode == "differential evolution":
        return [(de, 0.8), (snooker, 0.2)]
    w = MIXED_WEIGHTS if mode == "mixed" else PHASE_2_WEIGHTS
    return [(proposal, w["t"]), (de, w["de"]), (snooker, w["snooker"])]
