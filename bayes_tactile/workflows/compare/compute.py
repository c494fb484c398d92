"""The computation of a design comparison: posterior draws per design, metrics, summary.

:func:`read_inputs` reads and verifies what the posterior comes from (finished run
directories, or the data, prior and likelihood of a joint fit), so that every input
error is refused before anything runs; :func:`compute_comparison` draws, computes the
metrics and summarises them (no file is written but the joint fit's checkpoint).
"""

from __future__ import annotations

import dataclasses
import hashlib
import json
from collections.abc import Mapping
from pathlib import Path
from typing import Any

import numpy as np

from bayes_tactile import __version__
from bayes_tactile.io.errors import ConfigError
from bayes_tactile.physics import parameters
from bayes_tactile.rundir import Run, RunDirectoryError, load_run
from bayes_tactile.workflows.compare.config import CompareConfig, sweep_design
from bayes_tactile.workflows.compare.metrics import METRIC_INFO, DesignMetrics, design_metrics

#: The parameters the metrics need from a calibration run's posterior.
POSTERIOR_NAMES = (*parameters.MATERIAL, "mu0")
TRANSFER_ASSUMPTION = (
    "ASSUMPTION (transfer mode): q and gamma calibrated on one design are carried over to "
    "every design; the paper's Fig. 12 shows they change with the electrode gap "
    "(q = 2.52, 2.10, 0.42; gamma = -0.27, -0.07, 0.13 for D_e = 20, 50, 100 um), so "
    "differences between designs are those of the parallel-plate geometry alone"
)


@dataclasses.dataclass(frozen=True)
class ComparisonInputs:
    """What a comparison takes its posterior from, read and verified.

    ``runs``: finished runs by the resolved directory the file names; ``joint``: the
    joint mode's JointLogPosterior, and the hash of what its checkpoint is valid for;
    ``config``: the comparison with its designs resolved (:func:`resolve_designs`).
    """

    runs: dict[str, Run]
    joint: Any = None
    joint_fingerprint: str = ""
    config: CompareConfig | None = None


def _load(cfg: CompareConfig, run_dir: str, key: str) -> Run:
    try:
        return load_run(run_dir)
    except RunDirectoryError as err:
        raise RunDirectoryError(f"{cfg.source}: {key}: {err}") from None


def _joint_inputs(cfg: CompareConfig) -> tuple[Any, str]:
    from bayes_tactile.data.csv_reader import load_dataset
    from bayes_tactile.inference.likelihood import DEFAULT_LIKELIHOOD, likelihood_from_mapping
    from bayes_tactile.inference.multi_design import JointLogPosterior
    from bayes_tactile.inference.priors.files import load_prior

    assert cfg.joint_prior is not None and cfg.joint_sampler is not None  # joint mode has both
    prior = load_prior(cfg.joint_prior)
    likelihood = (
        likelihood_from_mapping(cfg.joint_likelihood, source=f"{cfg.source} [joint.likelihood]")
        if cfg.joint_likelihood
        else DEFAULT_LIKELIHOOD
    )
    members = []
    for spec in cfg.designs:
        assert spec.data is not None  # each joint-mode design has its data
        members.append((load_dataset(spec.data), spec.resolved()))
    target = JointLogPosterior(members, prior, likelihood, pooling=cfg.joint_pooling)
    fingerprint = json.dumps(
        {
            "data": [m[0].sha256 for m in members],
            "designs": [m[1].to_dict() for m in members],
            "prior": prior.sha256,
            "pooling": cfg.joint_pooling,
            "likelihood": likelihood.to_dict(),
            "sampler": cfg.joint_sampler.to_table(),
            "version": __version__,
        },
        sort_keys=True,
    )
    return target, hashlib.sha256(fingerprint.encode()).hexdigest()


def read_inputs(cfg: CompareConfig) -> ComparisonInputs:
    """Read and verify the runs (or the joint fit's inputs) a comparison uses.

    Raises
    ------
    bayes_tactile.io.errors.UserError
        A run directory that is missing, unfinished or damaged (named with the key of
        the comparison file that points at it), or joint-mode data, prior or
        likelihood that cannot be used.
    """
    if cfg.mode == "joint":
        cfg = resolve_designs(cfg, {})
        target, fingerprint = _joint_inputs(cfg)
        return ComparisonInputs({}, target, fingerprint, config=cfg)
    if cfg.mode == "transfer":
        named = [(cfg.calibration_run, "calibration.run")]
    else:
        named = [(d.run, f"designs[{i}].run ({d.label!r})") for i, d in enumerate(cfg.designs)]
    runs: dict[str, Run] = {}
    for path, key in named:
        assert path is not None  # the transfer mode's run, each separate-mode design's run
        if path not in runs:
            runs[path] = _load(cfg, path, key)
    return ComparisonInputs(runs, config=resolve_designs(cfg, runs))


