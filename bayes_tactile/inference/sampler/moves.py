"""Red-blue moves confined to blocks of walkers: K independent ensembles in one sampler."""

from __future__ import annotations

import numpy as np
from emcee.moves import Move, RedBlueMove, StretchMove
from emcee.state import State


class BlockRedBlueMove(RedBlueMove):
    """A red-blue move within each of ``ensembles`` blocks of walkers (abstract)."""

    def __init__(
        self,
        ensembles: int,
        *,
        nsplits: int = 2,
        randomize_split: bool = True,
        accepted: np.ndarray | None = None,
    ) -> None:
        super().__init__(nsplits=nsplits, randomize_split=randomize_split)
        self.ensembles = int(ensembles)
        self.accepted = accepted

    def propose(self, model, state):
        """One step of every block; returns emcee's ``(state, accepted)``."""
        K, nsplits = self.ensembles, self.nsplits
        n, ndim = state.coords.shape
        W = n // K
        if W < 2 * ndim and not self.live_dangerously:
            raise RuntimeError(
                f"{W} walkers per ensemble: a red-blue move needs at least 2 * ndim = {2 * ndim}"
            )
        self.setup(state.coords)
        labels = np.tile(np.arange(W) % nsplits, (K, 1))
        if self.randomize_split:
            for row in labels:
                model.random.shuffle(row)
        # Each block's walkers grouped by set, ascending within a set; every row holds
        # the same number of each label, so set j is the same columns of every row.
        order = np.argsort(labels, axis=1, kind="stable")
        bounds = np.concatenate([[0], np.cumsum(np.bincount(labels[0], minlength=nsplits))])
        columns = [order[:, bounds[j] : bounds[j + 1]] for j in range(nsplits)]
        accepted = np.zeros(n, dtype=bool)
        for split in range(nsplits):
            grouped = np.take_along_axis(state.coords.reshape(K, W, ndim), order[..., None], 1)
            sets = [grouped[:, bounds[j] : bounds[j + 1]] for j in range(nsplits)]
            q, factor = self.get_proposal(
                sets[split], sets[:split] + sets[split + 1 :], model.random
            )
            # Rows of the set in the sampler's walker order (ascending, as q is laid out).
            idx = (np.arange(K)[:, None] * W + columns[split]).ravel()
            q = q.reshape(-1, ndim)
            new_log_prob, new_blobs = model.compute_log_prob_fn(q)
            log_u = np.log(model.random.rand(idx.size))
            accepted[idx] = factor.ravel() + new_log_prob - state.log_prob[idx] > log_u
            subset = np.zeros(n, dtype=bool)
            subset[idx] = True
            state = self.update(
                state, State(q, log_prob=new_log_prob, blobs=new_blobs), accepted, subset
            )
        if self.accepted is not None:
            self.accepted += accepted
        return state, accepted


class EnsembleBlocks(BlockRedBlueMove):
    """An emcee red-blue ``move`` applied within each of ``ensembles`` blocks of walkers."""

    def __init__(
        self, move: RedBlueMove, ensembles: int, accepted: np.ndarray | None = None
    ) -> None:
        super().__init__(
            ensembles,
            nsplits=move.nsplits,
            randomize_split=move.randomize_split,
            accepted=accepted,
        )
        self.move = move

    def setup(self, coords):
        """The wrapped move's ``setup``."""
        self.move.setup(coords)

    def get_proposal(self, s, c, random):
        """``move.get_proposal`` block by block."""
        out = [self.move.get_proposal(s[k], [ck[k] for ck in c], random) for k in range(s.shape[0])]
        return np.stack([q for q, _ in out]), np.stack([f for _, f in out])


class DEBlocks(BlockRedBlueMove):
    """Differential evolution within blocks: ``emcee.moves.DEMove``'s proposal, vectorised."""

    def __init__(
        self,
        ensembles: int,
        sigma: float = 1.0e-5,
        gamma0: float | None = None,
        accepted: np.ndarray | None = None,
    ) -> None:
        super().__init__(ensembles, nsplits=2, accepted=accepted)
        self.sigma, self.gamma0 = float(sigma), gamma0

    def setup(self, coords):
        """``gamma0`` for ``coords`` (walkers, ndim), when not given."""
        ndim = coords.shape[1]
        self.g0 = self.gamma0 if self.gamma0 is not None else 2.38 / np.sqrt(2 * ndim)

    def get_proposal(self, s, c, random):
        """Proposals (K, Ns, ndim) for the sets ``s`` from the complement ``c``; factors 0."""
        c = np.concatenate(c, axis=1)
        K, ns, _ = s.shape
        nc = c.shape[1]
        a = random.randint(nc, size=(K, ns))
        b = random.randint(nc - 1, size=(K, ns))
        b += b >= a  # uniform over the walkers other than a
        rows = np.arange(K)[:, None]
        gamma = self.g0 * (1.0 + self.sigma * random.randn(K, ns, 1))
        return s + gamma * (c[rows, b] - c[rows, a]), np.zeros((K, ns))


class SnookerBlocks(BlockRedBlueMove):
    """The snooker update within blocks (ter Braak and Vrugt 2008), vectorised."""

    def __init__(
        self, ensembles: int, gammas: float = 1.7, accepted: np.ndarray | None = None
    ) -> None:
        super().__init__(ensembles, nsplits=4, accepted=accepted)
        self.gammas = float(gammas)

    def get_proposal(self, s, c, random):
        """Proposals (K, Ns, ndim) for the sets ``s`` from ``c``; log factors (K, Ns)."""
        K, ns, ndim = s.shape
        rows = np.arange(K)[:, None]
        w = np.stack([cj[rows, random.randint(cj.shape[1], size=(K, ns))] for cj in c])
        # A random assignment of the three to (z, z1, z2), as a shuffle of the triple.
        roles = np.argsort(random.rand(K, ns, 3), axis=-1)
        z, z1, z2 = (np.take_along_axis(w, roles[None, ..., j, None], axis=0)[0] for j in range(3))
        delta = s - z
        norm = np.linalg.norm(delta, axis=-1, keepdims=True)
        e = delta / norm
        q = s + self.gammas * np.sum(e * (z1 - z2), axis=-1, keepdims=True) * e
        factor = (ndim - 1.0) * (np.log(np.linalg.norm(q - z, axis=-1)) - np.log(norm[..., 0]))
        return q, factor


def make_moves(
    name: str, ensembles: int, accepted: np.ndarray | None = None
) -> list[tuple[Move, float]]:
    """The ``(move, weight)`` list of ``sampler.moves`` (phase 1 of ``"adaptive"``)."""
    if name == "stretch":
        return [(EnsembleBlocks(StretchMove(), ensembles, accepted), 1.0)]
    if name not in ("de-snooker", "adaptive"):
        raise ValueError(f"unknown moves {name!r}")
    return [
        (DEBlocks(ensembles, accepted=accepted), 0.8),
        (SnookerBlocks(ensembles, accepted=accepted), 0.2),
    ]
