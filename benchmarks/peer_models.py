"""The paper posterior written in NumPyro and PyMC: the worker of ``benchmarks/peers.py``.

Run in a fresh interpreter by the peers section (``python -m benchmarks.peer_models
PROBLEM.json RESULT.json``), so its start-up, the imports of the peer, compilation,
sampling and the ESS / R-hat of the result are all inside the time measured. It
imports numpy, the peer and ArviZ only, never bayes_tactile: the problem file holds
the data-only factors the package computed (``K = F / mu0`` of eq. 10, ``plate`` and
``log_ratio`` of eq. 12), the observations and the prior's numbers, so every tool
starts from the same arrays.

The posterior (runs/paper-table1.toml, SI units)::

    C1, C2 ~ Normal(0, s_C) restricted to mu0 = C1 - C2 > 0
    q ~ LogNormal(log median_q, s_q),   gamma ~ Normal(m_g, s_g)
    sigma_F ~ HalfNormal(s_F),          sigma_dC ~ HalfNormal(s_dC)
    F_i  ~ StudentT(nu, (C1 - C2) K_i, sigma_F)
    dC_i ~ Normal(q eps_r plate_i exp(gamma log_ratio_i), sigma_dC)

Two ways to write it per peer:

``user``
    As the model is first written: C1 and C2 sampled, SI units, the mu0 > 0
    restriction as a -inf potential. NUTS sees (C1, C2, log q, gamma, log sigma_F,
    log sigma_dC), the package's own sampler coordinates ``u``.
``expert``
    The reparametrisation that makes NUTS behave: ``mu0 = C1 - C2`` in kPa and the
    standardised ``t = (C1 + C2) / (sqrt(2) s_C)``; because C1 and C2 are independent
    normals of equal scale, ``mu0 ~ HalfNormal(sqrt(2) s_C)`` and ``t ~ Normal(0, 1)``
    independently (the restriction becomes the half-normal's support), and dC and
    sigma_dC in fF. NUTS sees ``z = (log mu0_kPa, t, log q, gamma, log sigma_F,
    log sigma_dC_fF)``. With ``u = (C1, C2, ...)``: ``C1 = (mu0 + sqrt(2) s_C t) / 2``,
    ``C2 = (sqrt(2) s_C t - mu0) / 2``, so ``log p_z(z) = log p_u(u) + log(mu0 / 2)
    + log(sqrt(2) s_C) + const`` (the Jacobian ``|d(C1, C2) / d(log mu0, t)| = mu0
    sqrt(2) s_C / 2``; the unit changes of mu0, dC and sigma_dC add constants only).

Both run in float64 (``jax_enable_x64``; PyMC's default floatX): the density check
against the package is at 1e-9, and sigma_dC^2 ~ 1e-32 F^2 sits near float32's
smallest normal number in the user model.
"""

from __future__ import annotations

import json
import math
import os
import sys
import time
from typing import Any

import numpy as np

#: Parameters whose bulk ESS and R-hat decide "converged": those the data inform
#: (C1 + C2, hence C1 and C2 one by one, is the prior's; see the run's identifiability).
QUALITY_PARAMETERS = ("mu0", "q", "gamma", "sigma_F", "sigma_dC")
#: The prior families the models below are written for (checked against the file).
PRIOR_FAMILIES = {
    "C1": "normal",
    "C2": "normal",
    "q": "lognormal",
    "gamma": "normal",
    "sigma_F": "halfnormal",
    "sigma_dC": "halfnormal",
}
FF = 1e-15  # farads per fF
KPA = 1e3  # pascals per kPa


def constants(problem: dict[str, Any]) -> dict[str, Any]:
    p = problem["prior"]
    if p["C1"] != p["C2"] or p["C1"]["mu"] != 0.0:
        raise ValueError("the expert model needs C1 and C2 ~ Normal(0, s) with the same s")
    return {
        "K": np.asarray(problem["K"]),
        "plate": np.asarray(problem["plate"]),
        "log_ratio": np.asarray(problem["log_ratio"]),
        "F": np.asarray(problem["F"]),
        "dC": np.asarray(problem["dC"]),
        "eps_r": float(problem["eps_r"]),
        "nu": float(problem["nu_F"]),
        "s_C": float(p["C1"]["sigma"]),
        "log_median_q": math.log(p["q"]["median"]),
        "s_q": float(p["q"]["sigma"]),
        "m_g": float(p["gamma"]["mu"]),
        "s_g": float(p["gamma"]["sigma"]),
        "s_F": float(p["sigma_F"]["sigma"]),
        "s_dC": float(p["sigma_dC"]["sigma"]),
    }


