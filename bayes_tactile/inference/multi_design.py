"""Joint calibration of several sensor designs: shared material, design-specific correction."""

from __future__ import annotations

import math
from collections.abc import Sequence
from typing import Any

import numpy as np

from bayes_tactile.data.measurements import Dataset
from bayes_tactile.inference.likelihood import LikelihoodConfig
from bayes_tactile.inference.posterior import LogPosterior, natural_to_sampler, sampler_to_natural
from bayes_tactile.inference.priors.distributions import HalfNormal, LogNormal, Normal
from bayes_tactile.io.errors import ConfigError
from bayes_tactile.physics.design import SensorDesign

#: Hyperprior of the between-design sd of ``log q_d`` (partial pooling): q varies by
#: a factor of about 6 across the designs of Fig. 12, log(6) = 1.8, within 2 sd.
TAU_LOGQ_PRIOR = HalfNormal(1.0)
#: Hyperprior of the between-design sd of ``gamma_d``: Fig. 12 spans -0.27 to 0.13.
TAU_GAMMA_PRIOR = HalfNormal(0.5)


class JointLogPosterior:
    """Log-posterior over several (dataset, design) pairs with shared C1, C2."""

    def __init__(
        self,
        members: Sequence[tuple[Dataset, SensorDesign]],
        prior: Any,
        likelihood: LikelihoodConfig,
        pooling: str = "none",
    ) -> None:
        if len(members) < 2:
            raise ConfigError(f"joint mode needs at least two designs, got {len(members)}")
        if pooling not in ("none", "partial"):
            raise ConfigError(f"joint.pooling = {pooling!r}; allowed: 'none', 'partial'")
        for name in ("q", "gamma"):
            if name not in prior.free_names:
                raise ConfigError(
                    f"{prior.source}: joint mode samples {name} per design; "
                    "the prior must not fix it"
                )
        self.prior = prior
        self.likelihood = likelihood
        self.pooling = pooling
        self.parts = [LogPosterior(data, design, prior, likelihood) for data, design in members]
        self.designs = [design for _, design in members]
        self.n_designs = len(members)
        base = self.parts[0].names
        self._shared = [n for n in base if n in ("C1", "C2") or n.startswith(("sigma_F", "nu_F"))]
        self._local = [n for n in base if n not in self._shared]
        names = list(self._shared)
        for d in range(self.n_designs):
            names += [f"{n}[{d}]" for n in self._local]
        if pooling == "partial":
            names += ["mu_logq", "tau_logq", "mu_gamma", "tau_gamma"]
            q_marginal, g_marginal = prior.marginal("q"), prior.marginal("gamma")
            if not isinstance(q_marginal, LogNormal) or not isinstance(g_marginal, Normal):
                raise ConfigError(
                    f"{prior.source}: partial pooling takes its hyperpriors from a lognormal "
                    f"q and a normal gamma; found {type(q_marginal).__name__} and "
                    f"{type(g_marginal).__name__}"
                )
            # (name, hyperprior) in sampling order: the population means from the
            # prior file's marginals, the between-design sds from the stated defaults.
            self._hyper = {
                "mu_logq": Normal(math.log(q_marginal.median), q_marginal.sigma),
                "tau_logq": TAU_LOGQ_PRIOR,
                "mu_gamma": Normal(g_marginal.mu, g_marginal.sigma),
                "tau_gamma": TAU_GAMMA_PRIOR,
            }
        self.names = tuple(names)
        self.ndim = len(names)
        self.log_scale = np.array(
            [
                not (n in ("C1", "C2", "mu_logq", "mu_gamma") or n.startswith("gamma["))
                for n in names
            ]
        )
        self.sampler_names = tuple(
            f"log_{n}" if log else n for n, log in zip(names, self.log_scale, strict=True)
        )
        self._index = {n: i for i, n in enumerate(names)}

    def to_natural(self, u: np.ndarray) -> np.ndarray:
        """Sampler coordinates to natural parameters."""
        return sampler_to_natural(u, self.log_scale)

    def to_sampler(self, theta: np.ndarray) -> np.ndarray:
        """Natural parameters to sampler coordinates."""
        return natural_to_sampler(theta, self.log_scale)

    def member_theta(self, theta: np.ndarray, d: int) -> np.ndarray:
        """Columns of design ``d``'s own log-posterior, (walkers, ndim_d)."""
        cols = []
        for name in self.parts[d].names:
            key = name if name in self._shared else f"{name}[{d}]"
            cols.append(theta[:, self._index[key]])
        return np.column_stack(cols)

    def natural_log_posterior(self, theta: np.ndarray) -> np.ndarray:
        """Log-posterior of natural parameters, (walkers,); -inf, never NaN."""
        theta = np.atleast_2d(np.asarray(theta, dtype=float))
        with np.errstate(all="ignore"):
            total = np.zeros(theta.shape[0])
            shared = {n: theta[:, self._index[n]] for n in self._shared}
            total += self.prior.log_prob(shared) if shared else 0.0
            for d, _part in enumerate(self.parts):
                local = {n: theta[:, self._index[f"{n}[{d}]"]] for n in self._local}
                if self.pooling == "partial":
                    local_free = {k: v for k, v in local.items() if k not in ("q", "gamma")}
                    if local_free:
                        total += self.prior.log_prob(local_free)
                else:
                    total += self.prior.log_prob(local)
            if self.pooling == "partial":
                total += self._hierarchical(theta)
            ok = np.isfinite(total) & np.all(np.isfinite(theta), axis=1)
            out = np.full(theta.shape[0], -np.inf)
            if np.any(ok):
                ll = np.zeros(int(ok.sum()))
                for d, part in enumerate(self.parts):
                    ll += part.log_likelihood(self.member_theta(theta[ok], d))
                out[ok] = np.where(np.isfinite(total[ok] + ll), total[ok] + ll, -np.inf)
        return out

    def _hierarchical(self, theta: np.ndarray) -> np.ndarray:
        """Hyperpriors plus the per-design conditionals of q_d and gamma_d, (walkers,)."""

        def col(name: str) -> np.ndarray:
            return theta[:, self._index[name]]

        out = np.zeros(theta.shape[0])
        mu_lq, tau_lq = col("mu_logq"), col("tau_logq")
        mu_g, tau_g = col("mu_gamma"), col("tau_gamma")
        with np.errstate(all="ignore"):
            for name, hyperprior in self._hyper.items():
                out = out + hyperprior.logpdf(col(name))
            for d in range(self.n_designs):
                q, g = col(f"q[{d}]"), col(f"gamma[{d}]")
                log_q = np.log(q)
                lognormal_q = Normal.log_density(log_q, mu=mu_lq, sigma=tau_lq) - log_q
                out = out + np.where(q > 0, lognormal_q, -np.inf)
                out = out + Normal.log_density(g, mu=mu_g, sigma=tau_g)
        return out

    def __call__(self, u: np.ndarray) -> np.ndarray:
        """Log-density of sampler coordinates (with the log-transform Jacobian)."""
        u = np.atleast_2d(np.asarray(u, dtype=float))
        with np.errstate(invalid="ignore"):
            jacobian = np.where(self.log_scale, u, 0.0).sum(axis=1)
            out = self.natural_log_posterior(self.to_natural(u)) + jacobian
        return np.where(np.isnan(out), -np.inf, out)

    def mode_objective(self, u: np.ndarray) -> np.ndarray:
        """Natural-scale density at ``to_natural(u)`` (the MAP search's objective)."""
        return self.natural_log_posterior(self.to_natural(np.atleast_2d(u)))

    def sample_prior(self, rng: np.random.Generator, n: int) -> np.ndarray:
        """``n`` draws from the joint prior in sampler coordinates (MAP candidates)."""
        draws = self.prior.sample(rng, n)
        cols = {name: np.asarray(draws[name], dtype=float) for name in self._shared}
        for d in range(self.n_designs):
            own = self.prior.sample(rng, n)
            for name in self._local:
                cols[f"{name}[{d}]"] = np.asarray(own[name], dtype=float)
        if self.pooling == "partial":
            for name, hyperprior in self._hyper.items():
                cols[name] = np.asarray(hyperprior.sample(rng, n), dtype=float)
        theta = np.column_stack([cols[name] for name in self.names])
        return self.to_sampler(theta)
