"""The finite-element reference (section ``fe``): one solve of the paper's sensor, timed.

One solve of the paper's sensor (``physics.design.PAPER``, eq. 18's C1, C2) to
30-150 um in 30 um steps on the model-check's mesh (``fe.DEFAULT_LEVEL``) for each
contact case, bonded and frictionless punch, wall and CPU seconds, against the
target of 10 s; then, once, the bonded punch's mesh study of three meshes (levels 1,
2, 4) with the observed order and Richardson's extrapolation, the figures
RESULTS.md quotes. "fe extra not installed" without
scikit-fem.
"""

from __future__ import annotations

import time
from typing import Any

import numpy as np

from benchmarks.common import fmt, spread

#: Seconds (wall) one solve of the paper's sensor to 150 um is to stay under.
TARGET_S = 10.0
DEPTHS = np.arange(30.0, 151.0, 30.0) * 1e-6


def bench_fe(repeats: int) -> dict[str, Any]:
    """``repeats`` solves on the default mesh, then the three-mesh study once."""
    try:
        from bayes_tactile.physics import fe
    except ImportError:
        return {"missing": True}
    from bayes_tactile.physics import paper
    from bayes_tactile.physics.design import PAPER

    material = fe.Material(paper.VALUES["C1"], paper.VALUES["C2"])
    solves = {}
    for contact in fe.CONTACTS:
        walls, cpus = [], []
        for _ in range(repeats):
            wall, cpu = time.perf_counter(), time.process_time()
            curve = fe.solve_indentation(PAPER, material, DEPTHS, contact=contact)
            walls.append(time.perf_counter() - wall)
            cpus.append(time.process_time() - cpu)
        solves[contact] = {
            "wall_s": spread(walls),
            "cpu_s": spread(cpus),
            "newton": list(curve.newton),
            "force_N": curve.force.tolist(),
        }
    study = fe.mesh_convergence(PAPER, material, DEPTHS, level=1)
    return {
        "target_s": TARGET_S,
        "solves": solves,
        "level": curve.level,
        "elements": curve.elements,
        "dofs": curve.dofs,
        "study": {
            "levels": list(study.levels),
            "forces_N": study.forces.tolist(),
            "order": study.order.tolist(),
            "extrapolated_N": study.extrapolated.tolist(),
        },
    }


def fe_lines(r: dict[str, Any]) -> list[str]:
    """The report of :func:`bench_fe`."""
    lines = ["## n. finite-element reference (paper's sensor)", ""]
    if r.get("missing"):
        return lines + ["fe extra not installed (pip install 'bayes_tactile[fe]')", ""]
    for contact, solve in r["solves"].items():
        wall = solve["wall_s"]
        verdict = "met" if wall["median"] <= r["target_s"] else "MISSED"
        forces = ", ".join(f"{f:.3f}" for f in solve["force_N"])
        lines.append(
            f"{contact} punch, one solve to 150 um, level {r['level']} ({r['elements']} "
            f"Q2-Q1 elements, {r['dofs']} unknowns, Newton iterations per step "
            f"{solve['newton']}; F = {forces} N): wall {fmt(wall, ' s')}, CPU "
            f"{fmt(solve['cpu_s'], ' s')} (target <= {r['target_s']:g} s: {verdict})"
        )
        lines.append("")
    s = r["study"]
    lines += [
        "bonded punch, mesh study:",
        "",
        "| U (um) | "
        + " | ".join(f"F level {k} (N)" for k in s["levels"])
        + " | observed order | extrapolated (N) |",
        "|---" * (len(s["levels"]) + 3) + "|",
    ]
    for i, U in enumerate(DEPTHS * 1e6):
        row = [f"{U:.0f}"] + [f"{f[i]:.4f}" for f in s["forces_N"]]
        row += [f"{s['order'][i]:.2f}", f"{s['extrapolated_N'][i]:.4f}"]
        lines.append("| " + " | ".join(row) + " |")
    return lines + [""]
