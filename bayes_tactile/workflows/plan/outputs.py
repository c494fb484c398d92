"""Files of a measurement plan: CSV tables, the EIG figure (PNG + PDF), an HTML page.

``eig.csv``: EIG of one reading at each candidate depth, with its SE (``width.csv``
instead for a force-interval target: the expected width reduction, in N);
``steps.csv``: the gain of one more reading at every depth at every greedy step;
``plan.csv``: the chosen readings in order, with the cumulative EIG and whether
each choice is resolved beyond Monte Carlo error; ``designs.csv`` (with ``[designs]``):
each design's P(meets spec) and calibration EIG under each assumption, with their
Monte Carlo SEs; ``index.html``; ``figures/``.
"""

from __future__ import annotations

from pathlib import Path
from typing import Any

import numpy as np

from bayes_tactile.reporting.html import Report, write_table_csv
from bayes_tactile.workflows.echo import GEOMETRY_ORDER

#: Messages shown as banners at the top of the page (prefix: title, level), not again
#: among the assumptions.
_BANNERS = {
    "NOT CONVERGED": ("NOT CONVERGED", "danger"),
    "SATURATED": ("EIG NOT MEASURABLE WITH THESE SAMPLES", "danger"),
    "COLLAPSED": ("IMPORTANCE WEIGHTS COLLAPSED", "danger"),
    "NOT RESOLVED": ("NOT RESOLVED", "warning"),
    "EDGE": ("AT THE EDGE OF THE CANDIDATES", "warning"),
    "AT THE NOISE FLOOR": ("AT THE NOISE FLOOR", "warning"),
    "EXTRAPOLATED": ("EXTRAPOLATED", "warning"),
}

#: A force-width plan narrowing the read-back by less than this share of today's
#: width (or by less than two Monte Carlo SEs) is at the noise floor.
FLOOR_SHARE = 0.01


def _fmt(value: float, se: float) -> str:
    # Significant digits: a width of a few mN or an EIG of thousands of nats alike.
    return f"{value:.3g} \u00b1 {se:.2g}"


def beyond_data(summary: dict[str, Any], depth_um: float) -> bool:
    """Whether a depth lies beyond the deepest depth of the belief's calibration data."""
    data = summary.get("belief", {}).get("data") or {}
    return "U_max_um" in data and depth_um > data["U_max_um"]


def plan_notes(summary: dict[str, Any]) -> list[str]:
    """The plan's "AT THE NOISE FLOOR" and "EXTRAPOLATED" messages (page and console alike).

    At the noise floor: a force-interval plan whose width reduction is within two
    Monte Carlo SEs of zero or under :data:`FLOOR_SHARE` of today's width; what is
    left of the width is the reading's own noise through the curve's slope, which no
    calibration reading narrows. Extrapolated: readings deeper than the calibration
    data, where the belief's curve is the model's, not the data's.
    """
    if "plan" not in summary:
        return []
    notes = []
    u, p = summary["utility"], summary["plan"]
    if u["kind"] != "eig":
        value, se, before = p["value"], p["se"], u["width_before"]
        if value <= 2 * se or value < FLOOR_SHARE * before:
            notes.append(
                f"AT THE NOISE FLOOR: the {summary['readings']} planned readings narrow the "
                f"{100 * u['level']:g}% force read-back by {_fmt(value, se)} N of "
                f"{before:.3g} N today (within two Monte Carlo SEs of zero or under "
                f"{100 * FLOOR_SHARE:g}% of it): what is left is the capacitance noise through "
                "the calibration curve's slope, which more calibration readings do not narrow; "
                "no reading is worth taking for this target"
            )
    order = p["order_um"]
    beyond = [d for d in order if beyond_data(summary, d)]
    if beyond:
        deepest = summary["belief"]["data"]["U_max_um"]
        depths = ", ".join(f"{d:g}" for d in dict.fromkeys(beyond))
        notes.append(
            f"EXTRAPOLATED: {len(beyond)} of the {len(order)} planned readings ({depths} um) "
            f"lie beyond the calibration data, which end at {deepest:.4g} um: the belief's "
            "curve there is the model's extrapolation, not the data's"
        )
    return notes


def _write_csv(records, columns, path: Path) -> tuple[list, list]:
    """Write ``records`` as the CSV ``path``; ``columns`` are (header, key or function)."""
    header = [h for h, _ in columns]
    rows = [[get(r) if callable(get) else r[get] for _, get in columns] for r in records]
    write_table_csv(rows, header, path)
    return rows, header