# -- NumPyro ------------------------------------------------------------------------------


def numpyro_model(variant: str, c: dict[str, Any]):
    """The model function of ``variant`` (``user`` or ``expert``) on the constants ``c``."""
    import jax.numpy as jnp
    import numpyro
    import numpyro.distributions as dist

    K, plate, log_ratio = (jnp.asarray(c[k]) for k in ("K", "plate", "log_ratio"))
    qe_plate = c["eps_r"] * plate
    if variant == "user":

        def model(F, dC):
            C1 = numpyro.sample("C1", dist.Normal(0.0, c["s_C"]))
            C2 = numpyro.sample("C2", dist.Normal(0.0, c["s_C"]))
            numpyro.factor("mu0_positive", jnp.where(C1 - C2 > 0, 0.0, -jnp.inf))
            q = numpyro.sample("q", dist.LogNormal(c["log_median_q"], c["s_q"]))
            gamma = numpyro.sample("gamma", dist.Normal(c["m_g"], c["s_g"]))
            sigma_F = numpyro.sample("sigma_F", dist.HalfNormal(c["s_F"]))
            sigma_dC = numpyro.sample("sigma_dC", dist.HalfNormal(c["s_dC"]))
            numpyro.sample("F", dist.StudentT(c["nu"], (C1 - C2) * K, sigma_F), obs=F)
            mean = q * qe_plate * jnp.exp(gamma * log_ratio)
            numpyro.sample("dC", dist.Normal(mean, sigma_dC), obs=dC)

        return model, (jnp.asarray(c["F"]), jnp.asarray(c["dC"]))
    sqrt2_s = math.sqrt(2.0) * c["s_C"]
    K_kpa, qe_plate_ff = K * KPA, qe_plate / FF

    def model(F, dC_ff):
        mu0_kpa = numpyro.sample("mu0_kPa", dist.HalfNormal(sqrt2_s / KPA))
        numpyro.sample("t", dist.Normal(0.0, 1.0))
        q = numpyro.sample("q", dist.LogNormal(c["log_median_q"], c["s_q"]))
        gamma = numpyro.sample("gamma", dist.Normal(c["m_g"], c["s_g"]))
        sigma_F = numpyro.sample("sigma_F", dist.HalfNormal(c["s_F"]))
        sigma_dC_ff = numpyro.sample("sigma_dC_fF", dist.HalfNormal(c["s_dC"] / FF))
        numpyro.sample("F", dist.StudentT(c["nu"], mu0_kpa * K_kpa, sigma_F), obs=F)
        mean = q * qe_plate_ff * jnp.exp(gamma * log_ratio)
        numpyro.sample("dC_fF", dist.Normal(mean, sigma_dC_ff), obs=dC_ff)

    return model, (jnp.asarray(c["F"]), jnp.asarray(c["dC"] / FF))


#: NUTS options per variant: the user takes the defaults; the expert adapts a dense
#: mass matrix (log q and gamma are strongly correlated) and a smaller step (the
#: posterior of the noise scales narrows towards zero: fewer divergences). NumPyro's
#: default on one CPU device runs the chains one after the other; the expert runs the
#: four in one vectorised kernel (one compilation; about 1.5x less wall time here).
OPTIONS = {
    "user": {"dense": False, "target_accept": 0.8},
    "expert": {"dense": True, "target_accept": 0.9, "chain_method": "vectorized"},
}


def numpyro_sample(variant: str, c: dict[str, Any], tune: int, draws: int, seed: int, opts):
    """4 NUTS chains; returns ``{parameter: (4, draws)}`` natural-scale draws and divergences."""
    import jax
    from numpyro.infer import MCMC, NUTS

    model, data = numpyro_model(variant, c)
    method = opts.get("chain_method", "sequential")
    kernel = NUTS(model, dense_mass=opts["dense"], target_accept_prob=opts["target_accept"])
    mcmc = MCMC(
        kernel,
        num_warmup=tune,
        num_samples=draws,
        num_chains=4,
        chain_method=method,
        progress_bar=False,
    )
    mcmc.run(jax.random.PRNGKey(seed), *data)
    s = {k: np.asarray(v) for k, v in mcmc.get_samples(group_by_chain=True).items()}
    divergences = int(np.asarray(mcmc.get_extra_fields()["diverging"]).sum())
    return _natural_draws(variant, s, c), divergences


