"""The K ensembles of one run in lockstep: chain storage, convergence checks, the loop.

:func:`bayes_tactile.inference.sampler.driver.run_ensembles` starts a
:class:`Lockstep` (from the MAP or a checkpoint) and runs it with
:func:`sample_pipelined`, block by block, a convergence decision after each
(:class:`~bayes_tactile.inference.sampler.schedule.CheckSchedule`) and a checkpoint at
the end of each chunk.

Speed: the K ensembles advance in lockstep, and the proposals of all K are sent to
the vectorised log-posterior in one call per half-step (one call of ``K W / 2``
walkers instead of K calls of ``W / 2``). Each ensemble keeps its own emcee move
objects and its own random stream, consumed in exactly the order of emcee's
``EnsembleSampler.sample`` and ``RedBlueMove.propose`` (move choice, split
shuffle, proposal, one uniform per walker for the acceptance), so every chain is
the one emcee itself would produce, bit for bit
(tests/test_speed_equivalence.py; :mod:`bayes_tactile.inference.sampler.moves`,
which refuses an emcee other than 3.1.6). Within a step (:func:`lockstep_step`)
the draws are made ensemble by ensemble, and the ensembles that chose the same
move share one proposal and one Metropolis computation per sub-step
(:class:`MoveGroup`). The chains live in preallocated storage that
doubles when full (not a concatenation per chunk), and tau is estimated for all
ensembles in one batched transform
(:func:`~bayes_tactile.inference.autocorr.integrated_time_ensembles_and_pooled`).
"""

from __future__ import annotations

import concurrent.futures
import dataclasses
import functools
from collections.abc import Callable
from pathlib import Path
from typing import Any

import numpy as np

from bayes_tactile.inference.autocorr import integrated_time_ensembles_and_pooled
from bayes_tactile.inference.sampler import adapt
from bayes_tactile.inference.sampler import checkpoint as checkpoint_module
from bayes_tactile.inference.sampler.checkpoint import EnsembleChain
from bayes_tactile.inference.sampler.moves import (
    DEMove,
    DESnookerMove,
    Ensemble,
    evaluate,
    make_moves,
)
from bayes_tactile.inference.sampler.schedule import CheckSchedule, kept_ess
from bayes_tactile.inference.sampler.settings import SamplerSettings

__all__ = [
    "ChainStore",
    "Lockstep",
    "sample_pipelined",
    "set_overlap",
    "overlaps",
    "lockstep_step",
    "MoveGroup",
    "SecondPhase",
]


class ChainStore:
    """Chains of K ensembles in one preallocated array, doubled when full.

    ``chain[k, :steps]`` is ensemble k's chain, shape (steps, walkers, ndim);
    appending a step is a copy into place, never a concatenation of the whole chain.
    """

    def __init__(self, K: int, W: int, ndim: int, capacity: int) -> None:
        capacity = max(int(capacity), 1)
        self.chain = np.empty((K, capacity, W, ndim))
        self.log_prob = np.empty((K, capacity, W))
        self.accepted = np.zeros((K, W))
        self.steps = 0

    def reserve(self, steps: int, limit: int) -> None:
        """Make room for ``steps`` steps (doubling, capped at ``limit``)."""
        capacity = self.chain.shape[1]
        if steps <= capacity:
            return
        new = min(max(steps, 2 * capacity), max(limit, steps))
        K, _, W, ndim = self.chain.shape
        chain = np.empty((K, new, W, ndim))
        log_prob = np.empty((K, new, W))
        chain[:, : self.steps] = self.chain[:, : self.steps]
        log_prob[:, : self.steps] = self.log_prob[:, : self.steps]
        self.chain, self.log_prob = chain, log_prob

    def ensemble_chains(self, states: list[Any]) -> list[EnsembleChain]:
        """Return views of the stored steps, one EnsembleChain per ensemble."""
        n = self.steps
        return [
            EnsembleChain(self.chain[k, :n], self.log_prob[k, :n], self.accepted[k].copy(), state)
            for k, state in enumerate(states)
        ]


