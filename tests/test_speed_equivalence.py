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
* The sampler's options (the stretch move with 64 walkers, the de-snooker default)
  give the same posterior within Monte Carlo error (slow); a resume at a step cap
  off the check grid replays the same checks.
"""

from __future__ import annotations

import concurrent.futures
import dataclasses
import math
import zlib
from pathlib import Path

import numpy as np
import pytest
from scipy import special

from bayes_tactile.data.csv_reader import load_dataset
from bayes_tactile.data.measurements import dataset_from_arrays
from bayes_tactile.inference import sampler
from bayes_tactile.inference.likelihood import (
    DEFAULT_LIKELIHOOD,
    LikelihoodConfig,
    ObservableLikelihood,
)
from bayes_tactile.inference.noise import NoiseModel
from bayes_tactile.inference.posterior import LogPosterior
from bayes_tactile.inference.priors.distributions import Affine, StudentT
from bayes_tactile.inference.priors.files import load_prior, prior_from_toml
from bayes_tactile.inference.priors.joint import Prior
from bayes_tactile.inference.sampler import SamplerSettings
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


RUN_FILE = Path(__file__).resolve().parent.parent / "runs" / "paper-table1.toml"


@pytest.mark.slow
def test_stretch_with_64_walkers_and_the_de_snooker_default_give_the_same_posterior(tmp_path):
    """The option benchmarks/RESULTS.md finds fastest to a converged posterior (stretch
    move, 64 walkers) and the de-snooker x 32 default sample the same paper posterior:
    means and sds agree within 4 Monte Carlo standard errors (from each run's ESS).

    The standard error of a mean is sd / sqrt(ESS); that of an sd, relative, is
    sqrt((kurtosis - 1) / (4 ESS)) (the variance of a sample variance is
    (kurtosis - 1) sigma^4 / n), with each run's kurtosis from its kept draws: 1 /
    (2 ESS) for a normal marginal, about 1.8 times that for mu0, whose posterior has
    a kurtosis of 6-7."""
    from bayes_tactile.rundir.read import load_run

    names = ("mu0", "q", "gamma", "C1", "C2", "sigma_F", "sigma_dC")
    summaries, kurtosis = {}, {}
    for moves, walkers in (("de-snooker", 32), ("stretch", 64)):
        cfg = load_run_config(
            RUN_FILE, overrides={"moves": moves, "walkers": walkers, "progress": False}
        )
        outcome = run(cfg, out=tmp_path / moves)
        assert outcome.summary["converged"]
        summaries[moves] = outcome.summary["parameters"]
        draws = load_run(tmp_path / moves).draws(names)
        kurtosis[moves] = {
            name: float(np.mean((x - x.mean()) ** 4) / np.var(x) ** 2) for name, x in draws.items()
        }
    for name in names:
        a, b = summaries["de-snooker"][name], summaries["stretch"][name]
        mean_se = math.sqrt(a["sd"] ** 2 / a["ess_bulk"] + b["sd"] ** 2 / b["ess_bulk"])
        assert abs(a["mean"] - b["mean"]) < 4 * mean_se, (name, a, b)
        ka, kb = kurtosis["de-snooker"][name], kurtosis["stretch"][name]
        sd_rel_se = math.sqrt((ka - 1) / (4 * a["ess_bulk"]) + (kb - 1) / (4 * b["ess_bulk"]))
        assert abs(a["sd"] / b["sd"] - 1) < 4 * sd_rel_se, (name, a, b, ka, kb)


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
        stop_early=False,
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
