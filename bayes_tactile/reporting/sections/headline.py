"""Section 1, what the calibration says about the sensor, and the banners at the top of the page.

The numbers a reader acts on come first: a verdict of the checks, the quantities the
data determine, the calibration curve, the read-back accuracy, then what the prior sets.
"""

from __future__ import annotations

import math
from collections.abc import Callable, Mapping
from typing import Any

from bayes_tactile.inference import convergence, identifiability
from bayes_tactile.inference.baseline import BaselineFit
from bayes_tactile.inference.noise import FAMILIES
from bayes_tactile.physics import paper, parameters, units
from bayes_tactile.physics.units import TO_KPA, TO_UM
from bayes_tactile.reporting.html import Section
from bayes_tactile.reporting.sections.common import (
    ReportContext,
    binomial_range,
    display,
    eps_r_statement,
    fmt,
    num,
    predictive_checks,
    symbol,
    unusual_statement,
)
from bayes_tactile.reporting.sections.curves import (
    calibration_figure,
    read_back,
    read_back_figure,
)

HEADLINE_ORDER = parameters.REPORTED
#: The parameters the model sees only through μ0 = C1 − C2 = 2 (C10 + C01) (eq. 10):
#: whatever the data, their individual intervals are the prior's.
RIDGE = ("C1", "C2", "C10", "C01")
_CSV_HEADER = "name symbol unit median q05 q95 paper least_squares contraction set_by note".split()


def paper_value(name: str, eps_r: float) -> float | None:
    """The paper's value of a parameter, SI (q·εr: its q times the run's εr), or None."""
    if name == "q_eps_r":
        return paper.VALUES["q"] * eps_r
    return paper.VALUES.get(name)


def _baseline_value(name: str, fit: BaselineFit | None) -> float | None:
    if fit is None:
        return None
    return {
        "mu0": fit.mu0_Pa,
        "q": fit.q,
        "gamma": fit.gamma,
        "q_eps_r": fit.q_eps_r,
        "sigma_F": fit.force_rms_N,
        "sigma_dC": fit.capacitance_rms_F,
    }.get(name)


def _note(name: str, summary: Mapping[str, Any], eps_r: float, paper_data: bool) -> str:
    likelihood = summary.get("likelihood", {})
    if name in RIDGE:
        return "the model sees only C1 − C2: this interval is the prior's"
    if name == "mu0" and paper_data:
        return f"paper: from its C10, C01 (eq. 15); it prints {paper.MU0_PRINTED * TO_KPA:.2f} kPa"
    if name == "q":
        if paper_data:
            return f"for the assumed εr = {eps_r:g} (not given in the paper); the data fix q·εr"
        return f"for the run's εr = {eps_r:g}; the data fix q·εr"
    if name == "q_eps_r" and paper_data:
        return f"paper: its q times εr = {eps_r:g}"
    if name.startswith("sigma_"):
        obs = "F" if name.startswith("sigma_F") else "dC"
        spec = likelihood.get(obs, {})
        family = FAMILIES[spec.get("family", "normal")]
        kind = family.scale_label
        if family.shape is not None and spec.get(family.shape) is not None:
            kind += f" (ν = {spec[family.shape]:g})"
        return f"{kind}; least squares: rms residual"
    return ""


def headline_rows(
    summary: Mapping[str, Any],
    eps_r: float,
    fit: BaselineFit | None,
    *,
    paper_data: bool = False,
) -> list[dict[str, Any]]:
    """Return the headline table as plain data, one dict per parameter, display units.

    The keys are the CSV's columns; ``paper`` is None unless ``paper_data``.
    """
    params = summary["parameters"]
    names = parameters.order(params)
    rows = []
    for name in names:
        p = params[name]
        if "test" in p:
            continue  # a test's baseline C0: its own table (_baseline_table)
        unit, factor = display(name, summary)
        prior_sd = p.get("prior", {}).get("sd") if p.get("prior") else None
        shrink = identifiability.contraction(p["sd"], prior_sd) if prior_sd else float("nan")
        ref = paper_value(name, eps_r) if paper_data else None
        base = _baseline_value(name, fit)
        set_by = "fixed" if p.get("fixed") else identifiability.determined_by(shrink)
        if name in RIDGE:
            set_by = "the prior (individually)"
        rows.append(
            {
                "name": name,
                "symbol": symbol(name),
                "unit": "–" if unit == "1" else unit,
                "median": p["q50"] * factor,
                "q05": p["q05"] * factor,
                "q95": p["q95"] * factor,
                "paper": None if ref is None else ref * factor,
                "least_squares": None if base is None else base * factor,
                "contraction": shrink,
                "set_by": set_by,
                "note": _note(name, summary, eps_r, paper_data),
            }
        )
    return rows


