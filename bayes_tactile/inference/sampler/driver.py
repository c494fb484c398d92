"""The emcee driver: MAP start, K independent ensembles, run-until-converged, exact resume.

* Start: the MAP (scipy.optimize, Nelder-Mead in prior-scaled coordinates, from the
  best of many prior draws), then a small Gaussian ball; every walker must start
  with a finite log-posterior.
* K independent ensembles, each its own emcee ``EnsembleSampler`` with its own
  random stream from ``numpy.random.SeedSequence(seed).spawn``; R-hat is computed
  across ensembles, never across the walkers of one ensemble (they are not
  independent chains).
* Run in chunks; after each chunk, estimate the integrated autocorrelation time
  tau of every parameter in every ensemble (``emcee.autocorr.integrated_time``).
  Converged when every ensemble is longer than ``tau_factor * tau`` (50) of its own
  tau and tau moved by less than ``tau_rtol`` (1%) since the previous check, as the
  emcee documentation recommends; a cap on steps ends in status ``not_converged``.
  The 1% condition is judged on the tau of each parameter estimated from the walkers
  of all ensembles together (``tau_stability = "pooled"``): K times as many walkers
  as one ensemble's estimate, so about sqrt(K) times less noise from check to check,
  and one condition per parameter instead of K. Judged on every ensemble's own
  estimate (``"each"``, the rule of 0.1.0), the rule waits on the noisiest of
  ``K x ndim`` estimates: on the paper's data and five SBC datasets it stopped at a
  median of 6,100 steps against 2,300 pooled, while the 50-tau length held from a
  median of 2,000 (benchmarks/RESULTS.md, section h).
* Checkpoint: emcee's HDF5 backend layout (``chain.h5``, one group per ensemble),
  written once per chunk in one batch rather than once per step (the backend reopens
  the file on every step, which dominates a cheap model), by a writer thread, through
  a temporary and an atomic rename (:mod:`bayes_tactile.inference.sampler.checkpoint`).
  A write that fails raises its :class:`~bayes_tactile.io.files.OutputError` here, in
  the calling thread, at the next decision or before this returns. The stored random
  state makes a resumed run continue the same stream, so it equals an uninterrupted
  run step for step.

Speed: the K ensembles advance in lockstep, and the proposals of all K are sent to
the vectorised log-posterior in one call per half-step (one call of ``K W / 2``
walkers instead of K calls of ``W / 2``). Each ensemble keeps its own emcee move
objects and its own random stream, consumed in exactly the order of emcee's
``EnsembleSampler.sample`` and ``RedBlueMove.propose`` (move choice, split
shuffle, proposal, one uniform per walker for the acceptance), so every chain is
the one emcee itself would produce, bit for bit
(tests/test_speed_equivalence.py; :mod:`bayes_tactile.inference.sampler.moves`,
which refuses an emcee other than 3.1.6). The chains live in preallocated storage that
doubles when full (not a concatenation per chunk), and tau is estimated for all
ensembles in one batched transform
(:func:`~bayes_tactile.inference.autocorr.integrated_time_ensembles_and_pooled`).
"""

from __future__ import annotations

import concurrent.futures
import dataclasses
from collections.abc import Callable
from pathlib import Path
from typing import Any

import emcee
import numpy as np
from scipy import optimize

from bayes_tactile.inference.autocorr import integrated_time, integrated_time_ensembles_and_pooled
from bayes_tactile.inference.sampler import checkpoint as checkpoint_module
from bayes_tactile.inference.sampler.checkpoint import (
    CheckpointError,
    EnsembleChain,
    read_checkpoint,
)
from bayes_tactile.inference.sampler.moves import (
    Ensemble,
    check_emcee_version,
    evaluate,
    lockstep_step,
    make_moves,
)
from bayes_tactile.inference.sampler.settings import SamplerSettings

__all__ = [
    "SamplingResult",
    "find_map",
    "initial_ball",
    "run_ensembles",
    "autocorr_times",
    "burn_and_thin",
]


