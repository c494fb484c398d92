"""The optimised numerics equal straightforward references, bit for bit where promised.

* The joint prior's column density (``Prior.log_density``) equals the sum of the
  marginals' ``logpdf`` restricted by ``Prior.admissible``, on draws, support edges
  and hostile values (NaN, inf, huge, negative, subnormal), for every shipped prior
  and hand-written ones of every registry family. Both call the same family density
  (whose agreement with scipy is tests/test_priors.py's); what this checks is the
  masks, the blocks of columns and the Jacobians of the affine marginals.
* ``LogPosterior`` equals the plain composition of ``Prior.log_prob`` and each
  observable's ``NoiseModel.log_density``, written out here as a user would write it:
  what this checks is the buffers, the masks, the blocks of walkers and the Jacobian.
* ``run_ensembles`` (ensembles in lockstep, one vectorised call per sub-step, faster
  DE and snooker proposals, pipelined bookkeeping) produces the chains of emcee's own
  ``EnsembleSampler`` with emcee's own moves, run ensemble by ensemble, and stops at
  the same step.
* The batched autocorrelation time equals the per-ensemble one and emcee's.
* Where the algorithm would change (the stretch move with 64 walkers, which
  benchmarks/RESULTS.md measures as fastest to a converged posterior), the
  posterior is the same within Monte Carlo error (slow).
"""

from __future__ import annotations

import concurrent.futures
import dataclasses
import importlib.metadata
import math
import zlib
from pathlib import Path

import emcee
import h5py
import numpy as np
import pytest
from scipy import special

from bayes_tactile.data.dataset import dataset_from_arrays, load_dataset
from bayes_tactile.inference import sampler
from bayes_tactile.inference.autocorr import integrated_time, integrated_time_ensembles
from bayes_tactile.inference.convergence import ensemble_bulk_tail_ess
from bayes_tactile.inference.likelihood import (
    DEFAULT_LIKELIHOOD,
    LikelihoodConfig,
    ObservableLikelihood,
)
from bayes_tactile.inference.noise import NoiseModel
from bayes_tactile.inference.posterior import LogPosterior
from bayes_tactile.inference.priors import (
    Affine,
    Prior,
    StudentT,
    load_prior,
    prior_from_toml,
)
from bayes_tactile.inference.sampler import SamplerSettings, adapt
from bayes_tactile.inference.sampler import moves as fast_moves
from bayes_tactile.inference.sampler.lockstep import set_overlap
from bayes_tactile.physics import model
from bayes_tactile.physics.design import PAPER
from bayes_tactile.workflows.config import load_run_config
from bayes_tactile.workflows.run import run

TABLE1 = load_dataset("paper-table1")
SHIPPED = ["weakly-informative", "pdms-literature", "paper-fe"]

HAND_WRITTEN = {
    # Every family, plain and through C10 / C01 (Affine with scale 2 and -2), closed
    # and open support ends, positive parameters on [0, ...), a Student-t q prior.
    "uniform-truncnormal": """
        [C10]
        distribution = "uniform"
        lower = 10.0
        upper = 200.0
        unit = "kPa"
        [C01]
        distribution = "truncnormal"
        mu = 40.0
        sigma = 20.0
        lower = 0.0
        upper = 150.0
        unit = "kPa"
        [q]
        distribution = "uniform"
        lower = 0.0
        upper = 3.0
        unit = "1"
        [gamma]
        distribution = "student_t"
        nu = 3.0
        mu = -0.2
        sigma = 0.5
        unit = "1"
        [sigma_F]
        distribution = "truncnormal"
        mu = 0.1
        sigma = 0.5
        lower = 0.0
        unit = "N"
        [sigma_dC]
        distribution = "uniform"
        lower = 0.0
        upper = 2.0
        unit = "fF"
        [nu_dC]
        distribution = "truncnormal"
        mu = 5.0
        sigma = 5.0
        lower = 0.5
        upper = 60.0
        unit = "1"
    """,
    "lognormal-halfnormal-studentt": """
        [C10]
        distribution = "lognormal"
        median = 80.0
        sigma = 0.5
        unit = "kPa"
        [C01]
        distribution = "halfnormal"
        sigma = 50.0
        unit = "kPa"
        [q]
        distribution = "halfnormal"
        sigma = 1.0
        unit = "1"
        [gamma]
        distribution = "uniform"
        lower = -2.0
        upper = 2.0
        unit = "1"
        [sigma_F]
        distribution = "lognormal"
        median = 0.2
        sigma = 1.0
        unit = "N"
        [sigma_dC]
        distribution = "halfnormal"
        sigma = 0.5
        unit = "fF"
        [nu_F]
        distribution = "lognormal"
        median = 10.0
        sigma = 0.8
        unit = "1"
    """,
    # Four families interleaved: TruncNormal columns apart, LogNormal columns alone
    # and in a run of three, HalfNormal.
    "quadratic-families-interleaved": """
        [C1]
        distribution = "normal"
        mu = 150.0
        sigma = 80.0
        unit = "kPa"
        [C2]
        distribution = "truncnormal"
        mu = -80.0
        sigma = 30.0
        upper = 0.0
        unit = "kPa"
        [q]
        distribution = "lognormal"
        median = 0.3
        sigma = 1.0
        unit = "1"
        [gamma]
        distribution = "normal"
        mu = -0.27
        sigma = 0.3
        unit = "1"
        [sigma_F]
        distribution = "halfnormal"
        sigma = 0.5
        unit = "N"
        [nu_F]
        distribution = "truncnormal"
        mu = 5.0
        sigma = 5.0
        lower = 1.0
        unit = "1"
        [sigma_dC]
        distribution = "lognormal"
        median = 0.5
        sigma = 1.0
        unit = "fF"
        [sigma_dC_rel]
        distribution = "lognormal"
        median = 0.05
        sigma = 0.5
        unit = "1"
        [nu_dC]
        distribution = "lognormal"
        median = 10.0
        sigma = 0.8
        unit = "1"
    """,
    "student-t-moduli-fixed-q": """
        [C1]
        distribution = "student_t"
        nu = 2.5
        mu = 150.0
        sigma = 80.0
        unit = "kPa"
        [C2]
        distribution = "normal"
        mu = -80.0
        sigma = 30.0
        unit = "kPa"
        [q]
        fixed = 0.25
        unit = "1"
        [gamma]
        distribution = "normal"
        mu = -0.27
        sigma = 0.3
        unit = "1"
        [sigma_F]
        fixed = 0.2
        unit = "N"
    """,
    "fixed-C2-only-C1-sampled": """
        [C1]
        distribution = "uniform"
        lower = -500.0
        upper = 1500.0
        unit = "kPa"
        [C2]
        fixed = -79.06
        unit = "kPa"
        [q]
        distribution = "lognormal"
        median = 0.3
        sigma = 1.0
        unit = "1"
        [gamma]
        fixed = -0.27
        unit = "1"
    """,
}


