"""The emcee driver: MAP start, K independent ensembles, run-until-converged, exact resume.

* Start: the MAP (Nelder-Mead in prior-scaled coordinates from the best of many
  prior draws, the starts' simplices batched: :mod:`bayes_tactile.inference.optimise`),
  then a small Gaussian ball; every walker must start with a finite log-posterior.
* K independent ensembles, each its own emcee ``EnsembleSampler`` with its own
  random stream from ``numpy.random.SeedSequence(seed).spawn``; R-hat is computed
  across ensembles, never across the walkers of one ensemble (they are not
  independent chains).
* Run in blocks of ``check_every`` steps; after each, estimate the integrated
  autocorrelation time tau of every parameter in every ensemble (emcee's estimator,
  :mod:`bayes_tactile.inference.autocorr`). Converged (``sampler.stop = "ess"``) when
  every ensemble is longer than ``tau_factor * tau`` (50) of its own tau and the bulk
  and tail ESS of every sampled parameter, over the draws the run would keep, reach
  ``ess_target`` (400); ``"tau-stable"`` is the rule of 0.6 (the same length, and tau
  moved by less than ``tau_rtol`` since the previous check). The rules and why:
  :mod:`bayes_tactile.inference.sampler.schedule`. A cap on steps ends in status
  ``not_converged``.
* Checkpoint: emcee's HDF5 backend layout (``chain.h5``, one group per ensemble),
  written once per chunk in one batch rather than once per step (the backend reopens
  the file on every step, which dominates a cheap model), by a writer thread, through
  a temporary and an atomic rename (:mod:`bayes_tactile.inference.sampler.checkpoint`).
  A write that fails raises its :class:`~bayes_tactile.io.files.OutputError` here, in
  the calling thread, at the next decision or before this returns. The stored random
  state makes a resumed run continue the same stream, so it equals an uninterrupted
  run step for step.

The running ensembles (chain storage, the check schedule, the pipelined loop of
lockstep steps) are :mod:`bayes_tactile.inference.sampler.lockstep`.
"""

from __future__ import annotations

import dataclasses
from collections.abc import Callable
from pathlib import Path
from typing import Any

import numpy as np

from bayes_tactile.inference.autocorr import integrated_time
from bayes_tactile.inference.optimise import nelder_mead
from bayes_tactile.inference.sampler.checkpoint import (
    CheckpointError,
    EnsembleChain,
    read_checkpoint,
)
from bayes_tactile.inference.sampler.kept import MAX_KEPT_DRAWS, burn_and_thin, kept_steps
from bayes_tactile.inference.sampler.lockstep import ChainStore, Lockstep, sample_pipelined
from bayes_tactile.inference.sampler.moves import (
    Ensemble,
    check_emcee_version,
    evaluate,
    make_moves,
    walkers_independent,
)
from bayes_tactile.inference.sampler.settings import SamplerSettings

