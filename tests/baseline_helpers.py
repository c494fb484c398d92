"""Absolute-capacitance data sets made outside the inference code, and their fits.

:func:`absolute_c_csv` writes what an LCR meter and a load cell record for the
sensor of sensors/example-50um.toml: several tests (mountings), each with its own
baseline ``C0``, a zero-displacement reading at the start of every loading cycle,
loading depths after it. The means are the physics model's (eqs. 10 and 12); the
noise is drawn here with numpy, independent per reading, and the file is written
by hand, so nothing of the package's likelihood or noise code makes the data.

:func:`interval_hits` fits one such file with the package's own pipeline (the
CSV reader, :class:`~bayes_tactile.inference.posterior.LogPosterior`, the ensemble
sampler) and says which 90% intervals hold the generating values.
"""

from __future__ import annotations

from pathlib import Path

import numpy as np

from bayes_tactile.data.csv_reader import load_dataset
from bayes_tactile.data.measurements import dataset_from_arrays
from bayes_tactile.inference.likelihood import likelihood_from_mapping
from bayes_tactile.inference.posterior import LogPosterior
from bayes_tactile.inference.priors.files import load_prior
from bayes_tactile.inference.sampler import run_ensembles
from bayes_tactile.inference.sampler.settings import SamplerSettings
from bayes_tactile.physics import model
from bayes_tactile.physics.design import load_sensor

ROOT = Path(__file__).resolve().parents[1]
DESIGN = load_sensor(ROOT / "sensors" / "example-50um.toml").design
#: The generating values (SI); mu0 = C1 - C2 is what the force sees.
TRUTH = {"mu0": 210e3, "q": 0.30, "gamma": -0.15, "sigma_F": 0.03, "sigma_dC": 0.02e-15}
DEPTHS_UM = np.arange(15, 151, 15)  # 10 loading depths, 0-150 um in 15 um steps
TESTS, REPEATS = 3, 2
#: Short runs that still meet the package's convergence rule (50 tau, ESS target):
#: two ensembles of 16 walkers, checked every 100 steps.
SAMPLER = SamplerSettings(
    ensembles=2,
    walkers=16,
    chunk=500,
    check_every=100,
    max_steps=6000,
    ess_target=200,
    progress=False,
)
CHECKED = ("mu0", "q", "gamma", "sigma_dC")


def absolute_c_csv(rng: np.random.Generator, zero_sd: float) -> str:
    """One file: ``TESTS`` tests x ``REPEATS`` cycles, absolute ``C [pF]``, ``F [N]``.

    ``zero_sd``: the zero readings' noise sd (F); every other capacitance reading has
    ``TRUTH["sigma_dC"]``. Each test's C0 is drawn near 1.8 pF.
    """
    lines = ["# name: coverage", "test,repeat,U [um],F [N],C [pF]"]
    U = DEPTHS_UM * 1e-6
    F = model.contact_force(U, TRUTH["mu0"], DESIGN)
    dC = model.capacitance_change(U, TRUTH["q"], TRUTH["gamma"], DESIGN)
    for test in range(1, TESTS + 1):
        c0 = 1.8e-12 + rng.normal(0.0, 0.02e-12)
        for repeat in range(1, REPEATS + 1):
            zero = c0 + rng.normal(0.0, zero_sd)
            lines.append(f"{test},{repeat},0,0,{float(zero * 1e12)!r}")
            f_obs = F + rng.normal(0.0, TRUTH["sigma_F"], U.size)
            c_obs = c0 + dC + rng.normal(0.0, TRUTH["sigma_dC"], U.size)
            for u, f, c in zip(DEPTHS_UM, f_obs, c_obs, strict=True):
                lines.append(f"{test},{repeat},{u},{float(max(f, 0.0))!r},{float(c * 1e12)!r}")
    return "\n".join(lines) + "\n"


def interval_hits(path: Path, zero_sd: float, seed: int, *, subtract: bool = False) -> dict:
    """Whether each of :data:`CHECKED`'s 90% intervals holds its generating value.

    ``zero_sd`` is what the run states (``[likelihood.baseline] zero_noise``) when it
    differs from the capacitance noise. ``subtract``: fit the same readings with each
    test's zero reading subtracted as if exact (``dC = C - C0`` given as data), the
    treatment without a baseline parameter.
    """
    dataset = load_dataset(path)
    baseline = (
        {}
        if zero_sd == TRUTH["sigma_dC"]
        else {"zero_noise": zero_sd * 1e15, "zero_noise_unit": "fF"}
    )
    table = {"F": {"family": "normal"}, "dC": {"family": "normal"}, "baseline": baseline}
    likelihood = likelihood_from_mapping(table, source="coverage")
    if subtract:
        dataset = dataset_from_arrays(dataset.U, dataset.F, dataset.dC, name="coverage")
    posterior = LogPosterior(dataset, DESIGN, load_prior("weakly-informative"), likelihood)
    settings = SamplerSettings(**{**SAMPLER.to_table(), "seed": seed})
    result = run_ensembles(
        posterior,
        posterior.sampler_names,
        lambda rng, n: posterior.to_sampler(posterior.pack(posterior.prior.sample(rng, n))),
        settings,
        mode_objective=posterior.mode_objective,
    )
    burn, thin = result.burn_and_thin()
    draws = np.concatenate([c.chain[burn::thin].reshape(-1, posterior.ndim) for c in result.chains])
    natural = posterior.to_natural(draws)
    values = {n: natural[:, i] for i, n in enumerate(posterior.names)}
    values["mu0"] = values["C1"] - values["C2"]
    hits = {}
    for name in CHECKED:
        low, high = np.quantile(values[name], [0.05, 0.95])
        hits[name] = bool(low <= TRUTH[name] <= high)
    return {"hits": hits, "converged": bool(result.converged)}