def _tables(summary: dict[str, Any], out_dir: Path) -> tuple[list, list, list, list]:
    """``eig.csv`` (or ``width.csv`` for the force-interval target), ``steps.csv``, ``plan.csv``."""
    u = summary["utility"]
    unit, label, eig = u["unit"], u["label"], u["kind"] == "eig"
    per_candidate = (
        [
            ("depth (um)", "depth_um"),
            ("EIG of one reading (nats)", "eig"),
            ("SE (nats)", "se"),
            ("prior-contrastive (nats)", "eig_lower"),
        ]
        if eig
        else [
            ("depth (um)", "depth_um"),
            ("width reduction of one reading (N)", "value"),
            ("SE (N)", "se"),
            ("width after (N)", "width"),
            ("width after SE (N)", "width_se"),
            ("median ESS", "ess_median"),
        ]
    )
    name = "eig.csv" if eig else "width.csv"
    first_rows, first_header = _write_csv(summary["per_candidate"], per_candidate, out_dir / name)
    steps_rows = [
        [s["reading"], d, g, se]
        for s in summary["steps"]
        for d, g, se in zip(summary["candidates_um"], s["gains"], s["gains_se"], strict=True)
    ]
    gain = "EIG gain" if eig else "width reduction"
    steps_header = ["reading", "depth (um)", f"{gain} ({unit})", f"SE ({unit})"]
    write_table_csv(steps_rows, steps_header, out_dir / "steps.csv")
    columns = [
        ("reading", "reading"),
        ("depth (um)", "depth_um"),
        (f"gain ({unit})", "gain"),
        ("gain SE", "gain_se"),
        (f"plan {label} ({unit})", "total"),
        (f"plan {label} SE", "total_se"),
        ("runner-up (um)", "runner_up_um"),
        (f"margin ({unit})", "margin"),
        ("margin SE", "margin_se"),
        ("resolved", lambda s: "yes" if s["resolved"] else "no"),
    ]
    if not eig:
        columns.append(("median ESS", lambda s: f"{s['ess_median']:.0f}"))
    plan_rows, plan_header = _write_csv(summary["steps"], columns, out_dir / "plan.csv")
    return first_rows, first_header, plan_rows, plan_header


def write_plan_outputs(summary: dict[str, Any], out_dir: Path) -> None:
    """Write the plan's tables, figure and ``index.html`` into ``out_dir`` (it exists)."""
    belief = summary["belief"]
    report = Report(
        f"Measurement plan: {summary['name']}",
        subtitle=f"belief: {belief['kind']} | bayes_tactile {summary['version']}",
    )
    for message in summary["messages"]:
        for prefix, (title, level) in _BANNERS.items():
            if message.startswith(prefix):
                report.banner(message, title=title, level=level)
                break
    if "plan" in summary:
        _measurement_sections(report, summary, out_dir)
    if "designs" in summary:
        _designs_section(report, summary["designs"], out_dir)
    s = report.section("What the answer hangs on")
    s.bullets(_assumptions(summary))
    report.write(out_dir / "index.html")


