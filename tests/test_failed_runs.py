"""A run whose results hold NaN or infinity fails once; outputs appear whole or not at all.

A chain too short for its estimates (``check_every = chunk = 1``, three steps) gives
NaN ESS and Monte Carlo errors; a half-normal prior of scale 1e308 gives an infinite
prior mean. Either ended in a traceback after the whole run, and every rerun resumed
the complete chain and crashed again. Now the run writes ``summary.json`` with status
``failed`` (the values as ``null``, the reason in ``failure``), says so in one line
(exit 2), and a rerun, ``report`` and ``predict`` refuse it in one line naming the
reason, without sampling again.

``plan`` stages its outputs in ``.staging.tmp-PID`` inside its folder and moves them
into place at the end, ``plan.json`` last: a one-candidate plan (no runner-up, an
infinite margin) writes its plan.json, and the staging folder a killed plan leaves is
removed by the next plan on the folder.
"""

from __future__ import annotations

import json
from pathlib import Path

import pytest

from bayes_tactile.cli.app import main
from bayes_tactile.io.files import MARKER

from .fault_helpers import one_line, write_fault_run

ROOT = Path(__file__).resolve().parents[1]


def _wide_noise_prior(folder: Path) -> str:
    """The weakly-informative prior with sigma_F's half-normal scale at 1e308 N."""
    text = (ROOT / "priors" / "weakly-informative.toml").read_text()
    start = text.index("[sigma_F]")
    end = text.index("[", start + 1)
    table = text[start:end].replace("sigma = 0.5\n", "sigma = 1e308\n")
    assert "1e308" in table
    (folder / "wide.toml").write_text(text[:start] + table + text[end:])
    return "wide.toml"


def _short_chain(folder: Path) -> Path:
    return write_fault_run(folder, name="short", check_every=1, chunk=1, max_steps=3)


def _huge_prior_scale(folder: Path) -> Path:
    path = write_fault_run(folder, name="huge", walkers=10, max_steps=50)
    text = path.read_text().replace('"weakly-informative"', f'"{_wide_noise_prior(folder)}"')
    text = text.replace('sigma = 0.3\nsigma_unit = "N"', 'sigma = "sampled"')
    path.write_text(text)
    return path


@pytest.mark.parametrize(
    "make, named",
    # The entries named: the short chain's ESS of C1; with the 1e308 scale, sigma_F's
    # (which of its statistics overflow first depends on where the chain wanders).
    [(_short_chain, "parameters.C1.ess_bulk"), (_huge_prior_scale, "parameters.sigma_F.")],
    ids=["check_every = chunk = 1", "half-normal scale 1e308"],
)
def test_a_run_with_non_finite_results_fails_once_and_is_not_resumed(make, named, tmp_path, capsys):
    run_file = make(tmp_path)
    out = tmp_path / "run"
    argv = ["run", str(run_file), "--out", str(out), "--no-progress"]
    assert main(argv) == 2
    lines = capsys.readouterr().err.splitlines()  # "This is what I understood", then it
    line = lines[-1]
    assert [x for x in lines if "error" in x] == [line]
    assert f"{out}: the run failed: its results hold" in line and named in line
    assert "non-finite value(s) (NaN or infinity" in line and "--force" in line
    summary = json.loads((out / "summary.json").read_text())  # valid JSON: nulls
    assert summary["status"] == "failed" and summary["converged"] is False
    assert named in summary["failure"] and summary["messages"][-1].startswith("FAILED: ")
    # Stated once: a rerun is refused before sampling, naming the failure.
    assert main(argv) == 2
    out_text, err = capsys.readouterr()
    assert "holds a failed run (its results hold" in one_line(err)
    assert "resumed from the checkpoint" not in out_text
    for argv in (
        ["report", str(out), "--out", str(tmp_path / "rep")],
        ["predict", str(out), "--dC", "2"],
    ):
        assert main(argv) == 2
        assert "the run failed (its results hold" in one_line(capsys.readouterr().err)
    assert not (tmp_path / "rep").exists()


PLAN = """name = "p"
[belief]
prior = "weakly-informative"
sensor = "s.toml"
[candidates]
units = "um"
{candidates}
[budget]
readings = 2
[monte_carlo]
outer = 100
inner = 100
"""


def _plan_file(folder: Path, candidates: str) -> Path:
    (folder / "s.toml").write_text('[design]\nbase = "paper"\n')
    path = folder / "p.toml"
    path.write_text(PLAN.format(candidates=candidates))
    return path


def test_a_plan_of_one_candidate_writes_its_plan_json(tmp_path, capsys):
    path = _plan_file(tmp_path, "start = 30\nstop = 90\ncount = 1")
    out = tmp_path / "out"
    assert main(["plan", str(path), "--out", str(out)]) == 0
    steps = json.loads((out / "plan.json").read_text())["steps"]
    assert [s["runner_up_um"] for s in steps] == [None, None]
    assert [s["margin"] for s in steps] == [None, None]  # no runner-up: no margin
    assert all(s["resolved"] for s in steps)


def test_a_killed_plans_staging_folder_is_removed_and_the_plan_written_whole(tmp_path, capsys):
    path = _plan_file(tmp_path, "depths = [30, 60]")
    out = tmp_path / "out"
    out.mkdir()
    (out / MARKER).write_text('{"kind": "plan"}\n')
    stale = out / ".staging.tmp-999999"  # what a plan killed while writing leaves
    (stale / "figures").mkdir(parents=True)
    (stale / "eig.csv").write_text("half a table")
    (out / "notes.txt").write_text("mine\n")
    assert main(["plan", str(path), "--out", str(out)]) == 0
    names = sorted(p.name for p in out.iterdir())
    assert names == sorted(
        [MARKER, ".lock", "eig.csv", "figures", "index.html", "notes.txt", "plan.csv"]
        + ["plan.json", "steps.csv"]
    )
    assert (out / "notes.txt").read_text() == "mine\n"