def convergence_warning(summary: Mapping[str, Any], tau_factor: float = 50.0) -> str | None:
    """Return the text of the NOT CONVERGED banner, or None for a converged run."""
    if summary.get("converged", False) is True:
        return None
    if summary.get("stop_reason"):
        return (
            f"The sampler {summary['stop_reason']}. The chain so far is kept, NOT converged: "
            "do not use the intervals below to calibrate a sensor."
        )
    return (
        f"The sampler stopped after {summary.get('steps')} steps per ensemble (status "
        f"{summary.get('status')!r}) without meeting its convergence criterion: every ensemble "
        f"longer than {tau_factor:g} autocorrelation times and the estimate stable (largest tau "
        f"now {fmt(summary.get('tau_max'), 3)} steps). The intervals below may be too narrow or "
        "in the wrong place: do not use them to calibrate a sensor. Run again with a larger "
        "sampler.max_steps."
    )


def _failing(ctx: ReportContext) -> list[convergence.Check]:
    """The failed convergence checks of the parameters."""
    checks = convergence.parameter_checks(ctx.summary, ctx.tau_factor)
    return [c for row in checks for c in row if c.passed is False]


def banners(ctx: ReportContext) -> list[tuple[str, str, str]]:
    """The page's top banners as ``(message, title, level)``."""
    s = ctx.summary
    out = []
    warning = convergence_warning(s, ctx.tau_factor)
    if warning is not None:
        out.append((warning, "NOT CONVERGED", "danger"))
    failing = [f"{c.quantity} {c.diagnostic}" for c in _failing(ctx)]
    if failing and s.get("converged", False):
        out.append(
            (
                "Some diagnostics fail (see Diagnostics): "
                + ", ".join(failing[:8])
                + (" ..." if len(failing) > 8 else ""),
                "CHECK THE DIAGNOSTICS",
                "warning",
            )
        )
    # The run's own warnings (an implausible unit, q or mu0) as loud as a failed convergence.
    out += [
        (message.removeprefix("WARNING: "), "WARNING", "danger")
        for message in s.get("messages", [])
        if message.startswith("WARNING: ")
    ]
    out += [(message, "NOTE", "warning") for message in ctx.run.messages]
    return out


def _one_line(rows: list[dict[str, Any]]) -> str:
    by_name = {r["name"]: r for r in rows}
    parts = []
    for name in ("mu0", "q_eps_r", "gamma"):
        r = by_name.get(name)
        if r is None:
            continue
        unit = "" if r["unit"] == "–" else f" {r['unit']}"
        interval = f"90%: {fmt(r['q05'])} to {fmt(r['q95'])}"
        parts.append(f"{r['symbol']} = {fmt(r['median'])}{unit} ({interval})")
    return "In one line: " + "; ".join(parts) + "." if parts else ""


def _facts(ctx: ReportContext) -> list[str]:
    """The likelihood, what was held fixed, εr, the sign convention and suspicious data."""
    items = [
        "likelihood: " + spec.describe()
        for obs in ctx.likelihood.names()
        if (spec := ctx.likelihood.get(obs)) is not None
    ]
    fixed = ctx.summary.get("fixed") or {}
    if fixed:
        items.append("held fixed: " + ", ".join(f"{k} = {v:g}" for k, v in fixed.items()))
    items.append(
        "permittivity: "
        + eps_r_statement(ctx.run.config, ctx.design.eps_r, ctx.paper_data)
        + "; only q·εr is identifiable."
    )
    items.append(
        "capacitance sign: the model's ΔC = C − C0 is negative (the gap widens under load); "
        "tables and figures show the decrease C0 − C, a positive number."
    )
    d = ctx.dataset
    for i in ctx.suspicious:
        assert d.F is not None  # a suspicious force is one of the data's forces
        shallower = float(d.U[d.U < d.U[i]].max())
        items.append(
            f"data: the force at U = {d.U[i] * TO_UM:g} µm ({d.F[i]:.4g} N) is below the force "
            f"at {shallower * TO_UM:g} µm ({float(d.F[d.U == shallower].mean()):.4g} N), though "
            "force must grow with indentation; it is used as given (ringed in the figures)."
        )
    return items


