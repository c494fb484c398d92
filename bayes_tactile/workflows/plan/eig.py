"""Expected information gain of a measurement plan by nested Monte Carlo.

The estimator of Rainforth et al. (2018, "On nesting Monte Carlo estimators", ICML),
as ``pyro.contrib.oed.eig.nmc_eig`` writes it, for a plan of readings ``d`` (each one
indentation depth giving the observables the likelihood uses)::

    EIG(d) ~ 1/N sum_n [ log p(y_n | theta_n, d) - log 1/M sum_m p(y_n | theta_m, eta_m, d) ]

with N outer draws ``(theta_n, eta_n)`` of the belief, ``y_n`` simulated from them by
:meth:`bayes_tactile.inference.noise.NoiseModel.rvs`, and M inner draws independent of
the outer ones. ``theta`` is the target, ``eta`` the noise, so the conditional term is
``p(y_n | theta_n) = integral p(y_n | theta_n, eta) p(eta | theta_n) d eta``. Under a
posterior the noise depends on the target, and each observable's noise is integrated on
a grid of its conditional posterior ``p(eta | theta_n, D)`` (:class:`NoiseNodes`,
:func:`posterior_noise_nodes`; the observables' noise is conditionally independent given
the target). An observable without nodes takes the inner draws' noise, exact when the
noise is independent of the target (a prior belief); a fixed noise needs neither.

Reported: ``eig`` (its inner bias is positive, O(1/M)); ``se``, ``sd(v_n) / sqrt(N)``;
``eig_lower``, the prior-contrastive estimate (Foster et al. 2020, the own draw added to
the inner sum; a lower bound in expectation for a fixed noise). Plans are compared with
common random numbers (the same outer draws and the same standard noise for reading
slot ``j`` whatever its depth), so their paired SE is much smaller than either SE.
"""

from __future__ import annotations

import dataclasses
from collections.abc import Mapping, Sequence

import numpy as np
from numpy.typing import NDArray

from bayes_tactile.inference.noise import NoiseModel, noise_parameters
from bayes_tactile.physics import model
from bayes_tactile.physics.design import SensorDesign

Array = NDArray[np.float64]
#: Summed log densities of readings: marginal (M, N), conditional (or None), own (N,).
Terms = tuple[Array, list[Array] | None, Array]


@dataclasses.dataclass(frozen=True)
class ObservableArrays:
    """One observable (``"F"``, ``"dC"``) at the candidates and its noise, per draw.

    ``mean`` (ndraws, ncandidates) in SI; ``sigma`` and ``nu`` (ndraws,) the noise scale
    and Student-t degrees of freedom; ``nodes`` the noise given each draw's target (a
    posterior belief), else None: the inner draws' noise stands for it.
    """

    name: str
    mean: Array
    model: NoiseModel
    sigma: Array
    nu: Array | None = None
    nodes: NoiseNodes | None = None

    @property
    def noise_fixed(self) -> bool:
        """Whether every draw has the same noise scale and degrees of freedom."""
        same = bool(np.all(self.sigma == self.sigma[0]))
        return same and (self.nu is None or bool(np.all(self.nu == self.nu[0])))


def observable_arrays(
    draws: Mapping[str, np.ndarray],
    depths: np.ndarray,
    design: SensorDesign,
    likelihood,
    nodes: Mapping[str, NoiseNodes] | None = None,
) -> list[ObservableArrays]:
    """Model values of every draw at every candidate depth (N; F as ``C - C0``), per observable.

    ``draws`` hold ``mu0``, ``q``, ``gamma`` and the noise parameters (SI); an observable
    not in ``nodes`` (:func:`posterior_noise_nodes`) takes the inner draws' noise.
    """
    out = []
    for name in likelihood.names():
        noise, sigma, nu = noise_parameters(draws, name, likelihood)
        if name == "F":
            mean = np.asarray(draws["mu0"])[:, None] * model.force_per_mu0(depths, design)[None, :]
        else:
            amp = np.asarray(draws["q"]) * design.eps_r
            gamma = np.asarray(draws["gamma"], dtype=float)
            basis = model.capacitance_basis(depths, design)
            mean = model.capacitance_from_basis(basis, amp[:, None], gamma[:, None])
        out.append(ObservableArrays(name, mean, noise, sigma, nu, (nodes or {}).get(name)))
    return out


