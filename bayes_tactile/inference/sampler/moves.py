"""emcee moves confined to blocks of walkers: K independent ensembles in one sampler.

The driver runs one ``emcee.EnsembleSampler`` (``vectorize=True``) over ``K * W``
walkers, walker ``k * W + i`` being walker ``i`` of ensemble ``k``. Its moves are
:class:`EnsembleBlocks` (a subclass of emcee's documented extension point,
``emcee.moves.Move``), which applies one of emcee's red-blue moves (``StretchMove``,
``DEMove``, ``DESnookerMove``, through their ``get_proposal``) within each ensemble's
block of walkers only: a walker's proposal is built from the walkers of its own
ensemble, so the ensembles never see each other and stay independent chains (R-hat
across them keeps its meaning). The proposals of all K ensembles of one half-step go
to the vectorised log-posterior in one call.
"""

from __future__ import annotations

import numpy as np
from emcee.moves import DEMove, DESnookerMove, Move, RedBlueMove, StretchMove
from emcee.state import State

__all__ = ["EnsembleBlocks", "make_moves"]


class EnsembleBlocks(Move):
    """emcee's red-blue ``move`` applied within each of ``ensembles`` blocks of walkers.

    As ``RedBlueMove.propose`` for every block: split each block's walkers into
    ``move.nsplits`` sets (shuffled when ``move.randomize_split``), then per set the
    proposal from the block's other sets, one log-posterior call for the set of every
    block together, and the Metropolis test ``factor + lp_new - lp_old > log(u)``.

    Parameters
    ----------
    move : emcee.moves.RedBlueMove
    ensembles : int
        Blocks; the sampler's walkers must be a multiple of it.
    accepted : ndarray, shape (walkers,), optional
        Acceptance counts, incremented by every step of this move.
    """

    def __init__(
        self, move: RedBlueMove, ensembles: int, accepted: np.ndarray | None = None
    ) -> None:
        self.move = move
        self.ensembles = int(ensembles)
        self.accepted = accepted

    def propose(self, model, state):
        """One step of every block; returns emcee's ``(state, accepted)``."""
        move, K = self.move, self.ensembles
        n, ndim = state.coords.shape
        W = n // K
        move.setup(state.coords)
        labels = np.tile(np.arange(W) % move.nsplits, (K, 1))
        if move.randomize_split:
            for row in labels:
                model.random.shuffle(row)
        accepted = np.zeros(n, dtype=bool)
        for split in range(move.nsplits):
            blocks = state.coords.reshape(K, W, ndim)
            proposals, factors, rows = [], [], []
            for k in range(K):
                sets = [blocks[k][labels[k] == j] for j in range(move.nsplits)]
                q, f = move.get_proposal(
                    sets[split], sets[:split] + sets[split + 1 :], model.random
                )
                proposals.append(q)
                factors.append(f)
                rows.append(k * W + np.flatnonzero(labels[k] == split))
            q, factor, idx = map(np.concatenate, (proposals, factors, rows))
            new_log_prob, new_blobs = model.compute_log_prob_fn(q)
            log_u = np.log(model.random.rand(idx.size))
            accepted[idx] = factor + new_log_prob - state.log_prob[idx] > log_u
            subset = np.zeros(n, dtype=bool)
            subset[idx] = True  # idx ascends, the order of q
            state = self.update(
                state, State(q, log_prob=new_log_prob, blobs=new_blobs), accepted, subset
            )
        if self.accepted is not None:
            self.accepted += accepted
        return state, accepted


def make_moves(
    name: str, ensembles: int, accepted: np.ndarray | None = None
) -> list[tuple[Move, float]]:
    """The ``(move, weight)`` list of ``sampler.moves`` (phase 1 of ``"adaptive"``).

    ``"stretch"``: emcee's stretch move; ``"de-snooker"`` and ``"adaptive"``:
    differential evolution (80%) with snooker updates (20%), emcee documentation's
    mixture for correlated, non-Gaussian targets.
    """
    if name == "stretch":
        return [(EnsembleBlocks(StretchMove(), ensembles, accepted), 1.0)]
    if name not in ("de-snooker", "adaptive"):
        raise ValueError(f"unknown moves {name!r}")
    return [
        (EnsembleBlocks(DEMove(), ensembles, accepted), 0.8),
        (EnsembleBlocks(DESnookerMove(), ensembles, accepted), 0.2),
    ]
