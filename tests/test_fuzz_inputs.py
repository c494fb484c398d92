"""Every input the command line reads, fuzzed: a clean refusal or a correct acceptance.

Hypothesis mutates a valid seed of each kind (tests/fuzz_inputs.py: run, prior, sensor
and data files, comparison, plan, campaign and SBC files, ``predict`` arguments and
batch files) and the kind's reader runs in a worker process with a time bound per
case. Every case must end in a one-line refusal naming the file (the CLI's exit 2) or
in an acceptance whose values lie inside what the format documents; a traceback, a
hang or a silent acceptance fails the test and prints the input.

The example count per kind is fixed and the generation is derandomised (no example
database), so the suite runs the same cases every time; ``python -m
tests.fuzz_inputs --examples N --seed S`` runs many more. A few cases go through
``bayes_tactile.cli.app.main`` and the installed script to tie the reader's verdict to
the exit status.
"""

from __future__ import annotations

import subprocess
import sys
from pathlib import Path

import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from bayes_tactile.cli.app import main

from . import fuzz_inputs
from .fault_helpers import one_line
from .report_helpers import small_run

SCRIPT = Path(sys.executable).with_name("bayes-tactile")

#: Kinds whose reader loads the finished run (about half a second a case) run fewer.
SLOW = ("compare", "batch", "predict-args")
FAST = [k for k in fuzz_inputs.KINDS if k not in SLOW]

FUZZ = settings(
    derandomize=True,
    database=None,
    deadline=None,  # the worker's time bound detects a hang, not a deadline on speed
    suppress_health_check=[HealthCheck.function_scoped_fixture, HealthCheck.too_slow],
)


@pytest.fixture(scope="module")
def ctx(tmp_path_factory):
    return fuzz_inputs.Context(small_run(tmp_path_factory))


@pytest.fixture(scope="module")
def worker(ctx):
    w = fuzz_inputs.Worker(ctx)
    yield w
    w.close()


def _one_case(kind, data, ctx, worker) -> None:
    content = data.draw(fuzz_inputs.strategy(kind, ctx), label="input")
    outcome, detail = worker.run(kind, content)
    assert outcome in ("refused", "accepted"), f"{outcome}: {detail}"


@pytest.mark.parametrize("kind", FAST)
@settings(FUZZ, max_examples=25)
@given(data=st.data())
def test_mutated_file_is_refused_cleanly_or_accepted_correctly(kind, data, ctx, worker):
    _one_case(kind, data, ctx, worker)


@pytest.mark.parametrize("kind", SLOW)
@settings(FUZZ, max_examples=8)
@given(data=st.data())
def test_mutated_run_input_is_refused_cleanly_or_accepted_correctly(kind, data, ctx, worker):
    _one_case(kind, data, ctx, worker)


# --------------------------------------------------------------------------------------
# Inputs the fuzzer found: each was a traceback, a hang or a silent acceptance
# --------------------------------------------------------------------------------------


def _sensor_with(line: str) -> bytes:
    text = (fuzz_inputs.SHIPPED / "sensors" / "example-50um.toml").read_text(encoding="utf-8")
    return text.replace("w_e = 1500", line).encode()


#: case: (kind, input, a fragment of the refusal). Each was a traceback or a hang.
FOUND: dict[str, tuple[str, bytes, str]] = {
    # OverflowError in float(): TOML integers are 64-bit (TOML 1.0), tomllib reads any.
    "integer beyond 64 bits": ("sensor", _sensor_with("w_e = 1" + "0" * 400), "64 bits"),
    # ValueError from int(): Python refuses to parse an integer of over 4300 digits.
    "integer of 5000 digits": ("sensor", _sensor_with("w_e = " + "9" * 5000), "invalid TOML"),
    # ValueError "embedded null byte" from Path.resolve().
    "NUL in a path (sbc run)": (
        "sbc",
        fuzz_inputs.SBC_SEED.replace('run = "base.toml"', 'run = "\\u0000"').encode(),
        "NUL character",
    ),
    "NUL in a path (plan prior)": (
        "plan",
        fuzz_inputs.PLAN_SEED.replace('"weakly-informative"', '"a\\u0000b"').encode(),
        "NUL character",
    ),
    # TypeError: sorted() of a list mixing strings and numbers.
    "plan target not all names": (
        "plan",
        fuzz_inputs.PLAN_SEED.replace('"gamma"]', "2.5]").encode(),
        "target.parameters",
    ),
    # TypeError: unhashable type 'list' (a membership test on a dict of families).
    "likelihood family a list": (
        "campaign",
        fuzz_inputs.CAMPAIGN_SEED.replace('F = { family = "normal"', "F = { family = [1]").encode(),
        "likelihood.F.family = [1]",
    ),
    "sbc parameter a list": (
        "sbc",
        fuzz_inputs.SBC_SEED.replace('"mu0"]', "[[1]]]").encode(),
        "parameters = ",
    ),
    # Planned 10^9 replicates before saying a word.
    "sbc replicates 10^9": (
        "sbc",
        fuzz_inputs.SBC_SEED.replace("replicates = 20", "replicates = 1000000000").encode(),
        "replicates = 1000000000",
    ),
}


