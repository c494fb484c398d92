"""A decision quantity as the target: the width of the force read back from a reading.

A calibrated sensor turns a capacitance reading ``y`` at an unknown force ``F`` into the
posterior predictive of ``F`` (the readout, :class:`bayes_tactile.predict.batch.ForceReadout`).
The utility of a calibration plan ``d`` is::

    u(d) = E_{theta_n, y_d} [ 1/J sum_j ( W_j(belief) - W_j(belief | y_d) ) ]

the expected reduction of the width ``W_j`` of the central ``level`` interval of the
force read back from a reading at ``F_j``, the midpoints of ``J`` equal cells of
``[a, b]``: newtons, 0 for the empty plan, a Bayes risk reduction (Lindley 1972;
Chaloner & Verdinelli 1995). Estimated by preposterior simulation:

* for each outer draw ``theta_n`` the plan's readings ``y_d`` are simulated as for the
  EIG (:class:`ForceWidthMC` subclasses :class:`~bayes_tactile.workflows.plan.eig.NestedMC`:
  the same noise, common random numbers), and one use-time reading ``y_nj`` per force;
* the posterior after ``y_d`` is the M inner draws reweighted by ``p(y_d | theta_m)``
  (self-normalised importance sampling); a median effective sample size below
  ``min_ess`` is flagged ``COLLAPSED`` (weighted quantiles carry an O(1/ESS) bias);
* the read-back of ``y_nj`` is the readout's own importance samples
  (:meth:`~bayes_tactile.predict.batch.ForceReadout.importance_samples`, force prior
  uniform in ``K = F / mu0``, the draws mixed with equal weights; a draw whose weights
  are far from 1, where the readout would use its grid method, is normalised within
  itself). The plan changes only the draws' weights, so the samples are drawn and
  sorted once; the width is the distance between the weighted ``(1 - level)/2`` and
  ``(1 + level)/2`` quantiles, as the readout computes them;
* the SE is ``sd / sqrt(N)`` over the outer draws, paired between plans; the shared
  inner draws' own error is not in it.

Only the part of the width from the calibration's uncertainty shrinks; the reading's
own noise through the curve's slope stays, so ``W(belief | y_d)`` tends to that floor.
A quantile interval, not ``3.29 sd``: a few draws whose curve is flat near the reading
put heavy tails on the read-back. tests/test_plan_decision.py checks the estimator on a
linear-Gaussian toy where the width after ``n`` readings is closed form.
"""

from __future__ import annotations

import dataclasses
from collections.abc import Callable, Mapping, Sequence

import numpy as np
from numpy.typing import NDArray

from bayes_tactile.inference.draws import Draws
from bayes_tactile.inference.likelihood import LikelihoodConfig
from bayes_tactile.physics import model
from bayes_tactile.physics.design import SensorDesign
from bayes_tactile.predict.batch import ForceReadout
from bayes_tactile.predict.curves import U_MIN_OVER_H
from bayes_tactile.rundir.readout import MIN_REACHING
from bayes_tactile.workflows.plan.config import PlanConfig, PlanConfigError
from bayes_tactile.workflows.plan.eig import (
    NestedMC,
    ObservableArrays,
    PairedEstimate,
    standard_error,
)

Array = NDArray[np.float64]


def force_nodes(force_range: tuple[float, float], count: int) -> Array:
    """Midpoints of ``count`` equal cells of ``[a, b]``, newtons, shape (count,)."""
    a, b = force_range
    return a + (np.arange(count) + 0.5) * (b - a) / count


@dataclasses.dataclass(frozen=True)
class ReadoutArrays:
    """The read-back of one use-time reading per (force, outer draw), as weighted samples.

    ``value`` (J, N, S), float32: read-back force samples of the reading at ``forces[j]``
    under outer draw ``n``, minus ``forces[j]``, ascending; ``draw`` the inner draw behind
    each sample, ``weight`` its weight within the draw; ``renormalised`` the share of
    (reading, inner draw) pairs normalised within the draw (:func:`readout_arrays`).
    """

    forces: Array
    value: NDArray[np.float32]
    draw: NDArray[np.int32]
    weight: NDArray[np.float32]
    level: float
    renormalised: float = 0.0

    @classmethod
    def from_samples(
        cls, forces: Array, samples: Array, weight: Array, level: float
    ) -> ReadoutArrays:
        """From samples of shape (J, N, M, per_draw), newtons, and their weights."""
        forces = np.asarray(forces, dtype=float)
        J, N, M, per = np.shape(samples)
        value = (np.asarray(samples, dtype=float) - forces[:, None, None, None]).reshape(
            J, N, M * per
        )
        draw = np.broadcast_to(np.repeat(np.arange(M, dtype=np.int32), per), value.shape)
        order = np.argsort(value, axis=-1, kind="stable")
        return cls(
            forces,
            np.take_along_axis(value, order, axis=-1).astype(np.float32),
            np.take_along_axis(draw, order, axis=-1),
            np.take_along_axis(
                np.asarray(weight, dtype=float).reshape(J, N, M * per), order, axis=-1
            ).astype(np.float32),
            float(level),
        )

    @property
    def shape(self) -> tuple[int, int, int]:
        """``(J, N, M)``."""
        return self.value.shape[0], self.value.shape[1], int(self.draw.max()) + 1


