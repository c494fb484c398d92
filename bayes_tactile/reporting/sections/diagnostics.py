"""Section 5, whether the sampler can be trusted: convergence checks, acceptance, traces, tau."""

from __future__ import annotations

from bayes_tactile.inference import convergence
from bayes_tactile.reporting.html import Mark, Section
from bayes_tactile.reporting.sections.common import ReportContext, display, fmt, num, symbol
from bayes_tactile.rundir.read import ChangedFileError

#: At most this many steps per walker are drawn in the traces (about 800 px wide).
TRACE_POINTS = 600
#: Resolution of the trace figure (the others are 200 dpi).
TRACE_DPI = 110.0


def _mark(check: convergence.Check) -> Mark:
    if check.value is None or check.passed is None:
        return Mark(None, "fixed" if check.value is None else fmt(check.value, 4))
    if check.diagnostic == "R-hat":
        value = f"{check.value:.4f}"
    elif check.diagnostic.startswith("ESS"):
        value = f"{check.value:.0f}"
    else:
        value = fmt(check.value, 3)
    return Mark(check.passed, value)


def diagnostics(ctx: ReportContext) -> Section:
    """Section 5: R-hat, ESS and chain length per parameter, acceptance, traces, tau."""
    from bayes_tactile.reporting import plots  # matplotlib only when drawing

    s = ctx.summary
    section = Section("5. Sampler diagnostics")
    status = "converged" if s.get("converged") else f"NOT CONVERGED ({s.get('status')})"
    section.paragraph(
        f"Status: {status} after {s['steps']} steps per walker, "
        f"{s['ensembles']} independent ensembles of {s['walkers']} walkers; largest "
        f"autocorrelation time at the end {fmt(s.get('tau_max'), 3)} steps. Thresholds: "
        f"R-hat < {convergence.RHAT_MAX:g} and bulk and tail ESS ≥ {convergence.ESS_MIN:g} "
        "(Vehtari et al. 2021), chain length ≥ "
        f"{ctx.tau_factor:g} τ (emcee's guidance), acceptance fraction in "
        f"[{convergence.ACCEPTANCE_RANGE[0]:g}, {convergence.ACCEPTANCE_RANGE[1]:g}] (the "
        "stretch move's 0.2–0.5 rule of thumb widened for differential-evolution moves, "
        "which accept less often at the same efficiency). R-hat compares the ensembles."
    )
    sampled = set(s.get("sampled", [])) | {"mu0"}
    rows, csv_rows = [], []
    for row in convergence.parameter_checks(s, ctx.tau_factor):
        name = row[0].quantity
        if name not in sampled:
            continue
        rows.append([symbol(name), *[_mark(c) for c in row]])
        csv_rows.append([name, *[x for c in row for x in (c.value, c.passed)]])
    ctx.table(
        section,
        "diagnostics",
        [
            "quantity",
            f"R-hat (< {convergence.RHAT_MAX:g})",
            f"ESS bulk (≥ {convergence.ESS_MIN:g})",
            f"ESS tail (≥ {convergence.ESS_MIN:g})",
            f"steps / τ (≥ {ctx.tau_factor:g})",
        ],
        rows,
        csv_header="name r_hat r_hat_pass ess_bulk ess_bulk_pass ess_tail ess_tail_pass "
        "steps_over_tau steps_over_tau_pass".split(),
        csv_rows=csv_rows,
    )
    section.paragraph(
        "C10, C01 and q·εr are fixed multiples of C1, C2 and q and share their "
        "diagnostics. τ here is of the kept draws, the largest over the ensembles."
    )
    _quantile_table(ctx, section, sampled)
    _proposal_note(section, s)
    checks = convergence.acceptance_checks(s.get("acceptance_fraction_per_ensemble", []))
    ctx.table(
        section,
        "acceptance",
        ["ensemble", "acceptance fraction", "check"],
        [[c.quantity, num(c.value, 3), Mark(c.passed)] for c in checks],
        csv_header=["ensemble", "acceptance_fraction", "pass"],
        csv_rows=[[c.quantity, c.value, c.passed] for c in checks],
    )
    try:
        chains, names = ctx.run.chains()
    except ChangedFileError:  # an edited checkpoint is refused, not drawn from
        raise
    except ValueError as err:
        section.banner(str(err), title="NO TRACES", level="warning")
        return section
    stride = max(1, chains[0].shape[0] // TRACE_POINTS)
    fig = plots.trace_plot(
        [c[::stride] for c in chains], names, burn_in=int(s["burn_in"]), stride=stride
    )
    ctx.figure(
        section,
        "traces",
        fig,
        "Walker traces, one colour per ensemble: thin lines are walkers, thick lines the "
        "ensemble's median. Grey: burn-in, discarded. Well-mixed ensembles overlap and show "
        "no trend after the burn-in." + (f" One step in {stride} is drawn." if stride > 1 else ""),
        dpi=TRACE_DPI,
        pdf=False,
    )
    start = int(s.get("first_phase_steps", 0))
    lengths = convergence.length_grid(chains[0].shape[0] - start)
    tau = convergence.tau_against_length(chains, lengths, start)
    fig = plots.tau_plot(lengths, tau, names)
    after = (
        f" after the adaptive moves' first {start} steps (burn-in; the run's convergence "
        "checks leave them out too)"
        if start
        else ""
    )
    ctx.figure(
        section,
        "tau",
        fig,
        f"Integrated autocorrelation time estimated on the first N steps of each ensemble{after} "
        "(the largest over the ensembles; natural scale of each parameter) against N. The "
        "estimate is reliable, and the chain long enough, below the dashed N/50 line; it "
        "should level off as N grows.",
        pdf=False,
    )
    rows = [
        [str(int(n)), *[num(t, 3) for t in tau_row]]
        for n, tau_row in zip(lengths, tau, strict=True)
    ]
    ctx.table(
        section,
        "tau_against_length",
        ["N (steps)", *[symbol(n) for n in names]],
        rows,
        csv_header=["N", *names],
        csv_rows=[[int(n), *t.tolist()] for n, t in zip(lengths, tau, strict=True)],
    )
    return section


#: The reported quantiles, as summary.json keys them.
_QUANTILE_KEYS = (("q05", "5%"), ("q50", "50%"), ("q95", "95%"))


def _quantile_table(ctx: ReportContext, section: Section, sampled: set[str]) -> None:
    """Each reported quantile with its Monte Carlo SE and its own ESS (each tail alone)."""
    s = ctx.summary
    rows, csv_rows = [], []
    for name, p in s["parameters"].items():
        q = p.get("quantile_mcse")
        if name not in sampled or not q:
            continue
        unit, factor = display(name, s)
        cells, raw = [], []
        for key, _ in _QUANTILE_KEYS:
            value = f"{fmt(p[key] * factor)} ± {fmt(q[key]['mcse'] * factor, 2)}"
            cells += [value, num(q[key]["ess"], 4)]
            raw += [p[key], q[key]["mcse"], q[key]["ess"]]
        rows.append([symbol(name), unit, *cells])
        csv_rows.append([name, p.get("unit", "1"), *raw])
    if not rows:
        return
    header = ["quantity", "unit"]
    csv_header = ["name", "unit"]
    for key, label in _QUANTILE_KEYS:
        header += [f"{label} quantile ± MCSE", f"ESS {label}"]
        csv_header += [key, f"{key}_mcse", f"{key}_ess"]
    section.paragraph(
        "Monte Carlo error of each reported quantile: the ensemble sampler's ESS of the "
        "indicator below the quantile (so each tail has its own) and ArviZ's quantile "
        "MCSE (Vehtari et al. 2021, §4.3) scaled to it. A tail ESS far below the bulk's "
        "means that tail's quantile is the least certain figure of the row."
    )
    ctx.table(section, "quantile_mcse", header, rows, csv_header=csv_header, csv_rows=csv_rows)


def _proposal_note(section: Section, s) -> None:
    """Whether the run's independence proposal could be trusted in the tails."""
    k = s.get("proposal_pareto_k")
    if not k:
        return
    # null: weights too uneven for their tail to be fitted (counted as above 0.7).
    shown = ", ".join("beyond estimation" if x is None else f"{x:.2f}" for x in k)
    mode = s.get("proposal_mode", "independence")
    text = (
        "Independence proposal after the burn-in: Pareto k of its importance weights "
        f"(posterior over proposal) on the burn-in draws it was fitted to, per ensemble: "
        f"{shown}. "
    )
    if mode == "independence":
        section.paragraph(text + "At most 0.5: its tails cover the posterior's.")
        return
    section.banner(
        text
        + (
            "Above 0.7: its tails are lighter than the posterior's, so after the burn-in "
            "the run used differential-evolution and snooker moves alone."
            if mode == "differential evolution"
            else "Above 0.5 (the weights have no finite variance): half of the steps after "
            "the burn-in are differential evolution, which follows the walkers into the tails."
        ),
        title="PROPOSAL TAILS",
        level="warning",
    )