def _measurement_sections(report: Report, summary: dict[str, Any], out_dir: Path) -> None:
    from bayes_tactile.reporting.plots.io import save_figure
    from bayes_tactile.reporting.plots.plan import eig_depth_figure

    figures = out_dir / "figures"
    figures.mkdir(parents=True, exist_ok=True)
    first_rows, first_header, plan_rows, plan_header = _tables(summary, out_dir)
    u = summary["utility"]
    eig = u["kind"] == "eig"
    unit = u["unit"]
    depths = np.array(summary["candidates_um"])
    gains = np.array([s["gains"] for s in summary["steps"]])
    gains_se = np.array([s["gains_se"] for s in summary["steps"]])
    labels: dict[str, Any] = {} if eig else _width_labels(u)
    fig = eig_depth_figure(
        depths,
        gains,
        gains_se,
        summary["plan"]["order_um"],
        summary["even_plan"]["order_um"],
        data_end_um=(summary["belief"].get("data") or {}).get("U_max_um"),
        **labels,
    )
    files = save_figure(fig, figures / "eig_depth")
    p, even, mc = summary["plan"], summary["even_plan"], summary["monte_carlo"]
    s = report.section("The plan")
    readings = ", ".join(
        f"{d:g} um" + (f" x {k}" if k > 1 else "")
        for d, k in zip(p["depths_um"], p["repeats"], strict=True)
    )
    what = u["what"]
    s.paragraph(
        f"Take {summary['readings']} readings (force and capacitance at each): {readings}. "
        f"{what[0].upper() + what[1:]}: {_fmt(p['value'], p['se'])} {unit} "
        f"(Monte Carlo SE); an evenly spaced plan of the same size over "
        f"{depths[0]:g}-{depths[-1]:g} um gives {_fmt(even['value'], even['se'])} {unit}, "
        f"{_fmt(even['advantage'], even['advantage_se'])} {unit} less (paired SE)."
    )
    if not eig:
        _width_paragraph_and_table(s, u, p, even)
    s.table(
        plan_rows,
        plan_header,
        caption="Greedy order. A choice is resolved when the SE of its margin over the runner-up "
        f"is at most {mc['max_se_fraction']:g} of the margin.",
    )
    s = report.section("EIG against depth" if eig else "Width reduction against depth")
    s.figure(
        files["png"],
        pdf=files["pdf"],
        caption="Top: gain of one more reading at each depth, at the first greedy step (with "
        "its Monte Carlo band) and at later steps; triangles mark the chosen depths. Bottom: "
        "readings per depth, chosen and evenly spaced.",
    )
    s.table(
        first_rows,
        first_header,
        caption="EIG of a single reading at each candidate depth."
        if eig
        else "Expected width reduction of a single reading at each candidate depth, the "
        "expected width after it, and the median effective sample size of the reweighted "
        "inner draws.",
    )


def _width_labels(u: dict[str, Any]) -> dict[str, str]:
    a, b = u["range_N"]
    pct = f"{100 * u['level']:g}%"
    return {
        "ylabel": f"expected reduction of the {pct}\nforce read-back width (N)",
        "title": f"Which depth to measure next: the force read back over [{a:g}, {b:g}] N",
        "chosen_label": "chosen plan (greedy width reduction)",
    }


def _width_paragraph_and_table(s, u: dict[str, Any], p: dict, even: dict) -> None:
    """The force-interval target: what the width is, and the widths at each force."""
    pct = f"{100 * u['level']:g}%"
    s.paragraph(
        f"The target is the width of the {pct} interval of the force read back from one "
        "capacitance reading (as bayes-tactile predict reads it) at each of "
        + ", ".join(f"{f:.3g}" for f in u["forces_N"])
        + " N, averaged: today "
        f"{u['width_before']:.3f} N, after the plan {_fmt(p['width'], p['width_se'])} N, "
        f"after the evenly spaced plan {_fmt(even['width'], even['width_se'])} N. Only the "
        "part of the width from the calibration's uncertainty can shrink; the reading's own "
        "noise through the curve's slope stays. Estimated by simulating the plan's readings "
        "from each outer draw and reweighting the inner draws by their likelihood "
        f"(self-normalised importance sampling; median effective sample size after the plan "
        f"{p['ess_median']:.0f}, least {p['ess_min']:.0f})."
    )
    rows = [
        [f"{f:.3g}", f"{b:.3f}", f"{a:.3f}", f"{e:.3f}"]
        for f, b, a, e in zip(
            u["forces_N"],
            u["width_before_by_force"],
            p["width_by_force"],
            even["width_by_force"],
            strict=True,
        )
    ]
    s.table(
        rows,
        ["force (N)", "width today (N)", "after the plan (N)", "after the even plan (N)"],
        caption=f"Expected width of the {pct} force read-back at each force (mean over the "
        "outer draws: the truth and the use-time reading simulated from each).",
    )


def _se(value: float | None) -> str:
    return "n/a" if value is None else f"{value:.3f}"