def numpyro_log_density(variant: str, c: dict[str, Any], z: np.ndarray) -> np.ndarray:
    """``-potential_energy`` (what NUTS samples) at unconstrained points ``z`` (m, 6)."""
    import jax
    import jax.numpy as jnp
    from numpyro.infer.util import potential_energy

    model, data = numpyro_model(variant, c)
    names = _SITES[variant]

    def one(row):
        params = {n: row[i] for i, n in enumerate(names)}
        return -potential_energy(model, data, {}, params)

    return np.asarray(jax.jit(jax.vmap(one))(jnp.asarray(z)))


# -- PyMC ---------------------------------------------------------------------------------


def pymc_model(variant: str, c: dict[str, Any]):
    """The PyMC model of ``variant`` on the constants ``c``."""
    import pymc as pm
    import pytensor.tensor as pt

    qe_plate = c["eps_r"] * c["plate"]
    with pm.Model() as m:
        if variant == "user":
            C1 = pm.Normal("C1", 0.0, c["s_C"])
            C2 = pm.Normal("C2", 0.0, c["s_C"])
            pm.Potential("mu0_positive", pt.switch(C1 - C2 > 0, 0.0, -np.inf))
            q = pm.LogNormal("q", c["log_median_q"], c["s_q"])
            gamma = pm.Normal("gamma", c["m_g"], c["s_g"])
            sigma_F = pm.HalfNormal("sigma_F", c["s_F"])
            sigma_dC = pm.HalfNormal("sigma_dC", c["s_dC"])
            pm.StudentT("F", nu=c["nu"], mu=(C1 - C2) * c["K"], sigma=sigma_F, observed=c["F"])
            mean = q * qe_plate * pt.exp(gamma * c["log_ratio"])
            pm.Normal("dC", mean, sigma_dC, observed=c["dC"])
        else:
            mu0_kpa = pm.HalfNormal("mu0_kPa", math.sqrt(2.0) * c["s_C"] / KPA)
            pm.Normal("t", 0.0, 1.0)
            q = pm.LogNormal("q", c["log_median_q"], c["s_q"])
            gamma = pm.Normal("gamma", c["m_g"], c["s_g"])
            sigma_F = pm.HalfNormal("sigma_F", c["s_F"])
            sigma_dC_ff = pm.HalfNormal("sigma_dC_fF", c["s_dC"] / FF)
            pm.StudentT(
                "F", nu=c["nu"], mu=mu0_kpa * (c["K"] * KPA), sigma=sigma_F, observed=c["F"]
            )
            mean = q * (qe_plate / FF) * pt.exp(gamma * c["log_ratio"])
            pm.Normal("dC_fF", mean, sigma_dC_ff, observed=c["dC"] / FF)
    return m


def pymc_sample(variant: str, c: dict[str, Any], tune: int, draws: int, seed: int, opts):
    """4 NUTS chains (PyMC's default sampler and cores); natural-scale draws, divergences."""
    import logging

    import pymc as pm

    logging.getLogger("pymc").setLevel(logging.ERROR)
    with pymc_model(variant, c):
        idata = pm.sample(
            draws=draws,
            tune=tune,
            chains=4,
            random_seed=seed,
            init="jitter+adapt_full" if opts["dense"] else "jitter+adapt_diag",
            target_accept=opts["target_accept"],
            progressbar=False,
            compute_convergence_checks=False,
        )
    s = {k: idata.posterior[k].values for k in _SITES[variant] if k != "t"}
    divergences = int(idata.sample_stats["diverging"].values.sum())
    return _natural_draws(variant, s, c), divergences


def pymc_log_density(variant: str, c: dict[str, Any], z: np.ndarray) -> np.ndarray:
    """The log density NUTS samples (transformed space, Jacobians included) at ``z`` (m, 6)."""
    m = pymc_model(variant, c)
    logp = m.compile_logp(jacobian=True)
    value_names = [v.name for v in m.value_vars]
    out = np.empty(len(z))
    for i, row in enumerate(z):
        point = dict(zip(_SITES[variant], row, strict=True))
        out[i] = logp({name: point[_VALUE_TO_SITE[name]] for name in value_names})
    return out


