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
* Checkpoint: emcee's HDF5 backend layout (``chain.h5``, one group per ensemble,
  readable with ``emcee.backends.HDFBackend(path, name="ensemble_0")``), written
  once per chunk in one batch rather than once per step (the backend reopens the
  file on every step, which dominates a cheap model). Each batch is written to a
  copy that replaces the file atomically, so a kill leaves the last complete
  checkpoint. The stored random state makes a resumed run continue the same stream,
  so it equals an uninterrupted run step for step.

Speed: the K ensembles advance in lockstep, and the proposals of all K are sent to
the vectorised log-posterior in one call per half-step (one call of ``K W / 2``
walkers instead of K calls of ``W / 2``). Each ensemble keeps its own emcee move
objects and its own random stream, consumed in exactly the order of emcee's
``EnsembleSampler.sample`` and ``RedBlueMove.propose`` (move choice, split
shuffle, proposal, one uniform per walker for the acceptance), so every chain is
the one emcee itself would produce, bit for bit
(tests/test_speed_equivalence.py). The chains live in preallocated storage that
doubles when full (not a concatenation per chunk), and tau is estimated for all
ensembles in one batched transform
(:func:`~bayes_tactile.inference.autocorr.integrated_time_ensembles_and_pooled`).
"""

from __future__ import annotations

import concurrent.futures
import dataclasses
import functools
import hashlib
import os
import shutil
from collections.abc import Callable
from pathlib import Path
from typing import Any

import emcee
import h5py
import numpy as np
from scipy import optimize

from bayes_tactile.inference.autocorr import integrated_time, integrated_time_ensembles_and_pooled
from bayes_tactile.inference.chain_metadata import describe_ensemble
from bayes_tactile.workflows.config import SamplerSettings

__all__ = [
    "SamplingResult",
    "CheckpointError",
    "find_map",
    "initial_ball",
    "run_ensembles",
    "autocorr_times",
    "read_checkpoint",
    "burn_and_thin",
]


class CheckpointError(RuntimeError):
    """A checkpoint that cannot be trusted (corrupt, truncated, or from another run)."""


@dataclasses.dataclass
class EnsembleChain:
    """Chain of one ensemble: coordinates (steps, walkers, ndim), log-probabilities, acceptances."""

    chain: np.ndarray
    log_prob: np.ndarray
    accepted: np.ndarray
    random_state: Any
    #: The SHA-256 stored with this ensemble in the checkpoint (None when not read from one).
    checksum: str | None = None

    @property
    def steps(self) -> int:
        """Number of stored steps."""
        return int(self.chain.shape[0])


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


# -- checkpoint ---------------------------------------------------------------------


def _group(k: int) -> str:
    return f"ensemble_{k}"


def read_checkpoint(
    path: Path,
    *,
    ensembles: int,
    walkers: int,
    ndim: int,
    fingerprint: str,
    verify_checksum: bool = True,
) -> list[EnsembleChain] | None:
    """Load a checkpoint, or None when there is none.

    Every ensemble's group must carry the SHA-256 of :func:`ensemble_checksum`
    written with it; with ``verify_checksum`` (the default) it is recomputed and
    compared. A caller that makes more specific checks first (naming the step and
    walker of an altered value) passes False and calls :func:`check_checksum` last.

    Raises
    ------
    CheckpointError
        The file is unreadable, truncated, altered (checksum), or belongs to another
        configuration.
    """
    if not path.exists():
        return None
    try:
        with h5py.File(path, "r") as f:
            found = f.attrs.get("fingerprint")
            if found != fingerprint:
                raise CheckpointError(
                    f"{path}: checkpoint belongs to another configuration "
                    f"(fingerprint {found!r}, expected {fingerprint!r})"
                )
            stored_checksums = [
                f[_group(k)].attrs.get(CHECKSUM_ATTR) if _group(k) in f else None
                for k in range(ensembles)
            ]
        chains = []
        for k in range(ensembles):
            backend = emcee.backends.HDFBackend(str(path), name=_group(k), read_only=True)
            if backend.shape != (walkers, ndim):
                raise CheckpointError(
                    f"{path}: ensemble {k} has shape {backend.shape}, expected {(walkers, ndim)}"
                )
            n = backend.iteration
            if n == 0:
                return None
            chain = backend.get_chain()
            log_prob = backend.get_log_prob()
            if chain.shape[0] != n or not np.all(np.isfinite(chain)):
                raise CheckpointError(
                    f"{path}: ensemble {k} chain is truncated or holds non-finite values"
                )
            state = backend.random_state
            if state is None:
                raise CheckpointError(f"{path}: ensemble {k} has no random state")
            stored = stored_checksums[k]
            if isinstance(stored, bytes):
                stored = stored.decode("ascii", "replace")
            if stored is None:
                raise CheckpointError(
                    f"{path}: ensemble {k} has no checksum (attribute {CHECKSUM_ATTR}): "
                    "not written by this version of bayes_tactile, or edited"
                )
            c = EnsembleChain(chain, log_prob, np.array(backend.accepted), state, str(stored))
            if verify_checksum:
                check_checksum(path, k, c)
            chains.append(c)
    except CheckpointError:
        raise
    except (
        OSError,
        KeyError,
        ValueError,
        AttributeError,
        RuntimeError,
        TypeError,
        IndexError,
    ) as err:  # noqa: E501
        raise CheckpointError(
            f"{path}: checkpoint is corrupt or truncated ({type(err).__name__}: {err})"
        ) from None
    if len({c.steps for c in chains}) != 1:
        raise CheckpointError(
            f"{path}: ensembles have different lengths {[c.steps for c in chains]}"
        )
    return chains


CHECKSUM_ATTR = "bayes_tactile_sha256"


def ensemble_checksum(
    iteration: int,
    chain: np.ndarray,
    log_prob: np.ndarray,
    accepted: np.ndarray,
    random_state: Any,
) -> str:
    """SHA-256 of everything a resume reads from one ensemble's checkpoint group.

    Covers the step count, ``chain[:iteration]`` and ``log_prob[:iteration]``
    (float64, C order), the acceptance counts and the five parts of the MT19937 state
    (name, 624 keys, position, has-gauss flag, cached Gaussian). A byte changed in
    any of them, including bits that leave the numbers plausible (a random-state key,
    the low bits of a float), changes the digest.
    """
    h = hashlib.sha256()
    h.update(f"iteration={int(iteration)};".encode())
    for name, array in (
        ("chain", chain[:iteration]),
        ("log_prob", log_prob[:iteration]),
        ("accepted", accepted),
    ):
        a = np.ascontiguousarray(np.asarray(array, dtype="<f8"))
        h.update(f"{name}{a.shape};".encode())
        h.update(a.tobytes())
    kind, keys, pos, has_gauss, cached = tuple(random_state)
    h.update(f"random_state={kind};{int(pos)};{int(has_gauss)};{float(cached)!r};".encode())
    h.update(np.ascontiguousarray(np.asarray(keys, dtype="<u4")).tobytes())
    return h.hexdigest()


def check_checksum(path: Path, k: int, c: EnsembleChain) -> None:
    """Raise :class:`CheckpointError` unless ``c`` matches the checksum stored with it."""
    try:
        actual = ensemble_checksum(c.steps, c.chain, c.log_prob, c.accepted, c.random_state)
    except (TypeError, ValueError) as err:
        raise CheckpointError(
            f"{path}: ensemble {k}: the random state is malformed ({err})"
        ) from None
    if c.checksum != actual:
        raise CheckpointError(
            f"{path}: ensemble {k}: checksum mismatch (stored {str(c.checksum)[:16]}..., "
            f"computed {actual[:16]}...): the chain, log-probabilities, acceptance counts "
            "or random state were altered on disk"
        )


def _write_checkpoint(
    path: Path,
    chains: list[EnsembleChain],
    fingerprint: str,
    walkers: int,
    ndim: int,
    names: tuple[str, ...] = (),
) -> None:
    """Write (or extend) the checkpoint through a copy and an atomic rename.

    The groups are created with emcee's own ``HDFBackend.reset`` (its layout and
    attributes), then every ensemble's new steps are written in one open of the file.
    """
    tmp = path.with_name(path.name + ".tmp")
    if path.exists():
        shutil.copyfile(path, tmp)
    elif tmp.exists():
        tmp.unlink()
    with h5py.File(tmp, "a") as f:
        f.attrs["fingerprint"] = fingerprint
        f.attrs["format"] = "emcee HDFBackend groups, one per ensemble"
        missing = [k for k in range(len(chains)) if _group(k) not in f]
    for k in missing:
        emcee.backends.HDFBackend(str(tmp), name=_group(k)).reset(walkers, ndim)
    with h5py.File(tmp, "a") as f:
        for k, c in enumerate(chains):
            g = f[_group(k)]
            describe_ensemble(g, names)
            have = int(g.attrs["iteration"])
            n = c.steps
            if n > have:
                g["chain"].resize(n, axis=0)
                g["log_prob"].resize(n, axis=0)
                g["chain"][have:n] = c.chain[have:n]
                g["log_prob"][have:n] = c.log_prob[have:n]
                g["accepted"][:] = c.accepted
                for i, v in enumerate(c.random_state):
                    g.attrs[f"random_state_{i}"] = v
                g.attrs["iteration"] = n
                g.attrs[CHECKSUM_ATTR] = ensemble_checksum(
                    n, c.chain, c.log_prob, c.accepted, c.random_state
                )
    with open(tmp, "rb") as fh:
        os.fsync(fh.fileno())
    os.replace(tmp, path)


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


class _Ensemble:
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


def _evaluate(log_posterior: Callable[[np.ndarray], np.ndarray], q: np.ndarray) -> np.ndarray:
    _check_proposals(q)
    values = np.asarray(log_posterior(q), dtype=float).reshape(-1)
    if values.shape[0] != q.shape[0]:
        raise ValueError(
            f"log_posterior returned {values.shape[0]} values for {q.shape[0]} walkers"
        )
    if np.any(np.isnan(values)):
        raise ValueError("Probability function returned NaN")
    return values


def _lockstep_step(
    ensembles: list[_Ensemble],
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
        new_log_prob = _evaluate(log_posterior, proposals)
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
    """
    ndim = len(names)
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
    ensembles: list[_Ensemble] = []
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
        ensembles.append(_Ensemble(_moves(settings.moves), random, coords[k], log_prob[k]))
    if chains:
        store.steps = resumed_from
        for k, c in enumerate(chains):
            store.chain[k, :resumed_from] = c.chain
            store.log_prob[k, :resumed_from] = c.log_prob
            store.accepted[k] = c.accepted
    else:
        # The initial log-probabilities, as emcee computes them for a State without any.
        log_prob[:] = _evaluate(log_posterior, coords.reshape(K * W, ndim)).reshape(K, W)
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
            _lockstep_step(ensembles, log_posterior, step_accepted)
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
            write = writer.submit(
                _write_checkpoint, checkpoint, snapshot, fingerprint, W, ndim, names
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


class _DEMove(emcee.moves.DEMove):
    """emcee's ``DEMove`` with the same draws and arithmetic, less overhead per call.

    ``random.choice(n, size, replace=True)`` is ``random.randint(0, n, size)`` in
    ``RandomState`` (the same stream), and ``np.diff(c[pairs], axis=1)`` is
    ``c[pairs[:, 1]] - c[pairs[:, 0]]``; the proposal is emcee's bit for bit
    (tests/test_speed_equivalence.py).
    """

    def get_proposal(self, s, c, random):
        c = c[0] if len(c) == 1 else np.concatenate(c, axis=0)
        ns = s.shape[0]
        pairs = _nondiagonal_pairs(c.shape[0])
        pairs = pairs[random.randint(0, pairs.shape[0], size=ns)]
        diffs = c[pairs[:, 1]] - c[pairs[:, 0]]
        gamma = self.g0 * (1 + self.sigma * random.randn(ns, 1))
        return s + gamma * diffs, np.zeros(ns, dtype=np.float64)


class _DESnookerMove(emcee.moves.DESnookerMove):
    """emcee's ``DESnookerMove`` with the same draws and arithmetic, vectorised where exact.

    Per walker emcee draws one ``randint`` per complementary set and shuffles the
    three picks; both are masked-rejection draws of 32-bit words from the
    ``RandomState``'s MT19937 (frozen by numpy's stream-compatibility policy), which
    :func:`_bounded_draws` reproduces for all walkers at once and shuffling the
    pick indices orders them as emcee's shuffle orders the rows. The dot products
    stay per-walker 1-D ``dot`` calls, as in emcee (a batched product may round
    differently); the rest is done for all walkers at once. The proposal equals
    emcee's bit for bit (tests/test_speed_equivalence.py).
    """

    def get_proposal(self, s, c, random):
        ns, ndim = s.shape
        sizes = [len(cj) for cj in c]
        if min(sizes) == 0:
            # Fewer than four walkers: emcee's own move refuses (randint of an empty set).
            return super().get_proposal(s, c, random)
        pool = np.concatenate(c, axis=0)
        offsets = np.cumsum([0] + sizes[:-1])
        # Per walker: randint(n_j) for the three sets, then shuffle's random_interval(2)
        # and random_interval(1), i.e. (max, mask) = (n_j - 1, mask), (2, 3), (1, 1).
        per_walker = [(n - 1, _mask(n - 1)) for n in sizes] + [(2, 3), (1, 1)]
        values = np.array(_bounded_draws(random, per_walker * ns), dtype=np.intp).reshape(ns, 5)
        draws = values[:, :3] + offsets
        # Slot k of walker i holds the pick from set orders[i, k].
        orders = _SHUFFLED_3[values[:, 3], values[:, 4]]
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


_SHUFFLED_3 = _shuffled_3()


def _mask(value: int) -> int:
    """Smallest ``2^k - 1 >= value`` (numpy's ``gen_mask``)."""
    value = int(value)
    for shift in (1, 2, 4, 8, 16, 32):
        value |= value >> shift
    return value


def _bounded_draws(random: np.random.RandomState, requests: list[tuple[int, int]]) -> list[int]:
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
def _nondiagonal_pairs(n: int) -> np.ndarray:
    """Index pairs (i, j), i != j, in emcee's order (``emcee.moves.de._get_nondiagonal_pairs``)."""
    rows, cols = np.tril_indices(n, -1)
    return np.column_stack([np.concatenate([rows, cols]), np.concatenate([cols, rows])])


def _moves(name: str):
    """Return the emcee moves: the stretch move (None), or differential evolution with snooker."""
    if name == "stretch":
        return None
    # emcee documentation's mixture for correlated, non-Gaussian targets.
    return [(_DEMove(), 0.8), (_DESnookerMove(), 0.2)]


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