def _designs_section(report: Report, d: dict[str, Any], out_dir: Path) -> None:
    """The ranking of the designs, per assumption side by side; ``designs.csv``."""
    rows, assumptions = d["rows"], d["assumptions"]
    by = {(r["label"], r["assumption"]): r for r in rows}
    labels = list(dict.fromkeys(r["label"] for r in rows))
    columns = [
        ("assumption", "assumption"),
        ("rank", "rank"),
        ("design", "label"),
        ("D_e (um)", "D_e_um"),
        ("P(meets spec)", "P_meets"),
        ("P SE", "P_se"),
        ("P ESS (draws)", "P_ess"),
        ("calibration EIG (nats)", "eig"),
        ("EIG SE (nats)", "eig_se"),
        ("EIG prior-contrastive (nats)", "eig_lower"),
        ("EIG saturated", lambda r: "yes" if r["eig_saturated"] else "no"),
    ]
    _write_csv(rows, columns, out_dir / "designs.csv")
    header = ["design", "D_e (um)"]
    for a in assumptions:
        header += [f"{a}: rank", f"{a}: P(meets) ± SE", f"{a}: EIG (nats) ± SE"]
    first = assumptions[0]
    table = []
    for label in sorted(labels, key=lambda lab: by[(lab, first)]["rank"]):
        line: list[Any] = [label, f"{by[(label, first)]['D_e_um']:g}"]
        for a in assumptions:
            r = by[(label, a)]
            eig = _fmt(r["eig"], r["eig_se"]) + (" (saturated)" if r["eig_saturated"] else "")
            line += [r["rank"], f"{r['P_meets']:.3f} ± {_se(r['P_se'])}", eig]
        table.append(line)
    spec = d["spec"]
    a, b = spec["force_range_N"]
    s = report.section("Which sensor to build next")
    s.paragraph(
        f"Specification: force resolution at most {spec['resolution_N']:g} N over "
        f"[{a:g}, {b:g}] N (checked at five forces) with a capacitance noise of "
        f"{spec['capacitance_noise_fF']:g} fF per reading, and a dynamic range of at least "
        f"{spec['dynamic_range_N']:g} N (the force where the sensitivity has fallen to "
        f"{spec['sensitivity_fraction']:g} of its value at {a:g} N). Each design is ranked by "
        "the posterior probability that it meets it, then by the expected information "
        "(nats) that its own calibration, one capacitance reading at each of "
        + ", ".join(f"{u:g}" for u in d["calibration_um"])
        + " um, would give about its q*eps_r and gamma."
    )
    s.paragraph(_decision_sentence(d))
    s.table(
        table,
        header,
        caption="Rows in the order of the first assumption. P(meets) SE: binomial, on the "
        "effective sample size of the indicator (the run's correlated draws; ESS in "
        "designs.csv). EIG SE: nested Monte Carlo with "
        f"N = {d['outer']}, M = {d['inner']}. 'transfer': q and gamma carried over from the "
        "calibrated sensor; 'trend': shifted along the paper's Fig. 12 fits, each draw's "
        f"slope drawn with an sd of {d['trend_sd']:g} x the fitted slope. '(saturated)': the "
        "EIG is beyond what the inner draws can measure.",
    )
    _geometry_table(s, d)


def _geometry_table(s: Any, d: dict[str, Any]) -> None:
    """Every design's full geometry; the sensor they change; where the data end."""
    geometry = d.get("geometry") or {}
    header = ["design", *(f"{f} (um)" for f in GEOMETRY_ORDER), "eps_r"]
    rows = [
        [label, *(f"{g[f + '_um']:.6g}" for f in GEOMETRY_ORDER), f"{g['eps_r']:.6g}"]
        for label, g in geometry.items()
    ]
    base = d.get("base_sensor")
    where = f"changes of the belief's sensor ({base['name']}, {base['source']})" if base else ""
    s.table(rows, header, caption=f"Every design's geometry: {where}." if where else None)
    data = d.get("calibration_data")
    if data:
        line = (
            f"The calibration data end at depths {data['U_min_um']:.4g}-{data['U_max_um']:.4g} um"
        )
        if "F_max_N" in data:
            line += f" and forces up to {data['F_max_N']:.3g} N"
        s.paragraph(line + "; the specification's forces beyond them are extrapolated.")


def _decision_sentence(d: dict[str, Any]) -> str:
    """What the decision hangs on: whether the ranking changes between the assumptions."""
    ranking = d["ranking"]
    best = ranking["best"]
    shaky = [a for a, ok in ranking["best_resolved"].items() if not ok]
    if len(best) == 1:
        ((a, label),) = best.items()
        text = f"Under the '{a}' assumption alone, {label!r} ranks first."
    elif not ranking["changes"]:
        text = (
            f"The ranking is the same under every assumption ({', '.join(best)}): "
            f"{next(iter(best.values()))!r} ranks first whether q and gamma transfer from the "
            "calibrated gap or follow the Fig. 12 trend, so the decision does not hang on that "
            "assumption."
        )
    else:
        firsts = "; ".join(f"under '{a}', {label!r} first" for a, label in best.items())
        same_first = len(set(best.values())) == 1
        text = f"The ranking changes between the assumptions ({firsts}): " + (
            "the first choice is the same, the order below it is not."
            if same_first
            else "the decision hangs on how q and gamma change with the gap; a "
            "calibration of the candidate gap (or data at another gap) settles it."
        )
    if shaky:
        text += (
            " Under " + ", ".join(f"'{a}'" for a in shaky) + " the first two designs are tied "
            "within 2 Monte Carlo SEs (of P(meets), or of the calibration EIG where P(meets) "
            "is equal): either is as good a choice at this sample size."
        )
    return text


