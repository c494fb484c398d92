"""The emcee driver: MAP start, K independent ensembles, run-until-converged, exact resume."""

from __future__ import annotations

import dataclasses
from collections.abc import Callable
from pathlib import Path
from typing import Any

import emcee
import numpy as np
import scipy.optimize

from bayes_tactile.inference.autocorr import integrated_time, integrated_time_ensembles
from bayes_tactile.inference.sampler import adapt
from bayes_tactile.inference.sampler.checkpoint import (
    CheckpointError,
    EnsembleChain,
    read_checkpoint,
    write_checkpoint,
)
from bayes_tactile.inference.sampler.kept import kept_steps
from bayes_tactile.inference.sampler.moves import make_moves
from bayes_tactile.inference.sampler.schedule import CheckSchedule, kept_ess
from bayes_tactile.inference.sampler.settings import SamplerSettings


@dataclasses.dataclass
class SamplingResult:
    """Everything the driver produced."""

    names: tuple[str, ...]
    chains: list[EnsembleChain]
    converged: bool
    status: str
    tau: np.ndarray
    tau_history: list[tuple[int, np.ndarray]]
    theta_map: np.ndarray
    resumed_from: int
    origin: int = 0
    stop_reason: str | None = None
    proposal_k: np.ndarray | None = None
    proposal_mode: str | None = None

    @property
    def steps(self) -> int:
        """Steps per ensemble."""
        return self.chains[0].steps

    def burn_and_thin(self) -> tuple[int, int]:
        """Burn-in and thinning of this result."""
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


#: Step of the central differences of :func:`find_map`'s gradient, prior-scaled units.
GRADIENT_STEP = 1e-6


def find_map(
    log_posterior: Callable[[np.ndarray], np.ndarray],
    prior_samples: np.ndarray,
    *,
    n_starts: int = 4,
) -> np.ndarray:
    """Maximum a-posteriori point: scipy's BFGS from the best prior draws."""
    centre, scale = _prior_scale(prior_samples)
    lp = log_posterior(prior_samples)
    finite = np.flatnonzero(np.isfinite(lp))
    if finite.size == 0:
        raise RuntimeError(
            "no prior draw has a finite log-posterior: the prior excludes every parameter "
            "value the data allow (check the prior file's bounds)"
        )
    order = finite[np.argsort(lp[finite])[::-1][:n_starts]]
    h = GRADIENT_STEP
    steps = h * np.eye(prior_samples.shape[1])

    def objective(z: np.ndarray) -> tuple[float, np.ndarray]:
        values = log_posterior(centre + scale * np.vstack([z, z + steps, z - steps]))
        value, up, down = values[0], *np.split(values[1:], 2)
        if not np.isfinite(value):
            return 1e300, np.zeros(z.size)
        gradient = np.where(
            np.isfinite(up) & np.isfinite(down),
            (up - down) / (2 * h),
            np.where(np.isfinite(up), (up - value) / h, (value - down) / h),
        )
        return -float(value), -np.where(np.isfinite(gradient), gradient, 0.0)

    results = [
        scipy.optimize.minimize(
            objective, (prior_samples[i] - centre) / scale, method="BFGS", jac=True
        )
        for i in order
    ]
    return centre + scale * min(results, key=lambda r: r.fun).x


def initial_ball(
    log_posterior: Callable[[np.ndarray], np.ndarray],
    centre: np.ndarray,
    scale: np.ndarray,
    walkers: int,
    rng: np.random.Generator,
    *,
    max_tries: int = 100,
) -> np.ndarray:
    """Walkers in a Gaussian ball ``centre + scale * N(0, 1)``, all with finite log-posterior."""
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
    """Integrated autocorrelation time of each parameter, steps (emcee's estimator)."""
    return integrated_time(chain)


