"""SBC replicates: a truth drawn from the prior, a dataset simulated from it, a member to fit.

The data are the forward model of :mod:`bayes_tactile.physics.model` plus the
likelihood's noise (:meth:`bayes_tactile.inference.noise.NoiseModel.rvs`).
"""

from __future__ import annotations

import dataclasses
import hashlib
import json
from collections.abc import Mapping
from typing import Any

import numpy as np

from bayes_tactile import __version__
from bayes_tactile.inference.likelihood import LikelihoodConfig
from bayes_tactile.workflows.campaign.members import Member, build_member, input_sha256
from bayes_tactile.workflows.sbc.config import SBCConfig


def simulate_observations(
    rng: np.random.Generator,
    truth: Mapping[str, float],
    U: np.ndarray,
    design: Any,
    likelihood: LikelihoodConfig,
) -> dict[str, np.ndarray]:
    """One dataset from the generative model: forward model plus the likelihood's noise.

    ``truth`` (SI) holds ``C1``, ``C2``, ``q``, ``gamma`` and the sampled noise
    parameters. Returns ``F`` in newtons (eq. 10) and ``dC = C - C0`` in farads
    (eq. 12), the observables the likelihood uses.
    """
    from bayes_tactile.physics import model

    means = {
        "F": lambda: model.contact_force(U, truth["C1"] - truth["C2"], design),
        "dC": lambda: model.capacitance_change(U, truth["q"], truth["gamma"], design),
    }
    out = {}
    for obs in likelihood.observables:
        name = obs.observable_name
        mean = np.asarray(means[name](), dtype=float)
        values = {**truth, **obs.fixed_parameters()}
        nu = values[obs.nu_name] if obs.dist.shape is not None else None
        out[name] = obs.rvs(rng, mean, values[obs.sigma_name], nu)
    return out


def dataset_csv(
    U: np.ndarray, observations: Mapping[str, np.ndarray], metadata: Mapping[str, str]
) -> bytes:
    """Write a dataset file: SI units, full precision, ``dC`` as ``C - C0``; read back exactly."""
    units = {"F": "N", "dC": "F"}
    names = [n for n in ("F", "dC") if n in observations]
    lines = [f"# {k}: {v}" for k, v in metadata.items()]
    lines.append("# dC_convention: C - C0")
    lines.append("# simulated: true")  # noise may make a force negative (data/csv_reader.py)
    lines.append(",".join(["U [m]", *(f"{n} [{units[n]}]" for n in names)]))
    for i, u in enumerate(U):
        lines.append(",".join([repr(float(u)), *(repr(float(observations[n][i])) for n in names)]))
    return ("\n".join(lines) + "\n").encode()


def absolute_dataset_csv(
    rng: np.random.Generator,
    layout: Any,
    observations: Mapping[str, np.ndarray],
    truth: Mapping[str, float],
    likelihood: LikelihoodConfig,
    metadata: Mapping[str, str],
) -> bytes:
    """An absolute-``C`` file in ``layout``'s tests, zero readings and reading order.

    Loading readings are ``C0 + dC`` (already noisy); zero readings are ``C0`` plus
    the dC noise model's noise with sd ``[likelihood.baseline] zero_noise`` (else the
    true ``sigma_dC``), drawn after the observations. ``C0`` of each test is the mean
    of its zero readings in ``layout``. A new ``repeat`` starts where the depth falls.
    """
    noise = likelihood.get("dC")
    assert noise is not None  # an absolute C column is simulated for a dC likelihood
    baseline = likelihood.baseline
    values = {**truth, **noise.fixed_parameters()}
    sigma_z = baseline.zero_noise if baseline.zero_noise is not None else values[noise.sigma_name]
    test = (
        layout.test if layout.test is not None else np.full(layout.n, next(iter(layout.baseline)))
    )
    rows: list[tuple[int, int, float, float, float]] = []  # test, order, U, F, C
    F = observations.get("F")
    for i in range(layout.n):
        t = int(test[i])
        f = 0.0 if F is None else float(F[i])
        rows.append(
            (
                t,
                int(layout.order[i]),
                float(layout.U[i]),
                f,
                layout.baseline[t] + float(observations["dC"][i]),
            )
        )
    for t, readings in layout.zero_readings.items():
        z = noise.rvs(rng, np.full(readings.size, layout.baseline[t]), sigma_z)
        for order, c in zip(layout.zero_order[t], z, strict=True):
            rows.append((int(t), int(order), 0.0, 0.0, float(c)))
    rows.sort(key=lambda r: (r[0], r[1]))
    lines = [f"# {k}: {v}" for k, v in metadata.items()]
    lines.append("# simulated: true")
    has_F = F is not None
    lines.append("test,repeat,U [m]," + ("F [N]," if has_F else "") + "C [F]")
    cycle: dict[int, int] = {}
    last: dict[int, float] = {}
    for t, _, u, f, c in rows:
        if t not in cycle or u < last[t]:
            cycle[t] = cycle.get(t, 0) + 1
        last[t] = u
        cells = [str(t), str(cycle[t]), repr(u)] + ([repr(f)] if has_F else []) + [repr(c)]
        lines.append(",".join(cells))
    return ("\n".join(lines) + "\n").encode()


