"""Section 4, what the data determine: contractions, constrained directions, in words."""

from __future__ import annotations

import numpy as np

from bayes_tactile.inference import identifiability
from bayes_tactile.physics.units import TO_KPA
from bayes_tactile.reporting.html import Section
from bayes_tactile.reporting.sections.common import ReportContext, display, fixed3, fmt, num
from bayes_tactile.reporting.sections.headline import headline_rows


def determined(ctx: ReportContext) -> Section:
    """Section 4: contraction per parameter, the constrained directions, in words."""
    section = Section("4. What the data determine")
    s = ctx.summary
    rows, csv_rows = [], []

    def add(label: str, name: str, unit: str, prior_sd: float, sd: float, c: float, by: str):
        shown_unit = "–" if unit == "1" else unit
        rows.append([label, shown_unit, num(prior_sd), num(sd), fixed3(c), by])
        csv_rows.append([name, unit, prior_sd, sd, c, by])

    for r in headline_rows(s, ctx.design.eps_r, None):
        p = s["parameters"][r["name"]]
        if p.get("prior"):
            unit, factor = display(r["name"], s)
            prior_sd, sd = p["prior"]["sd"] * factor, p["sd"] * factor
            add(r["symbol"], r["name"], unit, prior_sd, sd, r["contraction"], r["set_by"])
    ident = s.get("identifiability", {})
    for key, label in (("C1_minus_C2", "C1 − C2"), ("C1_plus_C2", "C1 + C2")):
        entry = ident.get(key)
        if entry:
            c = entry.get("contraction")
            c = float("nan") if c is None else float(c)
            prior_sd, sd = entry["prior_sd"] * TO_KPA, entry["posterior_sd"] * TO_KPA
            add(label, key, "kPa", prior_sd, sd, c, identifiability.determined_by(c))
    section.paragraph(
        "Contraction = 1 − var(posterior) / var(prior): 1 when the data fix a quantity, 0 "
        "when it stays as uncertain as the prior made it. 'The data' means at least "
        f"{identifiability.DATA_DETERMINED:g}, 'the prior' below "
        f"{identifiability.PRIOR_DETERMINED:g}."
    )
    ctx.table(
        section,
        "contraction",
        ["quantity", "unit", "prior sd", "posterior sd", "contraction", "set by"],
        rows,
        csv_header=["name", "unit", "prior_sd", "posterior_sd", "contraction", "set_by"],
        csv_rows=csv_rows,
    )
    directions = _directions(ctx, section)
    section.subheading("In words")
    section.bullets(_sentences(ctx, directions))
    return section


def _directions(ctx: ReportContext, section: Section) -> identifiability.Directions | None:
    prior = ctx.run.prior_draws()
    try:
        d = identifiability.constrained_directions(ctx.run.draws(), prior)
    except (ValueError, KeyError) as err:
        section.paragraph(f"Constrained directions not computed: {err}")
        return None
    section.subheading("Directions the data constrain")
    section.paragraph(
        "Eigen-directions of the posterior covariance against the prior's (the generalised "
        "eigenproblem Σ_post a = λ Σ_prior a) on C1, C2, log q and γ, each "
        "standardised by its prior mean and sd (marked *). λ is the posterior-to-prior "
        "variance ratio of the combination a·x*; a small λ is a direction the data "
        "pin down, λ near 1 one the data do not see."
    )
    rows, csv_rows = [], []
    for j in range(d.variance_ratio.size):
        lam = float(d.variance_ratio[j])
        sd_ratio = np.sqrt(max(lam, 0.0))
        rows.append(
            [j + 1, d.describe(j), d.name(j) or "–", num(lam, 3), num(sd_ratio, 3), fixed3(1 - lam)]
        )
        csv_rows.append([j + 1, *d.vectors[:, j].tolist(), lam, 1.0 - lam, d.name(j)])
    header = ["direction", "combination", "reading", "λ (variance ratio)", "sd ratio √λ"]
    ctx.table(
        section,
        "constrained_directions",
        [*header, "contraction 1 − λ"],
        rows,
        csv_header=[
            "direction",
            *[f"weight_{c.replace(' ', '_')}" for c in d.coordinates],
            "variance_ratio",
            "contraction",
            "reading",
        ],
        csv_rows=csv_rows,
    )
    return d


