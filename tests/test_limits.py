"""Every size a user gives is bounded before any work, or streamed.

Each refusal is one line (exit 2) naming the file and key or the flag, the value, what
it costs in the unit of the resource (bytes of this machine's memory from
``os.sysconf``, or CPU seconds against the stated budget of a command) and the
largest value allowed; nothing is written (``tree`` hashes every file before and
after). The sizes are those that ran for more than ten minutes or ended in a
MemoryError: a billion SBC replicates, a campaign grid of millions of members, a
100,000-value comparison sweep, a million-row data file, a plan's nested Monte Carlo
of 10^12 pairs of draws. ``predict`` reads any number of readings in bounded memory
and predicts them in chunks whose rows equal those of one batch.
"""

from __future__ import annotations

import json
import math
import tracemalloc

import numpy as np
import pandas as pd
import pytest

from bayes_tactile.cli.app import main
from bayes_tactile.io import limits
from bayes_tactile.io.errors import UserError
from bayes_tactile.rundir import readout
from bayes_tactile.workflows.run import run

from .fault_helpers import one_line, tree, write_fault_run
from .test_sbc import _write_problem


def _refused(argv, folder, capsys) -> str:
    """``main(argv)``: exit 2, one line on stderr, nothing under ``folder`` changed."""
    before = tree(folder)
    assert main(argv) == 2
    assert tree(folder) == before
    return one_line(capsys.readouterr().err)


def test_check_memory_states_the_bytes_the_memory_and_the_largest_value():
    # 10 items of 100 bytes, 3 times at the peak = 3000 bytes > 2000: at most 6 items.
    with pytest.raises(UserError) as err:
        limits.check_memory("f.toml: n", 10, bytes_each=100, what="items", peak=3, memory=2000)
    line = str(err.value)
    assert line.startswith("f.toml: n = 10: items take 100 bytes each, 10 x 100 = 1e+03 bytes")
    assert "2e+03 bytes of memory (os.sysconf)" in line and line.endswith("1 <= value <= 6")
    limits.check_memory("f.toml: n", 6, bytes_each=100, what="items", peak=3, memory=2000)
    with pytest.raises(UserError, match=r"budget of 10 s .*<= value <= 4$"):
        limits.check_time("--n", 5, seconds_each=2.5, what="items", budget=10)
    limits.check_time("--n", 4, seconds_each=2.5, what="items", budget=10)


def test_a_billion_sbc_replicates_are_refused_before_any_is_planned(tmp_path, capsys):
    problem = _write_problem(tmp_path, simulate_sigma=None, name="sbc-huge")
    line = _refused(
        ["sbc", str(problem), "--replicates", "1000000000", "--no-progress"], tmp_path, capsys
    )
    # The file's cap (MAX_REPLICATES) comes first; the memory bound holds below it on a
    # machine of less than 100,000 x 64 kB = 6.4 GB (test_check_memory_... covers it).
    assert (
        "--replicates (over " in line and "= 1000000000: must be an integer in [1, 100000]" in line
    )


def test_a_campaign_grid_beyond_memory_is_refused_before_its_members_are_built(tmp_path, capsys):
    # Enough members for any machine's memory: seeds x 200 likelihoods x 2 priors.
    memory = limits.machine_memory()
    assert memory is not None
    members = memory // limits.RUN_MEMBER_BYTES + 1
    seeds = math.ceil(members / 400)
    lines = [
        'name = "huge"',
        'datasets = ["paper-table1"]',
        'priors = ["weakly-informative", "pdms-literature"]',
        "seeds = [" + ", ".join(map(str, range(seeds))) + "]",
    ]
    for k in range(200):
        lines += [
            f"[likelihoods.n{k}]",
            'observables = ["F"]',
            f'F = {{ family = "normal", sigma = {0.1 + k / 1000}, sigma_unit = "N" }}',
        ]
    path = tmp_path / "huge.toml"
    path.write_text("\n".join(lines) + "\n")
    line = _refused(["campaign", str(path), "--no-progress"], tmp_path, capsys)
    assert f"{path}: members (datasets x designs x priors x likelihoods x seeds) = " in line
    assert f"= {400 * seeds}: planned members take" in line and "os.sysconf" in line