def _tau_all(store: ChainStore, n: int, origin: int = 0) -> tuple[np.ndarray, np.ndarray]:
    """Tau of every ensemble (K, ndim) and of all walkers pooled (ndim,), steps origin to n."""
    return integrated_time_ensembles_and_pooled(store.chain[:, origin:n])


@dataclasses.dataclass
class Lockstep:
    """The K ensembles of one run in lockstep, their chains and their convergence checks.

    ``coords`` (K, W, ndim) and ``log_prob`` (K, W) are the current walkers, shared
    with the ensembles' views; ``tau_history`` holds every tau estimate made so far.
    ``origin`` is the first step of the chain the convergence checks judge: 0, or
    ``adapt_steps`` with the adaptive moves, whose first phase is burn-in
    (:mod:`bayes_tactile.inference.sampler.adapt`).
    """

    log_posterior: Callable[[np.ndarray], np.ndarray]
    settings: SamplerSettings
    names: tuple[str, ...]
    store: ChainStore
    coords: np.ndarray
    log_prob: np.ndarray
    ensembles: list[Ensemble]
    checkpoint: Path | None
    fingerprint: str
    schedule: CheckSchedule = dataclasses.field(init=False)
    tau_history: list[tuple[int, np.ndarray]] = dataclasses.field(default_factory=list)

    def __post_init__(self) -> None:
        settings = self.settings
        self.origin = settings.adapt_at
        self.second: SecondPhase | None = None
        self.schedule = CheckSchedule(settings, self.origin)
        self.step_accepted = np.zeros(self.log_prob.shape, dtype=bool)

    def step(self) -> None:
        """Advance every ensemble by one step: phase 1's moves, or phase 2's from ``origin``.

        Phase 2's proposals are fitted when it begins, from the stored chain alone, so
        a resumed run (whose stored chain is the same) refits them bit for bit.
        """
        i = self.store.steps
        if not self.origin or i < self.origin:
            lockstep_step(
                self.ensembles, self.log_posterior, self.step_accepted, self.coords, self.log_prob
            )
            return
        if self.second is None:
            self.second = SecondPhase(adapt.fit_proposals(self.store.chain[:, :i], self.origin))
        self.second.step(i - self.origin, self)

    def current(self) -> list[EnsembleChain]:
        """The chains so far with the ensembles' random states, one per ensemble."""
        return self.store.ensemble_chains([e.random.get_state() for e in self.ensembles])

    def sample_block(self) -> int:
        """Advance ``check_every`` steps (fewer at the step cap); return how many."""
        store, settings = self.store, self.settings
        steps = min(settings.check_every, settings.max_steps - store.steps)
        store.reserve(store.steps + steps, settings.max_steps)
        for _ in range(steps):
            self.step()
            i = store.steps
            store.chain[:, i] = self.coords
            store.log_prob[:, i] = self.log_prob
            store.accepted += self.step_accepted
            store.steps = i + 1
        return steps

    def save(self) -> tuple[Any, ...]:
        """What :meth:`restore` needs to undo the next block."""
        states = [e.random.get_state() for e in self.ensembles]
        store = self.store
        return self.coords.copy(), self.log_prob.copy(), states, store.accepted.copy(), store.steps

    def restore(self, saved: tuple[Any, ...]) -> None:
        """Roll back to :meth:`save`'s walkers, random states and acceptance counts."""
        store = self.store
        self.coords[:], self.log_prob[:], states, store.accepted[:], store.steps = saved
        for e, state in zip(self.ensembles, states, strict=True):
            e.random.set_state(state)
        if self.second is not None and store.steps < self.origin:
            for e in self.ensembles:
                e.set_moves(make_moves(self.settings.moves))
            self.second = None
        elif self.second is not None and self.second.proposals is not None:
            self.second.proposals.forget()

    def replay_checks(self, resumed_from: int) -> bool:
        """Make the convergence checks of the steps already done; True if one converged.

        A resumed run thus makes exactly the decisions an uninterrupted one would.
        Blocks end at multiples of check_every and at the step cap (the last block may
        be shorter), where the uninterrupted run also checks (:meth:`decide`).
        """
        every, cap = self.settings.check_every, self.settings.max_steps
        block_ends = list(range(every, resumed_from + 1, every))
        if resumed_from >= cap and block_ends[-1:] != [resumed_from]:
            block_ends.append(resumed_from)
        for n in block_ends:
            if self.schedule.due(n) or n >= cap:
                tau, pooled = _tau_all(self.store, n, self.origin)
                self.tau_history.append((n, tau))
                if self.schedule.update(n, tau, pooled, self._ess(n, tau)):
                    return True
        return False

    def _ess(self, n: int, tau: np.ndarray) -> Callable[[], float]:
        """The smallest ESS of the draws kept at step n, computed when called."""
        return lambda: kept_ess(self.store.chain, n, tau, self.origin)

    def decide(
        self, n: int, snapshot: list[EnsembleChain], writer: concurrent.futures.Executor
    ) -> tuple[bool, np.ndarray | None, bool, concurrent.futures.Future | None]:
        """Make the decisions after step n: tau (when due), convergence; queue the checkpoint.

        Returns (converged, tau or None when not estimated, at a chunk's end, the write).
        """
        settings = self.settings
        tau_n = None
        converged = False
        if self.schedule.due(n) or n >= settings.max_steps:
            # One core samples meanwhile; the transform (single-threaded) takes the other.
            tau_n, pooled_n = _tau_all(self.store, n, self.origin)
            converged = self.schedule.update(n, tau_n, pooled_n, self._ess(n, tau_n))
        at_chunk = n % settings.chunk == 0 or n >= settings.max_steps or converged
        write = None
        if self.checkpoint is not None and at_chunk:
            # Looked up on the module at each call: the checkpoint benchmark times the
            # writer by replacing it (benchmarks/run.py, section c).
            write = writer.submit(
                checkpoint_module.write_checkpoint,
                self.checkpoint,
                snapshot,
                self.fingerprint,
                settings.walkers,
                len(self.names),
                self.names,
            )
        return converged, tau_n, at_chunk, write