__all__ = [
    "SamplingResult",
    "find_map",
    "initial_ball",
    "run_ensembles",
    "autocorr_times",
    "burn_and_thin",
    "MAX_KEPT_DRAWS",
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
    origin : int
        First step of the chain the convergence checks judged (the adaptive moves'
        ``adapt_steps``, else 0); steps before it are burn-in.
    """

    names: tuple[str, ...]
    chains: list[EnsembleChain]
    converged: bool
    status: str
    tau: np.ndarray
    tau_history: list[tuple[int, np.ndarray]]
    theta_map: np.ndarray
    resumed_from: int
    origin: int = 0

    @property
    def steps(self) -> int:
        """Steps per ensemble."""
        return self.chains[0].steps

    def burn_and_thin(self) -> tuple[int, int]:
        """Burn-in and thinning of this result.

        :func:`burn_and_thin` with its origin, the thinning raised where needed to keep
        at most :data:`MAX_KEPT_DRAWS` draws.
        """
        walkers = self.chains[0].chain.shape[1] if self.chains else 0
        return kept_steps(self.tau, self.origin, self.steps, len(self.chains), walkers)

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
    """Maximum a-posteriori point by Nelder-Mead from the best prior draws, all at once.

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

    def objective(z: np.ndarray) -> np.ndarray:
        value = log_posterior(centre + scale * z)
        return np.where(np.isfinite(value), -value, 1e300)

    starts = (prior_samples[order] - centre) / scale
    result = nelder_mead(objective, starts, xatol=1e-8, fatol=1e-10)
    return centre + scale * result.x[int(np.argmin(result.fun))]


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


def _start(
    log_posterior: Callable[[np.ndarray], np.ndarray],
    names: tuple[str, ...],
    prior_sampler: Callable[[np.random.Generator, int], np.ndarray],
    settings: SamplerSettings,
    mode_objective: Callable[[np.ndarray], np.ndarray] | None,
    checkpoint: Path | None,
    fingerprint: str,
) -> tuple[Lockstep, np.ndarray, int]:
    """The start: the MAP, then a ball around it per ensemble, or the checkpoint's walkers.

    Returns the ensembles, the MAP (ndim,) and the steps per ensemble resumed from.
    """
    K, W, ndim = settings.ensembles, settings.walkers, len(names)
    init_seq, *ensemble_seqs = np.random.SeedSequence(settings.seed).spawn(K + 1)
    prior_samples = prior_sampler(np.random.default_rng(init_seq), 2000)
    theta_map = find_map(mode_objective or log_posterior, prior_samples)
    _, scale = _prior_scale(prior_samples)
    chains = (
        read_checkpoint(checkpoint, ensembles=K, walkers=W, ndim=ndim, fingerprint=fingerprint)
        if checkpoint
        else None
    )
    resumed_from = chains[0].steps if chains else 0
    store = ChainStore(K, W, ndim, min(settings.max_steps, max(resumed_from, settings.chunk)))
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
            store.chain[k, :resumed_from] = c.chain
            store.log_prob[k, :resumed_from] = c.log_prob
            store.accepted[k] = c.accepted
        else:
            ball_rng = np.random.default_rng(ensemble_seqs[k].spawn(1)[0])
            p0 = initial_ball(log_posterior, theta_map, settings.init_scale * scale, W, ball_rng)
            if not walkers_independent(p0):
                raise ValueError(
                    "Initial state has a large condition number. Make sure that your walkers are "
                    "linearly independent for the best performance"
                )
            coords[k] = p0
        ensembles.append(Ensemble(make_moves(settings.moves), random, coords[k], log_prob[k]))
    store.steps = resumed_from
    if not chains:
        # The initial log-probabilities, as emcee computes them for a State without any.
        log_prob[:] = evaluate(log_posterior, coords.reshape(K * W, ndim)).reshape(K, W)
    lockstep = Lockstep(
        log_posterior,
        settings,
        tuple(names),
        store,
        coords,
        log_prob,
        ensembles,
        checkpoint,
        fingerprint,
    )
    return lockstep, theta_map, resumed_from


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
    W = settings.walkers
    if W < 2 * ndim:
        raise ValueError(
            f"sampler.walkers = {W}: emcee needs at least 2 * ndim = {2 * ndim} walkers"
        )
    lockstep, theta_map, resumed_from = _start(
        log_posterior, names, prior_sampler, settings, mode_objective, checkpoint, fingerprint
    )
    if progress_bar is not None and resumed_from:
        progress_bar.update(resumed_from * settings.ensembles)
    converged = lockstep.replay_checks(resumed_from) or sample_pipelined(
        lockstep, stop_after_chunks, progress_bar
    )
    history = lockstep.tau_history
    tau = history[-1][1] if history else np.full((settings.ensembles, ndim), np.nan)
    return _result(
        names, lockstep.current(), converged, tau, history, theta_map, resumed_from, lockstep.origin
    )


def _result(
    names, chains, converged, tau, history, theta_map, resumed_from, origin=0
) -> SamplingResult:
    return SamplingResult(
        names=tuple(names),
        chains=chains,
        converged=converged,
        status="converged" if converged else "not_converged",
        tau=tau,
        tau_history=history,
        theta_map=theta_map,
        resumed_from=resumed_from,
        origin=origin,
    )