@dataclasses.dataclass(frozen=True)
class Replicate:
    """One SBC replicate: its index, campaign member and true values."""

    index: int
    member: Member
    truth: dict[str, float]


def plan_replicates(cfg: SBCConfig) -> list[Replicate]:
    """Draw every replicate's truth and dataset, and build its member (nothing runs).

    Replicate ``n`` uses ``SeedSequence([seed, n])``: its first child draws the truth
    and the noise, its second seeds the sampler, so replicates are independent of
    one another and of how many there are.
    """
    from bayes_tactile.inference.posterior import derived_quantities
    from bayes_tactile.inference.priors.files import load_prior

    prior = load_prior(cfg.run.prior)
    prior_sha = input_sha256("prior", cfg.run.prior)
    root = cfg.out / "replicates"
    template = {
        k: v for k, v in cfg.run_document.items() if k not in ("name", "description", "data")
    }
    replicates = []
    for n in range(cfg.replicates):
        simulation, fit = np.random.SeedSequence([cfg.seed, n]).spawn(2)
        rng = np.random.default_rng(simulation)
        draw = prior.sample(rng, 1)
        truth = {k: float(v[0]) for k, v in draw.items()}
        truth.update(
            {k: float(v) for k, v in derived_quantities(truth, cfg.run.design.eps_r).items()}
        )
        observations = simulate_observations(
            rng, truth, cfg.U, cfg.run.design, cfg.simulate_likelihood
        )
        metadata = {
            "name": f"{cfg.name}-rep{n:04d}",
            "source": f"simulated by SBC {cfg.name}, replicate {n}",
        }
        if cfg.layout is None:
            data = dataset_csv(cfg.U, observations, metadata)
        else:
            data = absolute_dataset_csv(
                rng, cfg.layout, observations, truth, cfg.simulate_likelihood, metadata
            )
        data_sha = hashlib.sha256(data).hexdigest()
        sampler_seed = int(fit.generate_state(1, dtype=np.uint32)[0])
        document = {
            **template,
            "name": f"{cfg.name}-rep{n:04d}",
            "description": f"SBC {cfg.name} replicate {n}",
            "sampler": {**template.get("sampler", {}), "seed": sampler_seed},
        }
        identity = hashlib.sha256(
            json.dumps(
                {
                    "document": document,
                    "data": data_sha,
                    "prior": prior_sha,
                    "version": __version__,
                },
                sort_keys=True,
                default=str,
            ).encode()
        ).hexdigest()
        directory_name = f"rep{n:04d}-{identity[:12]}"
        document["data"] = {"dataset": str(root / directory_name / "data.csv")}
        truth_json = json.dumps(
            {"replicate": n, "seed": [cfg.seed, n], "sampler_seed": sampler_seed, "truth": truth},
            indent=2,
        ).encode()

        member = build_member(
            document,
            root=root,
            settings={"replicate": n, "sampler_seed": sampler_seed},
            source=f"{cfg.source} (replicate {n})",
            base=root,
            directory_name=directory_name,
            files=(("data.csv", data), ("truth.json", truth_json)),
            data_sha256=data_sha,
        )
        replicates.append(Replicate(n, member, truth))
    return replicates
