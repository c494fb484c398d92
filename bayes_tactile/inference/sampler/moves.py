"""emcee's moves and sample loop, reproduced draw for draw (emcee 3.1.6 only).

The driver advances K ensembles in lockstep and sends all their proposals to the
log-posterior in one call per half-step. For every ensemble to remain the chain emcee
itself would produce, bit for bit, this module mirrors emcee internals: the order in
which ``EnsembleSampler.sample`` and ``RedBlueMove.propose`` consume the random
stream (move choice, split shuffle, proposal, one uniform per walker), the arithmetic
of ``DEMove`` and ``DESnookerMove``, the order of ``de._get_nondiagonal_pairs`` and
numpy's masked-rejection ``randint``. Those are not emcee's public API, so they are
tied to the one version they were checked against (tests/test_speed_equivalence.py):
:func:`check_emcee_version` refuses any other before a run starts.
"""

from __future__ import annotations

import functools
from collections.abc import Callable
from typing import Any

import emcee
import numpy as np

__all__ = [
    "EMCEE_VERSION",
    "check_emcee_version",
    "DEMove",
    "DESnookerMove",
    "SHUFFLED_3",
    "gen_mask",
    "bounded_draws",
    "nondiagonal_pairs",
    "make_moves",
    "Ensemble",
    "evaluate",
    "lockstep_step",
]

#: The emcee release whose internals this module reproduces (requirements.lock).
EMCEE_VERSION = "3.1.6"


def check_emcee_version(version: str | None = None) -> None:
    """Refuse an emcee other than :data:`EMCEE_VERSION`.

    Parameters
    ----------
    version : str, optional
        The version to check (default: the installed ``emcee.__version__``).

    Raises
    ------
    RuntimeError
        Another version: its sample loop or moves may consume the random stream
        differently, so the chains would silently stop being emcee's.
    """
    version = emcee.__version__ if version is None else version
    if version != EMCEE_VERSION:
        raise RuntimeError(
            f"emcee {version} is installed; bayes_tactile's lockstep sampler reproduces the "
            f"internals of emcee {EMCEE_VERSION} only (its chains would no longer be emcee's): "
            f"install emcee=={EMCEE_VERSION} (requirements.lock)"
        )


class DEMove(emcee.moves.DEMove):
    """emcee's ``DEMove`` with the same draws and arithmetic, less overhead per call.

    ``random.choice(n, size, replace=True)`` is ``random.randint(0, n, size)`` in
    ``RandomState`` (the same stream), and ``np.diff(c[pairs], axis=1)`` is
    ``c[pairs[:, 1]] - c[pairs[:, 0]]``; the proposal is emcee's bit for bit
    (tests/test_speed_equivalence.py).
    """

    def get_proposal(self, s, c, random):
        """Proposal for the walkers ``s`` from the complementary sets ``c`` (emcee's)."""
        c = c[0] if len(c) == 1 else np.concatenate(c, axis=0)
        ns = s.shape[0]
        pairs = nondiagonal_pairs(c.shape[0])
        pairs = pairs[random.randint(0, pairs.shape[0], size=ns)]
        diffs = c[pairs[:, 1]] - c[pairs[:, 0]]
        gamma = self.g0 * (1 + self.sigma * random.randn(ns, 1))
        return s + gamma * diffs, np.zeros(ns, dtype=np.float64)