def _plan_assumptions(summary: dict[str, Any], belief: dict, source: str) -> list[str]:
    mc = summary["monte_carlo"]
    u = summary["utility"]
    items = [
        f"The belief is the {belief['kind']} ({source}) as {mc['ndraws']} draws: the plan "
        "is only as good as that belief and the model (eqs. 10, 12) behind it.",
    ]
    if u["kind"] == "eig":
        items += [
            f"EIG by nested Monte Carlo (Rainforth et al. 2018) with N = {mc['outer']} outer and "
            f"M = {mc['inner']} inner draws (seed {mc['seed']}); the nested estimate is biased "
            "upward by O(1/M), the prior-contrastive one (in eig.csv) downward when the noise "
            "is fixed.",
            "Noise of each reading: the run's likelihood ("
            + ", ".join(summary["observables"])
            + ") with its noise scales drawn from the belief; "
            + (
                "they are fixed, so log p(y | target) is exact."
                if mc["noise_fixed"]
                else f"they are marginalised given the target, by {mc['noise_given_target']}."
            ),
        ]
    else:
        items += [
            f"Width reduction by preposterior simulation with N = {mc['outer']} outer draws (the "
            f"truth, the plan's readings and one use-time reading per force) and M = "
            f"{mc['inner']} inner draws reweighted by the simulated readings' likelihood (seed "
            f"{mc['seed']}); widths from weighted quantiles carry an O(1/ESS) bias, so a median "
            f"ESS below {mc['min_ess']:g} is flagged. The inner draws are shared by the outer "
            "ones, so their own error is not in the SE.",
            "The read-back is the readout's (importance samples of the force behind a reading "
            "per draw, force prior uniform in F/mu0 up to U = 0.5 H, the draws mixed with equal "
            "weights; for "
            f"{100 * u['renormalised_share']:.2g}% of the (reading, draw) pairs the "
            "weights were far from 1, where the readout would use its grid method, and were "
            "normalised within the draw); the forces are the midpoints of "
            f"{len(u['forces_N'])} equal cells of [{u['range_N'][0]:g}, {u['range_N'][1]:g}] N, "
            "equally weighted. Noise of each reading: the run's likelihood ("
            + ", ".join(summary["observables"])
            + ") with its noise scales drawn from the belief, jointly with the parameters.",
        ]
    items.append(
        "Greedy selection: each reading is the best given the ones before; its loss against "
        "exhaustive search is measured in tests/test_plan.py on a small case."
    )
    return items


def _assumptions(summary: dict[str, Any]) -> list[str]:
    belief = summary["belief"]
    source = belief.get("run") or belief.get("prior")
    items = []
    if "plan" in summary:
        items += _plan_assumptions(summary, belief, source)
    if "designs" in summary:
        items += [
            f"Designs: the belief is the {belief['kind']} ({source}) of the calibrated sensor; "
            "a design never calibrated gets its q and gamma by an assumption, shown side by "
            "side ('transfer', 'trend'). mu0 is the elastomer's and shared by every design.",
            "P(meets) SE: sqrt(p (1 - p) / ESS), ESS the ensemble sampler's effective sample "
            "size of the indicator (ensemble_ess, method 'mean')"
            + (
                " with the run's walkers per ensemble, at most the run's smallest ESS per "
                "draw over its parameters (summary.json, estimated on every step); 0 when "
                "no draw or every draw meets it."
                if summary["designs"]["ess_layout"]
                else "; the prior's draws are independent, so ESS = draws."
            ),
        ]
        rows = summary["designs"]["rows"]
        saturated = list(dict.fromkeys(r["label"] for r in rows if r["eig_saturated"]))
        if saturated:
            items.append(
                f"SATURATED calibration EIG for {', '.join(saturated)}: beyond what M = "
                f"{summary['designs']['inner']} inner draws can measure (the nested estimate and "
                "the prior-contrastive one in designs.csv differ by over a nat); the ranking by "
                "EIG among those is not reliable. Raise designs.inner well above exp(EIG)."
            )
    items += [m for m in summary["messages"] if not m.startswith(tuple(_BANNERS))]
    return items
