"""The next measurements for a sensor: the plan of readings with the largest utility.

``plan("runs/plan-next.toml")`` writes ``runs/plan-next/``; :func:`compute_plan` works
on draws, a design and a likelihood without files. In the conventions of
pyro.contrib.oed / BoTorch:

* the belief is the empirical distribution of the run's posterior draws (or of prior
  draws); the EIG is about (mu0, q*eps_r, gamma), in nats, the noise marginalised given
  the target (:mod:`.eig`), or the target is the force read-back width (:mod:`.decision`);
* one reading is one indentation at a candidate depth giving every observable of the
  likelihood; greedy sequential selection, repeats allowed (:mod:`.select`);
* an unresolved greedy step doubles the outer sample size as often as the SE's
  ``1 / sqrt(N)`` decay says it takes, within ``max_outer``; what stays unresolved is
  reported with the utility it may cost;
* an evenly spaced plan of the same size, on the same draws, is the baseline.
"""

from __future__ import annotations

import dataclasses
import functools
import time
from collections.abc import Mapping
from pathlib import Path
from typing import Any

import numpy as np

from bayes_tactile import __version__
from bayes_tactile.inference.posterior import LogPosterior
from bayes_tactile.inference.priors.distributions import PriorError
from bayes_tactile.inference.priors.files import load_prior
from bayes_tactile.io.files import (
    atomic_write_json,
    move_aside,
    output_directory,
    staged_outputs,
    written_json_holds,
)
from bayes_tactile.physics import model
from bayes_tactile.physics.design import SensorDesign, SensorSpec, load_sensor_spec
from bayes_tactile.physics.units import TO_UM
from bayes_tactile.rundir import display, load_run
from bayes_tactile.rundir.posterior_file import ess_per_draw
from bayes_tactile.workflows.plan.config import (
    ForceInterval,
    PlanConfig,
    PlanConfigError,
    check_depths,
    check_design_depths,
    load_plan_config,
    resolve_designs,
)
from bayes_tactile.workflows.plan.decision import (
    ForceWidthMC,
    WidthEstimate,
    check_force_interval,
    force_nodes,
    readout_arrays,
)
from bayes_tactile.workflows.plan.designs import check_designs_likelihood, compute_designs
from bayes_tactile.workflows.plan.eig import (
    NestedMC,
    observable_arrays,
    posterior_noise_nodes,
)
from bayes_tactile.workflows.plan.outputs import plan_notes, write_plan_outputs
from bayes_tactile.workflows.plan.select import greedy, plan_counts
from bayes_tactile.workflows.run import ResultExistsError

PLAN_FILES = [
    "plan.json",
    "eig.csv",
    "width.csv",
    "steps.csv",
    "plan.csv",
    "designs.csv",
    "index.html",
    "figures",
]


@dataclasses.dataclass(frozen=True, repr=False)
class PlanResult(display.Headline):
    """What :func:`plan` wrote: the output directory and the summary (as in ``plan.json``)."""

    directory: Path
    summary: dict[str, Any]
    messages: tuple[str, ...]

    #: The columns of the headline table (one row per reading of the plan).
    HEADER = ("reading", "depth (um)", "gain", "SE", "unit")

    def _headline(self) -> tuple[dict[str, Any], list[tuple[str, ...]], tuple[str, ...]]:
        s = self.summary
        unit = s.get("utility", {}).get("unit", "nats")
        fields: dict[str, Any] = {
            "name": s.get("name"),
            "directory": str(self.directory),
        }
        if "plan" in s:
            fields["value"] = f"{s['plan']['value']:.4g} +/- {s['plan']['se']:.2g} {unit}"
        if "designs" in s:
            fields["designs"] = len(s["designs"].get("rows", []))
        fields["messages"] = len(self.messages)
        rows: list[tuple[str, ...]] = [
            (
                str(step["reading"]),
                f"{step['depth_um']:g}",
                f"{step['gain']:.4g}",
                f"{step['gain_se']:.2g}",
                unit,
            )
            for step in s.get("steps", [])
        ]
        return fields, rows, self.HEADER