class DESnookerMove(emcee.moves.DESnookerMove):
    """emcee's ``DESnookerMove`` with the same draws and arithmetic, vectorised where exact.

    Per walker emcee draws one ``randint`` per complementary set and shuffles the
    three picks; both are masked-rejection draws of 32-bit words from the
    ``RandomState``'s MT19937 (frozen by numpy's stream-compatibility policy), which
    :func:`bounded_draws` reproduces for all walkers at once and shuffling the
    pick indices orders them as emcee's shuffle orders the rows. The dot products
    stay per-walker 1-D ``dot`` calls, as in emcee (a batched product may round
    differently); the rest is done for all walkers at once. The proposal equals
    emcee's bit for bit (tests/test_speed_equivalence.py).
    """

    def get_proposal(self, s, c, random):
        """Proposal for the walkers ``s`` from the complementary sets ``c`` (emcee's)."""
        ns, ndim = s.shape
        sizes = [len(cj) for cj in c]
        if min(sizes) == 0:
            # Fewer than four walkers: emcee's own move refuses (randint of an empty set).
            return super().get_proposal(s, c, random)
        pool = np.concatenate(c, axis=0)
        offsets = np.cumsum([0] + sizes[:-1])
        # Per walker: randint(n_j) for the three sets, then shuffle's random_interval(2)
        # and random_interval(1), i.e. (max, mask) = (n_j - 1, mask), (2, 3), (1, 1).
        per_walker = [(n - 1, gen_mask(n - 1)) for n in sizes] + [(2, 3), (1, 1)]
        values = np.array(bounded_draws(random, per_walker * ns), dtype=np.intp).reshape(ns, 5)
        draws = values[:, :3] + offsets
        # Slot k of walker i holds the pick from set orders[i, k].
        orders = SHUFFLED_3[values[:, 3], values[:, 4]]
        picks = pool[np.take_along_axis(draws, orders, axis=1)]
        z, z1, z2 = picks[:, 0], picks[:, 1], picks[:, 2]
        delta = s - z
        norm = np.sqrt(np.array([d.dot(d) for d in delta]))
        u = delta / np.sqrt(norm)[:, None]
        along = np.array([ui.dot(a) - ui.dot(b) for ui, a, b in zip(u, z1, z2, strict=True)])
        q = s + u * self.gammas * along[:, None]
        moved = q - z
        distance = np.sqrt(np.array([m.dot(m) for m in moved]))
        metropolis = np.log(distance) - np.log(norm)
        return q, 0.5 * (ndim - 1.0) * metropolis


def _shuffled_3() -> np.ndarray:
    """``order`` after shuffle's swaps (2, j2) then (1, j1) of ``[0, 1, 2]``, by (j2, j1)."""
    table = np.empty((3, 2, 3), dtype=np.intp)
    for j2 in range(3):
        for j1 in range(2):
            order = [0, 1, 2]
            order[2], order[j2] = order[j2], order[2]
            order[1], order[j1] = order[j1], order[1]
            table[j2, j1] = order
    return table


SHUFFLED_3 = _shuffled_3()


def gen_mask(value: int) -> int:
    """Smallest ``2^k - 1 >= value`` (numpy's ``gen_mask``)."""
    value = int(value)
    for shift in (1, 2, 4, 8, 16, 32):
        value |= value >> shift
    return value


def bounded_draws(random: np.random.RandomState, requests: list[tuple[int, int]]) -> list[int]:
    """Values of successive masked-rejection draws, as ``RandomState`` makes them.

    ``RandomState.randint(n)`` (``max = n - 1``) and the ``random_interval(max)`` of
    ``shuffle`` each draw 32-bit words until ``word & mask <= max`` (no word when
    ``max == 0``). Words are taken from the bit generator in blocks no larger than
    the number of draws still to make, so exactly the words the individual calls
    would consume are consumed.

    Parameters
    ----------
    random : numpy.random.RandomState
        Backed by MT19937 (32-bit words).
    requests : list of (max, mask)
    """
    bit_generator = random._bit_generator
    remaining = len(requests) - requests.count((0, 0))
    words: list[int] = []
    pos = 0
    out = []
    for top, mask in requests:
        if top == 0:
            out.append(0)
            continue
        while True:
            if pos == len(words):
                words = bit_generator.random_raw(remaining).tolist()
                pos = 0
            value = words[pos] & mask
            pos += 1
            if value <= top:
                break
        out.append(value)
        remaining -= 1
    return out


@functools.lru_cache(maxsize=8)
def nondiagonal_pairs(n: int) -> np.ndarray:
    """Index pairs (i, j), i != j, in emcee's order (``emcee.moves.de._get_nondiagonal_pairs``)."""
    rows, cols = np.tril_indices(n, -1)
    return np.column_stack([np.concatenate([rows, cols]), np.concatenate([cols, rows])])


def make_moves(name: str):
    """Return the emcee moves: the stretch move (None), or differential evolution with snooker."""
    if name == "stretch":
        return None
    # emcee documentation's mixture for correlated, non-Gaussian targets.
    return [(DEMove(), 0.8), (DESnookerMove(), 0.2)]


