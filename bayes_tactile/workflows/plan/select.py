"""Choosing the readings: greedy sequential selection, and exhaustive search to judge it.

Greedy selection adds, one reading at a time, the candidate depth whose reading
raises the plan's utility most (repeats allowed): the EIG of
:class:`~bayes_tactile.workflows.plan.eig.NestedMC`, or the expected reduction of the
force read-back width of :class:`~bayes_tactile.workflows.plan.decision.ForceWidthMC`
(any estimator with the same methods, whose estimates have ``value`` and ``minus``).
Neither is submodular in general for a non-linear model, so greedy is not guaranteed
within ``1 - 1/e`` of the optimum; its loss against exhaustive search over every
multiset is what :func:`exhaustive` measures on a small case (tests/test_plan.py).

A step is *resolved* when the SE of the paired difference between the best and the
runner-up candidate is at most ``max_se_fraction`` of that difference: the Monte
Carlo error cannot then have swapped them. An unresolved step is reported as such;
the utility lost by picking the wrong one of the two is then at most the difference plus
a few SE, and :attr:`Step.loss_bound` states it.
"""

from __future__ import annotations

import dataclasses
import itertools
import math
from collections.abc import Sequence
from concurrent.futures import Executor, ThreadPoolExecutor

import numpy as np

from bayes_tactile.workflows.plan.eig import NestedMC, Utility


@dataclasses.dataclass(frozen=True)
class Step:
    """One greedy step.

    Attributes
    ----------
    index : int
        Reading number, 1-based.
    choice : int
        Candidate index chosen.
    totals : tuple of estimates
        Utility (EIG, nats; or width reduction, N) of the plan so far plus one
        reading at each candidate.
    gains : ndarray, shape (ncandidates,)
        Gain of each candidate over the plan before this step, nats.
    gain_se : ndarray, shape (ncandidates,)
        Paired SE of each gain, nats.
    runner_up : int or None
        The second-best candidate (None with one candidate).
    margin, margin_se : float
        Utility of best minus runner-up and its paired SE.
    resolved : bool
        ``margin_se <= max_se_fraction * margin``.
    """

    index: int
    choice: int
    totals: tuple[Utility, ...]
    gains: np.ndarray
    gain_se: np.ndarray
    runner_up: int | None
    margin: float
    margin_se: float
    resolved: bool

    @property
    def total(self) -> Utility:
        """Utility of the plan up to and including this step."""
        return self.totals[self.choice]

    def loss_bound(self, z: float = 2.0) -> float:
        """Utility this step may lose to MC error: 0 when resolved, else margin + z SE."""
        return 0.0 if self.resolved else max(0.0, self.margin) + z * self.margin_se


def greedy(nmc: NestedMC, budget: int, max_se_fraction: float, workers: int = 1) -> list[Step]:
    """Choose ``budget`` readings greedily; ``nmc`` ends holding the chosen plan.

    Parameters
    ----------
    nmc : NestedMC
        Its committed plan is reset first.
    budget : int, >= 1
        Number of readings.
    max_se_fraction : float, > 0
        Resolution criterion of a step (see the module docstring).
    workers : int
        Threads evaluating the candidates of a step (numpy releases the GIL in the
        O(N M) array work; the result does not depend on it).

    Returns
    -------
    list of Step, one per reading
    """
    nmc.reset()
    steps = []
    pool = ThreadPoolExecutor(max_workers=workers) if workers > 1 else None
    try:
        for k in range(budget):
            steps.append(_step(nmc, k, max_se_fraction, pool))
            nmc.commit(steps[-1].choice)
    finally:
        if pool is not None:
            pool.shutdown()
    return steps


def _step(nmc: NestedMC, k: int, max_se_fraction: float, pool: Executor | None) -> Step:
    """Evaluate every candidate as reading ``k + 1`` and pick the best."""
    before = nmc.current()
    mapper = map if pool is None else pool.map
    totals = tuple(mapper(nmc.with_candidate, range(nmc.ncandidates)))
    means = np.array([t.value for t in totals])
    order = np.argsort(-means, kind="stable")
    best = int(order[0])
    pairs = [t.minus(before) for t in totals]
    gains = np.array([p[0] for p in pairs])
    gain_se = np.array([p[1] for p in pairs])
    if len(order) > 1:
        runner = int(order[1])
        margin, margin_se = totals[best].minus(totals[runner])
        resolved = margin_se <= max_se_fraction * margin
    else:
        runner, margin, margin_se, resolved = None, math.inf, 0.0, True
    return Step(k + 1, best, totals, gains, gain_se, runner, margin, margin_se, bool(resolved))


def exhaustive(nmc: NestedMC, budget: int) -> list[tuple[tuple[int, ...], Utility]]:
    """Utility of every plan of ``budget`` readings (repeats allowed), best first.

    Each plan is evaluated in sorted order with the same outer draws and reading-slot
    noise, so differences between plans are paired. The committed plan of ``nmc``
    is left as it was.
    """
    rows = [
        (plan, nmc.evaluate(plan))
        for plan in itertools.combinations_with_replacement(range(nmc.ncandidates), budget)
    ]
    rows.sort(key=lambda row: -row[1].value)
    return rows


def plan_counts(plan: Sequence[int], ncandidates: int) -> np.ndarray:
    """Readings per candidate, shape (ncandidates,)."""
    return np.bincount(np.asarray(plan, dtype=int), minlength=ncandidates)
