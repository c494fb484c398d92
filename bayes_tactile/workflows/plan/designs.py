"""The next sensor: designs against a specification.

Each candidate design (any :class:`SensorDesign` field changed, D_e typically) gets

* ``P(meets)``: the posterior probability that it meets the specification (a force
  resolution over ``[a, b]`` N at a stated capacitance noise, and a dynamic range), with
  the binomial SE ``sqrt(p (1 - p) / ESS)``, ``ESS`` that of the indicator by
  :func:`~bayes_tactile.inference.convergence.ensemble_ess` (method ``"mean"``, the run's
  walkers per ensemble), capped by the run's smallest ESS per draw (the kept draws alone
  overstate a slow mode's, docs/explanation/convergence.md); ``ndraws`` for a prior;
* the EIG about its own (q*eps_r, gamma) of a calibration at stated depths (capacitance
  readings only: the force depends on mu0 alone, shared by the designs), by
  :class:`~.eig.NestedMC`.

q and gamma of a design never calibrated come by an explicit ``assumption``:
``"transfer"`` carries them over unchanged; ``"trend"`` shifts them along the paper's
Fig. 12 fits (docs/paper.md: a least-squares slope of ``log q`` and ``gamma`` in
``log D_e``), each draw with its own slope, normal with sd ``trend_sd`` times the fitted
one. Both are reported side by side, so what the ranking hangs on is visible.
"""

from __future__ import annotations

import time
from collections.abc import Mapping, Sequence
from typing import Any

import numpy as np

from bayes_tactile.inference.convergence import ensemble_ess
from bayes_tactile.inference.likelihood import LikelihoodConfig
from bayes_tactile.physics import paper
from bayes_tactile.physics.design import SensorDesign
from bayes_tactile.physics.units import TO_FF, TO_UM
from bayes_tactile.workflows.compare.compute import design_geometry
from bayes_tactile.workflows.compare.metrics import MetricSettings, design_metrics
from bayes_tactile.workflows.plan.config import ASSUMPTIONS, PlanConfig, PlanConfigError, Spec
from bayes_tactile.workflows.plan.eig import Estimate, NestedMC, observable_arrays

#: The paper's Fig. 12 fits (:data:`bayes_tactile.physics.paper.FIG12`): D_e [m], q, gamma.
FIG12 = {
    "D_e": np.array([gap / 1e6 for gap in paper.FIG12]),
    "q": np.array([fit["q"] for fit in paper.FIG12.values()]),
    "gamma": np.array([fit["gamma"] for fit in paper.FIG12.values()]),
}


def _trend_slopes() -> tuple[float, float]:
    x = np.log(FIG12["D_e"])
    slope_q = float(np.polyfit(x, np.log(FIG12["q"]), 1)[0])
    slope_g = float(np.polyfit(x, FIG12["gamma"], 1)[0])
    return slope_q, slope_g


def design_draws(
    draws: Mapping[str, np.ndarray],
    calibrated: SensorDesign,
    design: SensorDesign,
    assumption: str,
    *,
    trend_sd: float = 1.0,
    seed: int = 0,
) -> dict[str, np.ndarray]:
    """Draws of (mu0, q, gamma, noise) for ``design`` under ``assumption`` (module docstring)."""
    if assumption not in ASSUMPTIONS:
        raise ValueError(f"assumption {assumption!r}; allowed: {list(ASSUMPTIONS)}")
    out = {k: np.asarray(v, dtype=float) for k, v in draws.items()}
    if assumption == "transfer":
        return out
    n = out["q"].size
    rng = np.random.default_rng([seed, 17])
    slope_q, slope_g = _trend_slopes()
    step = np.log(design.D_e / calibrated.D_e)
    bq = slope_q * (1.0 + trend_sd * rng.standard_normal(n))
    bg = slope_g * (1.0 + trend_sd * rng.standard_normal(n))
    out["q"] = out["q"] * np.exp(bq * step)
    out["gamma"] = out["gamma"] + bg * step
    return out


def meets_spec(draws: Mapping[str, np.ndarray], design: SensorDesign, spec: Spec) -> np.ndarray:
    """Whether each draw's sensor meets ``spec`` (the resolution at five forces over [a, b])."""
    a, b = spec.force_range
    ok = np.ones(np.asarray(draws["mu0"]).size, dtype=bool)
    for i, force in enumerate(np.linspace(a, b, 5)):
        settings = MetricSettings(
            low_force=a,
            force_range=(a, b),
            sensitivity_fraction=spec.sensitivity_fraction,
            force_at=float(force),
            capacitance_noise=spec.capacitance_noise,
        )
        m = design_metrics(draws, design, settings)
        ok &= m.force_resolution <= spec.resolution
        if i == 0:
            ok &= m.dynamic_range_force >= spec.dynamic_range
    return ok