def outer_needed(steps, n: int, max_se_fraction: float) -> int:
    """Outer sample size at which every unresolved step would be resolved, doubling ``n``.

    A step with margin ``m`` and paired SE ``s`` at ``N = n`` is resolved at
    ``N >= n (s / (f m))^2``; a margin that is not positive needs an unbounded ``N``.
    """
    target = n
    for s in steps:
        if s.resolved:
            continue
        if not s.margin > 0:
            return 2**62
        target = max(target, int(np.ceil(n * (s.margin_se / (max_se_fraction * s.margin)) ** 2)))
    while target > n and n < 2**62:
        n *= 2
    return n


def _estimate_row(est) -> dict[str, Any]:
    """JSON fields of an estimate: ``value`` and ``se`` (the utility) and its own details."""
    if isinstance(est, WidthEstimate):
        return {
            "value": est.value,
            "se": est.se,
            "width": est.width,
            "width_se": est.width_se,
            "width_by_force": [float(w) for w in est.by_force],
            "ess_median": float(np.median(est.ess)),
            "ess_min": float(np.min(est.ess)),
        }
    return {"value": est.eig, "eig": est.eig, "se": est.se, "eig_lower": est.eig_lower}


def even_plan(ncandidates: int, readings: int) -> list[int]:
    """Candidate indices of ``readings`` readings evenly spaced over the candidates."""
    return [int(i) for i in np.round(np.linspace(0, ncandidates - 1, readings)).astype(int)]


def _estimator(arrays, draws, design, likelihood, inner, seed, force_interval):
    """A function of N giving the utility's estimator: NestedMC, or ForceWidthMC."""
    if force_interval is None:
        return lambda n: NestedMC(arrays, n, inner, seed)
    forces = force_nodes(force_interval.force_range, force_interval.forces)
    level = force_interval.level
    readout = functools.partial(
        readout_arrays, draws, design, likelihood, forces, seed=seed, level=level
    )
    return lambda n: ForceWidthMC(arrays, n, inner, seed, readout)


def _utility(force_interval) -> dict[str, Any]:
    """What the plan maximises, for the summary (and so the page and the command)."""
    if force_interval is None:
        return {
            "kind": "eig",
            "unit": "nats",
            "label": "EIG",
            "what": "expected information gain about (mu0, q*eps_r, gamma)",
        }
    a, b = force_interval.force_range
    pct = f"{100 * force_interval.level:g}%"
    return {
        "kind": "force_interval",
        "unit": "N",
        "label": "width reduction",
        "what": f"expected reduction of the width of the {pct} force interval read back from "
        f"a capacitance reading, averaged over [{a:g}, {b:g}] N",
        "range_N": [a, b],
        "forces_N": [float(f) for f in force_nodes((a, b), force_interval.forces)],
        "level": force_interval.level,
    }


