"""Files of a measurement plan: CSV tables, the EIG figure (PNG + PDF), an HTML page.

``eig.csv``: EIG of one reading at each candidate depth, with its SE;
``steps.csv``: the gain of one more reading at every depth at every greedy step;
``plan.csv``: the chosen readings in order, with the cumulative EIG and whether
each choice is resolved beyond Monte Carlo error; ``index.html``; ``figures/``.
"""

from __future__ import annotations

from pathlib import Path
from typing import Any

import numpy as np

from bayes_tactile.reporting.html import Report, write_table_csv

__all__ = ["write_plan_outputs"]

#: Messages shown as banners at the top of the page, not again among the assumptions.
_BANNERS = ("NOT CONVERGED", "NOT RESOLVED", "SATURATED", "EDGE")


def _fmt(value: float, se: float) -> str:
    return f"{value:.3f} \u00b1 {se:.3f}"


def _tables(summary: dict[str, Any], out_dir: Path) -> tuple[list, list, list, list]:
    eig_header = [
        "depth (um)",
        "EIG of one reading (nats)",
        "SE (nats)",
        "prior-contrastive (nats)",
    ]
    eig_rows = [
        [r["depth_um"], r["eig"], r["se"], r["eig_lower"]] for r in summary["per_candidate"]
    ]
    write_table_csv(eig_rows, eig_header, out_dir / "eig.csv")
    steps_rows = [
        [s["reading"], u, g, se]
        for s in summary["steps"]
        for u, g, se in zip(summary["candidates_um"], s["gains"], s["gains_se"], strict=True)
    ]
    write_table_csv(
        steps_rows, ["reading", "depth (um)", "EIG gain (nats)", "SE (nats)"], out_dir / "steps.csv"
    )
    plan_header = [
        "reading",
        "depth (um)",
        "gain (nats)",
        "gain SE",
        "plan EIG (nats)",
        "plan EIG SE",
        "runner-up (um)",
        "margin (nats)",
        "margin SE",
        "resolved",
    ]
    plan_rows = [
        [
            s["reading"],
            s["depth_um"],
            s["gain"],
            s["gain_se"],
            s["eig_total"],
            s["eig_total_se"],
            s["runner_up_um"],
            s["margin"],
            s["margin_se"],
            "yes" if s["resolved"] else "no",
        ]
        for s in summary["steps"]
    ]
    write_table_csv(plan_rows, plan_header, out_dir / "plan.csv")
    return eig_rows, eig_header, plan_rows, plan_header


def write_plan_outputs(summary: dict[str, Any], out_dir: Path) -> None:
    """Write the plan's tables, figure and ``index.html`` into ``out_dir`` (it exists)."""
    from bayes_tactile.reporting.plots.io import save_figure
    from bayes_tactile.reporting.plots.plan import eig_depth_figure

    figures = out_dir / "figures"
    figures.mkdir(parents=True, exist_ok=True)
    eig_rows, eig_header, plan_rows, plan_header = _tables(summary, out_dir)
    depths = np.array(summary["candidates_um"])
    gains = np.array([s["gains"] for s in summary["steps"]])
    gains_se = np.array([s["gains_se"] for s in summary["steps"]])
    fig = eig_depth_figure(
        depths, gains, gains_se, summary["plan"]["order_um"], summary["even_plan"]["order_um"]
    )
    files = save_figure(fig, figures / "eig_depth")

    p, even, mc = summary["plan"], summary["even_plan"], summary["monte_carlo"]
    belief = summary["belief"]
    report = Report(
        f"Measurement plan: {summary['name']}",
        subtitle=f"belief: {belief['kind']} | bayes_tactile {summary['version']}",
    )
    for message in summary["messages"]:
        if message.startswith("NOT CONVERGED"):
            report.banner(message, title="NOT CONVERGED", level="danger")
        elif message.startswith("SATURATED"):
            report.banner(message, title="EIG NOT MEASURABLE WITH THESE SAMPLES", level="danger")
        elif message.startswith("NOT RESOLVED"):
            report.banner(message, title="NOT RESOLVED", level="warning")
        elif message.startswith("EDGE"):
            report.banner(message, title="AT THE EDGE OF THE CANDIDATES", level="warning")
    s = report.section("The plan")
    readings = ", ".join(
        f"{u:g} um" + (f" x {k}" if k > 1 else "")
        for u, k in zip(p["depths_um"], p["repeats"], strict=True)
    )
    s.paragraph(
        f"Take {summary['readings']} readings (force and capacitance at each): {readings}. "
        f"Expected information gain about (mu0, q*eps_r, gamma): {_fmt(p['eig'], p['se'])} nats "
        f"(Monte Carlo SE); an evenly spaced plan of the same size over "
        f"{depths[0]:g}-{depths[-1]:g} um gives {_fmt(even['eig'], even['se'])} nats, "
        f"{_fmt(even['advantage'], even['advantage_se'])} nats less (paired SE)."
    )
    s.table(
        plan_rows,
        plan_header,
        caption="Greedy order. A choice is resolved when the SE of its margin over the runner-up "
        f"is at most {mc['max_se_fraction']:g} of the margin.",
    )
    s = report.section("EIG against depth")
    s.figure(
        files["png"],
        pdf=files["pdf"],
        caption="Top: gain of one more reading at each depth, at the first greedy step (with "
        "its Monte Carlo band) and at later steps; triangles mark the chosen depths. Bottom: "
        "readings per depth, chosen and evenly spaced.",
    )
    s.table(eig_rows, eig_header, caption="EIG of a single reading at each candidate depth.")
    s = report.section("What the answer hangs on")
    s.bullets(_assumptions(summary))
    report.write(out_dir / "index.html")


def _assumptions(summary: dict[str, Any]) -> list[str]:
    mc, belief = summary["monte_carlo"], summary["belief"]
    source = belief.get("run") or belief.get("prior")
    items = [
        f"The belief is the {belief['kind']} ({source}) as {mc['ndraws']} draws: the plan is "
        "only as good as that belief and the model (eqs. 10, 12) behind it.",
        f"EIG by nested Monte Carlo (Rainforth et al. 2018) with N = {mc['outer']} outer and "
        f"M = {mc['inner']} inner draws (seed {mc['seed']}); the nested estimate is biased "
        "upward by O(1/M), the prior-contrastive one (in eig.csv) downward when the noise is "
        "fixed.",
        "Noise of each reading: the run's likelihood ("
        + ", ".join(summary["observables"])
        + ") with its noise scales drawn from the belief; "
        + (
            "they are fixed, so log p(y | target) is exact."
            if mc["noise_fixed"]
            else "they are marginalised assuming them independent of the target "
            f"(largest |Spearman| target-noise correlation in the draws: "
            f"{mc['noise_target_correlation']:.2f})."
        ),
        "Greedy selection: each reading is the best given the ones before; its loss against "
        "exhaustive search is measured in tests/test_plan.py on a small case.",
    ]
    items += [m for m in summary["messages"] if not m.startswith(_BANNERS)]
    return items