class SecondPhase:
    """Phase 2 of the adaptive moves (:mod:`bayes_tactile.inference.sampler.adapt`).

    ``proposals``: each ensemble's independence proposal, or None (a fit failed: a
    differential-evolution step wherever the cycle has an independence step).
    """

    def __init__(self, proposals: adapt.Proposals | None) -> None:
        self.proposals = proposals
        self.moves = {"de": [(DEMove(), 1.0)], "snooker": [(DESnookerMove(), 1.0)]}

    def step(self, step: int, lockstep: Lockstep) -> None:
        """Make phase 2's step number ``step`` (from 0) of every ensemble."""
        kind = adapt.cycle_move(step)
        ensembles = lockstep.ensembles
        if kind == "t" and self.proposals is not None:
            self.proposals.step(
                [e.random for e in ensembles],
                lockstep.log_posterior,
                lockstep.step_accepted,
                lockstep.coords,
                lockstep.log_prob,
            )
            return
        if self.proposals is not None:
            self.proposals.forget()
        moves = self.moves["snooker" if kind == "snooker" else "de"]
        for e in ensembles:
            e.set_moves(moves)
        lockstep_step(
            ensembles,
            lockstep.log_posterior,
            lockstep.step_accepted,
            lockstep.coords,
            lockstep.log_prob,
        )


#: Whether :func:`sample_pipelined` samples the next block while the decisions of the
#: last are made (:func:`set_overlap`).
_overlap = True


def set_overlap(enabled: bool) -> None:
    """Set whether this process's runs overlap sampling with their decisions (default True).

    The overlap puts a run's tau and ESS estimates on a spare core while the next block
    is sampled; the block is rolled back when the decision ends the run. A process that
    has no spare core (a campaign's worker when there are as many workers as cores)
    gains nothing from it and does that block's work for nothing: about 100 steps, 5-8%
    of a short run's CPU. The chains and every decision are the same either way.
    """
    global _overlap
    _overlap = bool(enabled)