def readout_arrays(
    draws: Mapping[str, np.ndarray],
    design: SensorDesign,
    likelihood: object,
    forces: Array,
    outer: np.ndarray,
    inner: np.ndarray,
    *,
    seed: int,
    level: float = 0.90,
) -> ReadoutArrays:
    """The sensor's read-back samples (module docstring) of the outer and inner draws."""

    def pick(idx: np.ndarray) -> dict[str, np.ndarray]:
        return {k: np.asarray(v)[idx] for k, v in draws.items()}

    rng = np.random.default_rng([seed, 3])
    truth = ForceReadout(pick(outer), design, likelihood, rng, per_draw=1)
    read = ForceReadout(pick(inner), design, likelihood, rng)
    per_draw = read.per_draw
    forces = np.asarray(forces, dtype=float)
    mean_true = truth.mean_reading(forces[:, None] / truth.mu0[None, :])  # (J, N)
    noisy = truth.noise.rvs(np.random.default_rng([seed, 4]), mean_true.T, truth.sigma, truth.nu).T
    # A reading of the wrong sign would be a capacitance increase: kept just below 0.
    y = np.minimum(noisy, -np.finfo(float).tiny)
    J, N, M = forces.size, outer.size, inner.size
    samples = np.empty((J, N, M, per_draw))
    weight = np.empty((J, N, M, per_draw))
    # Fresh proposal draws per reading: the readout's error is then inside the outer SE.
    proposal = np.random.default_rng([seed, 5])
    refit = 0
    for j in range(J):
        for n in range(N):
            K, w = read.importance_samples(float(y[j, n]), proposal)
            # Each draw weighs 1 in the mixture; where its evidence-normalised weights are
            # far off (a curve bent over the noise width) it is normalised within itself.
            total = w.sum(axis=1)
            off = (total > 0) & ((total > 2 * per_draw) | (total < per_draw / 2))
            if off.any():
                refit += int(np.count_nonzero(off))
                w[off] *= per_draw / total[off, None]
            samples[j, n] = read.mu0[:, None] * K
            weight[j, n] = w
    arrays = ReadoutArrays.from_samples(forces, samples, weight, level)
    return dataclasses.replace(arrays, renormalised=refit / (J * N * M))


def check_force_interval(
    cfg: PlanConfig,
    draws: Mapping[str, np.ndarray],
    design: SensorDesign,
    likelihood: LikelihoodConfig,
) -> None:
    """Refuse a force-interval target the belief cannot read back.

    The readout needs the capacitance observable, and at least
    :data:`~bayes_tactile.rundir.readout.MIN_REACHING` of the draws must produce both ends
    of the range within ``mu0 K(U_lo)`` to ``mu0 K(0.5 H)`` (the force does not vanish as
    ``U -> 0``, eq. 7).
    """
    fi = cfg.force_interval
    if fi is None:
        return
    a, b = fi.force_range
    key = f"{cfg.source}: target.force_interval.range = [{a:g}, {b:g}] N"
    if "dC" not in likelihood.names():
        raise PlanConfigError(
            f"{key}: the read-back force needs capacitance readings, and the belief's "
            f"likelihood has only {list(likelihood.names())}; allowed: a run fitting dC"
        )
    K_lo, K_hi = model.force_per_mu0(np.array([U_MIN_OVER_H, 0.5]) * design.H, design)
    mu0 = Draws.of(draws).mu0
    low, high = mu0 * K_lo, mu0 * K_hi
    # The forces every draw but the 1% can produce: [99th pct of F(0+), 1st pct of F(U_max)].
    least = float(np.quantile(low, MIN_REACHING))
    most = float(np.quantile(high, 1 - MIN_REACHING))
    allowed = (
        f"a range within [{least:.3g}, {most:.3g}] N"
        if least < most
        else f"no range under this belief (the forces its draws reach share none: 99% reach "
        f"only above {least:.3g} N at U -> 0 or only below {most:.3g} N at 0.5 H); a narrower "
        "belief, such as a finished run"
    )
    for end, share, side in ((a, np.mean(low <= a), "below"), (b, np.mean(high >= b), "above")):
        if share < MIN_REACHING:
            raise PlanConfigError(
                f"{key}: only {100 * share:.3g}% of the belief's draws can produce {end:g} N "
                f"within 0 < U <= 0.5 H (at least {100 * MIN_REACHING:g}% needed; the model's "
                f"force does not vanish as U -> 0, eq. 7, and the readout stops at 0.5 H), "
                f"{side} the range they can; allowed: {allowed}"
            )