class ChainStore:
    """Chains of K ensembles in one preallocated array, doubled when full."""

    def __init__(self, K: int, W: int, ndim: int, capacity: int) -> None:
        capacity = max(int(capacity), 1)
        self.chain = np.empty((K, capacity, W, ndim))
        self.log_prob = np.empty((K, capacity, W))
        self.accepted = np.zeros(K * W)
        self.steps = 0

    def reserve(self, steps: int, limit: int) -> None:
        """Make room for ``steps`` steps (doubling, capped at ``limit``)."""
        capacity = self.chain.shape[1]
        if steps <= capacity:
            return
        new = min(max(steps, 2 * capacity), max(limit, steps))
        K, _, W, ndim = self.chain.shape
        chain, log_prob = np.empty((K, new, W, ndim)), np.empty((K, new, W))
        chain[:, : self.steps] = self.chain[:, : self.steps]
        log_prob[:, : self.steps] = self.log_prob[:, : self.steps]
        self.chain, self.log_prob = chain, log_prob

    def append(self, state: emcee.State) -> None:
        """Store the walkers of ``state`` (K * W walkers) as the next step."""
        K, _, W, ndim = self.chain.shape
        self.chain[:, self.steps] = state.coords.reshape(K, W, ndim)
        self.log_prob[:, self.steps] = state.log_prob.reshape(K, W)
        self.steps += 1

    def ensemble_chains(self, random_state: Any) -> list[EnsembleChain]:
        """Views of the stored steps, one EnsembleChain per ensemble, with the sampler's state."""
        n, K = self.steps, self.chain.shape[0]
        accepted = self.accepted.reshape(K, -1)
        return [
            EnsembleChain(self.chain[k, :n], self.log_prob[k, :n], accepted[k].copy(), random_state)
            for k in range(K)
        ]