class Ensemble:
    """One ensemble's walkers, emcee moves and random stream.

    Mirrors the state an ``emcee.EnsembleSampler`` keeps: its moves and normalised
    weights, its ``numpy.random.RandomState`` and the current coordinates and
    log-probabilities (views into arrays shared by all ensembles, so a step is
    stored with one copy).
    """

    def __init__(
        self, moves: Any, random: np.random.RandomState, coords: np.ndarray, log_prob: np.ndarray
    ) -> None:
        if moves is None:
            moves = [(emcee.moves.StretchMove(), 1.0)]
        self.moves, weights = zip(*moves, strict=True)
        for move in self.moves:
            if not isinstance(move, emcee.moves.RedBlueMove):
                raise TypeError(f"the lockstep driver runs emcee red-blue moves, not {move!r}")
        # As EnsembleSampler.__init__: weights as a float array summing to one.
        self.weights = np.atleast_1d(weights).astype(float)
        self.weights /= np.sum(self.weights)
        # RandomState.choice(moves, p=weights) draws one uniform and searches this cdf.
        self.cdf = self.weights.cumsum()
        self.cdf /= self.cdf[-1]
        self.random = random
        self.coords = coords
        self.log_prob = log_prob
        self.all_inds = np.arange(self.coords.shape[0])

    def choose_move(self) -> Any:
        """``self._random.choice(self._moves, p=self._weights)`` of emcee's sample loop."""
        u = self.random.random_sample()
        return self.moves[int(self.cdf.searchsorted(u, side="right"))]


def _check_proposals(q: np.ndarray) -> None:
    # emcee's compute_log_prob refuses non-finite coordinates.
    if not np.all(np.isfinite(q)):
        if np.any(np.isinf(q)):
            raise ValueError("At least one parameter value was infinite")
        raise ValueError("At least one parameter value was NaN")


def evaluate(log_posterior: Callable[[np.ndarray], np.ndarray], q: np.ndarray) -> np.ndarray:
    """``log_posterior(q)`` with the checks of emcee's ``compute_log_prob``.

    Parameters
    ----------
    q : ndarray, shape (walkers, ndim)

    Returns
    -------
    ndarray, shape (walkers,)

    Raises
    ------
    ValueError
        A non-finite coordinate, a NaN log-probability, or the wrong number of values.
    """
    _check_proposals(q)
    values = np.asarray(log_posterior(q), dtype=float).reshape(-1)
    if values.shape[0] != q.shape[0]:
        raise ValueError(
            f"log_posterior returned {values.shape[0]} values for {q.shape[0]} walkers"
        )
    if np.any(np.isnan(values)):
        raise ValueError("Probability function returned NaN")
    return values


def lockstep_step(
    ensembles: list[Ensemble],
    log_posterior: Callable[[np.ndarray], np.ndarray],
    accepted: np.ndarray,
) -> None:
    """Advance every ensemble by one emcee step, one log-posterior call per sub-step.

    Per ensemble the random stream is consumed as in emcee 3.1's
    ``EnsembleSampler.sample`` / ``RedBlueMove.propose``: the move choice, the
    shuffle of the split labels, then per sub-ensemble the proposal and one uniform
    per walker for the Metropolis test ``factor + lp_new - lp_old > log(u)``.
    ``accepted`` (ensembles, walkers) receives this step's acceptances.
    """
    accepted[:] = False
    plans = []
    for e in ensembles:
        move = e.choose_move()
        move.setup(e.coords)
        inds = e.all_inds % move.nsplits
        if move.randomize_split:
            e.random.shuffle(inds)
        masks = [inds == j for j in range(move.nsplits)]
        # The sub-ensembles as emcee forms them; after each sub-step only the one
        # just updated changes, so only it is gathered again.
        sets = [e.coords[mask] for mask in masks]
        plans.append((e, move, masks, sets))
    for split in range(max(move.nsplits for _, move, _, _ in plans)):
        active = []
        for k, (e, move, masks, sets) in enumerate(plans):
            if split >= move.nsplits:
                continue
            q, factors = move.get_proposal(sets[split], sets[:split] + sets[split + 1 :], e.random)
            active.append((k, e, masks, sets, q, factors))
        proposals = np.concatenate([a[4] for a in active]) if len(active) > 1 else active[0][4]
        new_log_prob = evaluate(log_posterior, proposals)
        start = 0
        for k, e, masks, sets, q, factors in active:
            stop = start + q.shape[0]
            lp = new_log_prob[start:stop]
            start = stop
            subset = masks[split]
            lnpdiff = factors + lp - e.log_prob[subset]
            accept = lnpdiff > np.log(e.random.rand(q.shape[0]))
            if accept.any():
                walkers = e.all_inds[subset][accept]
                accepted[k, walkers] = True
                e.coords[walkers] = q[accept]
                e.log_prob[walkers] = lp[accept]
                sets[split] = e.coords[subset]