@dataclasses.dataclass(frozen=True)
class WidthEstimate(PairedEstimate):
    """The expected reduction of the read-back width (N), per outer draw in ``values``.

    ``after`` the width after the plan per outer draw, ``ess`` the inner weights' effective
    sample size, ``by_force`` the expected width after the plan at each force.
    """

    after: Array
    ess: Array
    by_force: Array

    @property
    def width(self) -> float:
        """Expected read-back width after the plan, averaged over the forces, N."""
        return float(np.mean(self.after))

    @property
    def width_se(self) -> float:
        """Outer Monte Carlo SE of :attr:`width`, N."""
        return standard_error(self.after)


class ForceWidthMC(NestedMC):
    """Expected reduction of the force read-back width of plans of readings.

    As :class:`NestedMC`, with ``readout(outer_indices, inner_indices) -> ReadoutArrays``
    the use-time read-back (:func:`readout_arrays`, or a closed form for a toy). Memory:
    12 J N M per_draw bytes for the read-back samples.
    """

    uses_conditional = False

    def __init__(
        self,
        observables: Sequence[ObservableArrays],
        outer: int,
        inner: int,
        seed: int,
        readout: Callable[[np.ndarray, np.ndarray], ReadoutArrays],
    ) -> None:
        super().__init__(observables, outer, inner, seed)
        self.readout = readout(self.outer, self.inner)
        shape = (self.readout.forces.size, self.N, self.M)
        if self.readout.shape != shape:
            raise ValueError(f"readout arrays for (J, N, M) = {self.readout.shape}; need {shape}")
        self._rows = np.arange(self.N)
        # Index of (outer n, inner draw) in the flattened (N, M) weights, per sample.
        index = np.dtype(np.int32 if self.N * self.M < 2**31 else np.int64)
        self._flat = (
            self.readout.draw.astype(index) + (self._rows * self.M).astype(index)[None, :, None]
        )
        self.before = self.widths(np.zeros((self.M, self.N)))[0]

    def widths(self, log_lik: Array) -> tuple[Array, Array]:
        """Widths (J, N) and ESS (N,) for the log weights ``log_lik[m, n]`` of the inner draws."""
        top = np.max(log_lik, axis=0)
        if not np.all(np.isfinite(top)):
            raise FloatingPointError(
                "width estimate not finite: a simulated plan has zero density under every "
                "inner draw; raise the inner sample size"
            )
        w = np.exp(log_lik - top)
        ess = w.sum(axis=0) ** 2 / np.sum(w * w, axis=0)
        by_outer = np.ascontiguousarray(w.T, dtype=np.float32).ravel()  # (N M,)
        r = self.readout
        lo_p, hi_p = 0.5 - r.level / 2, 0.5 + r.level / 2
        out = np.empty((r.forces.size, self.N))
        last = r.value.shape[2] - 1
        for j in range(r.forces.size):
            # The readout's quantiles: the first sample whose weighted CDF reaches p.
            cdf = np.take(by_outer, self._flat[j]) * r.weight[j]
            np.cumsum(cdf, axis=1, out=cdf)
            total = cdf[:, -1:]
            lo = np.minimum(np.count_nonzero(cdf < lo_p * total, axis=1), last)
            hi = np.minimum(np.count_nonzero(cdf < hi_p * total, axis=1), last)
            out[j] = r.value[j][self._rows, hi] - r.value[j][self._rows, lo]
        return out, ess

    def _estimate(self, marg: Array, cond: list[Array] | None, own: Array) -> WidthEstimate:
        after, ess = self.widths(marg)
        return WidthEstimate(
            np.mean(self.before - after, axis=0),
            np.mean(after, axis=0),
            ess,
            np.mean(after, axis=1),
        )