def test_a_sweep_of_100000_values_is_refused_by_the_time_budget(tmp_path, capsys):
    # 100,000 designs x 4000 draws x 600 points x 4e-8 s = 9.6e3 s, beyond the hour.
    values = ", ".join(str(10 + (k % 90)) for k in range(100_000))
    path = tmp_path / "c.toml"
    path.write_text(
        'name = "c"\nmode = "transfer"\n[calibration]\nrun = "nowhere"\n'
        '[[designs]]\nlabel = "a"\nunits = "um"\nD_e = 20\n'
        f'[sweep]\nfield = "D_e"\nunits = "um"\nvalues = [{values}]\n'
    )
    line = _refused(["compare", str(path)], tmp_path, capsys)
    assert f"{path}: designs and [sweep] values = 100001: designs of 4000 draws x 600" in line
    assert "budget of 3600 s of a command; allowed: 2 <= value <= 37500" in line, line


def test_a_million_row_data_file_is_refused_before_it_is_parsed(tmp_path, capsys):
    data = tmp_path / "big.csv"
    rows = "".join(f"{30 + k * 1e-4:.4f},1.0\n" for k in range(1_000_000))
    data.write_text("U [um],F [N]\n" + rows)
    run_file = write_fault_run(tmp_path, name="big")
    text = run_file.read_text().replace('dataset = "paper-table1"', f'dataset = "{data}"')
    run_file.write_text(text)
    line = _refused(["run", str(run_file), "--no-progress"], tmp_path, capsys)
    assert f"{data}: lines after the header = 1000000: data rows (posterior.nc keeps" in line
    assert "about 3 times that at the peak" in line and "os.sysconf" in line


def test_a_nested_monte_carlo_beyond_memory_is_refused(tmp_path, capsys):
    (tmp_path / "s.toml").write_text('[design]\nbase = "paper"\n')
    path = tmp_path / "p.toml"
    path.write_text(
        'name = "p"\n[belief]\nprior = "weakly-informative"\nsensor = "s.toml"\n'
        '[candidates]\nunits = "um"\ndepths = [30, 60]\n[budget]\nreadings = 2\n'
        "[monte_carlo]\nouter = 100000\ninner = 100000\nmax_outer = 400000\nthreads = 64\n"
    )
    line = _refused(["plan", str(path)], tmp_path, capsys)
    assert "monte_carlo.inner x max_outer x threads = 2560000000000: pairs of draws" in line


@pytest.fixture(scope="module")
def finished(tmp_path_factory):
    folder = tmp_path_factory.mktemp("limits")
    # One checkpoint of 50 steps: a finished run to read, the shortest the sampler allows.
    return run(write_fault_run(folder, max_steps=50), out=folder / "run").directory


def test_readings_are_read_in_memory_of_the_file_not_of_its_lines(tmp_path):
    # 10^5 readings in a 200 kB file: a list of every line and value (the reader before)
    # holds over 100 bytes per line, 16 MB; the stream holds the file's bytes (read into
    # a buffer of the largest file allowed) and its text.
    path = tmp_path / "r.csv"
    path.write_text("dC [fF]\n" + "2\n" * 100_000)
    size = path.stat().st_size
    tracemalloc.start()
    try:
        quantity, unit, values = readout.iter_values_csv(path)
        count = sum(1 for _ in values)
        peak = tracemalloc.get_traced_memory()[1]
    finally:
        tracemalloc.stop()
    assert (quantity, unit, count) == ("dC", "fF", 100_000)
    assert peak < readout.MAX_READINGS_BYTES + 4 * size, (peak, size)


def test_streamed_predictions_equal_one_batch_and_a_bad_line_prints_nothing(
    finished, tmp_path, capsys, monkeypatch
):
    values = [1.5, 2.0, 0.0, 2.5, 3.0, 3.5, 4.0]
    batch = readout.forces_from_capacitances(finished, values, seed=3)
    monkeypatch.setattr(readout, "STREAM_CHUNK", 2)  # four chunks of the seven
    streamed = list(readout.iter_forces_from_capacitances(finished, iter(values), seed=3))
    # The table of the whole batch holds the streamed rows (NaN where a refused one has none).
    assert batch.equals(pd.DataFrame.from_records(streamed, columns=batch.columns))
    path = tmp_path / "r.csv"
    path.write_text("dC [fF]\n" + "\n".join(map(str, values)) + "\n")
    assert main(["predict", str(finished), "--dC-file", str(path), "--json", "--seed", "3"]) == 0
    printed = json.loads(capsys.readouterr().out)
    assert [r["median"] for r in printed if r["status"] == "ok"] == list(
        batch["median"][batch["status"] == "ok"]
    )
    assert np.all(np.isfinite([r["median"] for r in printed if r["status"] == "ok"]))
    path.write_text("dC [fF]\n" + "2.0\n" * 5 + "two\n")
    assert main(["predict", str(finished), "--dC-file", str(path)]) == 2
    out, err = capsys.readouterr()
    assert out == "" and "line 7: 'two' is not a number" in one_line(err)