@dataclasses.dataclass(frozen=True)
class PairedEstimate:
    """A plan's utility as the mean of per-outer-draw ``values`` (in the utility's unit).

    Plans evaluated with the same outer draws and noise are paired (common random
    numbers): :meth:`minus` gives their difference with its SE.
    """

    values: Array

    @property
    def value(self) -> float:
        """The utility greedy selection maximises: the mean of :attr:`values`."""
        return float(np.mean(self.values))

    @property
    def se(self) -> float:
        """Outer Monte Carlo standard error of :attr:`value`."""
        return standard_error(self.values)

    def minus(self, other: PairedEstimate) -> tuple[float, float]:
        """Paired difference ``self - other`` and its SE (common random numbers)."""
        d = self.values - other.values
        return float(np.mean(d)), standard_error(d)


@dataclasses.dataclass(frozen=True)
class Estimate(PairedEstimate):
    """An EIG estimate (nats): ``values`` per outer draw, ``lower`` prior-contrastive."""

    lower: Array

    @property
    def eig(self) -> float:
        """The NMC estimate, nats: :attr:`value`."""
        return self.value

    @property
    def eig_lower(self) -> float:
        """The prior-contrastive estimate, nats (a lower bound when the noise is fixed)."""
        return float(np.mean(self.lower))

    def saturated(self, inner: int) -> bool:
        """Whether the EIG is beyond what ``inner`` draws can measure.

        The true EIG lies (in expectation, fixed noise) between the two estimates; a
        bracket over a nat wide, or a contrastive estimate within a nat of its ceiling
        ``log(M + 1)``, means the inner draws rarely explain a simulated reading.
        """
        return bool(self.eig - self.eig_lower > 1.0 or self.eig_lower > np.log(inner + 1.0) - 1.0)


def standard_error(values: Array) -> float:
    """Monte Carlo SE of the mean of independent outer draws: ``sd / sqrt(n)``."""
    return float(np.std(values, ddof=1) / np.sqrt(values.size))


@dataclasses.dataclass(frozen=True)
class NoiseNodes:
    """One observable's noise on a grid of G nodes, given each draw's target.

    ``sigma`` and ``nu`` (or None) at each node; ``log_weight`` (ndraws, G), the quadrature
    weight times ``p(eta_g | theta_n, D)``, normalised over the nodes.
    """

    sigma: Array
    nu: Array | None
    log_weight: Array


#: Nodes of a sampled noise scale (log-spaced), and of sampled degrees of freedom.
SIGMA_NODES, NU_NODES = 96, 16
#: (nodes, widening factor) of a sampled scale (True) and degrees of freedom (False).
_GRID = {True: (SIGMA_NODES, 3.0), False: (NU_NODES, 2.0)}


def _log_grid(values: Array, size: int, widen: float) -> Array:
    """``size`` log-spaced nodes over the draws' range widened by ``widen`` each side."""
    lo, hi = float(np.min(values)), float(np.max(values))
    return np.geomspace(lo / widen, hi * widen, size)