def resolve_designs(cfg: CompareConfig, runs: dict[str, Run]) -> CompareConfig:
    """``cfg`` with every design's geometry on the sensor of the run it starts from.

    ``transfer``: the calibration run's sensor (also the sweep's); ``separate``: each
    design's own run's sensor, which the design must be; ``joint``: the paper's sensor
    or a design's ``base``. ConfigError for a design that is not physical on its base
    or contradicts its run's sensor.
    """
    designs = []
    base = None
    for i, spec in enumerate(cfg.designs):
        if cfg.mode == "transfer":
            assert cfg.calibration_run is not None  # the transfer mode's run
            base = runs[cfg.calibration_run].sensor
            design = spec.changes.on(base)
        elif cfg.mode == "separate":
            assert spec.run is not None  # each separate-mode design has its run
            run = runs[spec.run]
            design = spec.changes.on(run.sensor)
            if design != run.design:
                raise ConfigError(
                    f"{cfg.source}: designs[{i}] ({spec.label!r}) changes the sensor of its own "
                    f"run {run.path}; in mode 'separate' a design is its run's sensor "
                    "(drop the changed fields)"
                )
        else:
            design = spec.changes.on(None)
        designs.append(dataclasses.replace(spec, design=design))
    cfg = dataclasses.replace(cfg, designs=tuple(designs), base=base)
    for v in cfg.sweep_values:  # every swept design must be physical on the base
        assert cfg.sweep_field is not None  # values come with their field
        sweep_design(cfg.sweep_field, v, cfg.sweep_units, source=f"{cfg.source} [sweep]", base=base)
    return cfg


def run_draws(run: Run) -> Mapping[str, np.ndarray]:
    """The posterior draws of ``run`` the metrics use, ``name -> (ndraws,)``, SI."""
    names = [n for n in POSTERIOR_NAMES if n in run.parameter_names]
    return run.draws(names)


def subsample_draws(
    draws: Mapping[str, np.ndarray], n: int, rng: np.random.Generator
) -> dict[str, np.ndarray]:
    """At most ``n`` of the draws, the same random subset of every parameter."""
    size = next(iter(draws.values())).size
    idx = rng.choice(size, size=min(n, size), replace=False)
    return {k: v[idx] for k, v in draws.items()}


def _transfer_draws(cfg, inputs, rng, messages, provenance):
    run = inputs.runs[cfg.calibration_run]
    draws = subsample_draws(run_draws(run), cfg.draws, rng)
    summary = run.summary
    provenance["calibration"] = {
        "run": cfg.calibration_run,
        "data_sha256": summary.get("data_sha256"),
        "prior_sha256": summary.get("prior_sha256"),
        "converged": summary.get("converged"),
    }
    messages.extend(f"{run.path}: {note}" for note in run.messages)
    if not summary.get("converged", False):
        messages.append(f"the calibration run {cfg.calibration_run} did NOT converge")
    messages.append(TRANSFER_ASSUMPTION)
    return {spec.label: draws for spec in cfg.designs}


def _separate_draws(cfg, inputs, rng, messages, provenance):
    runs = {spec.label: inputs.runs[spec.run] for spec in cfg.designs}
    all_draws = {label: run_draws(run) for label, run in runs.items()}
    # The same number of draws for every design, so draws can be paired.
    n = min([cfg.draws] + [next(iter(d.values())).size for d in all_draws.values()])
    per_design = {}
    for spec in cfg.designs:
        run = runs[spec.label]
        per_design[spec.label] = subsample_draws(all_draws[spec.label], n, rng)
        messages.extend(f"{run.path}: {note}" for note in run.messages)
        if not run.summary.get("converged", False):
            messages.append(f"the run of {spec.label!r} ({spec.run}) did NOT converge")
        provenance[spec.label] = {
            "run": spec.run,
            "data_sha256": run.summary.get("data_sha256"),
            "prior_sha256": run.summary.get("prior_sha256"),
        }
    summaries = [run.summary for run in runs.values()]
    if len({s.get("prior_sha256") for s in summaries}) > 1:
        messages.append(
            "the designs were calibrated under DIFFERENT prior files; "
            "differences may reflect the priors"
        )
    if len({json.dumps(s.get("likelihood"), sort_keys=True) for s in summaries}) > 1:
        messages.append("the designs were calibrated under DIFFERENT likelihoods")
    if len({s.get("data_sha256") for s in summaries}) < len(summaries):
        messages.append("two or more designs were calibrated on the SAME data set")
    messages.append(
        "separate mode: each design calibrated on its own data; "
        "posteriors are independent across designs"
    )
    return per_design