@dataclasses.dataclass
class SamplingResult:
    """Everything the driver produced.

    Attributes
    ----------
    names : tuple of str
    chains : list of EnsembleChain, one per ensemble
    converged : bool
    status : str
        ``"converged"`` or ``"not_converged"``.
    tau : ndarray, shape (ensembles, ndim)
        Last autocorrelation-time estimates, steps.
    tau_history : list of (steps, ndarray (ensembles, ndim))
    theta_map : ndarray, shape (ndim,)
    resumed_from : int
        Steps per ensemble found in the checkpoint (0 for a fresh run).
    """

    names: tuple[str, ...]
    chains: list[EnsembleChain]
    converged: bool
    status: str
    tau: np.ndarray
    tau_history: list[tuple[int, np.ndarray]]
    theta_map: np.ndarray
    resumed_from: int

    @property
    def steps(self) -> int:
        """Steps per ensemble."""
        return self.chains[0].steps

    def acceptance_fraction(self) -> np.ndarray:
        """Mean acceptance fraction per ensemble, shape (ensembles,)."""
        return np.array([c.accepted.mean() / max(c.steps, 1) for c in self.chains])


def _prior_scale(prior_samples: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    centre = np.median(prior_samples, axis=0)
    q25, q75 = np.percentile(prior_samples, [25, 75], axis=0)
    scale = (q75 - q25) / 1.349
    scale = np.where(scale > 0, scale, np.maximum(np.abs(centre), 1.0))
    return centre, scale


def find_map(
    log_posterior: Callable[[np.ndarray], np.ndarray],
    prior_samples: np.ndarray,
    *,
    n_starts: int = 4,
) -> np.ndarray:
    """Maximum a-posteriori point by Nelder-Mead from the best prior draws.

    Parameters
    ----------
    log_posterior : callable
        Vectorised, ``(m, ndim) -> (m,)``.
    prior_samples : ndarray, shape (m, ndim)
        Draws from the prior (starting candidates and the coordinate scale).
    n_starts : int
        Optimisations from the ``n_starts`` best candidates; the best result wins.

    Raises
    ------
    RuntimeError
        If no candidate has a finite log-posterior.
    """
    centre, scale = _prior_scale(prior_samples)
    lp = log_posterior(prior_samples)
    finite = np.flatnonzero(np.isfinite(lp))
    if finite.size == 0:
        raise RuntimeError(
            "no prior draw has a finite log-posterior: the prior excludes every parameter "
            "value the data allow (check the prior file's bounds)"
        )
    order = finite[np.argsort(lp[finite])[::-1][:n_starts]]

    def objective(z: np.ndarray) -> float:
        value = log_posterior((centre + scale * z)[None, :])[0]
        return -value if np.isfinite(value) else 1e300

    best_z, best = None, np.inf
    for i in order:
        z0 = (prior_samples[i] - centre) / scale
        res = optimize.minimize(
            objective,
            z0,
            method="Nelder-Mead",
            options={"maxiter": 4000 * len(z0), "xatol": 1e-8, "fatol": 1e-10, "adaptive": True},
        )
        if res.fun < best:
            best, best_z = res.fun, res.x
    return centre + scale * best_z


def initial_ball(
    log_posterior: Callable[[np.ndarray], np.ndarray],
    centre: np.ndarray,
    scale: np.ndarray,
    walkers: int,
    rng: np.random.Generator,
    *,
    max_tries: int = 100,
) -> np.ndarray:
    """Walkers in a small Gaussian ball ``centre + scale * N(0, 1)``, all with finite log-posterior.

    Raises
    ------
    RuntimeError
        If a finite start cannot be found for every walker.
    """
    positions = centre + scale * rng.standard_normal((walkers, centre.size))
    for _ in range(max_tries):
        lp = log_posterior(positions)
        bad = ~np.isfinite(lp)
        if not bad.any():
            return positions
        positions[bad] = centre + 0.5 * (positions[bad] - centre)
    raise RuntimeError(
        f"could not start all {walkers} walkers with a finite log-posterior near the MAP {centre}"
    )


def autocorr_times(chain: np.ndarray) -> np.ndarray:
    """Integrated autocorrelation time of each parameter, steps (emcee's estimator).

    Parameters
    ----------
    chain : ndarray, shape (steps, walkers, ndim)

    Returns
    -------
    ndarray, shape (ndim,)
        emcee's estimator (see :mod:`bayes_tactile.inference.autocorr`); no exception for
        short chains, the 50-tau rule is applied by the caller.
    """
    return integrated_time(chain)


def burn_and_thin(tau: np.ndarray) -> tuple[int, int]:
    """Burn-in ``2 max(tau)`` and thinning ``ceil(max(tau))`` steps.

    Thinning by the largest tau leaves near-independent draws, so effective sample
    sizes estimated on the flattened draws are not inflated by the ensemble's
    walker structure.
    """
    tau_max = float(np.max(tau))
    return int(np.ceil(2.0 * tau_max)), max(1, int(np.ceil(tau_max)))


# -- driver -------------------------------------------------------------------------


class _ChainStore:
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


def _tau_all(
    store: _ChainStore, n: int, workers: int | None = None
) -> tuple[np.ndarray, np.ndarray]:
    """Tau of every ensemble (K, ndim) and of all walkers pooled (ndim,), after n steps."""
    return integrated_time_ensembles_and_pooled(store.chain[:, :n], workers=workers)


def run_ensembles(
    log_posterior: Callable[[np.ndarray], np.ndarray],
    names: tuple[str, ...],
    prior_sampler: Callable[[np.random.Generator, int], np.ndarray],
    settings: SamplerSettings,
    *,
    mode_objective: Callable[[np.ndarray], np.ndarray] | None = None,
    checkpoint: Path | None = None,
    fingerprint: str = "",
    stop_after_chunks: int | None = None,
    progress_bar: Any = None,
) -> SamplingResult:
    """Sample until converged or the step cap, checkpointing after every chunk.

    Parameters
    ----------
    log_posterior : callable
        Vectorised log-density of the sampler coordinates, ``(walkers, ndim) -> (walkers,)``.
        Its value for a walker must not depend on the other rows of the call (the
        ensembles' proposals are evaluated together).
    names : tuple of str
        Parameter names (columns).
    prior_sampler : callable
        ``(rng, n) -> (n, ndim)`` draws from the prior in sampler coordinates (MAP
        candidates and scales).
    settings : SamplerSettings
    mode_objective : callable, optional
        What the MAP search maximises (default ``log_posterior``); the natural-scale
        density, so the start is the MAP of the natural parametrisation.
    checkpoint : Path, optional
        HDF5 checkpoint; resumed from when it exists and matches ``fingerprint``.
        None runs without one.
    fingerprint : str
        Identifies the configuration the checkpoint belongs to.
    stop_after_chunks : int, optional
        Stop (unconverged) after this many chunks in this call; for interruption tests.
    progress_bar : object with ``update(n)``, optional

    Raises
    ------
    CheckpointError
        The checkpoint is corrupt or from another configuration.
    bayes_tactile.io.errors.ConfigError
        The chain of these settings with ``len(names)`` parameters would not fit in
        this machine's memory.
    bayes_tactile.io.files.OutputError
        A checkpoint could not be written; names the file and the step left intact.
    RuntimeError
        emcee is not the version :mod:`~bayes_tactile.inference.sampler.moves` reproduces.
    """
    check_emcee_version()
    ndim = len(names)
    settings.check_memory(ndim)
    K, W = settings.ensembles, settings.walkers
    if W < 2 * ndim:
        raise ValueError(
            f"sampler.walkers = {W}: emcee needs at least 2 * ndim = {2 * ndim} walkers"
        )
    root = np.random.SeedSequence(settings.seed)
    init_seq, *ensemble_seqs = root.spawn(K + 1)
    init_rng = np.random.default_rng(init_seq)

    prior_samples = prior_sampler(init_rng, 2000)
    theta_map = find_map(mode_objective or log_posterior, prior_samples)
    _, scale = _prior_scale(prior_samples)

    chains = (
        read_checkpoint(checkpoint, ensembles=K, walkers=W, ndim=ndim, fingerprint=fingerprint)
        if checkpoint
        else None
    )
    resumed_from = chains[0].steps if chains else 0
    store = _ChainStore(K, W, ndim, min(settings.max_steps, max(resumed_from, settings.chunk)))
    coords = np.empty((K, W, ndim))
    log_prob = np.empty((K, W))
    ensembles: list[Ensemble] = []
    for k in range(K):
        # The stream emcee's sampler would use: MT19937 from this ensemble's seed.
        random = np.random.RandomState(np.random.MT19937(ensemble_seqs[k]))
        if chains:
            c = chains[k]
            try:
                random.set_state(tuple(c.random_state))
            except (TypeError, ValueError) as err:
                raise CheckpointError(
                    f"{checkpoint}: ensemble {k} has an unusable random state ({err})"
                ) from None
            coords[k] = c.chain[-1]
            log_prob[k] = c.log_prob[-1]
        else:
            ball_rng = np.random.default_rng(ensemble_seqs[k].spawn(1)[0])
            p0 = initial_ball(log_posterior, theta_map, settings.init_scale * scale, W, ball_rng)
            if not emcee.ensemble.walkers_independent(p0):
                raise ValueError(
                    "Initial state has a large condition number. Make sure that your walkers are "
                    "linearly independent for the best performance"
                )
            coords[k] = p0
        ensembles.append(Ensemble(make_moves(settings.moves), random, coords[k], log_prob[k]))
    if chains:
        store.steps = resumed_from
        for k, c in enumerate(chains):
            store.chain[k, :resumed_from] = c.chain
            store.log_prob[k, :resumed_from] = c.log_prob
            store.accepted[k] = c.accepted
    else:
        # The initial log-probabilities, as emcee computes them for a State without any.
        log_prob[:] = evaluate(log_posterior, coords.reshape(K * W, ndim)).reshape(K, W)
    if progress_bar is not None and resumed_from:
        progress_bar.update(resumed_from * K)

    def current() -> list[EnsembleChain]:
        return store.ensemble_chains([e.random.get_state() for e in ensembles])

    tau_history: list[tuple[int, np.ndarray]] = []
    schedule = _CheckSchedule(settings)
    # Replay the convergence checks of the steps already done, so a resumed run makes
    # exactly the decisions an uninterrupted one would.
    # Blocks end at multiples of check_every and at the step cap (the last block may
    # be shorter), where the uninterrupted run also checks (see the loop below).
    block_ends = list(range(settings.check_every, resumed_from + 1, settings.check_every))
    if resumed_from >= settings.max_steps and block_ends[-1:] != [resumed_from]:
        block_ends.append(resumed_from)
    for n in block_ends:
        if schedule.due(n) or n >= settings.max_steps:
            tau, pooled = _tau_all(store, n)
            tau_history.append((n, tau))
            if schedule.update(n, tau, pooled):
                return _result(names, current(), True, tau, tau_history, theta_map, resumed_from)

    tau = tau_history[-1][1] if tau_history else np.full((K, ndim), np.nan)
    step_accepted = np.zeros((K, W), dtype=bool)

    def sample_block() -> int:
        steps = min(settings.check_every, settings.max_steps - store.steps)
        store.reserve(store.steps + steps, settings.max_steps)
        for _ in range(steps):
            lockstep_step(ensembles, log_posterior, step_accepted)
            i = store.steps
            store.chain[:, i] = coords
            store.log_prob[:, i] = log_prob
            store.accepted += step_accepted
            store.steps = i + 1
        return steps

    def bookkeeping(
        n: int, snapshot: list[EnsembleChain], writer: concurrent.futures.Executor
    ) -> tuple[bool, np.ndarray | None, bool, concurrent.futures.Future | None]:
        """Make the decisions after step n: tau (when due), convergence; queue the checkpoint."""
        tau_n = None
        converged_n = False
        if schedule.due(n) or n >= settings.max_steps:
            # One core samples meanwhile; the transform takes the other.
            tau_n, pooled_n = _tau_all(store, n, workers=1)
            converged_n = schedule.update(n, tau_n, pooled_n)
        at_chunk = n % settings.chunk == 0 or n >= settings.max_steps or converged_n
        write = None
        if checkpoint is not None and at_chunk:
            # Looked up on the module at each call: the checkpoint benchmark times the
            # writer by replacing it (benchmarks/run.py, section c).
            write = writer.submit(
                checkpoint_module.write_checkpoint, checkpoint, snapshot, fingerprint, W, ndim
            )
        return converged_n, tau_n, at_chunk, write

    # Pipelined by one block: the bookkeeping of block b (tau, the convergence
    # decision) runs in a thread while block b + 1 is sampled, and the checkpoint of
    # block b is written by a second thread, in order, without holding up either. The
    # decisions are the ones a sequential loop makes, in the same order; when block b
    # ends the run, block b + 1 is rolled back (walkers, log-probabilities, random
    # states, acceptance counts), so the result is exactly the sequential one. The
    # last checkpoint is on disk before this function returns; a failed write raises
    # here at the next decision at the latest.
    chunks_done = 0
    converged = False
    pending = None
    writes: list[concurrent.futures.Future] = []
    with (
        concurrent.futures.ThreadPoolExecutor(1, thread_name_prefix="bayes-tactile") as pool,
        concurrent.futures.ThreadPoolExecutor(1, thread_name_prefix="bayes-tactile-io") as writer,
    ):
        while True:
            sampled = store.steps < settings.max_steps
            if sampled:
                if pending is not None:
                    saved = (
                        coords.copy(),
                        log_prob.copy(),
                        [e.random.get_state() for e in ensembles],
                        store.accepted.copy(),
                        store.steps,
                    )
                steps = sample_block()
                block = (store.steps, steps, current())
            if pending is not None:
                n_done, steps_done, future = pending
                converged, tau_n, at_chunk, write = future.result()
                for done in [w for w in writes if w.done()]:
                    done.result()  # raises if that checkpoint could not be written
                    writes.remove(done)
                if write is not None:
                    writes.append(write)
                if tau_n is not None:
                    tau = tau_n
                    tau_history.append((n_done, tau_n))
                if progress_bar is not None:
                    progress_bar.update(steps_done * K)
                stop = converged
                if at_chunk:
                    chunks_done += 1
                    stop = stop or (
                        stop_after_chunks is not None and chunks_done >= stop_after_chunks
                    )
                if stop:
                    if sampled:
                        coords[:], log_prob[:], states, store.accepted[:], store.steps = saved
                        for e, state in zip(ensembles, states, strict=True):
                            e.random.set_state(state)
                    break
            if not sampled:
                break
            n, steps, snapshot = block
            pending = (n, steps, pool.submit(bookkeeping, n, snapshot, writer))
        for write in writes:
            write.result()
    return _result(names, current(), converged, tau, tau_history, theta_map, resumed_from)


class _CheckSchedule:
    """When to estimate tau, and whether the run has converged.

    tau is estimated every ``check_every`` steps (emcee's documented practice is
    every 100), except that while the chain is clearly shorter than ``tau_factor``
    times the last estimate, the estimate (an FFT over the whole chain) is skipped
    until the chain could pass. Converged: ``steps > tau_factor * tau`` for every
    parameter of every ensemble, and the tau estimates moved by less than
    ``tau_rtol`` since the previous estimate: the pooled estimate of each parameter
    (``tau_stability = "pooled"``, the default) or every ensemble's own
    (``"each"``). The schedule depends on the chain alone, so a resumed run replays
    it exactly.
    """

    def __init__(self, settings: SamplerSettings) -> None:
        self.settings = settings
        self.next_check = settings.check_every
        self.previous: np.ndarray | None = None

    def due(self, n: int) -> bool:
        return n >= self.next_check

    def update(self, n: int, tau: np.ndarray, pooled: np.ndarray) -> bool:
        s = self.settings
        judged = pooled if s.tau_stability == "pooled" else tau
        converged = _converged(n, tau, judged, self.previous, s)
        self.previous = judged
        self.next_check = n + s.check_every
        if np.all(np.isfinite(tau)):
            needed = 0.9 * s.tau_factor * float(np.max(tau))
            if needed > self.next_check:
                self.next_check = int(np.ceil(needed / s.check_every) * s.check_every)
        return converged


def _converged(
    n: int,
    tau: np.ndarray,
    judged: np.ndarray,
    previous: np.ndarray | None,
    settings: SamplerSettings,
) -> bool:
    """Every ensemble longer than ``tau_factor`` tau, and the judged estimates stable."""
    if previous is None or not (np.all(np.isfinite(tau)) and np.all(np.isfinite(judged))):
        return False
    long_enough = bool(np.all(n > settings.tau_factor * tau))
    stable = bool(np.all(np.abs(judged - previous) / judged < settings.tau_rtol))
    return long_enough and stable


def _result(names, chains, converged, tau, history, theta_map, resumed_from) -> SamplingResult:
    return SamplingResult(
        names=tuple(names),
        chains=chains,
        converged=converged,
        status="converged" if converged else "not_converged",
        tau=tau,
        tau_history=history,
        theta_map=theta_map,
        resumed_from=resumed_from,
    )