def posterior_noise_nodes(log_posterior, draws: Mapping[str, np.ndarray]) -> dict[str, NoiseNodes]:
    """The conditional noise posterior of every observable with sampled noise, on a grid.

    For draw ``n`` and node ``g``: the log-posterior (``log_posterior``, the run's) of the
    draw's parameters with that observable's noise replaced by the node, plus the log
    Jacobian of the log-spaced grid, normalised over the nodes. The other observables'
    noise cancels in the normalisation (separate likelihood factors and prior terms).
    """
    names = log_posterior.names
    theta = np.column_stack([np.asarray(draws[n], dtype=float) for n in names])
    out = {}
    for obs in log_posterior.likelihood.observables:
        sampled = [p for p in obs.sampled_parameters() if p in names]
        if not sampled:
            continue
        # The scale over three times the draws' range each side (the conditional of a
        # draw far from the centre sits above the marginal's range); nu over twice.
        grids = {
            p: _log_grid(theta[:, names.index(p)], *_GRID[p == obs.sigma_name]) for p in sampled
        }
        mesh = np.meshgrid(*grids.values(), indexing="ij")
        nodes = {p: m.ravel() for p, m in zip(grids, mesh, strict=True)}
        G = next(iter(nodes.values())).size
        log_w = np.empty((theta.shape[0], G))
        for g in range(G):
            t = theta.copy()
            jac = 0.0
            for p, v in nodes.items():
                t[:, names.index(p)] = v[g]
                jac += np.log(v[g])
            log_w[:, g] = log_posterior.natural_log_posterior(t) + jac
        log_w -= _log_mean_exp(log_w.copy(), axis=1)[:, None] + np.log(G)
        fixed = log_posterior.fixed
        sigma = nodes.get(obs.sigma_name)
        if sigma is None:
            sigma = np.full(G, float(fixed[obs.sigma_name]))
        nu = nodes.get(obs.nu_name)
        if nu is None and obs.dist.shape is not None:
            nu = np.full(G, float(fixed[obs.nu_name]))
        out[obs.observable] = NoiseNodes(sigma=sigma, nu=nu, log_weight=log_w)
    return out


def _log_mean_exp(x: Array, axis: int = 0) -> Array:
    """``log mean exp(x)`` along ``axis``, stable, in place (``x`` is overwritten)."""
    top = np.max(x, axis=axis, keepdims=True)
    safe = np.where(np.isfinite(top), top, 0.0)
    x -= safe
    np.exp(x, out=x)
    with np.errstate(divide="ignore"):
        return np.log(np.mean(x, axis=axis)) + np.squeeze(safe, axis=axis)