def _joint_fit(cfg, inputs, out_dir: Path, messages) -> tuple[list[dict[str, np.ndarray]], dict]:
    from bayes_tactile.inference.sampler import run_ensembles

    target = inputs.joint
    result = run_ensembles(
        target,
        target.sampler_names,
        target.sample_prior,
        cfg.joint_sampler,
        mode_objective=target.mode_objective,
        checkpoint=out_dir / "joint-chain.h5",
        fingerprint=inputs.joint_fingerprint,
    )
    burn, thin = result.burn_and_thin()
    kept = np.concatenate([c.chain[burn::thin].reshape(-1, target.ndim) for c in result.chains])
    theta = target.to_natural(kept)
    col = {n: theta[:, i] for i, n in enumerate(target.names)}
    shared = {"C1": col["C1"], "C2": col["C2"], "mu0": col["C1"] - col["C2"]}
    per_design = [
        {**shared, "q": col[f"q[{d}]"], "gamma": col[f"gamma[{d}]"]}
        for d in range(target.n_designs)
    ]
    info = {
        "converged": bool(result.converged),
        "steps": int(result.steps),
        "tau_max": float(np.max(result.tau)),
        "pooling": cfg.joint_pooling,
        "parameters": {
            n: {**_quantiles(col[n]), "sd": float(np.std(col[n], ddof=1))} for n in target.names
        },
        "mu0_sd": float(np.std(shared["mu0"], ddof=1)),
    }
    if not result.converged:
        messages.append(
            f"the joint fit did NOT converge in {result.steps} steps "
            f"(tau_max {info['tau_max']:.1f})"
        )
    return per_design, info


def _joint_draws(cfg, inputs, out_dir, rng, messages, provenance):
    draws_list, info = _joint_fit(cfg, inputs, out_dir, messages)
    provenance["joint"] = info
    per_design = {
        spec.label: subsample_draws(draws, cfg.draws, rng)
        for spec, draws in zip(cfg.designs, draws_list, strict=True)
    }
    pooled = "partially pooled" if cfg.joint_pooling == "partial" else "independent priors"
    messages.append(f"joint mode: shared C1, C2 across designs; q and gamma per design ({pooled})")
    return per_design


def _quantiles(x: np.ndarray) -> dict[str, float]:
    q05, q95 = np.quantile(x, [0.05, 0.95])
    return {"q05": float(q05), "q50": float(np.median(x)), "q95": float(q95)}


def summarise_metrics(labels: list[str], metrics: dict[str, DesignMetrics]) -> dict[str, Any]:
    """Quantiles of every metric, pairwise probabilities and the ranking.

    ``metrics``: ``{design: {metric: {q05, q50, q95}}}``, SI; ``pairwise``: ``{A: {B:
    P(A more sensitive than B)}}``; ``ranking``: by the median mean sensitivity.
    """
    table = {
        label: {name: _quantiles(v) for name, v in m.as_dict().items()}
        for label, m in metrics.items()
    }
    for label, m in metrics.items():
        table[label]["dynamic_range_force"]["censored_fraction"] = float(
            np.mean(m.dynamic_range_censored)
        )
    # Pairwise probabilities on the mean sensitivity. In transfer and joint mode the
    # designs share draws, so the comparison is per draw; in separate mode the
    # posteriors are independent, and pairing by index is a draw from their product.
    pairwise = {
        a: {
            b: float(np.mean(metrics[a].sensitivity_mean > metrics[b].sensitivity_mean))
            for b in labels
            if b != a
        }
        for a in labels
    }
    stack = np.vstack([metrics[label].sensitivity_mean for label in labels])
    best = np.bincount(np.argmax(stack, axis=0), minlength=len(labels)) / stack.shape[1]
    order = sorted(labels, key=lambda lab: -table[lab]["sensitivity_mean"]["q50"])
    ranking = [
        {
            "rank": i + 1,
            "design": lab,
            "sensitivity_mean_q50_fF_per_N": table[lab]["sensitivity_mean"]["q50"] * 1e15,
            "P_best": float(best[labels.index(lab)]),
        }
        for i, lab in enumerate(order)
    ]
    return {"metrics": table, "pairwise": pairwise, "ranking": ranking}


