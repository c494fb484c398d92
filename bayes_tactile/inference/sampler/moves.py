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

Self-contained: the moves (:class:`RedBlueMove`, :class:`StretchMove`,
:class:`DEMove`, :class:`DESnookerMove`) and :func:`walkers_independent` are emcee
3.1.6's (``emcee/moves/red_blue.py``, ``stretch.py``, ``de.py``, ``de_snooker.py``,
``emcee/ensemble.py``; MIT licence, D. Foreman-Mackey and contributors) with the same
defaults and arithmetic, written here so that a run does not import emcee: its
``__init__`` imports ``emcee.moves.kde`` and with it ``scipy.stats`` (half a
second of a run's start-up). tests/test_speed_equivalence.py compares each with
emcee's own.

Speed: the random draws are made ensemble by ensemble (each its own stream, in
emcee's order), the arithmetic of the ensembles that chose the same move in one
call per sub-step (``propose_batch``; the step is
:func:`bayes_tactile.inference.sampler.lockstep.lockstep_step`), element by element as
emcee computes it, so the chains stay emcee's bit for bit. What a step costs outside
the log-posterior, and why it cannot reach 100 us this way: benchmarks/RESULTS.md,
section a2.
"""

from __future__ import annotations

import functools
import importlib.metadata
from collections.abc import Callable
from typing import Any

import numpy as np

__all__ = [
    "EMCEE_VERSION",
    "check_emcee_version",
    "RedBlueMove",
    "StretchMove",
    "DEMove",
    "DESnookerMove",
    "SHUFFLED_3",
    "gen_mask",
    "bounded_draws",
    "bounded_draws_array",
    "RequestPlan",
    "draw_planned",
    "snooker_plan",
    "nondiagonal_pairs",
    "walkers_independent",
    "rowwise_dot",
    "make_moves",
    "Ensemble",
    "evaluate",
]

#: The emcee release whose internals this module reproduces (requirements.lock).
EMCEE_VERSION = "3.1.6"


def check_emcee_version(version: str | None = None) -> None:
    """Refuse an emcee other than :data:`EMCEE_VERSION`.

    Parameters
    ----------
    version : str, optional
        The version to check (default: the installed distribution's, from its
        metadata: importing emcee would import ``scipy.stats``).

    Raises
    ------
    RuntimeError
        Another version: its sample loop or moves may consume the random stream
        differently, so the chains would silently stop being emcee's.
    """
    if version is None:
        try:
            version = importlib.metadata.version("emcee")
        except importlib.metadata.PackageNotFoundError:
            version = "(none)"
    if version != EMCEE_VERSION:
        raise RuntimeError(
            f"emcee {version} is installed; bayes_tactile's lockstep sampler reproduces the "
            f"internals of emcee {EMCEE_VERSION} only (its chains would no longer be emcee's): "
            f"install emcee=={EMCEE_VERSION} (requirements.lock)"
        )


class RedBlueMove:
    """emcee 3.1.6's ``RedBlueMove``: the parameters the lockstep step reads.

    emcee's ``propose`` (split, shuffle, proposals, Metropolis test) is
    :func:`bayes_tactile.inference.sampler.lockstep.lockstep_step`; a subclass gives
    :meth:`get_proposal` and, where it needs one, :meth:`setup`.

    Parameters
    ----------
    nsplits : int
        Number of sub-ensembles (emcee's default 2).
    randomize_split : bool
        Shuffle the walkers between sub-ensembles every step (emcee's default True).
    live_dangerously : bool
        Kept for emcee's signature; the driver refuses fewer than ``2 ndim`` walkers.
    """

    def __init__(
        self, nsplits: int = 2, randomize_split: bool = True, live_dangerously: bool = False
    ) -> None:
        self.nsplits = int(nsplits)
        self.live_dangerously = live_dangerously
        self.randomize_split = randomize_split

    def setup(self, coords: np.ndarray) -> None:
        """Per-step setup from the current coordinates (walkers, ndim); none here."""

    def get_proposal(
        self, s: np.ndarray, c: list[np.ndarray], random: np.random.RandomState
    ) -> tuple[np.ndarray, np.ndarray]:
        """Proposals (ns, ndim) and log proposal factors (ns,) for the walkers ``s``."""
        raise NotImplementedError("The proposal must be implemented by subclasses")


class StretchMove(RedBlueMove):
    """emcee 3.1.6's ``StretchMove`` (Goodman & Weare 2010), its draws and arithmetic.

    Parameters
    ----------
    a : float
        The stretch scale (emcee's default 2.0).
    **kwargs
        :class:`RedBlueMove`'s.
    """

    def __init__(self, a: float = 2.0, **kwargs: Any) -> None:
        self.a = a
        super().__init__(**kwargs)

    def get_proposal(self, s, c, random):
        """Stretch by ``z``, ``g(z) ~ 1/sqrt(z)`` on ``[1/a, a]``, towards one other walker."""
        c = np.concatenate(c, axis=0)
        Ns, Nc = len(s), len(c)
        ndim = s.shape[1]
        zz = ((self.a - 1.0) * random.rand(Ns) + 1) ** 2.0 / self.a
        factors = (ndim - 1.0) * np.log(zz)
        rint = random.randint(Nc, size=(Ns,))
        return c[rint] - (c[rint] - s) * zz[:, None], factors


class DEMove(RedBlueMove):
    """emcee's ``DEMove`` with the same draws and arithmetic, less overhead per call.

    emcee 3.1.6's defaults: ``sigma = 1e-5``, ``gamma0 = 2.38 / sqrt(2 ndim)`` (set by
    :meth:`setup` when not given).

    ``random.choice(n, size, replace=True)`` is ``random.randint(0, n, size)`` in
    ``RandomState`` (the same stream), and ``np.diff(c[pairs], axis=1)`` is
    ``c[pairs[:, 1]] - c[pairs[:, 0]]``; the proposal is emcee's bit for bit
    (tests/test_speed_equivalence.py).
    """

    def __init__(self, sigma: float = 1.0e-5, gamma0: float | None = None, **kwargs: Any) -> None:
        self.sigma = sigma
        self.gamma0 = gamma0
        super().__init__(**kwargs)

    def setup(self, coords):
        """``g0 = gamma0``, or emcee's ``2.38 / sqrt(2 ndim)`` (Nelson et al. 2013)."""
        self.g0 = self.gamma0
        if self.g0 is None:
            self.g0 = 2.38 / np.sqrt(2 * coords.shape[1])

    def get_proposal(self, s, c, random):
        """Proposal for the walkers ``s`` from the complementary sets ``c`` (emcee's)."""
        c = c[0] if len(c) == 1 else np.concatenate(c, axis=0)
        ns = s.shape[0]
        pairs = nondiagonal_pairs(c.shape[0])
        pairs = pairs[random.randint(0, pairs.shape[0], size=ns)]
        diffs = c[pairs[:, 1]] - c[pairs[:, 0]]
        gamma = self.g0 * (1 + self.sigma * random.randn(ns, 1))
        return s + gamma * diffs, np.zeros(ns, dtype=np.float64)

    def propose_batch(
        self, s: np.ndarray, c: np.ndarray, randoms: list[np.random.RandomState]
    ) -> tuple[np.ndarray, np.ndarray]:
        """:meth:`get_proposal` of G ensembles at once, each with its own stream.

        Parameters
        ----------
        s : ndarray, shape (G, ns, ndim)
            The walkers to move.
        c : ndarray, shape (G, nc, ndim)
            Their complementary sets, concatenated as emcee concatenates them.
        randoms : list of G RandomState

        Returns
        -------
        q : ndarray, shape (G, ns, ndim)
        factors : ndarray, shape (G, ns), zeros
        """
        G, ns, _ = s.shape
        pairs = nondiagonal_pairs(c.shape[1])
        picks = pairs[np.array([r.randint(0, pairs.shape[0], size=ns) for r in randoms])]
        gauss = np.array([r.randn(ns, 1) for r in randoms])  # (G, ns, 1)
        rows = np.arange(G)[:, None]
        diffs = c[rows, picks[..., 1]] - c[rows, picks[..., 0]]
        gamma = self.g0 * (1 + self.sigma * gauss)
        return s + gamma * diffs, np.zeros((G, ns), dtype=np.float64)


class DESnookerMove(RedBlueMove):
    """emcee's ``DESnookerMove`` with the same draws and arithmetic, vectorised where exact.

    emcee 3.1.6's defaults: ``gammas = 1.7`` (Ter Braak & Vrugt 2008), four
    sub-ensembles whatever ``nsplits`` is passed.

    Per walker emcee draws one ``randint`` per complementary set and shuffles the
    three picks; both are masked-rejection draws of 32-bit words from the
    ``RandomState``'s MT19937 (frozen by numpy's stream-compatibility policy), which
    :func:`bounded_draws_array` reproduces for all walkers at once and shuffling the
    pick indices orders them as emcee's shuffle orders the rows. emcee's per-walker
    1-D ``dot`` calls are one stacked ``matmul`` of ``(1, ndim) @ (ndim, 1)``
    vectors (:func:`rowwise_dot`), which numpy computes with the same BLAS ``dot``
    per row; the rest is done for all walkers, and of several ensembles
    (:meth:`propose_batch`), at once. The proposal equals emcee's bit for bit
    (tests/test_speed_equivalence.py).
    """

    def __init__(self, gammas: float = 1.7, **kwargs: Any) -> None:
        self.gammas = gammas
        kwargs["nsplits"] = 4
        super().__init__(**kwargs)

    def get_proposal(self, s, c, random):
        """Proposal for the walkers ``s`` from the complementary sets ``c`` (emcee's)."""
        sizes = np.array([len(cj) for cj in c])
        if min(sizes) == 0:
            # Fewer than four walkers: emcee's own loop, which refuses (randint of an
            # empty set) unless there is no walker to move.
            return self._per_walker(s, c, random)
        q, factors = self.propose_batch(s[None], np.concatenate(c, axis=0)[None], sizes, [random])
        return q[0], factors[0]

    def _per_walker(self, s, c, random):
        # emcee 3.1.6's DESnookerMove.get_proposal, verbatim.
        Ns = len(s)
        Nc = list(map(len, c))
        ndim = s.shape[1]
        q = np.empty_like(s)
        metropolis = np.empty(Ns, dtype=np.float64)
        for i in range(Ns):
            w = np.array([c[j][random.randint(Nc[j])] for j in range(3)])
            random.shuffle(w)
            z, z1, z2 = w
            delta = s[i] - z
            norm = np.linalg.norm(delta)
            u = delta / np.sqrt(norm)
            q[i] = s[i] + u * self.gammas * (np.dot(u, z1) - np.dot(u, z2))
            metropolis[i] = np.log(np.linalg.norm(q[i] - z)) - np.log(norm)
        return q, 0.5 * (ndim - 1.0) * metropolis

    def propose_batch(
        self,
        s: np.ndarray,
        c: np.ndarray,
        sizes: np.ndarray,
        randoms: list[np.random.RandomState],
    ) -> tuple[np.ndarray, np.ndarray]:
        """:meth:`get_proposal` of G ensembles at once, each with its own stream.

        Parameters
        ----------
        s : ndarray, shape (G, ns, ndim)
            The walkers to move.
        c : ndarray, shape (G, nc, ndim)
            The three complementary sets of each ensemble, concatenated in order.
        sizes : ndarray of int, shape (3,)
            Their sizes (``sum(sizes) == nc``), all positive.
        randoms : list of G RandomState

        Returns
        -------
        q : ndarray, shape (G, ns, ndim)
        factors : ndarray, shape (G, ns)
        """
        G, ns, ndim = s.shape
        plan, offsets = snooker_plan(tuple(sizes.tolist()), ns)
        values = np.array([draw_planned(r, plan) for r in randoms])
        values = values.astype(np.intp).reshape(G * ns, 5)
        # Slot k of walker i holds the pick from set orders[i, k]: its index into c.
        orders = SHUFFLED_3[values[:, 3], values[:, 4]]
        draws = (values[:, :3] + offsets).ravel()[orders + 3 * np.arange(G * ns)[:, None]]
        nc = c.shape[1]
        rows = (np.arange(G) * nc).repeat(ns)[:, None]
        picks = c.reshape(G * nc, ndim)[draws + rows]  # (G * ns, 3, ndim)
        s = s.reshape(G * ns, ndim)
        z, z1, z2 = picks[:, 0], picks[:, 1], picks[:, 2]
        delta = s - z
        norm = np.sqrt(rowwise_dot(delta, delta))
        u = delta / np.sqrt(norm)[:, None]
        along = rowwise_dot(u, z1) - rowwise_dot(u, z2)
        q = s + u * self.gammas * along[:, None]
        moved = q - z
        distance = np.sqrt(rowwise_dot(moved, moved))
        metropolis = np.log(distance) - np.log(norm)
        return q.reshape(G, ns, ndim), (0.5 * (ndim - 1.0) * metropolis).reshape(G, ns)


@functools.lru_cache(maxsize=16)
def snooker_plan(sizes: tuple[int, ...], ns: int) -> tuple[RequestPlan, np.ndarray]:
    """The snooker draws of ``ns`` walkers as a :class:`RequestPlan`, and the sets' offsets.

    Per walker: ``randint(n_j)`` for the three sets, then shuffle's
    ``random_interval(2)`` and ``random_interval(1)``, i.e. (max, mask) =
    ``(n_j - 1, gen_mask(n_j - 1))``, ``(2, 3)``, ``(1, 1)``.
    """
    per_walker = [(n - 1, gen_mask(n - 1)) for n in sizes] + [(2, 3), (1, 1)]
    tops, masks = np.tile(np.array(per_walker, dtype=np.uint64), (ns, 1)).T
    offsets = np.concatenate([[0], np.cumsum(sizes[:-1])]).astype(np.intp)
    offsets.flags.writeable = False  # shared by every call with these sizes
    return RequestPlan(np.ascontiguousarray(tops), np.ascontiguousarray(masks)), offsets


def rowwise_dot(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    """``[a[i].dot(b[i]) for i]`` bit for bit, in one call.

    A stack of ``(1, ndim) @ (ndim, 1)`` products: numpy's matmul loop calls the BLAS
    ``dot`` that ``ndarray.dot`` calls for each pair of 1-D vectors, so the rounding
    is the same; an ``einsum`` or ``(a * b).sum(1)`` sums in another order and
    differs in the last bit for most rows (tests/test_speed_equivalence.py).

    Parameters
    ----------
    a, b : ndarray, shape (n, ndim)

    Returns
    -------
    ndarray, shape (n,)
    """
    return np.matmul(a[:, None, :], b[:, :, None])[:, 0, 0]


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
    ``max == 0``). :func:`bounded_draws_array` with the requests as a list of pairs.

    Parameters
    ----------
    random : numpy.random.RandomState
        Backed by MT19937 (32-bit words).
    requests : list of (max, mask)
    """
    if not requests:
        return []
    tops, masks = np.array(requests, dtype=np.uint64).T
    return bounded_draws_array(random, tops, masks).tolist()


def bounded_draws_array(
    random: np.random.RandomState, tops: np.ndarray, masks: np.ndarray
) -> np.ndarray:
    """:func:`bounded_draws` for requests given as arrays, vectorised over the requests.

    Only a request with ``0 < max < mask`` can reject a word; the others take the
    next word as it comes. So the stream is walked only at the requests that can
    reject (in Python: a handful per call, e.g. shuffle's ``random_interval(2)`` of
    the snooker move, which rejects 1 word in 4), counting the words they reject;
    the ``i``-th request that draws takes word ``i`` plus the rejections up to and
    including its own. Words are drawn only as far as the requests so far need them
    plus one for each request still to come, so none is drawn that the one-by-one
    calls would not consume: the bit generator ends in the state the individual
    calls leave (tests/test_speed_equivalence.py).

    Parameters
    ----------
    random : numpy.random.RandomState
        Backed by MT19937 (32-bit words).
    tops, masks : ndarray of uint64, shape (n,)
        Each request's ``max`` and ``mask`` (numpy's ``gen_mask(max)``).

    Returns
    -------
    ndarray of uint64, shape (n,)
    """
    return draw_planned(random, RequestPlan(tops, masks))


class RequestPlan:
    """What :func:`draw_planned` needs of a list of (max, mask) requests, computed once.

    Attributes: ``n`` requests, the indices of those that draw (``max > 0``), their
    masks, and ``rejecting``: (rank among the drawing ones, max, mask) of each that
    can reject a word (``max < mask``), as Python ints for the walk.
    """

    def __init__(self, tops: np.ndarray, masks: np.ndarray) -> None:
        self.n = tops.shape[0]
        self.drawing = np.flatnonzero(tops)  # max == 0 draws no word and returns 0
        top, self.mask = tops[self.drawing], masks[self.drawing]
        rank = np.flatnonzero(top < self.mask)
        self.rejecting = list(
            zip(rank.tolist(), top[rank].tolist(), self.mask[rank].tolist(), strict=True)
        )
        self.positions = np.arange(self.drawing.size)


def draw_planned(random: np.random.RandomState, plan: RequestPlan) -> np.ndarray:
    """The values of :func:`bounded_draws_array` for a :class:`RequestPlan`."""
    m = plan.drawing.size
    out = np.zeros(plan.n, dtype=np.uint64)
    if not m:
        return out
    bit_generator = random._bit_generator
    words = bit_generator.random_raw(m)
    if not plan.rejecting:
        out[plan.drawing] = words & plan.mask
        return out
    pieces, stream = [words], words.tolist()
    rejected = []
    extra = 0
    for i, top, mask in plan.rejecting:
        start = extra
        while True:
            if i + extra >= len(stream):
                # The words up to this one are needed, and one more for each
                # request after it: never a word too many.
                more = bit_generator.random_raw(m + extra - len(stream))
                pieces.append(more)
                stream += more.tolist()
            if stream[i + extra] & mask <= top:
                break
            extra += 1
        if extra > start:
            rejected.append((i, extra - start))
    if not rejected:
        out[plan.drawing] = words & plan.mask
        return out
    if len(stream) < m + extra:
        pieces.append(bit_generator.random_raw(m + extra - len(stream)))
    shift = np.zeros(m, dtype=np.intp)
    for i, count in rejected:
        shift[i] = count
    words = np.concatenate(pieces) if len(pieces) > 1 else words
    out[plan.drawing] = words[plan.positions + np.cumsum(shift)] & plan.mask
    return out


@functools.lru_cache(maxsize=8)
def nondiagonal_pairs(n: int) -> np.ndarray:
    """Index pairs (i, j), i != j, in emcee's order (``emcee.moves.de._get_nondiagonal_pairs``)."""
    rows, cols = np.tril_indices(n, -1)
    return np.column_stack([np.concatenate([rows, cols]), np.concatenate([cols, rows])])


def walkers_independent(coords: np.ndarray) -> bool:
    """Whether a start is usable: emcee 3.1.6's ``emcee.ensemble.walkers_independent``.

    False for a non-finite coordinate or a parameter with the same value in every
    walker; otherwise whether the condition number of the centred walkers, each
    column scaled by its largest magnitude and then to unit norm, is at most 1e8.

    Parameters
    ----------
    coords : ndarray, shape (walkers, ndim)
    """
    if not np.all(np.isfinite(coords)):
        return False
    C = coords - np.mean(coords, axis=0)[None, :]
    C_colmax = np.amax(np.abs(C), axis=0)
    if np.any(C_colmax == 0):
        return False
    C /= C_colmax
    C_colsum = np.sqrt(np.sum(C**2, axis=0))
    C /= C_colsum
    return bool(np.linalg.cond(C.astype(float)) <= 1e8)


def make_moves(name: str):
    """Return the moves: the stretch move (None), or differential evolution with snooker.

    ``"adaptive"`` starts with differential evolution and snooker too; its second
    phase is :class:`bayes_tactile.inference.sampler.lockstep.SecondPhase`.
    """
    if name == "stretch":
        return None
    if name not in ("de-snooker", "adaptive"):
        raise ValueError(f"unknown moves {name!r}")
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
        self.random = random
        self.coords = coords
        self.log_prob = log_prob
        self.all_inds = np.arange(self.coords.shape[0])
        self.set_moves(moves)

    def set_moves(self, moves: Any) -> None:
        """Use these (move, weight) pairs from the next step on (None: the stretch move)."""
        if moves is None:
            moves = [(StretchMove(), 1.0)]
        self.moves, weights = zip(*moves, strict=True)
        for move in self.moves:
            if not isinstance(move, RedBlueMove):
                raise TypeError(
                    f"the lockstep driver runs the red-blue moves of {__name__}, not {move!r}"
                )
        # As EnsembleSampler.__init__: weights as a float array summing to one.
        self.weights = np.atleast_1d(weights).astype(float)
        self.weights /= np.sum(self.weights)
        # RandomState.choice(moves, p=weights) draws one uniform and searches this cdf.
        self.cdf = self.weights.cumsum()
        self.cdf /= self.cdf[-1]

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