def proportion_se(
    ok: np.ndarray, layout: tuple[int, int] | tuple[int, int, float] | None
) -> tuple[float, float]:
    """Monte Carlo SE of the share of draws with ``ok``, and the effective size behind it.

    ``ok`` in ``posterior.nc`` order flattened over ensembles; ``layout`` the run's
    ``(ensembles, walkers[, ess_fraction])``, None for independent draws. The ESS is
    capped at ``ndraws`` (times ``ess_fraction``); it is ``ndraws`` without a layout or
    when ``ok`` does not vary (the SE is then 0), NaN (and the SE too) when the chains
    are too short to estimate it.
    """
    x = np.asarray(ok, dtype=float)
    n = x.size
    p = float(np.mean(x)) if n else 0.0
    if layout is None or p in (0.0, 1.0):
        ess = float(n)
    else:
        ensembles, walkers = layout[:2]
        cap = float(n) * (float(layout[2]) if len(layout) > 2 else 1.0)
        ess = min(ensemble_ess(x.reshape(ensembles, -1), walkers, "mean"), cap)
    return float(np.sqrt(p * (1.0 - p) / ess)) if ess > 0 else float("nan"), ess


def rank_designs(
    draws: Mapping[str, np.ndarray],
    calibrated: SensorDesign,
    likelihood: LikelihoodConfig,
    designs: Mapping[str, SensorDesign],
    spec: Spec,
    plan_depths: Sequence[float],
    *,
    assumptions: Sequence[str] = ASSUMPTIONS,
    outer: int = 500,
    inner: int = 500,
    trend_sd: float = 1.0,
    seed: int = 2027,
    layout: tuple[int, int] | tuple[int, int, float] | None = None,
) -> list[dict[str, Any]]:
    """Rank designs by P(meets spec), then by the EIG of their own calibration.

    One row per (assumption, design), best first within each assumption: ``label``,
    ``assumption``, ``rank``, ``D_e_um``, ``P_meets``, ``P_se``, ``P_ess``
    (:func:`proportion_se`), ``ndraws``, ``eig``, ``eig_se``, ``eig_lower`` (nats) and
    ``eig_saturated``. ``plan_depths`` are metres, one reading each.
    """
    dC = likelihood.get("dC")
    assert dC is not None  # refused before: check_designs_likelihood
    dC_only = LikelihoodConfig(observables=(dC,))
    depths = np.asarray(plan_depths, dtype=float)
    rows = []
    for assumption in assumptions:
        block: list[dict[str, Any]] = []
        for label, design in designs.items():
            d = design_draws(draws, calibrated, design, assumption, trend_sd=trend_sd, seed=seed)
            ok = meets_spec(d, design, spec)
            p = float(np.mean(ok))
            p_se, ess = proportion_se(ok, layout)
            arrays = observable_arrays(d, depths, design, dC_only)
            est = NestedMC(arrays, outer, inner, seed).evaluate(range(depths.size))
            assert isinstance(est, Estimate)  # NestedMC's utility is the EIG
            block.append(
                {
                    "label": label,
                    "assumption": assumption,
                    "D_e_um": design.D_e * TO_UM,
                    "P_meets": p,
                    "P_se": p_se,
                    "P_ess": ess,
                    "ndraws": int(ok.size),
                    "eig": est.eig,
                    "eig_se": est.se,
                    "eig_lower": est.eig_lower,
                    "eig_saturated": est.saturated(inner),
                }
            )
        block.sort(key=lambda r: (-r["P_meets"], -r["eig"]))
        for rank, row in enumerate(block, 1):
            row["rank"] = rank
        rows += block
    return rows