def sweep_summary(cfg: CompareConfig, draws: dict[str, np.ndarray]) -> dict[str, Any]:
    """Quantiles (5, 25, 50, 75, 95 %) of every metric at each swept value.

    ``quantiles[metric]`` has shape (5, n_values), SI.
    """
    rows: dict[str, list[np.ndarray]] = {name: [] for name in METRIC_INFO}
    for v in cfg.sweep_values:
        assert cfg.sweep_field is not None  # values come with their field
        design = sweep_design(
            cfg.sweep_field,
            v,
            cfg.sweep_units,
            source=f"sweep {cfg.sweep_field} = {v}",
            base=cfg.base,
        )
        m = design_metrics(
            draws, design, cfg.metrics, f"{cfg.sweep_field} = {v:g} {cfg.sweep_units}"
        )
        for name, values in m.as_dict().items():
            rows[name].append(np.quantile(values, [0.05, 0.25, 0.5, 0.75, 0.95]))
    return {
        "field": cfg.sweep_field,
        "units": cfg.sweep_units,
        "values": list(cfg.sweep_values),
        "quantiles": {name: np.array(r).T.tolist() for name, r in rows.items()},
    }


def compute_comparison(
    cfg: CompareConfig, out_dir: Path | None = None, inputs: ComparisonInputs | None = None
) -> tuple[dict[str, DesignMetrics], dict, list[str], dict]:
    """``(metrics, summary, messages, per_design)``: each design's metrics and draws (SI).

    ``summary`` holds :func:`summarise_metrics`, the ``sweep`` (:func:`sweep_summary`),
    the ``provenance`` of the draws, the designs' geometry and where the data end;
    ``messages`` the assumptions and warnings. ``out_dir`` keeps the joint fit's
    checkpoint (needed in joint mode); ``inputs`` are read here when not given.
    """
    inputs = read_inputs(cfg) if inputs is None else inputs
    cfg = inputs.config or cfg
    rng = np.random.default_rng(cfg.seed)
    messages: list[str] = []
    provenance: dict[str, Any] = {}
    if cfg.mode == "transfer":
        per_design = _transfer_draws(cfg, inputs, rng, messages, provenance)
    elif cfg.mode == "separate":
        per_design = _separate_draws(cfg, inputs, rng, messages, provenance)
    else:
        if out_dir is None:
            raise ValueError("joint mode needs out_dir for the joint fit's checkpoint")
        per_design = _joint_draws(cfg, inputs, out_dir, rng, messages, provenance)
    metrics = {
        spec.label: design_metrics(per_design[spec.label], spec.resolved(), cfg.metrics, spec.label)
        for spec in cfg.designs
    }
    labels = [spec.label for spec in cfg.designs]
    summary = summarise_metrics(labels, metrics)
    if cfg.sweep_field:
        summary["sweep"] = sweep_summary(cfg, per_design[labels[0]])
    summary["provenance"] = provenance
    summary["designs"] = {spec.label: design_geometry(spec.design) for spec in cfg.designs}
    if cfg.base is not None:
        summary["base_sensor"] = {"name": cfg.base.name, **design_geometry(cfg.base.design)}
    summary["calibration_data"] = calibration_data(cfg, inputs)
    messages.extend(_beyond_data(cfg, summary["calibration_data"]))
    return metrics, summary, messages, per_design


def design_geometry(design: Any) -> dict[str, float]:
    """Every field of ``design``: lengths in um (``<field>_um``), ``eps_r``."""
    return {
        (k if k == "eps_r" else f"{k}_um"): (v if k == "eps_r" else v * 1e6)
        for k, v in design.to_dict().items()
    }


def calibration_data(cfg: CompareConfig, inputs: ComparisonInputs) -> dict[str, dict[str, float]]:
    """Where each run's data end: ``{run: {U_min_um, U_max_um, F_max_N}}`` (F if fitted)."""
    out = {}
    for path, run in inputs.runs.items():
        ds = run.dataset
        entry = {"U_min_um": float(np.min(ds.U)) * 1e6, "U_max_um": float(np.max(ds.U)) * 1e6}
        if ds.F is not None:
            entry["F_max_N"] = float(np.max(ds.F))
        out[str(path)] = entry
    return out


def _beyond_data(cfg: CompareConfig, data: dict[str, dict[str, float]]) -> list[str]:
    """A message when the metrics' forces lie beyond every run's largest fitted force."""
    reach = [d["F_max_N"] for d in data.values() if "F_max_N" in d]
    top = max(cfg.metrics.force_range[1], cfg.metrics.force_at, cfg.metrics.low_force)
    if reach and top > max(reach):
        return [
            f"EXTRAPOLATED: the metrics read forces up to {top:g} N; the calibration data end "
            f"at {max(reach):.3g} N (marked on the figures)"
        ]
    return []