@dataclasses.dataclass(frozen=True)
class SkewedStudentT(StudentT):
    """A user subclass outside the registry: the joint prior must call its own density."""

    @staticmethod
    def log_density(x, nu, mu, sigma):
        return StudentT.log_density(x, nu, mu, sigma) + np.where(x > mu, 0.1, -0.1)


def all_priors() -> dict[str, Prior]:
    priors = {name: load_prior(name) for name in SHIPPED}
    for name, text in HAND_WRITTEN.items():
        priors[name] = prior_from_toml(text, source=name)
    base = load_prior("weakly-informative")
    params = dict(base.parameters)
    params["gamma"] = SkewedStudentT(nu=4.0, mu=0.0, sigma=1.0)
    params["C2"] = Affine(SkewedStudentT(nu=3.0, mu=40e3, sigma=50e3), -2.0)
    params["C1"] = Affine(Affine(base.parameters["C1"], 0.5), 2.0)  # nested affine
    priors["user-subclass-and-nested-affine"] = Prior(source="user", parameters=params)
    return priors


PRIORS = all_priors()


def hostile_columns(prior: Prior, names: tuple[str, ...], rng, m: int = 4000) -> np.ndarray:
    """(ndim, m) values: a third prior draws, a third perturbed draws, a third with
    support edges and hostile values (NaN, inf, huge, negative, subnormal) mixed in."""
    draws = prior.sample(rng, m)
    cols = np.array([draws[n] for n in names])
    rows = rng.integers(0, 3, size=m)
    scale = np.abs(cols).mean(axis=1, keepdims=True) + 1.0
    noise = rng.normal(size=cols.shape) * scale * rng.choice([0.01, 0.3, 3.0], size=cols.shape)
    cols = np.where(rows == 1, cols + noise, cols)
    edges = [0.0, -0.0, 5e-324, -5e-324, 1e-300, -1.0, 1e308, -1e308, np.inf, -np.inf, np.nan]
    for i, name in enumerate(names):
        lo, hi = prior.parameters[name].support
        extra = [
            lo,
            hi,
            np.nextafter(lo, -np.inf),
            np.nextafter(lo, np.inf),
            np.nextafter(hi, np.inf),
        ]
        pool = np.array([*edges, *extra], dtype=float)
        hit = (rows == 2) & (rng.random(m) < 0.3)
        cols[i, hit] = rng.choice(pool, size=hit.sum())
    # C1 == C2 exactly (mu0 = 0 is outside) and C1 a rounding above or below C2.
    if "C1" in names and "C2" in names:
        i1, i2 = names.index("C1"), names.index("C2")
        k = (rows == 0) & (rng.random(m) < 0.1)
        cols[i1, k] = cols[i2, k] * rng.choice([1.0, 1 + 1e-15, 1 - 1e-15], size=k.sum())
    return cols


def marginal_terms(prior: Prior, names, cols) -> tuple[np.ndarray, np.ndarray]:
    """Each marginal's ``logpdf`` on its column, (ndim, m), and ``Prior.admissible``."""
    values = {n: cols[i] for i, n in enumerate(names)}
    terms = np.array([prior.parameters[n].logpdf(cols[i]) for i, n in enumerate(names)])
    for n, v in prior.fixed_values.items():
        values.setdefault(n, np.full(cols.shape[1], v))
    return terms, prior.admissible(values)


def assert_is_the_sum_of_the_marginals(got, terms, admissible):
    """``got`` is -inf exactly where a term is or the values are not admissible, and
    elsewhere the terms' sum to within the rounding of a sum in another order.

    Tolerance: ``Prior.log_density`` adds the same per-marginal values by family block
    and the affine marginals' ``-log|scale|`` once for all, a different order from the
    canonical one; each of the ``ndim`` additions rounds by at most half an ulp of a
    partial sum, so the two differ by at most ``ndim * eps * sum(|terms|)`` (eps the
    double's machine epsilon, 2.2e-16). Each affine marginal's logpdf itself rounds
    ``-log|scale|`` into its term, one more half ulp per term, within the same bound.
    """
    ok = np.all(np.isfinite(terms), axis=0) & admissible
    assert not np.isnan(got).any()
    np.testing.assert_array_equal(np.isneginf(got), ~ok)
    expected = terms[:, ok].sum(axis=0)
    bound = terms.shape[0] * np.finfo(float).eps * np.abs(terms[:, ok]).sum(axis=0)
    assert np.all(np.abs(got[ok] - expected) <= bound), np.max(np.abs(got[ok] - expected) / bound)


@pytest.mark.parametrize("name", list(PRIORS))
def test_the_joint_prior_density_is_the_sum_of_the_marginals(name):
    prior = PRIORS[name]
    rng = np.random.default_rng(zlib.crc32(name.encode()))
    names = prior.free_names
    cols = hostile_columns(prior, names, rng)
    with np.errstate(all="ignore"):
        terms, admissible = marginal_terms(prior, names, cols)
    got = prior.log_density(cols.T, names)
    assert np.isfinite(got).mean() > 0.05 and np.isneginf(got).mean() > 0.05
    assert_is_the_sum_of_the_marginals(got, terms, admissible)
    # Any number of rows gives the same values (nothing depends on the batch).
    for m in (1, 3, 64, 512):
        np.testing.assert_array_equal(prior.log_density(cols.T[:m], names), got[:m])
    # Any subset of the free parameters in any order (LogPosterior samples a subset).
    order = list(rng.permutation(len(names)))[: max(1, len(names) - 2)]
    if "C1" in names and "C1" not in [names[i] for i in order]:
        order.append(names.index("C1"))
    if "C2" in names and "C2" not in [names[i] for i in order]:
        order.append(names.index("C2"))
    sub = tuple(names[i] for i in order)
    with np.errstate(all="ignore"):
        terms, admissible = marginal_terms(prior, sub, cols[order])
    assert_is_the_sum_of_the_marginals(prior.log_density(cols[order].T, sub), terms, admissible)


# -- log-posterior -------------------------------------------------------------------


