"""Write the finite-element force curves the model-error coverage test calibrates.

Usage: ``python scripts/fe_curves.py [bonded|frictionless ...]`` (default both). For
each contact case, the FE force of the paper's sensor (sensors/paper-20um.toml, eq.
18's C1, C2) at 30-150 um on the level-4 mesh, per unit initial shear modulus (the
incompressible force is linear in mu0; tests/test_fe.py), to
``tests/data/fe-paper-<contact>.csv``. Needs the ``fe`` extra.
"""

from __future__ import annotations

import sys
from pathlib import Path

import numpy as np

from bayes_tactile.physics import fe, paper
from bayes_tactile.physics.design import PAPER

DATA = Path(__file__).resolve().parents[1] / "tests" / "data"
DEPTHS_UM = np.arange(30.0, 151.0, 30.0)
LEVEL = 4


def write_curve(contact: str) -> Path:
    """Solve ``contact`` on the level-4 mesh and write its CSV; returns the path."""
    material = fe.Material(paper.VALUES["C1"], paper.VALUES["C2"])
    curve = fe.solve_indentation(PAPER, material, DEPTHS_UM * 1e-6, contact=contact, level=LEVEL)
    mu0 = material.mu0
    path = DATA / f"fe-paper-{contact}.csv"
    lines = [
        f"# The {contact}-punch finite-element force of the paper's sensor "
        "(sensors/paper-20um.toml)",
        "# per unit initial shear modulus: bayes_tactile.physics.fe.solve_indentation(PAPER,",
        f"# Material(140.5e3, -79.06e3), U, contact='{contact}', level={LEVEL}) divided by "
        f"mu0 = {mu0 / 1e3:.2f} kPa",
        "# (written by scripts/fe_curves.py). Mesh bar: benchmarks/RESULTS.md.",
        "U [um],F/mu0 [m^2]",
    ]
    lines += [f"{u:.0f},{f / mu0:.8e}" for u, f in zip(DEPTHS_UM, curve.force, strict=True)]
    path.write_text("\n".join(lines) + "\n")
    return path


if __name__ == "__main__":
    for contact in sys.argv[1:] or list(fe.CONTACTS):
        print(write_curve(contact))