def _sentences(ctx: ReportContext, d: identifiability.Directions | None) -> list[str]:
    s = ctx.summary
    p = s["parameters"]
    out = []
    ident = s.get("identifiability", {})
    minus = ident.get("C1_minus_C2", {})
    if "mu0" in p and minus:
        out.append(
            f"The force data fix μ0 = C1 − C2 = {fmt(p['mu0']['q50'] * TO_KPA)} kPa "
            f"(90%: {fmt(p['mu0']['q05'] * TO_KPA)} to {fmt(p['mu0']['q95'] * TO_KPA)} kPa): its "
            f"sd fell from {fmt(minus['prior_sd'] * TO_KPA, 3)} kPa in the prior to "
            f"{fmt(minus['posterior_sd'] * TO_KPA, 3)} kPa (contraction "
            f"{minus.get('contraction', float('nan')):.3f})."
        )
    if "q_eps_r" in p and "gamma" in p and p["q_eps_r"].get("prior") and p["gamma"].get("prior"):
        cq = identifiability.contraction(p["q_eps_r"]["sd"], p["q_eps_r"]["prior"]["sd"])
        cg = identifiability.contraction(p["gamma"]["sd"], p["gamma"]["prior"]["sd"])
        out.append(
            f"The capacitance data fix q·εr = {fmt(p['q_eps_r']['q50'], 3)} and "
            f"γ = {fmt(p['gamma']['q50'], 3)} (contractions {cq:.3f} and {cg:.3f}). "
            f"q alone is q·εr divided by the assumed εr = {ctx.design.eps_r:g}: "
            "the data cannot tell q from εr (docs/paper.md §5)."
        )
    plus = ident.get("C1_plus_C2", {})
    if plus and "C1" in p and "C2" in p:
        cp = plus.get("contraction")
        out.append(
            "C1 and C2 one by one come from the prior: the model sees only their difference "
            "(eq. 10 depends on μ0 alone, the capacitance on neither), so C1 + C2 keeps "
            f"its prior spread (contraction {fmt(cp, 2)}), and the 90% intervals of C1 "
            f"({fmt(p['C1']['q05'] * TO_KPA)} to {fmt(p['C1']['q95'] * TO_KPA)} kPa) and C2 "
            f"({fmt(p['C2']['q05'] * TO_KPA)} to {fmt(p['C2']['q95'] * TO_KPA)} kPa) are the "
            "prior's, cut by the measured difference. A different prior gives different C1 "
            "and C2 and the same μ0."
        )
    if d is not None:
        tight = [j for j in range(d.variance_ratio.size) if d.variance_ratio[j] < 0.1]
        loose = [j for j in range(d.variance_ratio.size) if d.variance_ratio[j] >= 0.5]
        text = (
            f"Of the four directions of (C1, C2, log q, γ), the data constrain "
            f"{len(tight)} (λ < 0.1)"
        )
        if loose:
            text += "; " + ", ".join(
                f"{d.name(j) or d.describe(j)} keeps "
                f"{100 * min(d.variance_ratio[j], 9.99):.0f}% of its prior variance"
                for j in loose
            )
        out.append(text + ".")
    if "sigma_F" in p and p["sigma_F"].get("prior"):
        c = identifiability.contraction(p["sigma_F"]["sd"], p["sigma_F"]["prior"]["sd"])
        out.append(
            f"Noise scales are learnt from {ctx.dataset.n} points per observable only: "
            f"σ_F contracts by {fmt(c, 2)}; their intervals are wide, and so are the "
            "new-reading bands."
        )
    return out