class NestedMC:
    """Nested Monte Carlo EIG of plans of readings, with a growing plan cached.

    The N outer and M inner draws are disjoint when there are ``N + M`` draws, else each
    set is drawn with replacement; ``seed`` seeds them and each reading slot's standard
    noise. Time and memory are O(N M) per observable and candidate. A subclass replaces
    ``_estimate`` to turn the summed log densities into another utility
    (:class:`bayes_tactile.workflows.plan.decision.ForceWidthMC`).
    """

    #: Whether ``_estimate`` needs the conditional term (sampled noise only).
    uses_conditional = True

    def __init__(
        self, observables: Sequence[ObservableArrays], outer: int, inner: int, seed: int
    ) -> None:
        self.observables = tuple(observables)
        size = self.observables[0].mean.shape[0]
        self.ncandidates = self.observables[0].mean.shape[1]
        self.seed = int(seed)
        rng = np.random.default_rng([self.seed, 0])
        if size >= outer + inner:
            perm = rng.permutation(size)
            self.outer, self.inner = perm[:outer], perm[outer : outer + inner]
            self.disjoint = True
        else:
            self.outer = rng.choice(size, outer, replace=outer > size)
            self.inner = rng.choice(size, inner, replace=inner > size)
            self.disjoint = False
        self.noise_fixed = all(o.noise_fixed for o in self.observables)
        self._with_cond = self.uses_conditional and not self.noise_fixed
        self.reset()

    @property
    def N(self) -> int:
        """Outer sample size."""
        return int(self.outer.size)

    @property
    def M(self) -> int:
        """Inner sample size."""
        return int(self.inner.size)

    def reset(self) -> None:
        """Forget the committed readings (an empty plan)."""
        self.plan: list[int] = []
        self._committed = self._zero_terms()

    def _zero_terms(self) -> Terms:
        """Zero terms; the conditional is the inner draws' noise, then each observable's nodes."""
        cond = None
        if self._with_cond:
            rows = [self.M] + [o.nodes.sigma.size for o in self.observables if o.nodes is not None]
            cond = [np.zeros((r, self.N)) for r in rows]
        return np.zeros((self.M, self.N)), cond, np.zeros(self.N)

    @staticmethod
    def _copy(terms: Terms) -> Terms:
        marg, cond, own = terms
        return marg.copy(), None if cond is None else [t.copy() for t in cond], own.copy()

    def _terms(self, c: int, slot: int) -> Terms:
        """Log densities of a reading at candidate ``c`` in reading slot ``slot``.

        ``(marginal (M, N), conditional or None, own (N,))``; the conditional is ``(M, N)``
        under the inner draws' noise, then ``(G, N)`` at each observable's noise nodes. The
        slot's noise comes from a generator seeded by the slot alone (common random numbers).
        """
        rng = np.random.default_rng([self.seed, 1, slot])
        o_idx, i_idx = self.outer, self.inner
        marg, cond, own = self._zero_terms()
        k = 0
        for obs in self.observables:
            nu_o = None if obs.nu is None else obs.nu[o_idx]
            nu_i = None if obs.nu is None else obs.nu[i_idx][:, None]
            mean_o = obs.mean[o_idx, c]
            sig_o = obs.sigma[o_idx]
            y = obs.model.rvs(rng, mean_o[:, None], sig_o, nu_o)[:, 0]
            sig_i = obs.sigma[i_idx][:, None]
            density = obs.model.prepare(y)
            with np.errstate(divide="ignore", invalid="ignore", over="ignore"):
                marg += density(obs.mean[i_idx, c][:, None], sig_i, nu_i)
                nu_own = None if nu_o is None else nu_o[None, :]
                own += density(mean_o[None, :], sig_o[None, :], nu_own)[0]
                if cond is None:
                    continue
                if obs.nodes is None:
                    cond[0] += density(mean_o[None, :], sig_i, nu_i)
                else:
                    k += 1
                    nodes = obs.nodes
                    nu_g = None if nodes.nu is None else nodes.nu[:, None]
                    cond[k] += density(mean_o[None, :], nodes.sigma[:, None], nu_g)
        return marg, cond, own

    def _log_conditional(self, cond: list[Array]) -> Array:
        """``log p(y_n | theta_n)`` from the conditional terms (overwritten), shape (N,)."""
        out = _log_mean_exp(cond[0])
        with_nodes = [o.nodes for o in self.observables if o.nodes is not None]
        for nodes, terms in zip(with_nodes, cond[1:], strict=True):
            terms += nodes.log_weight[self.outer].T
            # The weights are normalised: log sum exp = log mean exp + log G.
            out += _log_mean_exp(terms) + np.log(terms.shape[0])
        return out

    def _estimate(self, marg: Array, cond: list[Array] | None, own: Array) -> PairedEstimate:
        """Estimate from the summed log densities (``marg`` and ``cond`` are overwritten)."""
        log_marginal = _log_mean_exp(marg)
        log_cond = own if cond is None else self._log_conditional(cond)
        values = log_cond - log_marginal
        # Prior-contrastive: the own draw joins the M inner ones.
        pooled = np.logaddexp(log_marginal + np.log(self.M), own) - np.log(self.M + 1.0)
        lower = log_cond - pooled
        if not np.all(np.isfinite(values)):
            raise FloatingPointError(
                "EIG estimate not finite: a simulated reading has zero density under every "
                "inner draw; raise the inner sample size"
            )
        return Estimate(values, lower)

    def current(self) -> PairedEstimate:
        """EIG of the committed readings."""
        return self._estimate(*self._copy(self._committed))

    def _add(self, c: int, into: Terms) -> None:
        """Add the terms of a reading at candidate ``c`` in the next slot to ``into``."""
        marg, cond, own = self._terms(c, len(self.plan))
        total_marg, total_cond, total_own = into
        total_marg += marg
        if cond is not None and total_cond is not None:
            for total, new in zip(total_cond, cond, strict=True):
                total += new
        total_own += own

    def with_candidate(self, c: int) -> PairedEstimate:
        """EIG of the committed readings plus one reading at candidate ``c``."""
        terms = self._copy(self._committed)
        self._add(c, terms)
        return self._estimate(*terms)

    def commit(self, c: int) -> None:
        """Add a reading at candidate ``c`` to the plan."""
        self._add(c, self._committed)
        self.plan.append(int(c))

    def evaluate(self, plan: Sequence[int]) -> PairedEstimate:
        """EIG of a whole plan (candidate indices), from scratch; the committed plan is kept."""
        saved = (list(self.plan), self._committed)
        self.reset()
        try:
            for c in plan:
                self.commit(c)
            return self.current()
        finally:
            self.plan, self._committed = saved
