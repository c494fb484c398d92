"""Where the command line writes: results on stdout, the echo and notes on stderr.

Every command runs in a real process (``python -m bayes_tactile``), so stdout and
stderr are the streams a shell sees. stdout carries the results only (with
``--json`` one JSON document); the echo ("This is what I understood") and notes go
to stderr, and ``--quiet`` leaves only warnings and errors there. A reader of stdout
that goes away (``| head -c 1``) ends the command quietly with status 0.
"""

from __future__ import annotations

import json
import subprocess
from pathlib import Path

import pytest

from bayes_tactile.cli.app import build_parser

from .stream_helpers import (
    cli,
    command,
    compare_file,
    environment,
    force_only_files,
    plan_file,
    tiny_run_file,
)

ECHO = "This is what I understood:"


@pytest.fixture(scope="module")
def tiny(tmp_path_factory):
    """``bayes-tactile run tiny.toml --json``: the folder, the finished process, the run dir."""
    folder = tmp_path_factory.mktemp("streams")
    run_file = tiny_run_file(folder)
    done = cli("run", str(run_file), "--json", cwd=folder)
    assert done.returncode == 0, done.stderr
    return folder, done, folder / "tiny"


def _document(done: subprocess.CompletedProcess, status: int = 0):
    """The one JSON document on stdout (``json.loads`` refuses anything around it)."""
    assert done.returncode == status, done.stderr
    return json.loads(done.stdout)


# -- the echo -----------------------------------------------------------------------------


def test_fit_echo_goes_to_stderr_and_the_table_to_stdout(tmp_path):
    done = cli("fit", cwd=tmp_path)
    assert done.returncode == 0, done.stderr
    assert done.stdout.startswith("Deterministic least-squares baseline on paper-table1")
    assert ECHO not in done.stdout and "geometry" not in done.stdout
    assert done.stderr.startswith(ECHO)
    assert "  likelihood   least squares" in done.stderr


@pytest.mark.parametrize("where", ["before", "after"])
def test_quiet_before_or_after_the_subcommand_drops_the_echo(tmp_path, where):
    argv = ["-q", "fit"] if where == "before" else ["fit", "--quiet"]
    done = cli(*argv, cwd=tmp_path)
    assert done.returncode == 0, done.stderr
    assert done.stderr == ""
    assert done.stdout.startswith("Deterministic least-squares baseline")


def test_fit_json_is_the_only_thing_on_stdout(tmp_path):
    doc = _document(cli("fit", "--json", cwd=tmp_path))
    assert {"mu0_Pa", "q_eps_r", "gamma"} <= set(doc)
    assert _document(cli("fit", "--json", "-q", cwd=tmp_path)) == doc


def test_run_prints_the_echo_on_stderr_and_one_json_document_on_stdout(tiny):
    folder, done, run_dir = tiny
    doc = _document(done)
    assert Path(doc["directory"]) == run_dir
    assert doc["status"] == doc["summary"]["status"] == "not_converged"
    assert {"C1", "C2", "q", "gamma", "mu0"} <= set(doc["summary"]["parameters"])
    assert doc["summary"] == json.loads((run_dir / "summary.json").read_text())
    assert ECHO not in done.stdout
    assert done.stderr.startswith(ECHO)
    assert "weakly-informative; sampled: C1, C2, q, gamma, sigma_F, sigma_dC" in done.stderr
    # The run is too short to converge: said on stderr, and false in the document.
    assert "WARNING: NOT CONVERGED after 300 steps" in done.stderr
    assert doc["summary"]["converged"] is False


def test_run_quiet_shows_neither_echo_nor_notes(tiny):
    folder, _, _ = tiny
    done = cli("-q", "run", str(folder / "tiny.toml"), "--out", str(folder / "quiet"), cwd=folder)
    assert done.returncode == 0, done.stderr
    assert done.stderr == ""
    assert "run directory: " in done.stdout and "90% interval" in done.stdout
    assert ECHO not in done.stdout


def test_run_if_finished_skip_notes_on_stderr_and_the_summary_as_json(tiny):
    folder, first, run_dir = tiny
    done = cli("run", str(folder / "tiny.toml"), "--if-finished", "skip", "--json", cwd=folder)
    doc = _document(done)
    assert doc == json.loads(first.stdout)
    assert "keeping it (--if-finished skip)" in done.stderr
    quiet = cli("run", str(folder / "tiny.toml"), "--if-finished", "skip", "-q", cwd=folder)
    assert quiet.returncode == 0 and "keeping it" not in quiet.stderr + quiet.stdout


# -- --json on every command that prints results -----------------------------------------


def test_every_subcommand_takes_json_and_quiet():
    parser = build_parser()
    (sub,) = (a for a in parser._actions if a.dest == "command")
    for name, subparser in sub.choices.items():
        options = {o for action in subparser._actions for o in action.option_strings}
        assert {"--json", "--quiet", "-q"} <= options, name