# -- shared -------------------------------------------------------------------------------

#: Sample sites in the order of the unconstrained coordinates (z columns).
_SITES = {
    "user": ("C1", "C2", "q", "gamma", "sigma_F", "sigma_dC"),
    "expert": ("mu0_kPa", "t", "q", "gamma", "sigma_F", "sigma_dC_fF"),
}
#: PyMC's names of the transformed value variables, to the site.
_VALUE_TO_SITE = {
    "C1": "C1",
    "C2": "C2",
    "t": "t",
    "gamma": "gamma",
    "q_log__": "q",
    "sigma_F_log__": "sigma_F",
    "sigma_dC_log__": "sigma_dC",
    "mu0_kPa_log__": "mu0_kPa",
    "sigma_dC_fF_log__": "sigma_dC_fF",
}


def _natural_draws(variant: str, s: dict[str, np.ndarray], c: dict[str, Any]):
    """The quality parameters, SI, ``{name: (chains, draws)}``."""
    if variant == "user":
        mu0, sigma_dC = s["C1"] - s["C2"], s["sigma_dC"]
    else:
        mu0, sigma_dC = s["mu0_kPa"] * KPA, s["sigma_dC_fF"] * FF
    return {
        "mu0": mu0,
        "q": s["q"],
        "gamma": s["gamma"],
        "sigma_F": s["sigma_F"],
        "sigma_dC": sigma_dC,
    }


def unconstrained_from_package(variant: str, u: np.ndarray, c: dict[str, Any]):
    """The peer's ``z`` (m, 6) at the package's ``u`` (m, 6), and ``log p_z - log p_u``.

    ``u = (C1, C2, log q, gamma, log sigma_F, log sigma_dC)`` (SI). The second return
    is the log-Jacobian ``log |du/dz|`` up to a constant (zero for ``user``, where
    ``z = u``), so ``log p_u(u) = log p_z(z) - jacobian + const``.
    """
    u = np.asarray(u, dtype=float)
    if variant == "user":
        return u.copy(), np.zeros(len(u))
    mu0 = u[:, 0] - u[:, 1]
    sqrt2_s = math.sqrt(2.0) * c["s_C"]
    z = u.copy()
    z[:, 0] = np.log(mu0 / KPA)
    z[:, 1] = (u[:, 0] + u[:, 1]) / sqrt2_s
    z[:, 5] = u[:, 5] - math.log(FF)
    return z, np.log(mu0 / 2.0) + math.log(sqrt2_s)


def _quality(draws: dict[str, np.ndarray]) -> dict[str, Any]:
    import arviz as az

    ess = {k: float(az.ess(v, method="bulk")) for k, v in draws.items()}
    rhat = {k: float(az.rhat(v)) for k, v in draws.items()}
    return {
        "ess_bulk": ess,
        "r_hat": rhat,
        "min_ess": min(ess.values()),
        "max_rhat": max(rhat.values()),
    }


SAMPLERS = {"numpyro": numpyro_sample, "pymc": pymc_sample}
DENSITIES = {"numpyro": numpyro_log_density, "pymc": pymc_log_density}


def main(argv: list[str]) -> int:
    """``PROBLEM.json RESULT.json``: sample (or, with ``"mode": "density"``, evaluate)."""
    t0 = time.perf_counter()
    problem = json.loads(open(argv[0]).read())
    peer, variant = problem["peer"], problem["variant"]
    if peer == "numpyro":
        import numpyro

        numpyro.enable_x64()
    c = constants(problem)
    if problem.get("mode") == "density":
        z, _ = unconstrained_from_package(variant, np.asarray(problem["u"]), c)
        result: dict[str, Any] = {"log_density": DENSITIES[peer](variant, c, z).tolist()}
    else:
        opts = OPTIONS[variant] | problem.get("options", {})
        draws, divergences = SAMPLERS[peer](
            variant, c, problem["tune"], problem["draws"], problem["seed"], opts
        )
        result = _quality(draws) | {"divergences": divergences}
    result["inner_wall_s"] = time.perf_counter() - t0
    with open(argv[1], "w") as f:
        json.dump(result, f)
    return 0


if __name__ == "__main__":
    os.environ.setdefault("PYTHONWARNINGS", "ignore")
    raise SystemExit(main(sys.argv[1:]))
