"""The next sensor (issue 17, point 2, first part): designs against a specification.

For candidate designs (any :class:`SensorDesign` field changed, D_e typically) and a
specification -- force resolution better than ``resolution`` N over ``[a, b]`` N at a
stated capacitance noise, and a dynamic range above ``dynamic_range`` N -- each design
is given

* ``P(meets)``: the posterior probability that it meets the specification, with the
  binomial Monte Carlo SE ``sqrt(p (1 - p) / ndraws)`` (the run's draws are thinned
  to about one per autocorrelation time, so ``ndraws`` stands for the effective size);
* the EIG about its own (q*eps_r, gamma) that a calibration of that design with a
  stated plan of depths would give (capacitance readings only: the force depends on
  mu0 alone, which the designs share), by :class:`~.eig.NestedMC`.

q and gamma of a design that was never calibrated must come from somewhere; the
assumption is explicit (``assumption``):

* ``"transfer"``: carried over unchanged from the calibrated design;
* ``"trend"``: shifted along the trend of the paper's Fig. 12 fits
  (docs/paper.md, ``q = 2.52, 2.10, 0.42`` and ``gamma = -0.27, -0.07, 0.13`` at
  ``D_e = 20, 50, 100 um``), a least-squares slope of ``log q`` and ``gamma`` in
  ``log D_e``, treated as weak: each draw takes its own slope from a normal with sd
  ``trend_sd`` times the fitted slope (1: a 100% uncertain trend).

Both are reported side by side, so what the ranking hangs on is visible.
"""

from __future__ import annotations

import dataclasses
from collections.abc import Mapping, Sequence
from typing import Any

import numpy as np

from bayes_tactile.inference.likelihood import LikelihoodConfig
from bayes_tactile.physics import paper
from bayes_tactile.physics.design import SensorDesign
from bayes_tactile.workflows.compare.metrics import MetricSettings, design_metrics
from bayes_tactile.workflows.plan.core import observable_arrays
from bayes_tactile.workflows.plan.eig import NestedMC

__all__ = ["Spec", "FIG12", "ASSUMPTIONS", "design_draws", "meets_spec", "rank_designs"]

#: The paper's Fig. 12 fits as arrays (from :data:`bayes_tactile.physics.paper.FIG12`):
#: D_e [m], q, gamma.
FIG12 = {
    "D_e": np.array([gap / 1e6 for gap in paper.FIG12]),
    "q": np.array([fit["q"] for fit in paper.FIG12.values()]),
    "gamma": np.array([fit["gamma"] for fit in paper.FIG12.values()]),
}
#: How q and gamma reach a design that was not calibrated: carried over unchanged
#: (``"transfer"``), or shifted along the Fig. 12 trend with an uncertain slope (``"trend"``).
ASSUMPTIONS = ("transfer", "trend")


@dataclasses.dataclass(frozen=True)
class Spec:
    """A sensor specification (SI: newtons, farads).

    Attributes
    ----------
    force_range : (float, float)
        ``[a, b]``, N, over which the resolution must hold.
    resolution : float
        Largest acceptable force resolution ``sigma_C / (d|dC|/dF)``, N.
    capacitance_noise : float
        sd of one capacitance reading, F.
    dynamic_range : float
        Smallest acceptable dynamic-range force, N (the force where the sensitivity
        has fallen to ``sensitivity_fraction`` of its value at ``a``).
    sensitivity_fraction : float
    """

    force_range: tuple[float, float]
    resolution: float
    capacitance_noise: float
    dynamic_range: float
    sensitivity_fraction: float = 0.5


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
    """Draws of (mu0, q, gamma, noise) for ``design`` under ``assumption``.

    ``q`` is the design's own (its ``eps_r`` applies); under ``"trend"``
    ``log q`` and ``gamma`` move by ``slope * log(D_e / D_e_calibrated)``, each draw
    with its own slope (see the module docstring).
    """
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
    """Whether each draw's sensor meets ``spec``: bool, shape (ndraws,).

    The resolution is checked at five forces evenly over ``[a, b]`` (it worsens as
    the sensitivity saturates, so the worst is usually at ``b``).
    """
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
) -> list[dict[str, Any]]:
    """Rank designs by P(meets spec), then by the EIG of their own calibration.

    Parameters
    ----------
    draws : posterior draws of the calibrated design (``mu0``, ``q``, ``gamma``, noise)
    calibrated : SensorDesign the draws belong to
    likelihood : its LikelihoodConfig (the ``dC`` noise model is used)
    designs : label -> SensorDesign
    spec : Spec
    plan_depths : metres, one reading each, of the calibration whose EIG is reported
    assumptions : subset of :data:`~bayes_tactile.workflows.plan.designs.ASSUMPTIONS`

    Returns
    -------
    list of dict, best first within each assumption: ``label``, ``assumption``,
    ``P_meets``, ``P_se`` (0 when no draw or every draw meets it; ``ndraws`` given),
    ``eig``, ``eig_se``, ``eig_lower`` (nats, about q*eps_r and gamma) and
    ``eig_saturated`` (the EIG is beyond what ``inner`` draws can measure).
    """
    dC_only = LikelihoodConfig(observables=(likelihood.get("dC"),))
    depths = np.asarray(plan_depths, dtype=float)
    rows = []
    for assumption in assumptions:
        block = []
        for label, design in designs.items():
            d = design_draws(draws, calibrated, design, assumption, trend_sd=trend_sd, seed=seed)
            ok = meets_spec(d, design, spec)
            p = float(np.mean(ok))
            arrays = observable_arrays(d, depths, design, dC_only)
            est = NestedMC(arrays, outer, inner, seed).evaluate(range(depths.size))
            block.append(
                {
                    "label": label,
                    "assumption": assumption,
                    "D_e_um": design.D_e * 1e6,
                    "P_meets": p,
                    "P_se": float(np.sqrt(p * (1 - p) / ok.size)),
                    "ndraws": int(ok.size),
                    "eig": est.eig,
                    "eig_se": est.se,
                    "eig_lower": est.eig_lower,
                    # As the plan's SATURATED message: the bracket is over a nat wide.
                    "eig_saturated": bool(
                        est.eig - est.eig_lower > 1.0 or est.eig_lower > np.log(inner + 1.0) - 1.0
                    ),
                }
            )
        block.sort(key=lambda r: (-r["P_meets"], -r["eig"]))
        for rank, row in enumerate(block, 1):
            row["rank"] = rank
        rows += block
    return rows
