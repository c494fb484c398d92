"""Shared helpers for the calibration tests: small run and prior files in tmp_path."""

from __future__ import annotations

import textwrap
from pathlib import Path

# Test runs use the default convergence rule (sampler.stop = "ess": the 50-tau length
# and an ESS of 400) with fewer walkers; the statistical tests derive their tolerances
# from each run's own ESS, so they stay valid for whatever length the run reaches.
FAST_SAMPLER = {
    "ensembles": 4,
    "walkers": 16,
    "chunk": 500,
    "check_every": 100,
    "max_steps": 8000,
    "prior_draws": 4000,
    "progress": False,
}


#: Prior tables holding C2, q and gamma at the paper's values, for tests that sample
#: only C1 (mu0 = C1 - C2 then has exactly C1's prior).
FIXED_C2_Q_GAMMA = """[C2]
fixed = -79.06
unit = "kPa"
[q]
fixed = 0.25
unit = "1"
[gamma]
fixed = -0.27
unit = "1"
"""


def toml_value(value) -> str:
    if isinstance(value, bool):
        return "true" if value else "false"
    if isinstance(value, str):
        return f'"{value}"'
    if isinstance(value, (list, tuple)):
        return "[" + ", ".join(toml_value(v) for v in value) + "]"
    return repr(value)


def write_run(
    directory: Path,
    *,
    name: str = "test-run",
    dataset: str = "paper-table1",
    prior: str = "weakly-informative",
    likelihood: dict | None = None,
    sampler: dict | None = None,
    design: dict | None = None,
) -> Path:
    """Write a run file and return its path."""
    lines = [
        f'name = "{name}"',
        "[data]",
        f"dataset = {toml_value(dataset)}",
        "[prior]",
        f"file = {toml_value(prior)}",
    ]
    if design:
        lines.append("[design]")
        lines += [f"{k} = {toml_value(v)}" for k, v in design.items()]
    likelihood = likelihood or {}
    top = {k: v for k, v in likelihood.items() if not isinstance(v, dict)}
    if likelihood:
        lines.append("[likelihood]")
        lines += [f"{k} = {toml_value(v)}" for k, v in top.items()]
        for obs, table in likelihood.items():
            if isinstance(table, dict):
                lines.append(f"[likelihood.{obs}]")
                lines += [f"{k} = {toml_value(v)}" for k, v in table.items()]
    lines.append("[sampler]")
    merged = {**FAST_SAMPLER, **(sampler or {})}
    lines += [f"{k} = {toml_value(v)}" for k, v in merged.items()]
    path = directory / f"{name}.toml"
    path.write_text("\n".join(lines) + "\n")
    return path


def write_prior(directory: Path, name: str, text: str) -> Path:
    path = directory / f"{name}.toml"
    path.write_text(textwrap.dedent(text))
    return path


def write_csv(directory: Path, name: str, U_um, F_N=None, dC_fF=None) -> Path:
    """A dataset file; dC given as C - C0 in fF."""
    header = ["U [um]"]
    cols = [U_um]
    if F_N is not None:
        header.append("F [N]")
        cols.append(F_N)
    if dC_fF is not None:
        header.append("dC [fF]")
        cols.append(dC_fF)
    rows = [",".join(repr(float(c[i])) for c in cols) for i in range(len(U_um))]
    meta = ["# name: " + name, "# dC_convention: C - C0"]
    path = directory / f"{name}.csv"
    path.write_text("\n".join(meta + [",".join(header)] + rows) + "\n")
    return path