#: The identified quantities in the order a reader asks for them: the stiffness, the
#: capacitance response, then the noise. Parameters not named here (a per-test
#: offset, a baseline C0 of each test when it is sampled) follow the noise.
IDENTIFIED_FIRST = ("mu0", "q_eps_r", "gamma", "q", "sigma_F", "sigma_dC")


def split_rows(rows: list[dict[str, Any]]) -> tuple[list[dict[str, Any]], list[dict[str, Any]]]:
    """The headline rows as (identified, set by the prior: :data:`RIDGE` and low contraction)."""
    prior = [r for r in rows if r["name"] in RIDGE or r["set_by"] == "the prior"]
    identified = [r for r in rows if r not in prior]
    rank = {name: k for k, name in enumerate(IDENTIFIED_FIRST)}
    identified.sort(key=lambda r: rank.get(r["name"], len(rank)))
    return identified, prior


def _prior_reason(row: dict[str, Any]) -> str:
    if row["name"] in RIDGE:
        return (
            "the model sees only μ0 = C1 − C2 (eq. 10): the data fix the difference, not "
            "each term, so this interval is the prior's"
        )
    return (
        f"the data narrow the prior little (contraction {fmt(row['contraction'], 2)}, "
        "section 4): this interval is mostly the prior's"
    )


def verdict(ctx: ReportContext) -> str:
    """One line on the checks: convergence, the read-back coverage, unusual observations."""
    s = ctx.summary
    parts = []
    failing = _failing(ctx)
    if s.get("converged", False) is not True:
        parts.append("the sampler did NOT converge (banner above)")
    elif failing:
        parts.append(f"the sampler converged, {len(failing)} diagnostics fail (section 5)")
    else:
        parts.append("the sampler converged and every diagnostic passes (section 5)")
    back = read_back(ctx)
    if back is not None and back.n:
        lo, hi = binomial_range(back.n, 0.9)
        usual = "as expected" if lo <= back.n_inside <= hi else "fewer than expected"
        if back.n_inside > hi:
            usual = "more than expected: the intervals may be wide"
        parts.append(
            f"{back.n_inside} of {back.n} measured forces inside their 90% read-back interval "
            f"({usual}: a correct model gives {lo} to {hi})"
        )
    checks = predictive_checks(ctx)
    if checks:
        parts.append(unusual_statement([c.tail_probability for c in checks]) + " (section 6)")
    return "Checks: " + "; ".join(parts) + "."


