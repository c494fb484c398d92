"""Small inputs for the stream and repr tests: files that each command finishes in seconds.

The runs are far too short to converge (300 steps); what these tests check is where
the command line writes and what a notebook shows, not the statistics.
"""

from __future__ import annotations

import json
import os
import subprocess
import sys
from pathlib import Path

import bayes_tactile

from .calib_helpers import FIXED_C2_Q_GAMMA

#: The checkout whose bayes_tactile the tests import (the subprocesses import it too).
SOURCE = Path(bayes_tactile.__file__).resolve().parents[1]
TIMEOUT = 600

TINY_SAMPLER = {
    "ensembles": 2,
    "walkers": 16,
    "chunk": 100,
    "check_every": 100,
    "max_steps": 300,
    "stop_early": False,
    "prior_draws": 200,
    "progress": False,
    "seed": 3,
}


def _sampler(walkers: int) -> str:
    values = {**TINY_SAMPLER, "walkers": walkers}
    return "[sampler]\n" + "".join(f"{k} = {json.dumps(v)}\n" for k, v in values.items())


def tiny_run_file(folder: Path, name: str = "tiny") -> Path:
    """The paper's Table 1 with the weakly-informative prior, 300 steps of 2 x 16 walkers."""
    path = folder / f"{name}.toml"
    path.write_text(
        f'name = "{name}"\n[data]\ndataset = "paper-table1"\n[prior]\n'
        f'file = "weakly-informative"\n{_sampler(16)}',
        encoding="utf-8",
    )
    return path


def force_only_files(folder: Path) -> dict[str, Path]:
    """A prior sampling C1 only, a force-only run file, a one-member campaign, an SBC file."""
    (folder / "c1.toml").write_text(
        '[C1]\ndistribution = "normal"\nmu = 140.0\nsigma = 30.0\nunit = "kPa"\n'
        + FIXED_C2_Q_GAMMA,
        encoding="utf-8",
    )
    force = 'F = { family = "normal", sigma = 0.3, sigma_unit = "N" }\n'
    (folder / "force.toml").write_text(
        'name = "force"\n[data]\ndataset = "paper-table1"\n[prior]\nfile = "c1.toml"\n'
        '[likelihood]\nobservables = ["F"]\n' + force + _sampler(8),
        encoding="utf-8",
    )
    (folder / "campaign.toml").write_text(
        'name = "campaign"\ndatasets = ["paper-table1"]\npriors = ["c1.toml"]\nseeds = [11]\n'
        '[likelihoods.normal]\nobservables = ["F"]\n' + force + _sampler(8),
        encoding="utf-8",
    )
    (folder / "sbc.toml").write_text(
        'name = "sbc"\nrun = "force.toml"\nreplicates = 2\ndraws = 19\nseed = 5\n'
        'parameters = ["C1"]\n',
        encoding="utf-8",
    )
    return {name: folder / f"{name}.toml" for name in ("force", "campaign", "sbc")}


def compare_file(folder: Path, run_dir: Path) -> Path:
    """Two electrode gaps in transfer mode from ``run_dir``, 100 draws."""
    path = folder / "gaps.toml"
    path.write_text(
        f'name = "gaps"\ndraws = 100\n[calibration]\nrun = {json.dumps(str(run_dir))}\n'
        "[metrics]\nlow_force = 0.5\nforce_range = [0.5, 3.0]\nforce_at = 2.0\n"
        '[[designs]]\nlabel = "narrow"\nunits = "um"\nD_e = 20\n'
        '[[designs]]\nlabel = "wide"\nunits = "um"\nD_e = 50\n',
        encoding="utf-8",
    )
    return path


def plan_file(folder: Path, run_dir: Path) -> Path:
    """Two readings among three depths, from ``run_dir``'s posterior, N = M = 100."""
    path = folder / "next.toml"
    path.write_text(
        f'name = "next"\n[belief]\nrun = {json.dumps(str(run_dir))}\n'
        '[candidates]\nunits = "um"\ndepths = [30, 60, 90]\n[budget]\nreadings = 2\n'
        "[monte_carlo]\nouter = 100\ninner = 100\n",
        encoding="utf-8",
    )
    return path


def command(*args: str, python: tuple[str, ...] = ()) -> list[str]:
    """``bayes-tactile ARGS`` as this interpreter runs it (``python -m bayes_tactile``)."""
    return [sys.executable, *python, "-m", "bayes_tactile", *args]


def environment() -> dict[str, str]:
    """The environment with this checkout first on the import path."""
    path = os.pathsep.join(p for p in (str(SOURCE), os.environ.get("PYTHONPATH", "")) if p)
    return {**os.environ, "PYTHONPATH": path, "PYTHONDONTWRITEBYTECODE": "1"}


def cli(*args: str, cwd: Path) -> subprocess.CompletedProcess:
    """Run ``bayes-tactile ARGS`` in a real process; stdout and stderr captured apart."""
    return subprocess.run(
        command(*args),
        cwd=cwd,
        env=environment(),
        capture_output=True,
        text=True,
        timeout=TIMEOUT,
    )