@pytest.mark.parametrize("case", list(FOUND))
def test_found_by_the_fuzzer_is_now_refused(case, ctx, worker):
    kind, content, fragment = FOUND[case]
    outcome, detail = worker.run(kind, content)
    assert outcome == "refused", f"{outcome}: {detail}"
    assert fragment in detail, detail


# --------------------------------------------------------------------------------------
# The verdicts are the command line's exit statuses
# --------------------------------------------------------------------------------------


def _spoiled_run(folder: Path, what: str) -> Path:
    fuzz_inputs._prepare_campaign_folder(folder)
    text = fuzz_inputs.RUN_SEED
    if what == "run":
        text = text.replace("walkers = 16", "walkers = -3")
    elif what == "prior":
        (folder / "prior.toml").write_text("[C1]\ndist = 'normal'\nmu = nan\n", encoding="utf-8")
        text = text.replace('"weakly-informative"', '"prior.toml"')
    else:
        (folder / "data.csv").write_text("U [um],F [N]\n30,0.9\n60,nan\n", encoding="utf-8")
        text = text.replace('dataset = "paper-table1"', 'dataset = "data.csv"')
    path = folder / "run.toml"
    path.write_text(text, encoding="utf-8")
    return path


@pytest.mark.parametrize(
    "what, named", [("run", "run.toml"), ("prior", "prior.toml"), ("data", "data.csv")]
)
def test_a_refused_input_is_exit_2_with_one_line_in_process(what, named, tmp_path, capsys):
    path = _spoiled_run(tmp_path, what)
    status = main(["run", str(path), "--out", str(tmp_path / "out")])
    captured = capsys.readouterr()
    assert status == 2 and captured.out == ""
    line = one_line(captured.err)
    assert line.startswith("bayes-tactile run: error: ") and named in line, line
    assert not (tmp_path / "out").exists()


def test_predict_verdicts_are_the_exit_statuses(ctx, capsys):
    run_dir = str(ctx.run_dir)
    assert main(["predict", run_dir, "--dC", "3.0"]) == 0
    assert "median" in capsys.readouterr().out
    for argv in (
        ["--dC", "nan"],
        ["--dC", "\uff13"],  # a full-width 3: float() takes it, a data file does not
        ["--dC", "3", "--seed", "-5"],  # was numpy's ValueError, exit 1
    ):
        assert main(["predict", run_dir, *argv]) == 2, argv
        assert one_line(capsys.readouterr().err).startswith("bayes-tactile predict")


def test_the_installed_script_gives_the_same_statuses(tmp_path, ctx):
    path = _spoiled_run(tmp_path, "run")
    bad = subprocess.run(
        [str(SCRIPT), "run", str(path)], capture_output=True, text=True, timeout=120
    )
    assert bad.returncode == 2 and bad.stdout == ""
    assert "sampler.walkers" in one_line(bad.stderr)
    readings = tmp_path / "readings.csv"
    readings.write_text("dC [fF]\n3.0\n1_0\n", encoding="utf-8")
    batch = subprocess.run(
        [str(SCRIPT), "predict", str(ctx.run_dir), "--dC-file", str(readings)],
        capture_output=True,
        text=True,
        timeout=120,
    )
    assert batch.returncode == 2 and batch.stdout == ""
    assert "readings.csv: line 3: '1_0' is not a number" in one_line(batch.stderr)


# --------------------------------------------------------------------------------------
# The harness itself: a hang is detected and the worker replaced
# --------------------------------------------------------------------------------------


def test_a_reader_that_never_returns_is_a_hang_and_the_worker_recovers(ctx):
    # The hanging reader never answers, so any wait detects it: a short one. The fresh
    # worker that replaces it is then given the suite's own per-case wait, so a loaded
    # host (its start-up and imports slower) cannot turn an answer into a "hang".
    w = fuzz_inputs.Worker(ctx, timeout=1.0)
    try:
        assert w.run("hang", b"")[0] == "hang"
        w.timeout = fuzz_inputs.CASE_TIMEOUT
        assert w.run("sensor", b"[sensor]\n")[0] == "refused"  # a fresh worker answers
    finally:
        w.close()