def compute_plan(
    draws: Mapping[str, np.ndarray],
    design: SensorDesign,
    likelihood: Any,
    depths: np.ndarray,
    *,
    readings: int,
    outer: int = 1000,
    inner: int = 1000,
    max_outer: int | None = None,
    max_se_fraction: float = 0.25,
    seed: int = 2027,
    workers: int = 2,
    force_interval: ForceInterval | None = None,
    min_ess: float = 100.0,
    log_posterior: Any = None,
) -> dict[str, Any]:
    """The greedy plan and the utility of every candidate, with Monte Carlo errors (no files).

    ``draws`` are the belief (SI), ``depths`` metres; the keywords are the plan file's
    (:mod:`bayes_tactile.workflows.plan.config`). With ``log_posterior`` (the run's) the
    noise is integrated given each draw's target
    (:func:`~bayes_tactile.workflows.plan.eig.posterior_noise_nodes`); without it the
    draws are of a product prior. Returns the JSON-ready summary (depths in um).
    """
    start = time.perf_counter()
    depths = np.asarray(depths, dtype=float)
    nodes = (
        posterior_noise_nodes(log_posterior, draws)
        if log_posterior is not None and force_interval is None
        else {}
    )
    arrays = observable_arrays(draws, depths, design, likelihood, nodes)
    make = _estimator(arrays, draws, design, likelihood, inner, seed, force_interval)
    max_outer = outer if max_outer is None else max_outer
    n = outer
    while True:
        nmc = make(n)
        steps = greedy(nmc, readings, max_se_fraction, workers)
        needed = outer_needed(steps, n, max_se_fraction)
        if needed <= n or needed > max_outer:  # resolved, or a near-tie max_outer cannot settle
            break
        n = needed
    utility = _utility(force_interval)
    um = depths * TO_UM
    chosen = [s.choice for s in steps]
    final = steps[-1].total
    even = even_plan(depths.size, readings)
    even_est = nmc.evaluate(even)
    gain, gain_se = final.minus(even_est)
    messages = _messages(steps, um, nmc, final, max_se_fraction, utility["unit"])
    if force_interval is None:
        messages += _saturation_messages(nmc, final)
    else:
        messages += _collapse_messages(nmc, steps, min_ess)
        utility["width_before_by_force"] = [float(w) for w in np.mean(nmc.before, axis=1)]
        utility["width_before"] = float(np.mean(nmc.before))
        utility["renormalised_share"] = nmc.readout.renormalised
    messages += _edge_messages(chosen, um, readings, design)
    counts = plan_counts(chosen, depths.size)
    return {
        "utility": utility,
        "per_candidate": [
            {"depth_um": float(u), **_estimate_row(t)}
            for u, t in zip(um, steps[0].totals, strict=True)
        ],
        "steps": [_step_row(s, um, force_interval is None) for s in steps],
        "plan": {
            "order_um": [float(um[c]) for c in chosen],
            "depths_um": [float(u) for u, k in zip(um, counts, strict=True) if k],
            "repeats": [int(k) for k in counts if k],
            **_estimate_row(final),
            "resolved": all(s.resolved for s in steps),
            "loss_bound": float(sum(s.loss_bound() for s in steps)),
        },
        "even_plan": {
            "order_um": [float(um[c]) for c in even],
            **_estimate_row(even_est),
            "advantage": gain,
            "advantage_se": gain_se,
        },
        "monte_carlo": {
            "outer": nmc.N,
            "inner": nmc.M,
            "max_outer": max_outer,
            "max_se_fraction": max_se_fraction,
            "seed": seed,
            "threads": workers,
            "ndraws": int(next(iter(arrays)).mean.shape[0]),
            "disjoint_inner_outer": nmc.disjoint,
            "noise_fixed": nmc.noise_fixed,
            "noise_given_target": _noise_given_target(arrays, nmc, force_interval),
            "min_ess": min_ess if force_interval is not None else None,
            "estimator": "nested Monte Carlo (Rainforth et al. 2018), paired common random numbers"
            if force_interval is None
            else "preposterior simulation, self-normalised importance sampling of the inner "
            "draws, the readout's importance samples; paired common random numbers",
        },
        "candidates_um": [float(u) for u in um],
        "readings": readings,
        "observables": list(likelihood.names()),
        "messages": messages,
        "seconds": time.perf_counter() - start,
    }


def _step_row(s, um: np.ndarray, eig: bool) -> dict[str, Any]:
    """One greedy step for the summary; ``eig_total`` too for the EIG target."""
    row = {
        "reading": s.index,
        "depth_um": float(um[s.choice]),
        "gain": float(s.gains[s.choice]),
        "gain_se": float(s.gain_se[s.choice]),
        "total": s.total.value,
        "total_se": s.total.se,
        "runner_up_um": None if s.runner_up is None else float(um[s.runner_up]),
        # One candidate has no runner-up and no margin over it (JSON has no infinity).
        "margin": None if s.runner_up is None else float(s.margin),
        "margin_se": float(s.margin_se),
        "resolved": s.resolved,
        "loss_bound": float(s.loss_bound()),
        "gains": [float(g) for g in s.gains],
        "gains_se": [float(g) for g in s.gain_se],
    }
    if eig:
        row["eig_total"], row["eig_total_se"] = s.total.eig, s.total.se
    else:
        row["ess_median"] = float(np.median(s.total.ess))
    return row