def ranking_changes(rows: Sequence[Mapping[str, Any]]) -> dict[str, Any]:
    """Whether the order of the designs differs between the assumptions of ``rows``.

    ``orders`` (best first), ``changes``, ``best`` and ``best_resolved`` per assumption:
    the first design's P(meets) above the second's by over 2 combined SEs (its EIG when
    the two are equal; True with one design).
    """
    orders: dict[str, list[str]] = {}
    resolved: dict[str, bool] = {}
    for assumption in dict.fromkeys(r["assumption"] for r in rows):
        block = sorted((r for r in rows if r["assumption"] == assumption), key=lambda r: r["rank"])
        orders[assumption] = [r["label"] for r in block]
        if len(block) < 2:
            resolved[assumption] = True
            continue
        a, b = block[0], block[1]
        if a["P_meets"] != b["P_meets"]:
            se = float(np.hypot(a["P_se"], b["P_se"]))
            resolved[assumption] = bool(a["P_meets"] - b["P_meets"] > 2 * se)
        else:
            se = float(np.hypot(a["eig_se"], b["eig_se"]))
            resolved[assumption] = bool(a["eig"] - b["eig"] > 2 * se)
    changes = len({tuple(o) for o in orders.values()}) > 1
    return {
        "orders": orders,
        "changes": changes,
        "best": {k: v[0] for k, v in orders.items()},
        "best_resolved": resolved,
    }


def check_designs_likelihood(likelihood: LikelihoodConfig, source: str) -> None:
    """Refuse a belief without a ``dC`` model: a design is ranked by its capacitance calibration."""
    if likelihood.get("dC") is None:
        raise PlanConfigError(
            f"{source}: [designs] ranks designs by their capacitance calibration, and the "
            f"belief's likelihood has only {list(likelihood.names())}; allowed: a belief "
            "whose likelihood uses dC"
        )


def compute_designs(
    plan: PlanConfig,
    draws: Mapping[str, np.ndarray],
    calibrated: SensorDesign,
    likelihood: LikelihoodConfig,
    belief: Mapping[str, Any],
) -> dict[str, Any]:
    """The ``designs`` part of ``plan.json``: the ranking under each assumption.

    ``belief`` is the plan's (:func:`~bayes_tactile.workflows.plan.core.load_belief`): a
    run's gives the layout of its draws (:func:`proportion_se`) and where its data end.
    :class:`PlanConfigError` for a belief without ``dC``, or a spec's force outside the
    model's domain for a design.
    """
    assert plan.designs is not None  # a plan without [designs] has no designs to rank
    cfg, seed, source = plan.designs, plan.seed, plan.source
    check_designs_likelihood(likelihood, source)
    start = time.perf_counter()
    spec = cfg.spec
    layout = (
        (belief["ensembles"], belief["walkers"], belief["ess_fraction"])
        if "walkers" in belief
        else None
    )
    try:
        rows = rank_designs(
            draws,
            calibrated,
            likelihood,
            dict(cfg.designs),
            spec,
            cfg.calibration_depths,
            assumptions=cfg.assumptions,
            outer=cfg.outer,
            inner=cfg.inner,
            trend_sd=cfg.trend_sd,
            seed=seed,
            layout=layout,
        )
    except PlanConfigError:
        raise
    except ValueError as err:  # design_metrics: a force beyond the model's domain
        a, b = spec.force_range
        raise PlanConfigError(
            f"{source}: spec.force_range = [{a:g}, {b:g}] N (and dynamic_range): {err}"
        ) from None
    for row in rows:  # JSON has no NaN: an ESS the chains are too short for is null
        for key in ("P_se", "P_ess"):
            if not np.isfinite(row[key]):
                row[key] = None
    base = cfg.base
    return {
        "rows": rows,
        "ranking": ranking_changes(rows),
        # Every design's full geometry, and the sensor the designs change (the belief's).
        "geometry": {label: design_geometry(d) for label, d in cfg.designs},
        "base_sensor": None
        if base is None
        else {"name": base.name, "source": base.source, **design_geometry(base.design)},
        "spec": {
            "force_range_N": list(spec.force_range),
            "resolution_N": spec.resolution,
            "capacitance_noise_fF": spec.capacitance_noise * TO_FF,
            "dynamic_range_N": spec.dynamic_range,
            "sensitivity_fraction": spec.sensitivity_fraction,
        },
        "calibration_um": [d * TO_UM for d in cfg.calibration_depths],
        "assumptions": list(cfg.assumptions),
        "trend_sd": cfg.trend_sd,
        "outer": cfg.outer,
        "inner": cfg.inner,
        "ess_layout": None if layout is None else {"ensembles": layout[0], "walkers": layout[1]},
        "seconds": time.perf_counter() - start,
        "calibration_data": belief.get("data"),
    }