class _Run:
    """One run's sampler, chains and convergence checks, block by block."""

    def __init__(
        self,
        log_posterior: Callable[[np.ndarray], np.ndarray],
        settings: SamplerSettings,
        names: tuple[str, ...],
        store: ChainStore,
        state: emcee.State,
    ) -> None:
        self.log_posterior, self.settings, self.names = log_posterior, settings, names
        self.store, self.state = store, state
        self.origin = settings.adapt_at
        self.schedule = CheckSchedule(settings, self.origin)
        self.tau_history: list[tuple[int, np.ndarray]] = []
        self.sampler: emcee.EnsembleSampler | None = None
        self.phase = -1
        self.proposal_k: np.ndarray | None = None
        self.proposal_mode: str | None = None
        # emcee checks that a fresh start's walkers are linearly independent.
        self.check_start = store.steps == 0

    def _sampler(self) -> emcee.EnsembleSampler:
        """The sampler of the current phase: phase 1 before ``origin``, phase 2 from it."""
        s, store = self.settings, self.store
        phase = int(bool(self.origin) and store.steps >= self.origin)
        if phase != self.phase:
            K = s.ensembles
            if phase:
                # Fitted from the stored chain alone, so a resumed run refits the same.
                chains = store.chain[:, : store.steps]
                proposal = adapt.fit_proposals(chains, self.origin, store.accepted)
                if proposal is not None:
                    self.proposal_k = adapt.proposal_pareto_k(
                        proposal, chains, store.log_prob[:, : store.steps], self.origin
                    )
                # Tails lighter than the posterior's: more of emcee's moves, or those alone.
                self.proposal_mode = adapt.proposal_mode(self.proposal_k)
                moves = adapt.second_phase_moves(proposal, K, store.accepted, self.proposal_mode)
            else:
                moves = make_moves(s.moves, K, store.accepted)
            self.sampler = emcee.EnsembleSampler(
                K * s.walkers, len(self.names), self.log_posterior, moves=moves, vectorize=True
            )
            self.phase = phase
        assert self.sampler is not None
        return self.sampler

    def sample_block(self) -> None:
        """Advance to the next multiple of ``check_every`` (or ``origin``, or the cap)."""
        s, store = self.settings, self.store
        end = min((store.steps // s.check_every + 1) * s.check_every, s.max_steps)
        if self.origin and store.steps < self.origin:
            end = min(end, self.origin)
        store.reserve(end, s.max_steps)
        for state in self._sampler().sample(
            self.state,
            iterations=end - store.steps,
            store=False,
            skip_initial_state_check=not self.check_start,
        ):
            store.append(state)
        self.state = state
        self.check_start = False

    def check(self, n: int) -> bool:
        """The convergence check after step n, when due; True if converged."""
        if not (self.schedule.due(n) or n >= self.settings.max_steps):
            return False
        store, origin = self.store, self.origin
        tau = integrated_time_ensembles(store.chain[:, origin:n])
        self.tau_history.append((n, tau))
        return self.schedule.update(n, tau, lambda: kept_ess(store.chain, n, tau, origin))

    def replay_checks(self, resumed_from: int) -> bool:
        """Make the checks of the steps already done; True if one converged."""
        every, cap = self.settings.check_every, self.settings.max_steps
        ends = list(range(every, resumed_from + 1, every))
        if resumed_from >= cap and ends[-1:] != [resumed_from]:
            ends.append(resumed_from)
        for n in ends:
            if self.check(n):
                return True
            if self.schedule.stop_reason is not None:
                return False
        return False


def _show(bar: Any, schedule: Any, steps: int, done: int | None = None) -> None:
    """Advance ``bar`` by ``steps``; its total and postfix from ``schedule``."""
    if bar is None:
        return
    total = done if done is not None else schedule.expected_steps
    if total is not None and total != bar.total:
        bar.total = max(total, bar.n + steps)
    bar.set_postfix_str(schedule.describe(), refresh=False)
    bar.update(steps)
    if done is not None:
        bar.refresh()  # the last state is shown, however soon after the previous one


def _start(
    log_posterior: Callable[[np.ndarray], np.ndarray],
    names: tuple[str, ...],
    prior_sampler: Callable[[np.random.Generator, int], np.ndarray],
    settings: SamplerSettings,
    mode_objective: Callable[[np.ndarray], np.ndarray] | None,
    checkpoint: Path | None,
    fingerprint: str,
) -> tuple[_Run, np.ndarray, int]:
    """The start: the MAP, then a ball around it per ensemble, or the checkpoint's walkers."""
    K, W, ndim = settings.ensembles, settings.walkers, len(names)
    init_seq, stream_seq, *ball_seqs = np.random.SeedSequence(settings.seed).spawn(K + 2)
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
    if chains:
        for k, c in enumerate(chains):
            store.chain[k, :resumed_from] = c.chain
            store.log_prob[k, :resumed_from] = c.log_prob
            store.accepted.reshape(K, W)[k] = c.accepted
        store.steps = resumed_from
        random = np.random.RandomState()
        try:
            random.set_state(tuple(chains[0].random_state))
        except (TypeError, ValueError) as err:
            raise CheckpointError(f"{checkpoint}: unusable random state ({err})") from None
        state = emcee.State(
            store.chain[:, resumed_from - 1].reshape(K * W, ndim),
            log_prob=store.log_prob[:, resumed_from - 1].reshape(K * W),
            random_state=random.get_state(),
        )
    else:
        balls = [
            initial_ball(
                log_posterior, theta_map, settings.init_scale * scale, W, np.random.default_rng(seq)
            )
            for seq in ball_seqs
        ]
        random = np.random.RandomState(np.random.MT19937(stream_seq))
        state = emcee.State(np.concatenate(balls), random_state=random.get_state())
    return _Run(log_posterior, settings, tuple(names), store, state), theta_map, resumed_from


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
    """Sample until converged, the step cap or an early stop, checkpointing every chunk."""
    ndim = len(names)
    settings.check_memory(ndim)
    W = settings.walkers
    if W < 2 * ndim:
        raise ValueError(
            f"sampler.walkers = {W}: emcee needs at least 2 * ndim = {2 * ndim} walkers"
        )
    run, theta_map, resumed_from = _start(
        log_posterior, names, prior_sampler, settings, mode_objective, checkpoint, fingerprint
    )
    store = run.store
    converged = run.replay_checks(resumed_from)
    _show(progress_bar, run.schedule, resumed_from)
    chunks = 0
    schedule = run.schedule
    while not converged and schedule.stop_reason is None and store.steps < settings.max_steps:
        before = store.steps
        run.sample_block()
        n = store.steps
        if n % settings.check_every and n < settings.max_steps:
            _show(progress_bar, run.schedule, n - before)
            continue  # the end of phase 1 between two checks
        converged = run.check(n)
        stopped = converged or schedule.stop_reason is not None
        _show(progress_bar, run.schedule, n - before, done=n if stopped else None)
        finished = converged or schedule.stop_reason is not None or n >= settings.max_steps
        if n % settings.chunk and not finished:
            continue
        if checkpoint is not None:
            write_checkpoint(
                checkpoint,
                store.ensemble_chains(run.state.random_state),
                fingerprint,
                W,
                ndim,
                tuple(names),
            )
        chunks += 1
        if stop_after_chunks is not None and chunks >= stop_after_chunks:
            break
    if run.origin and store.steps >= run.origin:
        # A run resumed at or after its end has not built phase 2's moves; the
        # proposal and its Pareto k come from the stored chain, as in the first run.
        run._sampler()
    history = run.tau_history
    tau = history[-1][1] if history else np.full((settings.ensembles, ndim), np.nan)
    return SamplingResult(
        names=tuple(names),
        chains=store.ensemble_chains(run.state.random_state),
        converged=converged,
        status="converged" if converged else "not_converged",
        tau=tau,
        tau_history=history,
        theta_map=theta_map,
        resumed_from=resumed_from,
        origin=run.origin,
        stop_reason=schedule.stop_reason,
        proposal_k=run.proposal_k,
        proposal_mode=run.proposal_mode,
    )