def test_report_json_names_the_report(tiny):
    folder, _, run_dir = tiny
    out = folder / "report"
    done = cli("report", str(run_dir), "--out", str(out), "--json", cwd=folder)
    doc = _document(done)
    assert Path(doc["report"]) == out / "index.html" and (out / "index.html").is_file()
    assert doc["converged"] is False
    assert done.stderr == "WARNING: the run did NOT converge; the report says so at the top\n"


def test_compare_json_is_the_comparison_and_the_echo_is_on_stderr(tiny):
    folder, _, run_dir = tiny
    done = cli("compare", str(compare_file(folder, run_dir)), "--json", cwd=folder)
    doc = _document(done)
    assert [row["design"] for row in doc["ranking"]] == ["narrow", "wide"]
    assert doc["mode"] == "transfer" and any("ASSUMPTION" in m for m in doc["messages"])
    assert doc == {
        **json.loads((folder / "gaps" / "comparison.json").read_text()),
        "directory": str(folder / "gaps"),
        "report": str(folder / "gaps" / "index.html"),
    }
    assert done.stderr.startswith(ECHO) and "'wide': H 1000" in done.stderr


def test_plan_json_is_the_plan(tiny):
    folder, _, run_dir = tiny
    doc = _document(cli("plan", str(plan_file(folder, run_dir)), "--json", cwd=folder))
    assert len(doc["steps"]) == 2 and sum(doc["plan"]["repeats"]) == 2
    assert doc == {
        **json.loads((folder / "next" / "plan.json").read_text()),
        "directory": str(folder / "next"),
        "report": str(folder / "next" / "index.html"),
    }


def test_campaign_json_and_quiet_without_a_progress_bar(tmp_path):
    files = force_only_files(tmp_path)
    done = cli("-q", "campaign", str(files["campaign"]), "--workers", "1", "--json", cwd=tmp_path)
    doc = _document(done)
    assert doc["campaign"] == "campaign" and doc["members"] == 1
    assert sum(doc["counts"].values()) == 1 and doc["failed"] == {}
    assert Path(doc["table"]).is_file() and Path(doc["report"]).is_file()
    assert done.stderr == ""  # no progress bar


def test_sbc_json_with_nothing_finished_yet(tmp_path):
    files = force_only_files(tmp_path)
    doc = _document(cli("sbc", str(files["sbc"]), "--no-run", "--json", cwd=tmp_path), status=1)
    assert doc["sbc"] == "sbc" and doc["replicates"] == 2
    assert doc["counts"] == {"pending": 2} and doc["complete"] is False
    assert doc["verdict"] is None and doc["uniformity"] is None and doc["calibrated"] is False
    assert Path(doc["outputs"]["readme"]).is_file()


def test_example_json_lists_what_was_copied(tmp_path):
    dest = tmp_path / "mine"
    doc = _document(cli("example", "example-own-sensor", str(dest), "--json", cwd=tmp_path))
    copied = [Path(p) for p in doc["copied"]]
    assert Path(doc["run_file"]) in copied and all(p.is_file() for p in copied)
    assert sorted(copied) == sorted(p for p in dest.rglob("*") if p.is_file())
    assert doc["commands"][0] == ["bayes-tactile", "run", doc["run_file"]]


# -- a reader that goes away --------------------------------------------------------------


@pytest.mark.parametrize(
    ("argv", "python", "read"),
    [
        (("-q", "fit"), ("-u",), 0),
        (("-q", "fit"), ("-u",), 1),
        (("-q", "fit"), (), 0),
        (("--help",), ("-u",), 0),
    ],
    ids=[
        "unbuffered-closed-at-once",
        "unbuffered-one-byte-read",
        "buffered-closed-at-once",
        "help-closed-at-once",
    ],
)
def test_a_closed_pipe_on_stdout_ends_quietly_with_status_0(tmp_path, argv, python, read):
    # Unbuffered, the first print after the close meets the broken pipe inside the
    # command (or inside argparse, for --help); buffered, the flush at the exit does.
    err = tmp_path / "stderr.txt"
    with err.open("w") as stderr:
        proc = subprocess.Popen(
            command(*argv, python=python),
            cwd=tmp_path,
            env=environment(),
            stdout=subprocess.PIPE,
            stderr=stderr,
        )
        assert proc.stdout is not None
        if read:
            assert len(proc.stdout.read(read)) == read
        proc.stdout.close()
        status = proc.wait(timeout=300)
    assert status == 0, err.read_text()
    assert err.read_text() == ""


def test_a_shell_pipe_into_head_ends_with_status_0(tmp_path):
    line = " ".join(command("fit", python=("-u",))) + ' | head -c 1; echo " ${PIPESTATUS[0]}"'
    done = subprocess.run(
        ["bash", "-c", line],
        cwd=tmp_path,
        env=environment(),
        capture_output=True,
        text=True,
        timeout=300,
    )
    assert done.stdout == "D 0\n"
    assert "Traceback" not in done.stderr and "BrokenPipe" not in done.stderr