def _collapse_messages(nmc, steps, min_ess: float) -> list[str]:
    """COLLAPSED: the plan's reweighted inner draws rest on too few of them."""
    medians = [float(np.median(s.total.ess)) for s in steps]
    if medians[-1] >= min_ess:
        return []
    first = next(k for k, m in enumerate(medians) if m < min_ess)
    share = float(np.mean(steps[-1].total.ess < min_ess))
    return [
        f"COLLAPSED: from reading {first + 1} on, the M = {nmc.M} inner draws reweighted by "
        f"the simulated readings have a median effective sample size below min_ess = "
        f"{min_ess:g} ({medians[-1]:.3g} after the plan, below it for {100 * share:.3g}% of "
        "the outer draws): the widths rest on a few draws and carry an O(1/ESS) bias, so the "
        f"width reduction and the choices from reading {first + 1} on are not reliable. Take "
        f"the first {first} reading(s) and plan again from the run that fits them, or raise "
        "monte_carlo.inner"
        if first
        else f"COLLAPSED: the M = {nmc.M} inner draws reweighted by the simulated readings "
        f"have a median effective sample size of {medians[-1]:.3g} after the plan (below "
        f"min_ess = {min_ess:g} from the first reading on): the widths rest on a few draws "
        "and carry an O(1/ESS) bias, so neither the width reduction nor the choice of depths "
        "is reliable. Raise monte_carlo.inner"
    ]


def _edge_messages(chosen: list[int], um: np.ndarray, readings: int, design) -> list[str]:
    """EDGE messages: readings piled at the first or last candidate depth."""
    out = []
    for edge, word in ((um.size - 1, "deepest"), (0, "shallowest")):
        if um.size > 2 and chosen.count(edge):
            out.append(
                f"EDGE: {chosen.count(edge)} of the {readings} readings are at the {word} "
                f"candidate ({um[edge]:g} um): depths beyond the candidate range may be more "
                f"informative still; widen [candidates] if the sensor and the model's domain "
                f"(U < {model.U_OVER_H_MAX:.4f} H = {model.U_OVER_H_MAX * design.H * TO_UM:g} um) "
                "allow"
            )
    return out


def _noise_given_target(arrays, nmc, force_interval) -> str | None:
    """How the EIG's conditional term marginalises the noise, for the summary."""
    if force_interval is not None:
        return None
    if nmc.noise_fixed:
        return "fixed"
    if all(o.nodes is not None or o.noise_fixed for o in arrays):
        return "quadrature of the conditional noise posterior given each draw's target"
    return "the inner draws' noise (independent of the target under a product prior)"


def _messages(steps, um, nmc, final, fraction, unit: str) -> list[str]:
    """NOT RESOLVED: greedy steps the Monte Carlo error may have swapped."""
    open_steps = [s for s in steps if not s.resolved]
    if not open_steps:
        return []
    listed = ", ".join(
        f"reading {s.index} ({um[s.choice]:g} vs {um[s.runner_up]:g} um: "
        f"{s.margin:.3g} +/- {s.margin_se:.2g} {unit})"
        for s in open_steps
    )
    return [
        f"NOT RESOLVED at N = {nmc.N} outer draws: {listed}; the Monte Carlo error exceeds "
        f"{fraction:g} of the utility difference that decides these choices, so either depth "
        f"is as good within the error (at most {sum(s.loss_bound() for s in steps):.3g} {unit} "
        "lost)"
    ]