def overlaps() -> bool:
    """Whether this process's runs overlap sampling with their decisions (:func:`set_overlap`)."""
    return _overlap


def sample_pipelined(lockstep: Lockstep, stop_after_chunks: int | None, progress_bar: Any) -> bool:
    """Sample block after block until a decision ends the run; True if converged.

    Pipelined by one block (unless :func:`set_overlap` turned it off): the decisions of
    block b (tau, convergence) are made in a thread while block b + 1 is sampled, and
    the checkpoint of block b is written by a second thread, in order, without holding
    up either. The decisions are the ones a sequential loop makes, in the same order;
    when block b ends the run, block b + 1 is rolled back (walkers, log-probabilities,
    random states, acceptance counts), so the result is exactly the sequential one. The
    last checkpoint is on disk before this returns; a failed write raises here at the
    next decision at the latest.
    """
    max_steps = lockstep.settings.max_steps
    decisions = _Decisions(lockstep, stop_after_chunks, progress_bar)
    pending = None
    with (
        concurrent.futures.ThreadPoolExecutor(1, thread_name_prefix="bayes-tactile") as pool,
        concurrent.futures.ThreadPoolExecutor(1, thread_name_prefix="bayes-tactile-io") as writer,
    ):
        while True:
            sampled = lockstep.store.steps < max_steps
            if pending is not None and not _overlap:
                if decisions.stop(pending):
                    break
                pending = None
            if sampled:
                saved = lockstep.save() if pending is not None else None
                steps = lockstep.sample_block()
                block = (lockstep.store.steps, steps, lockstep.current())
            if pending is not None and decisions.stop(pending):
                if sampled:
                    lockstep.restore(saved)
                break
            if not sampled:
                break
            n, steps, snapshot = block
            pending = (n, steps, pool.submit(lockstep.decide, n, snapshot, writer))
        decisions.finish()
    return decisions.converged


class _Decisions:
    """What :func:`sample_pipelined` does with each block's decisions, in block order."""

    def __init__(self, lockstep: Lockstep, stop_after_chunks: int | None, bar: Any) -> None:
        self.lockstep, self.stop_after_chunks, self.bar = lockstep, stop_after_chunks, bar
        self.chunks_done = 0
        self.converged = False
        self.writes: list[concurrent.futures.Future] = []

    def stop(self, pending: tuple[int, int, concurrent.futures.Future]) -> bool:
        """Take a block's decisions (waiting for them); True if the run ends there."""
        n_done, steps_done, future = pending
        self.converged, tau_n, at_chunk, write = future.result()
        for done in [w for w in self.writes if w.done()]:
            done.result()  # raises if that checkpoint could not be written
            self.writes.remove(done)
        if write is not None:
            self.writes.append(write)
        if tau_n is not None:
            self.lockstep.tau_history.append((n_done, tau_n))
        if self.bar is not None:
            self.bar.update(steps_done * self.lockstep.settings.ensembles)
        if not at_chunk:
            return self.converged
        self.chunks_done += 1
        limit = self.stop_after_chunks
        return self.converged or (limit is not None and self.chunks_done >= limit)

    def finish(self) -> None:
        """Wait for the checkpoints still being written (raises if one failed)."""
        for write in self.writes:
            write.result()