def reference_log_posterior(lp: LogPosterior, u: np.ndarray) -> np.ndarray:
    """The log-posterior written out plainly: ``prior.log_prob`` plus each observable's
    summed ``NoiseModel.log_density`` (whose agreement with scipy.stats is
    tests/test_likelihood.py's), plus the Jacobian."""
    u = np.atleast_2d(np.asarray(u, dtype=float))
    m = u.shape[0]
    with np.errstate(all="ignore"):
        jacobian = np.where(lp.log_scale, u, 0.0).sum(axis=1)
        theta = np.where(lp.log_scale, np.exp(np.where(lp.log_scale, u, 0.0)), u)
        values = {n: theta[:, i] for i, n in enumerate(lp.names)}
        prior_values = dict(values)
        for n, v in lp.prior.fixed_values.items():
            prior_values.setdefault(n, np.full(m, float(v)))
        log_prior = np.asarray(lp.prior.log_prob(prior_values), dtype=float)
        col = {n: theta[:, i : i + 1] for i, n in enumerate(lp.names)}
        for n, v in lp.fixed.items():
            col.setdefault(n, v)
        total = np.zeros(m)
        for obs in lp.likelihood.observables:
            y = getattr(lp.dataset, obs.observable)
            if obs.observable == "F":
                mean = (np.asarray(col["C1"]) - np.asarray(col["C2"])) * model.force_per_mu0(
                    lp.U, lp.design
                )
            else:
                plate, log_ratio = model.capacitance_basis(lp.U, lp.design)
                mean = (
                    np.asarray(col["q"])
                    * lp.design.eps_r
                    * plate
                    * np.exp(np.asarray(col["gamma"]) * log_ratio)
                )
            nu = col[obs.nu_name] if obs.dist.shape is not None else None
            dens = obs.log_density(y, mean, col[obs.sigma_name], nu)
            total = total + dens.sum(axis=1)
        ok = np.isfinite(log_prior) & np.all(np.isfinite(theta), axis=1)
        out = np.where(ok, log_prior + total, -np.inf)
        out = np.where(np.isfinite(out), out, -np.inf) + jacobian
        return np.where(np.isnan(out), -np.inf, out)


LIKELIHOODS = {
    "default": None,
    "normal-proportional-nu-sampled": LikelihoodConfig(
        (
            ObservableLikelihood("F", family="normal", noise="proportional"),
            ObservableLikelihood("dC", family="student_t", nu_sampled=True),
        )
    ),
    "fixed-sigmas": LikelihoodConfig(
        (
            ObservableLikelihood("F", family="normal", sigma=0.3),
            ObservableLikelihood("dC", family="student_t", nu=3.0, sigma=0.1e-15),
        )
    ),
    "force-only": LikelihoodConfig((ObservableLikelihood("F", family="student_t", nu=4.0),)),
    "prior-only": LikelihoodConfig(()),
}


def _config(name):
    return LIKELIHOODS[name] or DEFAULT_LIKELIHOOD


# Every shipped prior with every likelihood, and a hand-written prior with the
# likelihoods whose noise parameters it defines.
COMBINATIONS = [
    (p, lik)
    for p in [*SHIPPED, "lognormal-halfnormal-studentt"]
    for lik in LIKELIHOODS
    if set(_config(lik).sampled_parameters()) <= set(PRIORS[p].parameters)
]


@pytest.mark.parametrize("prior_name, likelihood", COMBINATIONS)
def test_log_posterior_equals_the_plain_composition(prior_name, likelihood):
    prior = PRIORS[prior_name]
    lp = LogPosterior(TABLE1, PAPER, prior, _config(likelihood))
    rng = np.random.default_rng(7)
    cols = hostile_columns(prior, lp.names, rng, m=3000)
    with np.errstate(all="ignore"):
        u = lp.to_sampler(cols.T)
    expected = reference_log_posterior(lp, u)
    got = lp(u)
    np.testing.assert_array_equal(got, expected)
    assert np.isfinite(got).any()
    # One walker at a time gives the same numbers (nothing depends on the batch).
    for i in rng.choice(u.shape[0], size=20, replace=False):
        assert lp(u[i]) == got[i] or (np.isneginf(lp(u[i])) and np.isneginf(got[i]))
    # The MAP's objective is the natural log-posterior at to_natural(u), batched
    # (walker counts below and above the observations' cache of broadcast arrays)
    # and one point at a time as Nelder-Mead calls it.
    with np.errstate(all="ignore"):
        natural = lp.natural_log_posterior(lp.to_natural(u))
    np.testing.assert_array_equal(lp.mode_objective(u), natural)
    for m in (1, 2, 64, 1500):
        np.testing.assert_array_equal(lp(u[:m]), got[:m])
        np.testing.assert_array_equal(lp.mode_objective(u[:m]), natural[:m])
    for i in rng.choice(u.shape[0], size=20, replace=False):
        np.testing.assert_array_equal(lp.mode_objective(u[i][None, :]), natural[i : i + 1])