def _saturation_messages(nmc, final) -> list[str]:
    """SATURATED, or a small inner sample: the EIG bracket of the plan."""
    out = []
    ceiling = float(np.log(nmc.M + 1.0))
    gap = final.eig - final.eig_lower
    if final.saturated(nmc.M):
        out.append(
            f"SATURATED: the plan's EIG is beyond what M = {nmc.M} inner draws can measure "
            f"(prior-contrastive estimate {final.eig_lower:.3g} nats, ceiling log(M + 1) = "
            f"{ceiling:.3g}; nested estimate {final.eig:.4g} +/- {final.se:.2g}); neither the "
            "EIG nor the choice of depths is reliable. Raise monte_carlo.inner well above "
            "exp(EIG), or take a few readings first and plan from that run's posterior"
        )
    elif gap > 2 * final.se:
        out.append(
            f"inner sample M = {nmc.M} is small for this plan: the nested estimate exceeds the "
            f"prior-contrastive one by {gap:.3g} nats (> 2 SE); raise monte_carlo.inner"
        )
    return out


def belief_sensor(belief: dict[str, Any], design: SensorDesign) -> SensorSpec:
    """The sensor of the plan's belief (the run's or the prior's sensor file) as a spec."""
    if belief["kind"] == "posterior":
        return SensorSpec(design, belief["sensor_name"], "um", "", f"run {belief['run']}")
    return SensorSpec(design, Path(belief["sensor"]).stem, "um", "", belief["sensor"])


def load_belief(
    cfg: PlanConfig,
) -> tuple[Mapping[str, np.ndarray], SensorDesign, Any, dict, Any]:
    """Draws, design, likelihood and description of the belief, and the run's log-posterior."""
    if cfg.run is not None:
        run = load_run(cfg.run)
        draws = run.draws()
        info: dict[str, Any] = {
            "kind": "posterior",
            "run": str(run.path),
            "converged": run.converged,
            "ensembles": int(run.summary["ensembles"]),
            "walkers": int(run.summary["walkers"]),
            "ess_fraction": (ess_per_draw(run.summary) or (1.0, 1.0))[1],
            "sensor_name": run.sensor.name,
        }
        info["data"] = {
            "U_min_um": float(np.min(run.dataset.U)) * TO_UM,
            "U_max_um": float(np.max(run.dataset.U)) * TO_UM,
        }
        if run.dataset.F is not None:
            info["data"]["F_max_N"] = float(np.max(run.dataset.F))
        return draws, run.design, run.likelihood, info, _run_log_posterior(run)
    assert cfg.prior is not None and cfg.sensor is not None  # a belief without a run has both
    prior = load_prior(cfg.prior)
    design = load_sensor_spec(cfg.sensor).design
    prior.require(cfg.likelihood.sampled_parameters(), f"{cfg.source} [belief.likelihood]")
    sampled = prior.sample(np.random.default_rng([cfg.seed, 7]), cfg.max_outer + cfg.inner)
    sampled["mu0"] = sampled["C1"] - sampled["C2"]
    return (
        sampled,
        design,
        cfg.likelihood,
        {"kind": "prior", "prior": cfg.prior, "sensor": cfg.sensor},
        None,
    )


def _run_log_posterior(run) -> Any:
    """The run's log-posterior; :class:`PlanConfigError` if its prior file is gone or changed."""
    where = run.summary.get("prior", run.config.get("prior"))
    try:
        prior = load_prior(where)
    except PriorError as err:
        raise PlanConfigError(
            f"{run.path / 'summary.json'}: prior = {where!r} cannot be read ({err}); the EIG "
            "integrates the noise given the target under the run's prior"
        ) from None
    recorded = run.summary.get("prior_sha256")
    if recorded is not None and prior.sha256 != recorded:
        raise PlanConfigError(
            f"{run.path / 'summary.json'}: prior = {where!r} changed since the run (SHA-256 "
            f"{prior.sha256[:12]}..., the run records {recorded[:12]}...); run again"
        )
    return LogPosterior(run.dataset, run.design, prior, run.likelihood)


#: The marker kind of a plan's output folder (:func:`bayes_tactile.io.files.write_marker`).
PLAN_KIND = "plan"
#: Keys of every plan.json (0.7 and later): how a plan folder without a marker is known.
_PLAN_KEYS = {"name", "source", "belief", "design", "version", "targets", "messages"}