def headline(ctx: ReportContext) -> Section:
    """Section 1: what the calibration says about the sensor, on the page's first screen."""
    s = ctx.summary
    section = Section("1. What the calibration says about your sensor")
    section.paragraph(verdict(ctx))
    rows = headline_rows(s, ctx.design.eps_r, ctx.fit, paper_data=ctx.paper_data)
    identified, prior = split_rows(rows)
    columns: list[tuple[str, str, Callable[[Any], Any]]] = [
        ("quantity", "symbol", str),
        ("unit", "unit", str),
        ("median", "median", num),
        ("5%", "q05", num),
        ("95%", "q95", num),
        ("paper", "paper", num),
        ("least squares", "least_squares", num),
        ("set by", "set_by", str),
        ("note", "note", str),
    ]
    csv_header = list(_CSV_HEADER)
    if not ctx.paper_data:
        columns = [c for c in columns if c[1] != "paper"]
        csv_header.remove("paper")
    compared = "the paper's values and " if ctx.paper_data else ""
    section.paragraph(_one_line(rows))
    ctx.table(
        section,
        "headline",
        [c[0] for c in columns],
        [[show(r[key]) for _, key, show in columns] for r in identified],
        csv_header=csv_header,
        csv_rows=[[r[k] for k in csv_header] for r in identified],
        caption="What the data determine: posterior median and 90% credible interval",
    )
    calibration_figure(ctx, section)
    read_back_figure(ctx, section)
    prior_columns = [c for c in columns if c[1] not in ("least_squares", "set_by", "note")]
    ctx.table(
        section,
        "prior_set",
        [c[0] for c in prior_columns] + ["why the data do not set it"],
        [[show(r[key]) for _, key, show in prior_columns] + [_prior_reason(r)] for r in prior],
        csv_header=csv_header,
        csv_rows=[[r[k] for k in csv_header] for r in prior],
        caption="Set by the prior, not by the data",
    )
    _baseline_table(ctx, section)
    section.paragraph(
        "Medians and 90% credible intervals (5% and 95% quantiles), from "
        f"{s['ensembles']} ensembles x {s.get('draws_per_ensemble', '?')} draws (burn-in "
        f"{s['burn_in']} steps, thinned by {s['thin']}), beside {compared}the deterministic "
        "least-squares baseline (the paper's method: eq. 10 for μ0 on the forces, eq. 12 for "
        "q·εr and γ on the capacitances). 'Set by' is the prior-to-posterior contraction "
        "(section 4)."
    )
    with section.details("The run: likelihood, permittivity, sign convention, sensor geometry"):
        section.bullets(_facts(ctx))
        _sensor_table(ctx, section)
    return section


def _baseline_table(ctx: ReportContext, section: Section) -> None:
    """Each test's baseline C0: its posterior beside its zero-displacement reading(s)."""
    baseline = ctx.summary.get("baseline")
    if not baseline:
        return
    section.paragraph(
        "Baselines (absolute C): " + baseline["treatment"] + ". Each test's C0 posterior "
        "beside the zero-displacement reading(s) that measure it; every point of a test "
        "shares its C0's uncertainty."
    )
    params = ctx.summary["parameters"]
    to_pF = 1.0 / units.CAPACITANCE["pF"]
    rows, csv_rows = [], []
    for test, readings in baseline["zero_readings"].items():
        p = params.get(f"C0[{test}]")
        if p is None:
            continue
        sd = p["sd"] * to_pF
        digits = max(0, min(12, 1 - math.floor(math.log10(sd)))) if sd > 0 else 6

        def pf(x: float, digits: int = digits) -> str:
            return f"{x * to_pF:.{digits}f}"

        rows.append(
            [
                test,
                ", ".join(pf(c) for c in readings),
                pf(math.fsum(readings) / len(readings)),
                pf(p["q50"]),
                f"[{pf(p['q05'])}, {pf(p['q95'])}]",
                f"{p['sd'] * units.TO_FF:.3g}",
            ]
        )
        quantiles = [p[key] * to_pF for key in ("q50", "q05", "q95")]
        zeros = ";".join(repr(c * to_pF) for c in readings)
        csv_rows.append([test, zeros, *quantiles, p["sd"] * units.TO_FF])
    ctx.table(
        section,
        "baselines",
        [
            "test",
            "zero reading(s) [pF]",
            "their mean [pF]",
            "C0 median [pF]",
            "C0 90% interval [pF]",
            "C0 sd [fF]",
        ],
        rows,
        csv_header=["test", "zero_readings_pF", "C0_q50_pF", "C0_q05_pF", "C0_q95_pF", "C0_sd_fF"],
        csv_rows=csv_rows,
        caption="Each test's baseline C0: posterior and the zero readings",
    )


def _sensor_table(ctx: ReportContext, section: Section) -> None:
    """The sensor geometry the run used, in micrometres (config.json holds it in metres)."""
    fields = ctx.design.to_dict()
    eps_r = fields.pop("eps_r")
    rows = [[name, num(value * TO_UM, 6), "µm"] for name, value in fields.items()]
    rows.append(["eps_r", num(eps_r, 6), "–"])
    ctx.table(
        section,
        "sensor",
        ["quantity", "value", "unit"],
        rows,
        csv_header=["name", "value", "unit"],
        csv_rows=[[n, v * TO_UM, "um"] for n, v in fields.items()] + [["eps_r", eps_r, "1"]],
        caption="Sensor geometry",
    )