def test_log_posterior_in_blocks_of_walkers_equals_the_plain_composition():
    """More walkers than one block (32768 elements of walkers x points): the Jacobian
    is added block by block, and the values are still the plain composition's."""
    prior = PRIORS["weakly-informative"]
    lp = LogPosterior(TABLE1, PAPER, prior, DEFAULT_LIKELIHOOD)
    m = 2 * (32768 // TABLE1.U.size) + 17
    cols = hostile_columns(prior, lp.names, np.random.default_rng(11), m=m)
    with np.errstate(all="ignore"):
        u = lp.to_sampler(cols.T)
    got = lp(u)
    np.testing.assert_array_equal(got, reference_log_posterior(lp, u))
    assert np.isfinite(got).mean() > 0.05


@pytest.mark.parametrize("prior_name, likelihood", COMBINATIONS)
def test_pointwise_into_equals_pointwise_log_likelihood_and_predictions(prior_name, likelihood):
    """The conversion's buffered path (posterior.nc's log_likelihood and the predictive's
    means): the fresh-array values bit for bit, masked values included, in float64 and
    rounded once to float32; twice in a row (the buffers are reused)."""
    prior = PRIORS[prior_name]
    lp = LogPosterior(TABLE1, PAPER, prior, _config(likelihood))
    cols = hostile_columns(prior, lp.names, np.random.default_rng(5), m=600)
    theta = cols.T
    expected = lp.pointwise_log_likelihood(theta)
    with np.errstate(all="ignore"):
        means = lp.predictions(lp.unpack(theta))
    for dtype in (np.float64, np.float32, np.float64):
        out = {obs: np.empty((len(theta), TABLE1.n), dtype) for obs in expected}
        got = lp.pointwise_into(theta, out)
        for obs, values in expected.items():
            np.testing.assert_array_equal(out[obs], values.astype(dtype))
            np.testing.assert_array_equal(got[obs], means[obs])
    assert set(lp.pointwise_into(theta)) == set(expected)


@pytest.mark.parametrize("family, nu", [("normal", None), ("student_t", 4.0), ("student_t", "var")])
def test_observation_noise_into_a_buffer_and_with_one_nu_draws_the_same_stream(family, nu):
    from bayes_tactile.inference.noise import observation_noise

    mean = np.linspace(1.0, 2.0, 40 * 7).reshape(40, 7)
    sigma = np.linspace(0.1, 0.2, 40)
    if nu == "var":
        nu = np.linspace(2.0, 9.0, 40)
    elif nu is not None:
        nu = np.full(40, nu)
    plain = np.random.default_rng(3)
    # The broadcast draws observation_noise made before it took out= and a scalar nu.
    eps = (
        plain.standard_normal(mean.shape)
        if family == "normal"
        else plain.standard_t(np.broadcast_to(nu[:, None], mean.shape))
    )
    expected = mean + sigma[:, None] * eps
    rng = np.random.default_rng(3)
    buffer = np.empty(mean.shape)
    got = observation_noise(rng, mean, family, "absolute", sigma, nu, out=buffer)
    np.testing.assert_array_equal(got, expected)
    assert plain.random() == rng.random()  # the same number of words consumed


def test_a_prepared_log_density_equals_the_formula_with_scale_per_observation():
    rng = np.random.default_rng(3)
    y = rng.normal(size=7)
    mean = rng.normal(size=(50, 7))
    sigma = np.exp(rng.normal(size=(50, 1)))
    sigma[::7] = [0.0]
    nu = np.exp(rng.normal(size=(50, 1)))
    for family, noise in (
        ("normal", "absolute"),
        ("student_t", "absolute"),
        ("normal", "proportional"),
    ):
        with np.errstate(all="ignore"):
            scale = sigma * np.abs(mean) if noise == "proportional" else sigma * np.ones_like(mean)
            z = (y - mean) / scale
            if family == "normal":
                ref = -0.5 * z * z - np.log(scale) - 0.5 * math.log(2 * math.pi)
            else:
                ref = (
                    special.gammaln(0.5 * (4.0 + 1.0))
                    - special.gammaln(0.5 * 4.0)
                    - 0.5 * np.log(4.0 * math.pi)
                    - np.log(scale)
                    - 0.5 * (4.0 + 1.0) * np.log1p(z * z / 4.0)
                )
            ref = np.where(np.isfinite(ref) & (scale > 0), ref, -np.inf)
            fixed_nu = NoiseModel(family=family, noise=noise).prepare(y, nu=4.0)(mean, sigma)
        np.testing.assert_array_equal(fixed_nu, ref)
    with np.errstate(all="ignore"):
        sampled = NoiseModel(family="student_t").prepare(y)(mean, sigma, nu)
        fixed_sigma = NoiseModel().prepare(y, sigma=0.7)(mean, None)
        plain = NoiseModel().prepare(y)(mean, 0.7 * np.ones((50, 1)))
    assert np.isfinite(sampled[1:7]).all() and np.isneginf(sampled[0]).all()
    np.testing.assert_array_equal(fixed_sigma, plain)


# -- sampler -------------------------------------------------------------------------


def _stock_moves(name):
    if name == "stretch":
        return None
    return [(emcee.moves.DEMove(), 0.8), (emcee.moves.DESnookerMove(), 0.2)]


def _plain_fits(chains, origin):
    """Phase 2's proposals written plainly: the mean and Cholesky factor of the covariance
    of each ensemble's walkers at steps origin // 2 to origin; None if one fails."""
    fits = []
    for chain in chains:
        x = chain[origin // 2 : origin].reshape(-1, chain.shape[-1])
        try:
            chol = np.linalg.cholesky(np.cov(x.T))
        except np.linalg.LinAlgError:
            return None
        fits.append(adapt.IndependenceMove(x.mean(axis=0), chol, df=5.0))
    return fits


def _plain_second_phase_step(step, fits, log_posterior, states, randoms, accepted):
    """One step of phase 2, ensemble by ensemble: the independence move as its
    Metropolis-Hastings test reads, or emcee's own sampler with DEMove or DESnookerMove
    alone, drawing from the ensemble's stream."""
    kind = adapt.CYCLE[step % len(adapt.CYCLE)]
    for k, state in enumerate(states):
        coords, log_prob, random = state.coords, state.log_prob, randoms[k]
        W, ndim = coords.shape
        if kind == "t" and fits is not None:
            q, factors = fits[k].get_proposal(coords, [], random)
            new = log_posterior(q)
            accept = factors + new - log_prob > np.log(random.rand(W))
            coords, log_prob = coords.copy(), log_prob.copy()
            coords[accept], log_prob[accept] = q[accept], new[accept]
            states[k] = emcee.State(coords, log_prob=log_prob)
            accepted[k] = accepted[k] + accept
            continue
        move = emcee.moves.DESnookerMove() if kind == "snooker" else emcee.moves.DEMove()
        s = emcee.EnsembleSampler(W, ndim, log_posterior, vectorize=True, moves=[(move, 1.0)])
        s._random = random  # the ensemble's stream, shared
        states[k] = s.run_mcmc(
            emcee.State(coords, log_prob=log_prob), 1, progress=False, skip_initial_state_check=True
        )
        accepted[k] = accepted[k] + s.backend.accepted


def _plain_kept_ess(chains, n, tau, origin):
    """The smallest bulk or tail ESS of the draws a run stopping at step n keeps: burn-in
    origin + 2 tau, thinning tau raised to keep at most 8,000 draws."""
    K, W, ndim = len(chains), chains[0].shape[1], chains[0].shape[2]
    tau_max = float(np.max(tau))
    burn = origin + math.ceil(2 * tau_max)
    thin = max(1, math.ceil(tau_max), math.ceil((n - burn) / max(1, 8000 // (K * W))))
    if n - burn < 4 * thin:
        return math.nan
    draws = np.stack([c[burn:n] for c in chains])  # (K, steps, W, ndim)
    return min(
        min(ensemble_bulk_tail_ess(draws[..., j].reshape(K, -1), W, thin=thin)) for j in range(ndim)
    )


def reference_run(log_posterior, names, prior_sampler, settings: SamplerSettings):
    """The driver written plainly: one emcee.EnsembleSampler per ensemble, stock moves,
    run_mcmc block by block, concatenated chains, tau per ensemble."""
    ndim, K, W = len(names), settings.ensembles, settings.walkers
    root = np.random.SeedSequence(settings.seed)
    init_seq, *ensemble_seqs = root.spawn(K + 1)
    prior_samples = prior_sampler(np.random.default_rng(init_seq), 2000)
    theta_map = sampler.find_map(log_posterior, prior_samples)
    q25, q75 = np.percentile(prior_samples, [25, 75], axis=0)
    centre = np.median(prior_samples, axis=0)
    scale = (q75 - q25) / 1.349
    scale = np.where(scale > 0, scale, np.maximum(np.abs(centre), 1.0))
    samplers, states, chains = [], [], []
    for k in range(K):
        s = emcee.EnsembleSampler(
            W, ndim, log_posterior, vectorize=True, moves=_stock_moves(settings.moves)
        )
        s._random = np.random.RandomState(np.random.MT19937(ensemble_seqs[k]))
        ball_rng = np.random.default_rng(ensemble_seqs[k].spawn(1)[0])
        p0 = sampler.initial_ball(
            log_posterior, theta_map, settings.init_scale * scale, W, ball_rng
        )
        samplers.append(s)
        states.append(emcee.State(p0, random_state=s.random_state))
        chains.append(np.empty((0, W, ndim)))
    accepted = [np.zeros(W) for _ in range(K)]
    origin = (
        settings.adapt_steps
        if settings.moves == "adaptive"
        and settings.max_steps >= settings.adapt_steps + settings.check_every
        else 0
    )
    previous, next_check, n = None, origin + settings.check_every, 0
    fits = None
    while n < settings.max_steps:
        steps = min(settings.check_every, settings.max_steps - n)
        if origin and n >= origin:
            if n == origin:
                fits = _plain_fits(chains, origin)
            randoms = [s._random for s in samplers]
            for i in range(steps):
                _plain_second_phase_step(
                    n + i - origin, fits, log_posterior, states, randoms, accepted
                )
                for k in range(K):
                    chains[k] = np.concatenate([chains[k], states[k].coords[None]])
            n += steps
            for k in range(K):
                states[k].random_state = randoms[k].get_state()
        else:
            for k, s in enumerate(samplers):
                s.reset()
                states[k] = s.run_mcmc(
                    states[k], steps, progress=False, skip_initial_state_check=n > 0
                )
                chains[k] = np.concatenate([chains[k], s.get_chain()])
                accepted[k] = accepted[k] + s.backend.accepted
            n += steps
        if n >= next_check or n >= settings.max_steps:
            tau = np.array([integrated_time(c[origin:]) for c in chains])
            long_enough = bool(np.all(n - origin > settings.tau_factor * tau))
            if settings.stop == "ess":
                done = (
                    long_enough and _plain_kept_ess(chains, n, tau, origin) >= settings.ess_target
                )
            else:
                # The pooled estimate: emcee's estimator over the walkers of all ensembles.
                judged = (
                    integrated_time(np.concatenate([c[origin:] for c in chains], axis=1))
                    if settings.tau_stability == "pooled"
                    else tau
                )
                done = (
                    previous is not None
                    and long_enough
                    and bool(np.all(np.abs(judged - previous) / judged < settings.tau_rtol))
                )
                previous = judged
            next_check = n + settings.check_every
            needed = origin + 0.9 * settings.tau_factor * float(np.max(tau))
            if needed > next_check:
                next_check = int(np.ceil(needed / settings.check_every) * settings.check_every)
            if done:
                return chains, accepted, states, True
    return chains, accepted, states, False


def _small_problem():
    prior = PRIORS["fixed-C2-only-C1-sampled"]
    lik = LikelihoodConfig(
        (
            ObservableLikelihood("F", family="normal", sigma=0.3),
            ObservableLikelihood("dC", family="normal", sigma=0.2e-15),
        )
    )
    lp = LogPosterior(TABLE1, PAPER, prior, lik)

    def prior_sampler(rng, n):
        return lp.to_sampler(lp.pack(prior.sample(rng, n)))

    return lp, prior_sampler


def _same_random_state(mine, theirs) -> bool:
    """Two ``RandomState.get_state()`` tuples are equal (the key is an array)."""
    return mine[0] == theirs[0] and np.array_equal(mine[1], theirs[1]) and mine[2:] == theirs[2:]


@pytest.mark.parametrize(
    "moves, walkers, max_steps, rule",
    [
        ("de-snooker", 8, 3000, "pooled"),
        ("de-snooker", 8, 3000, "each"),
        ("de-snooker", 8, 3000, "ess"),
        ("stretch", 6, 3000, "pooled"),
        ("de-snooker", 18, 300, "pooled"),
        ("adaptive", 8, 3000, "pooled"),
        ("adaptive", 8, 3000, "ess"),
        ("adaptive", 18, 600, "each"),
        ("adaptive", 8, 350, "pooled"),  # too short to adapt: de-snooker throughout
    ],
)
def test_run_ensembles_equals_emcee_run_ensemble_by_ensemble(moves, walkers, max_steps, rule):
    """Same chains, log-probabilities, acceptances and random states; same stopping step.

    ``rule``: ``"ess"`` (``stop = "ess"``), or the ``tau_stability`` of ``stop =
    "tau-stable"``. 18 walkers make snooker sub-ensembles of 5, 5, 4 and 4 (randint
    with rejection).
    """
    lp, prior_sampler = _small_problem()
    # tau_rtol = 5%: converges within a few thousand steps (the 1% default waits
    # long for the estimate of a short tau to settle).
    rule_settings = (
        {"stop": "ess"}
        if rule == "ess"
        else {"stop": "tau-stable", "tau_rtol": 0.05, "tau_stability": rule}
    )
    settings = SamplerSettings(
        ensembles=3,
        walkers=walkers,
        chunk=200,
        check_every=100,
        max_steps=max_steps,
        moves=moves,
        progress=False,
        **rule_settings,
    )
    result = sampler.run_ensembles(lp, lp.sampler_names, prior_sampler, settings)
    chains, accepted, states, converged = reference_run(
        lp, lp.sampler_names, prior_sampler, settings
    )
    assert result.converged == converged
    if max_steps == 3000:
        assert converged and result.steps < max_steps  # the rollback path ran
    for c, ref_chain, ref_acc, ref_state in zip(
        result.chains, chains, accepted, states, strict=True
    ):
        np.testing.assert_array_equal(c.chain, ref_chain)
        np.testing.assert_array_equal(c.accepted, ref_acc)
        assert _same_random_state(c.random_state, ref_state.random_state)


@pytest.mark.parametrize(
    "moves, rule_settings",
    [
        ("adaptive", {"stop": "ess"}),
        ("de-snooker", {"stop": "tau-stable", "tau_rtol": 0.05, "tau_stability": "pooled"}),
    ],
)
def test_a_run_without_overlap_is_the_run_with_it(moves, rule_settings):
    # A campaign worker with no spare core turns the overlap off (set_overlap): its
    # runs make their decisions before sampling on, with nothing to roll back. The
    # chains, acceptances, random states, tau history and stopping step are the same.
    lp, prior_sampler = _small_problem()
    settings = SamplerSettings(
        ensembles=3,
        walkers=8,
        chunk=200,
        check_every=100,
        max_steps=3000,
        moves=moves,
        progress=False,
        **rule_settings,
    )
    overlapped = sampler.run_ensembles(lp, lp.sampler_names, prior_sampler, settings)
    set_overlap(False)
    try:
        alone = sampler.run_ensembles(lp, lp.sampler_names, prior_sampler, settings)
    finally:
        set_overlap(True)
    assert overlapped.converged and alone.converged and overlapped.steps == alone.steps < 3000
    for a, b in zip(overlapped.chains, alone.chains, strict=True):
        np.testing.assert_array_equal(a.chain, b.chain)
        np.testing.assert_array_equal(a.log_prob, b.log_prob)
        np.testing.assert_array_equal(a.accepted, b.accepted)
        assert _same_random_state(a.random_state, b.random_state)
    assert len(overlapped.tau_history) == len(alone.tau_history)
    for (n, tau), (m, tau_alone) in zip(overlapped.tau_history, alone.tau_history, strict=True):
        assert n == m
        np.testing.assert_array_equal(tau, tau_alone)


@pytest.mark.parametrize("walkers", [16, 18, 20, 40])
def test_fast_moves_equal_emcee_moves(walkers):
    rng = np.random.default_rng(walkers)
    coords = rng.normal(size=(walkers, 5)) * np.exp(rng.normal(size=5))
    for ours, theirs, nsplits in (
        (fast_moves.DEMove(), emcee.moves.DEMove(), 2),
        (fast_moves.DESnookerMove(), emcee.moves.DESnookerMove(), 4),
    ):
        _same_proposals(ours, theirs, coords, nsplits, walkers)


def _same_proposals(ours, theirs, coords, nsplits, seed, repeats=20):
    """Both moves, fed the same sub-ensembles and streams, propose the same bits."""
    ours.setup(coords)
    theirs.setup(coords)
    a = np.random.RandomState(np.random.MT19937(seed))
    b = np.random.RandomState(np.random.MT19937(seed))
    for repeat in range(repeats):
        inds = np.arange(len(coords)) % nsplits
        a.shuffle(inds)
        b.shuffle(inds.copy())
        sets = [coords[inds == j] for j in range(nsplits)]
        split = repeat % nsplits
        c = sets[:split] + sets[split + 1 :]
        qa, fa = ours.get_proposal(sets[split], c, a)
        qb, fb = theirs.get_proposal(sets[split], c, b)
        np.testing.assert_array_equal(qa, qb)
        np.testing.assert_array_equal(fa, fb)
    assert a.random_sample() == b.random_sample()


@pytest.mark.parametrize(
    "walkers, a, ndim", [(6, None, 3), (16, None, 5), (17, 1.3, 4), (8, 3.0, 1)]
)
def test_stretch_move_equals_emcee_stretch_move(walkers, a, ndim):
    # The moves are written out (moves.py) so that a run need not import emcee.
    rng = np.random.default_rng(walkers)
    coords = rng.normal(size=(walkers, ndim)) * np.exp(rng.normal(size=ndim))
    kwargs = {} if a is None else {"a": a}
    ours, theirs = fast_moves.StretchMove(**kwargs), emcee.moves.StretchMove(**kwargs)
    _same_proposals(ours, theirs, coords, 2, walkers)


def test_written_out_moves_have_emcee_defaults_and_parameters():
    coords = np.zeros((10, 5))
    cases = [
        ("StretchMove", {}, ("a",)),
        ("StretchMove", {"a": 1.5, "nsplits": 3, "randomize_split": False}, ("a",)),
        ("DEMove", {}, ("sigma", "gamma0", "g0")),
        ("DEMove", {"sigma": 0.1, "gamma0": 0.3, "live_dangerously": True}, ("sigma", "g0")),
        ("DESnookerMove", {}, ("gammas",)),
        ("DESnookerMove", {"gammas": 2.0, "nsplits": 2}, ("gammas",)),  # always 4 splits
    ]
    for name, kwargs, extra in cases:
        ours, theirs = getattr(fast_moves, name)(**kwargs), getattr(emcee.moves, name)(**kwargs)
        ours.setup(coords)
        theirs.setup(coords)
        for attr in ("nsplits", "randomize_split", "live_dangerously", *extra):
            mine, emcees = getattr(ours, attr), getattr(theirs, attr)
            assert mine == emcees and type(mine) is type(emcees), (name, kwargs, attr)


@pytest.mark.parametrize("walkers", [2, 3, 5])
def test_snooker_move_with_small_sub_ensembles_is_emcees(walkers):
    # Fewer than four walkers leave a sub-ensemble empty: emcee's loop refuses
    # (randint of an empty set) unless there is no walker to move; ours must too,
    # having drawn the same words.
    rng = np.random.default_rng(walkers)
    coords = rng.normal(size=(walkers, 2))
    ours, theirs = fast_moves.DESnookerMove(), emcee.moves.DESnookerMove()
    a = np.random.RandomState(np.random.MT19937(walkers))
    b = np.random.RandomState(np.random.MT19937(walkers))
    for split in range(4):
        inds = np.arange(walkers) % 4
        sets = [coords[inds == j] for j in range(4)]
        c = sets[:split] + sets[split + 1 :]
        outcomes = []
        for move, random in ((ours, a), (theirs, b)):
            try:
                outcomes.append(move.get_proposal(sets[split], c, random))
            except ValueError as err:
                outcomes.append(str(err))
        if isinstance(outcomes[1], str):
            assert outcomes[0] == outcomes[1]
        else:
            for x, y in zip(outcomes[0], outcomes[1], strict=True):
                np.testing.assert_array_equal(x, y)
        assert a.random_sample() == b.random_sample()


def test_walkers_independent_is_emcees_on_degenerate_starts():
    rng = np.random.default_rng(7)
    good = rng.normal(size=(16, 4)) * [1e3, 1.0, 1e-6, 10.0]
    noise = rng.normal(size=16)

    def edited(fn):
        c = good.copy()
        fn(c)
        return c

    cases = {
        "independent": good,
        "nan": edited(lambda c: c.__setitem__((3, 1), np.nan)),
        "inf": edited(lambda c: c.__setitem__((0, 0), -np.inf)),
        "constant column": edited(lambda c: c.__setitem__((slice(None), 2), 3.0)),
        "duplicated column": edited(lambda c: c.__setitem__((slice(None), 3), c[:, 1])),
        "collinear columns": edited(
            lambda c: c.__setitem__((slice(None), 3), 2 * c[:, 1] - c[:, 0])
        ),
        "one walker": good[:1],
        "fewer walkers than parameters": good[:3],
        "one parameter": good[:, :1],
        "huge": good * 1e300,
        "tiny": good * 1e-300,
    }
    # Around the threshold cond <= 1e8: a column that nearly repeats another.
    for eps in (1e-6, 1e-7, 3e-8, 1e-8, 3e-9, 1e-10):
        cases[f"nearly collinear {eps:g}"] = edited(
            lambda c, eps=eps: c.__setitem__((slice(None), 3), c[:, 1] + eps * noise)
        )
    verdicts = {}
    for name, coords in cases.items():
        theirs = emcee.ensemble.walkers_independent(coords.copy())
        assert fast_moves.walkers_independent(coords.copy()) == theirs, name
        verdicts[name] = bool(theirs)
    assert verdicts["independent"] and verdicts["nearly collinear 1e-06"]
    assert not verdicts["nearly collinear 1e-10"] and not verdicts["constant column"]


def test_checkpoint_groups_are_laid_out_as_emcees_hdf_backend_reset_makes_them(tmp_path):
    # chain.h5 is written with h5py alone (no emcee import in a run); its groups must
    # be what emcee.backends.HDFBackend.reset creates, so emcee's reader reads them.
    walkers, ndim, steps = 6, 3, 4
    rng = np.random.default_rng(3)
    chains = [
        sampler.EnsembleChain(
            rng.normal(size=(steps, walkers, ndim)),
            rng.normal(size=(steps, walkers)),
            rng.integers(0, steps, size=walkers).astype(float),
            np.random.RandomState(np.random.MT19937(k)).get_state(),
        )
        for k in range(2)
    ]
    ours = tmp_path / "chain.h5"
    sampler.write_checkpoint(ours, chains, "fingerprint", walkers, ndim, ("a", "b", "c"))
    theirs = tmp_path / "emcee.h5"
    emcee.backends.HDFBackend(str(theirs), name="ensemble_0").reset(walkers, ndim)
    with h5py.File(ours, "r") as f, h5py.File(theirs, "r") as g:
        reference = g["ensemble_0"]
        for k in range(2):
            group = f[f"ensemble_{k}"]
            for name, value in reference.attrs.items():
                if name != "iteration":
                    assert group.attrs[name] == value and type(group.attrs[name]) is type(value)
            assert type(group.attrs["iteration"]) is type(reference.attrs["iteration"])
            for name, dataset in reference.items():
                mine = group[name]
                assert (mine.dtype, mine.maxshape, mine.chunks, mine.compression) == (
                    dataset.dtype,
                    dataset.maxshape,
                    dataset.chunks,
                    dataset.compression,
                )
    for k, c in enumerate(chains):
        backend = emcee.backends.HDFBackend(str(ours), name=f"ensemble_{k}", read_only=True)
        np.testing.assert_array_equal(backend.get_chain(), c.chain)
        np.testing.assert_array_equal(backend.get_log_prob(), c.log_prob)
        np.testing.assert_array_equal(backend.accepted, c.accepted)
        state = backend.random_state
        assert state[0] == c.random_state[0] and np.array_equal(state[1], c.random_state[1])
    back = sampler.read_checkpoint(
        ours, ensembles=2, walkers=walkers, ndim=ndim, fingerprint="fingerprint"
    )
    for mine, c in zip(back, chains, strict=True):
        np.testing.assert_array_equal(mine.chain, c.chain)
        assert tuple(mine.random_state[2:]) == tuple(c.random_state[2:])


def test_the_emcee_version_is_read_from_the_installed_metadata():
    # Without importing emcee (a run does not): the same version emcee reports.
    assert importlib.metadata.version("emcee") == emcee.__version__ == fast_moves.EMCEE_VERSION
    fast_moves.check_emcee_version()


@pytest.mark.parametrize("ndim", [1, 2, 6, 7, 17])
def test_rowwise_dot_is_the_per_row_dot_bit_for_bit(ndim):
    """The snooker move's one stacked matmul rounds as emcee's per-walker ``dot``s."""
    rng = np.random.default_rng(ndim)
    a = rng.normal(size=(2000, ndim)) * np.exp(3 * rng.normal(size=(2000, ndim)))
    b = rng.normal(size=(2000, ndim))
    theirs = np.array([x.dot(y) for x, y in zip(a, b, strict=True)])
    np.testing.assert_array_equal(fast_moves.rowwise_dot(a, b), theirs)


@pytest.mark.parametrize(
    "sizes, repeats, seed",
    [
        ((1, 2, 3, 5, 7, 8, 9, 1000), 50, 1),
        # Half the words rejected (513: mask 1023), and 3 in 8 (5: mask 7): several
        # rejections in a row run past the words drawn so far.
        ((513, 5, 513), 40, 2),
        ((513,), 1, 3),
        ((5, 1, 1, 513), 3, 4),
        ((8, 8, 8), 8, 5),  # the snooker draws of 32 walkers
    ],
)
def test_bounded_draws_consume_the_words_randint_and_shuffle_consume(sizes, repeats, seed):
    requests = [(n - 1, fast_moves.gen_mask(n - 1)) for n in sizes] + [(2, 3), (1, 1)]
    requests = requests * repeats
    a = np.random.RandomState(np.random.MT19937(seed))
    b = np.random.RandomState(np.random.MT19937(seed))
    ours = fast_moves.bounded_draws(a, requests)
    # Replay with the public calls: randint for the set draws, shuffle for the pairs.
    theirs = []
    i = 0
    while i < len(requests):
        top, mask = requests[i]
        if (top, mask) == (2, 3) and requests[i + 1] == (1, 1):
            order = np.arange(3)
            b.shuffle(order)
            # shuffle's swaps (2, j2) and (1, j1) leave this order; recover j2, j1.
            j2, j1 = next(
                (p, q)
                for p in range(3)
                for q in range(2)
                if list(fast_moves.SHUFFLED_3[p, q]) == list(order)
            )
            theirs += [j2, j1]
            i += 2
        else:
            theirs.append(int(b.randint(top + 1)))
            i += 1
    assert ours == theirs
    # The same number of words consumed: the streams continue alike.
    assert a.random_sample() == b.random_sample()


# -- autocorrelation -----------------------------------------------------------------


def ar1(rng, a, steps, walkers, ndim):
    x = np.empty((steps, walkers, ndim))
    x[0] = rng.standard_normal((walkers, ndim)) / np.sqrt(1 - a * a)
    eps = rng.standard_normal((steps, walkers, ndim))
    for t in range(1, steps):
        x[t] = a * x[t - 1] + eps[t]
    return x


@pytest.mark.parametrize("a, steps", [(0.9, 2000), (0.995, 400), (0.3, 60)])
def test_batched_tau_equals_per_ensemble_and_emcee(a, steps):
    """(0.995, 400): the window lies beyond the first quarter of the lags (fallback)."""
    rng = np.random.default_rng(int(a * 1000) + steps)
    chains = np.stack([ar1(rng, a, steps, 12, 3) for _ in range(3)])
    chains[1, :, 4 % 12, 0] = 1.5  # one walker that never moves in one parameter
    batched = integrated_time_ensembles(chains)
    one_by_one = np.array([integrated_time(c) for c in chains])
    np.testing.assert_allclose(batched, one_by_one, rtol=1e-12)
    theirs = np.array(
        [emcee.autocorr.integrated_time(c, tol=0, quiet=True) for c in chains[[0, 2]]]
    )
    if a < 0.99:  # emcee returns tau = 1 when no window fits the chain; we keep the last lag
        np.testing.assert_allclose(batched[[0, 2]], theirs, rtol=1e-10)


def test_synthetic_dataset_sizes_do_not_change_per_walker_values():
    """A walker's log-posterior does not depend on the other walkers of the call."""
    U = np.linspace(20e-6, 300e-6, 40)
    data = dataset_from_arrays(
        U, model.contact_force(U, 2.2e5, PAPER), model.capacitance_change(U, 0.25, -0.27, PAPER)
    )
    lp = LogPosterior(data, PAPER, load_prior("weakly-informative"), _config("default"))
    rng = np.random.default_rng(0)
    u = lp.to_sampler(lp.pack(lp.prior.sample(rng, 300)))
    whole = lp(u)
    parts = np.concatenate([lp(u[i : i + 7]) for i in range(0, 300, 7)])
    np.testing.assert_array_equal(whole, parts)


def test_reused_buffers_leave_no_trace_between_calls_or_threads():
    """At 500 points the log-posterior writes into (walkers, n) buffers kept per thread
    and walker count: calls of 64 walkers in any order, and from two threads at once,
    equal the plain composition bit for bit; the pointwise values handed out are not
    overwritten by a later call."""
    U = np.linspace(20e-6, 300e-6, 500)
    rng = np.random.default_rng(3)
    F = model.contact_force(U, 2.2e5, PAPER) * (1 + 0.05 * rng.normal(size=U.size))
    dC = model.capacitance_change(U, 0.25, -0.27, PAPER) * (1 + 0.05 * rng.normal(size=U.size))
    prior = PRIORS["weakly-informative"]
    lp = LogPosterior(dataset_from_arrays(U, F, dC), PAPER, prior, _config("default"))
    with np.errstate(all="ignore"):
        u = lp.to_sampler(hostile_columns(prior, lp.names, rng, m=640).T)
    expected = reference_log_posterior(lp, u)
    assert np.isfinite(expected).sum() > 100
    blocks = [u[i : i + 64] for i in range(0, 640, 64)]
    pointwise = lp.pointwise_log_likelihood(lp.to_natural(blocks[0]))
    kept = {k: v.copy() for k, v in pointwise.items()}

    def evaluate(order):
        return {i: lp(blocks[i]) for i in order}

    with concurrent.futures.ThreadPoolExecutor(2) as pool:
        runs = list(pool.map(evaluate, [list(range(10)) * 3, list(range(9, -1, -1)) * 3]))
    for got in runs:
        np.testing.assert_array_equal(np.concatenate([got[i] for i in range(10)]), expected)
    for k, v in kept.items():
        np.testing.assert_array_equal(pointwise[k], v)


# -- sampler options -------------------------------------------------------------------

RUN_FILE = Path(__file__).resolve().parent.parent / "runs" / "paper-table1.toml"


@pytest.mark.slow
def test_stretch_with_64_walkers_and_the_de_snooker_default_give_the_same_posterior(tmp_path):
    """The option benchmarks/RESULTS.md finds fastest to a converged posterior (stretch
    move, 64 walkers) and the de-snooker x 32 default sample the same paper posterior:
    means and sds agree within 4 Monte Carlo standard errors (from each run's ESS)."""
    summaries = {}
    for moves, walkers in (("de-snooker", 32), ("stretch", 64)):
        cfg = load_run_config(
            RUN_FILE, overrides={"moves": moves, "walkers": walkers, "progress": False}
        )
        outcome = run(cfg, out=tmp_path / moves)
        assert outcome.summary["converged"]
        summaries[moves] = outcome.summary["parameters"]
    for name in ("mu0", "q", "gamma", "C1", "C2", "sigma_F", "sigma_dC"):
        a, b = summaries["de-snooker"][name], summaries["stretch"][name]
        mean_se = math.sqrt(a["sd"] ** 2 / a["ess_bulk"] + b["sd"] ** 2 / b["ess_bulk"])
        assert abs(a["mean"] - b["mean"]) < 4 * mean_se, (name, a, b)
        sd_rel_se = math.sqrt(1 / (2 * a["ess_bulk"]) + 1 / (2 * b["ess_bulk"]))
        assert abs(a["sd"] / b["sd"] - 1) < 4 * sd_rel_se, (name, a, b)


def test_resuming_at_a_step_cap_off_the_check_grid_replays_the_last_check(tmp_path):
    """max_steps = 1050 with checks every 100: the last block has 50 steps and ends in a
    check and a checkpoint; resuming from that checkpoint replays the same checks."""
    lp, prior_sampler = _small_problem()
    # tau_factor 1000: never converged, so both runs end at the cap.
    settings = SamplerSettings(
        ensembles=2,
        walkers=6,
        chunk=500,
        check_every=100,
        max_steps=1050,
        tau_factor=1000,
        progress=False,
    )
    path = tmp_path / "chain.h5"
    first = sampler.run_ensembles(
        lp, lp.sampler_names, prior_sampler, settings, checkpoint=path, fingerprint="x"
    )
    again = sampler.run_ensembles(
        lp, lp.sampler_names, prior_sampler, settings, checkpoint=path, fingerprint="x"
    )
    assert first.steps == again.steps == again.resumed_from == 1050
    assert [n for n, _ in again.tau_history] == [n for n, _ in first.tau_history]
    assert first.tau_history[-1][0] == 1050
    np.testing.assert_allclose(again.tau, first.tau, rtol=1e-12)
    assert again.converged == first.converged