def lockstep_step(
    ensembles: list[Ensemble],
    log_posterior: Callable[[np.ndarray], np.ndarray],
    accepted: np.ndarray,
    coords: np.ndarray,
    log_prob: np.ndarray,
) -> None:
    """Advance every ensemble by one emcee step, one log-posterior call per sub-step.

    Per ensemble the random stream is consumed as in emcee 3.1's
    ``EnsembleSampler.sample`` / ``RedBlueMove.propose``: the move choice, the
    shuffle of the split labels, then per sub-ensemble the proposal's draws and one
    uniform per walker for the Metropolis test ``factor + lp_new - lp_old > log(u)``.
    The streams are independent, so only each one's own order matters: the draws
    are made ensemble by ensemble, the arithmetic for all ensembles that chose the
    same move at once (:class:`MoveGroup`), element by element as emcee does it.

    Parameters
    ----------
    ensembles : list of Ensemble
        ``ensembles[k].coords`` and ``.log_prob`` are views of ``coords[k]`` and
        ``log_prob[k]``.
    accepted : ndarray of bool, shape (ensembles, walkers)
        Receives this step's acceptances.
    coords : ndarray, shape (ensembles, walkers, ndim)
    log_prob : ndarray, shape (ensembles, walkers)
    """
    for a in (coords, log_prob, accepted):
        if not a.flags.c_contiguous:
            # MoveGroup updates the walkers through flat views of these arrays.
            raise ValueError("lockstep_step needs C-contiguous coords, log_prob and accepted")
    accepted[:] = False
    groups: dict[Any, MoveGroup] = {}
    for k, e in enumerate(ensembles):
        move = e.choose_move()
        move.setup(e.coords)
        inds = e.all_inds % move.nsplits
        if move.randomize_split:
            e.random.shuffle(inds)
        key = _batch_key(move, k)
        if key not in groups:
            groups[key] = MoveGroup(move)
        groups[key].add(k, e.random, inds)
    active = list(groups.values())
    for group in active:
        group.index()
    for split in range(max(group.move.nsplits for group in active)):
        stepping = [group for group in active if split < group.move.nsplits]
        proposals = [group.propose(split, coords) for group in stepping]
        if len(proposals) == 1:
            q_all = proposals[0][0].reshape(-1, coords.shape[-1])
        else:
            q_all = np.concatenate([q.reshape(-1, q.shape[-1]) for q, _ in proposals])
        new_log_prob = evaluate(log_posterior, q_all)
        start = 0
        for group, (q, factors) in zip(stepping, proposals, strict=True):
            stop = start + factors.size
            group.accept(q, factors, new_log_prob[start:stop], coords, log_prob, accepted)
            start = stop


def _batch_key(move: Any, k: int) -> Any:
    """Moves whose proposals are computed together: ours, of equal parameters."""
    if type(move) is DEMove:
        return ("de", move.g0, move.sigma, move.nsplits, move.randomize_split)
    if type(move) is DESnookerMove:
        return ("snooker", move.gammas, move.nsplits, move.randomize_split)
    return ("own", k)


