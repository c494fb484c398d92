"""Shared helpers of the fault tests: a small run, chain and tree comparisons."""

from __future__ import annotations

import hashlib
import json
import stat
from pathlib import Path

import h5py
import numpy as np

from .calib_helpers import write_run

#: Four sampled parameters (C1, C2, q, gamma), the noise fixed: a cheap MAP start.
FAULT_LIKELIHOOD = {
    "F": {"family": "normal", "sigma": 0.3, "sigma_unit": "N"},
    "dC": {"family": "normal", "sigma": 0.1, "sigma_unit": "fF"},
}
#: Four checkpoints of 50 steps; ends not converged at 200 steps (a fixed length).
FAULT_SAMPLER = {
    "ensembles": 2,
    "walkers": 8,
    "chunk": 50,
    "check_every": 50,
    "max_steps": 200,
    "stop_early": False,  # a fixed length
    "prior_draws": 100,
    "progress": False,
}
#: summary.json entries that differ between two runs of one configuration (the
#: integrity hashes cover posterior.nc, whose attributes hold the time it was written).
RUN_SPECIFIC = {"messages", "command", "integrity"}


def write_fault_run(directory: Path, name: str = "fault-run", **sampler) -> Path:
    """The run file of the fault tests (``sampler`` overrides FAULT_SAMPLER)."""
    return write_run(
        directory, name=name, likelihood=FAULT_LIKELIHOOD, sampler={**FAULT_SAMPLER, **sampler}
    )


def read_chain(path: Path) -> dict[str, dict[str, np.ndarray]]:
    """Every ensemble's stored steps, acceptances and random state, as arrays."""
    out = {}
    with h5py.File(path, "r") as f:
        for name in sorted(g for g in f if g.startswith("ensemble_")):
            g = f[name]
            n = int(g.attrs["iteration"])
            out[name] = {
                "iteration": np.array(n),
                "chain": g["chain"][:n],
                "log_prob": g["log_prob"][:n],
                "accepted": g["accepted"][:],
                **{
                    key: np.asarray(g.attrs[key])
                    for key in g.attrs
                    if key.startswith("random_state_")
                },
            }
    return out


def assert_same_chain(path: Path, reference: dict, steps: int | None = None) -> None:
    """``path`` holds the reference chain, or its first ``steps`` steps, bit for bit."""
    chain = read_chain(path)
    assert sorted(chain) == sorted(reference)
    for name, ref in reference.items():
        got = chain[name]
        if steps is None:
            assert sorted(got) == sorted(ref), name
            for key in ref:
                np.testing.assert_array_equal(got[key], ref[key], err_msg=f"{name}/{key}")
        else:
            assert int(got["iteration"]) == steps
            np.testing.assert_array_equal(got["chain"], ref["chain"][:steps])
            np.testing.assert_array_equal(got["log_prob"], ref["log_prob"][:steps])


def summary(directory: Path) -> dict:
    return json.loads((directory / "summary.json").read_text(encoding="utf-8"))


def assert_same_summary(directory: Path, reference: dict) -> None:
    """Every number of summary.json equals the reference run's (not the messages)."""
    got = summary(directory)
    assert {k: v for k, v in got.items() if k not in RUN_SPECIFIC} == {
        k: v for k, v in reference.items() if k not in RUN_SPECIFIC
    }


def tree(root: Path) -> dict[str, str]:
    """Every file and folder under ``root`` (hidden ones too) with a hash of its bytes.

    What is neither a folder nor a regular file (a FIFO another test made, a dangling
    link) is recorded by its kind: opening a FIFO would block for ever.
    """
    out = {}
    for path in sorted(root.rglob("*")):
        key = str(path.relative_to(root))
        if path.is_dir():
            out[key] = "dir"
        elif path.is_file():
            out[key] = hashlib.sha256(path.read_bytes()).hexdigest()
        else:
            out[key] = f"mode {stat.S_IFMT(path.lstat().st_mode):o}"
    return out


def one_line(text: str) -> str:
    """The single line of ``text`` (fails on none or several)."""
    lines = text.splitlines()
    assert len(lines) == 1, lines
    return lines[0]