def _is_plan_of_0_7(folder: Path) -> bool:
    """Whether ``folder`` is a plan folder written before they carried a marker (by plan.json)."""
    return written_json_holds(folder, "plan.json", _PLAN_KEYS)


def plan(
    config: str | Path | PlanConfig, *, out: str | Path | None = None, force: bool = False
) -> PlanResult:
    """Choose the next readings for a plan file and write its report, tables and figure.

    The output folder is refused before anything is written unless it is new, empty,
    or a plan folder of ours (:func:`bayes_tactile.io.files.output_directory`); it is
    locked while the plan is written.

    Raises
    ------
    bayes_tactile.workflows.run.ResultExistsError
        A finished plan is in the output directory and ``force`` is false.
    bayes_tactile.io.files.ForeignDirectoryError
        The output folder holds files and is not a plan folder, or is a file, the
        root or the home folder; nothing is written.
    bayes_tactile.io.files.LockedError
        Another process writes the output folder.
    PlanConfigError, RunDirectoryError, PriorError, DesignError
        Invalid inputs (each a UserError naming the file).
    """
    cfg = config if isinstance(config, PlanConfig) else load_plan_config(config)
    draws, design, likelihood, belief, log_posterior = load_belief(cfg)
    cfg = resolve_designs(cfg, belief_sensor(belief, design))
    check_depths(cfg, design)
    check_design_depths(cfg)
    if cfg.force_interval is not None and cfg.readings:
        check_force_interval(cfg, draws, design, likelihood)
    if cfg.designs is not None:
        check_designs_likelihood(likelihood, cfg.source)
    out_dir = Path(out) if out is not None else Path(cfg.source).resolve().parent / cfg.name
    with output_directory(out_dir, PLAN_KIND, what="plan folder", recognise=_is_plan_of_0_7):
        if (out_dir / "plan.json").exists():
            if not force:
                raise ResultExistsError(
                    f"{out_dir}: holds a finished plan; pass --force to move it aside"
                )
        summary: dict[str, Any] = {"messages": []}
        if cfg.readings:
            summary = compute_plan(
                draws,
                design,
                likelihood,
                np.array(cfg.depths),
                readings=cfg.readings,
                outer=cfg.outer,
                inner=cfg.inner,
                max_outer=cfg.max_outer,
                max_se_fraction=cfg.max_se_fraction,
                seed=cfg.seed,
                workers=cfg.threads,
                force_interval=cfg.force_interval,
                min_ess=cfg.min_ess,
                log_posterior=log_posterior,
            )
        if cfg.designs is not None:
            summary["designs"] = compute_designs(cfg, draws, design, likelihood, belief)
            data = belief.get("data")
            spec = cfg.designs.spec
            top = max(spec.force_range[1], spec.dynamic_range)
            if data and "F_max_N" in data and top > data["F_max_N"]:
                summary["messages"].append(
                    f"EXTRAPOLATED: the specification reads forces up to {top:g} N; the "
                    f"calibration data end at {data['F_max_N']:.3g} N"
                )
        summary.update(
            {
                "name": cfg.name,
                "description": cfg.description,
                "source": cfg.source,
                "belief": belief,
                "design": design.to_dict(),
                "version": __version__,
                "targets": list(cfg.targets) if cfg.force_interval is None else ["force_interval"],
            }
        )
        if belief.get("converged") is False:
            summary["messages"].insert(
                0,
                "NOT CONVERGED: the run's chains did not converge; the posterior draws, and "
                "so this plan, are not to be trusted",
            )
        summary["messages"] += plan_notes(summary)

        # Staged, plan.json last: a failure or a kill leaves no partial plan.
        with staged_outputs(out_dir, last=("plan.json",)) as stage:
            write_plan_outputs(summary, stage)
            atomic_write_json(stage / "plan.json", summary)
            if force:
                move_aside(out_dir, PLAN_FILES)
    return PlanResult(out_dir, summary, tuple(summary["messages"]))