class MoveGroup:
    """The ensembles that chose the same move in one step: their draws and arithmetic.

    :meth:`add` each ensemble (after its move choice and split shuffle), :meth:`index`
    once, then per sub-ensemble :meth:`propose` and, with the log-posterior of the
    proposals, :meth:`accept`.
    """

    def __init__(self, move: Any) -> None:
        self.move = move
        self.layout: _SplitLayout
        self.ks: list[int] = []
        self.randoms: list[np.random.RandomState] = []
        self.labels: list[np.ndarray] = []

    def add(self, k: int, random: np.random.RandomState, inds: np.ndarray) -> None:
        """Ensemble ``k`` with its stream and its shuffled split labels (walkers,)."""
        self.ks.append(k)
        self.randoms.append(random)
        self.labels.append(inds)

    def index(self) -> None:
        """Walker indices of each sub-ensemble and its complement, as emcee forms them.

        ``state.coords[inds == j]`` lists the walkers of label j in index order, and
        the complement concatenates the other labels' in label order: both are
        blocks of the stable sort of the labels. Every ensemble of the group has
        the same label counts (``arange(W) % nsplits``, shuffled), so the blocks'
        bounds depend on ``(W, nsplits)`` alone (``_split_layout``).
        """
        labels = np.array(self.labels)  # (G, W)
        self.order = np.argsort(labels, axis=1, kind="stable")
        self.layout = _split_layout(labels.shape[1], self.move.nsplits)
        self.rows = np.array(self.ks)[:, None]
        # Row ``k * W + i`` of the (K * W, ndim) walkers is walker i of ensemble k.
        self.flat_order = self.order + self.rows * labels.shape[1]

    def propose(self, split: int, coords: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """Proposals (G, ns, ndim) and log proposal factors (G, ns) for sub-ensemble ``split``.

        ``coords`` (K, W, ndim) must be C-contiguous (its walkers are gathered as rows
        of one (K * W, ndim) view).
        """
        layout = self.layout
        a, b = layout.bounds[split], layout.bounds[split + 1]
        self.own = self.flat_order[:, a:b]
        walkers = coords.reshape(-1, coords.shape[-1])
        move = self.move
        s = walkers[self.own]
        if type(move) is DEMove:
            return move.propose_batch(
                s, walkers[self.flat_order[:, layout.others[split]]], self.randoms
            )
        if type(move) is DESnookerMove and layout.all_others_filled[split]:
            c = walkers[self.flat_order[:, layout.others[split]]]
            return move.propose_batch(s, c, layout.other_sizes[split], self.randoms)
        # Any other red-blue move: its own get_proposal, one ensemble at a time.
        bounds = layout.bounds
        blocks = [(bounds[j], bounds[j + 1]) for j in range(move.nsplits) if j != split]
        out = []
        for g, k in enumerate(self.ks):
            c = [coords[k, self.order[g, lo:hi]] for lo, hi in blocks]
            out.append(move.get_proposal(s[g], c, self.randoms[g]))
        return np.stack([q for q, _ in out]), np.stack([f for _, f in out])

    def accept(
        self,
        q: np.ndarray,
        factors: np.ndarray,
        new_log_prob: np.ndarray,
        coords: np.ndarray,
        log_prob: np.ndarray,
        accepted: np.ndarray,
    ) -> None:
        """The Metropolis test (emcee's) of the last proposed sub-ensemble; update its walkers.

        Parameters
        ----------
        q : ndarray, shape (G, ns, ndim)
        factors, new_log_prob : ndarray, shape (G, ns) (``new_log_prob`` may be flat)
        coords, log_prob, accepted
            As :func:`lockstep_step`'s (C-contiguous), updated in place through flat
            views: walker ``(k, i)`` is entry ``k * W + i``.
        """
        own = self.own
        new_log_prob = new_log_prob.reshape(factors.shape)
        log_u = np.log(np.array([r.rand(own.shape[1]) for r in self.randoms]))
        flat_log_prob = log_prob.reshape(-1)
        accept = factors + new_log_prob - flat_log_prob[own] > log_u
        if accept.any():
            chosen = own[accept]
            accepted.reshape(-1)[chosen] = True
            coords.reshape(-1, coords.shape[-1])[chosen] = q[accept]
            flat_log_prob[chosen] = new_log_prob[accept]


@dataclasses.dataclass(frozen=True)
class _SplitLayout:
    """Where each sub-ensemble sits in the stable sort of ``W`` split labels.

    ``bounds[j]:bounds[j + 1]`` are label j's positions; ``others[j]`` the positions
    of the other labels in label order (emcee's complementary sets, concatenated),
    ``other_sizes[j]`` their sizes and ``all_others_filled[j]`` whether none is empty.
    """

    bounds: tuple[int, ...]
    others: tuple[np.ndarray, ...]
    other_sizes: tuple[np.ndarray, ...]
    all_others_filled: tuple[bool, ...]


@functools.lru_cache(maxsize=32)
def _split_layout(W: int, nsplits: int) -> _SplitLayout:
    """The layout of ``arange(W) % nsplits`` (any shuffle of it has the same counts)."""
    sizes = np.bincount(np.arange(W) % nsplits, minlength=nsplits)
    bounds = tuple(int(b) for b in np.concatenate([[0], np.cumsum(sizes)]))
    others, other_sizes = [], []
    for j in range(nsplits):
        idx = np.concatenate([np.arange(bounds[0], bounds[j]), np.arange(bounds[j + 1], W)])
        idx.flags.writeable = False  # shared by every step with this layout
        rest = sizes[np.arange(nsplits) != j]
        rest.flags.writeable = False
        others.append(idx)
        other_sizes.append(rest)
    return _SplitLayout(
        bounds, tuple(others), tuple(other_sizes), tuple(bool(np.all(r > 0)) for r in other_sizes)
    )
