"""Choosing the readings: greedy sequential selection, and exhaustive search to judge it.

Greedy selection adds, one reading at a time, the candidate depth that raises the
plan's utility most (repeats allowed): the EIG of
:class:`~bayes_tactile.workflows.plan.eig.NestedMC` or the width reduction of
:class:`~bayes_tactile.workflows.plan.decision.ForceWidthMC`. Neither is submodular in
general for a non-linear model, so greedy is not guaranteed within ``1 - 1/e`` of the
optimum; :func:`exhaustive` measures its loss on a small case (tests/test_plan.py).

A step is *resolved* when the paired SE of best minus runner-up is at most
``max_se_fraction`` of that difference; an unresolved step may lose at most the
difference plus a few SE (:meth:`Step.loss_bound`).
"""

from __future__ import annotations

import dataclasses
import itertools
import math
from collections.abc import Sequence
from concurrent.futures import Executor, ThreadPoolExecutor

import numpy as np

from bayes_tactile.workflows.plan.eig import NestedMC, PairedEstimate


@dataclasses.dataclass(frozen=True)
class Step:
    """One greedy step: reading ``index`` (1-based) at candidate ``choice``.

    ``totals``: the utility of the plan plus one reading at each candidate; ``gains`` and
    ``gain_se`` over the plan before; ``margin`` and ``margin_se`` of the choice over the
    ``runner_up`` (None with one candidate).
    """

    index: int
    choice: int
    totals: tuple[PairedEstimate, ...]
    gains: np.ndarray
    gain_se: np.ndarray
    runner_up: int | None
    margin: float
    margin_se: float
    resolved: bool

    @property
    def total(self) -> PairedEstimate:
        """Utility of the plan up to and including this step."""
        return self.totals[self.choice]

    def loss_bound(self, z: float = 2.0) -> float:
        """Utility this step may lose to MC error: 0 when resolved, else margin + z SE."""
        return 0.0 if self.resolved else max(0.0, self.margin) + z * self.margin_se


def greedy(nmc: NestedMC, budget: int, max_se_fraction: float, workers: int = 1) -> list[Step]:
    """Choose ``budget`` readings greedily; ``nmc`` ends holding the chosen plan.

    ``workers`` threads evaluate a step's candidates (numpy releases the GIL in the
    O(N M) array work; the result does not depend on it).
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


def exhaustive(nmc: NestedMC, budget: int) -> list[tuple[tuple[int, ...], PairedEstimate]]:
    """Utility of every plan of ``budget`` readings (repeats allowed, paired), best first."""
    rows = [
        (plan, nmc.evaluate(plan))
        for plan in itertools.combinations_with_replacement(range(nmc.ncandidates), budget)
    ]
    rows.sort(key=lambda row: -row[1].value)
    return rows


def plan_counts(plan: Sequence[int], ncandidates: int) -> np.ndarray:
    """Readings per candidate, shape (ncandidates,)."""
    return np.bincount(np.asarray(plan, dtype=int), minlength=ncandidates)
