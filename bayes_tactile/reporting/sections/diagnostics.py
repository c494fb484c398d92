"""Section 5, whether the sampler can be trusted.

Convergence checks with their thresholds, acceptance fractions, walker traces and
tau against chain length.
"""

from __future__ import annotations

from bayes_tactile.inference import convergence
from bayes_tactile.reporting.html import Mark, Section
from bayes_tactile.reporting.sections.common import ReportContext, fmt, num, symbol

__all__ = ["TRACE_POINTS", "diagnostics"]

#: At most this many steps per walker are drawn in the traces.
TRACE_POINTS = 1500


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
        csv_header=[
            "name",
            "r_hat",
            "r_hat_pass",
            "ess_bulk",
            "ess_bulk_pass",
            "ess_tail",
            "ess_tail_pass",
            "steps_over_tau",
            "steps_over_tau_pass",
        ],
        csv_rows=csv_rows,
    )
    section.paragraph(
        "C10, C01 and q·εr are fixed multiples of C1, C2 and q and share their "
        "diagnostics. τ here is of the kept draws, the largest over the ensembles."
    )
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
