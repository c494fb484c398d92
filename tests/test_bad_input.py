"""Bad input at the command line: one clear line, exit status 2, nothing written.

Every case goes through ``bayes_tactile.cli.app.main`` (a few through the installed
``bayes-tactile`` script in a subprocess): the error is exactly one line on stderr
that names the file, the line or key, and what is allowed; stdout stays empty; the
folder holding the inputs is byte for byte the same afterwards (no run directory,
no lock file, no temporary file). The loaders' own messages are tested in
test_data.py and test_priors.py; these tests are about what reaches the user.

Input is data, never code: no config value is evaluated, names of outputs cannot
leave the folder they belong in, and the package source calls nothing that could
execute or unpickle a value (an AST scan).
"""

from __future__ import annotations

import ast
import dataclasses
import json
import subprocess
import sys
import textwrap
from pathlib import Path

import pytest
from hypothesis import HealthCheck, assume, given, settings
from hypothesis import strategies as st

import bayes_tactile
from bayes_tactile.cli.app import main
from bayes_tactile.data.csv_reader import load_dataset
from bayes_tactile.data.measurements import DataError
from bayes_tactile.io.errors import ConfigError
from bayes_tactile.workflows.config import load_run_config
from bayes_tactile.workflows.run import run_directory

from .calib_helpers import toml_value
from .fault_helpers import FAULT_LIKELIHOOD, FAULT_SAMPLER, one_line, tree

SCRIPT = Path(sys.executable).with_name("bayes-tactile")

TABLE1_CSV = """\
# name: table1-copy
# dC_convention: C0 - C
U [um],F [N],dC [fF]
30,0.9021,1.3710
60,1.7351,2.5004
90,1.5792,3.0618
120,3.4213,3.8438
150,4.2637,4.6920
"""


def _toml_literal(value) -> str:
    if isinstance(value, float):
        if value != value:
            return "nan"
        if value in (float("inf"), float("-inf")):
            return "inf" if value > 0 else "-inf"
        return repr(value)
    if isinstance(value, str):
        return json.dumps(value)  # a JSON string is a TOML basic string (\n, \uXXXX escapes)
    return toml_value(value)


def run_toml(
    *,
    name: str = "bad-input",
    dataset: str = "data.csv",
    prior: str = "weakly-informative",
    likelihood: dict | None = None,
    sampler: dict | None = None,
    top: str = "",
    extra: str = "",
) -> str:
    lines = [top + f"name = {_toml_literal(name)}", "[data]", f"dataset = {_toml_literal(dataset)}"]
    lines += ["[prior]", f"file = {_toml_literal(prior)}"]
    for obs, table in (FAULT_LIKELIHOOD if likelihood is None else likelihood).items():
        lines.append(f"[likelihood.{obs}]")
        lines += [f"{k} = {toml_value(v)}" for k, v in table.items()]
    lines.append("[sampler]")
    lines += [f"{k} = {toml_value(v)}" for k, v in {**FAULT_SAMPLER, **(sampler or {})}.items()]
    return "\n".join(lines) + "\n" + extra


@pytest.fixture
def inputs(tmp_path):
    """A folder with a valid data file and run file; each test spoils one thing."""
    (tmp_path / "data.csv").write_text(TABLE1_CSV, encoding="utf-8")
    (tmp_path / "run.toml").write_text(run_toml(), encoding="utf-8")
    return tmp_path


def refused(argv, root, capsys, prefix="bayes-tactile run: error: "):
    """Run the CLI; check status 2, one line on stderr, nothing on stdout, ``root`` unchanged."""
    before = tree(root)
    status = main([str(a) for a in argv])
    captured = capsys.readouterr()
    assert status == 2, captured
    assert captured.out == ""
    line = one_line(captured.err)
    assert line.startswith(prefix), line
    assert tree(root) == before
    return line


def expect(line, *fragments):
    for fragment in fragments:
        assert fragment in line, (fragment, line)


# --------------------------------------------------------------------------------------
# Data files
# --------------------------------------------------------------------------------------

CONV = "# dC_convention: C0 - C\n"

BAD_DATA = {
    "missing columns": ("U [um]\n30\n60\n", ["line 1", "need at least one of the columns F, dC"]),
    "renamed column": (
        "U [um],Force [N]\n30,0.9\n",
        ["line 1", "unknown column 'Force'", "allowed: ['C', 'F', 'U', 'dC'] with a unit"],
    ),
    "missing unit": ("U,F [N]\n30,0.9\n", ["line 1", "must be 'NAME [UNIT]'"]),
    "unknown unit": ("U [inch],F [N]\n30,0.9\n", ["line 1", "unknown unit 'inch' for U", "'um'"]),
    "micrometres written as metres": (
        "U [m],F [N]\n30,0.9\n60,1.7\n",
        # The value as written and in the file's unit, not 3e-05 m.
        ["line 2: U = 30 m is outside the model's domain", "check the unit in the U column's"],
    ),
    "metres written as micrometres": (
        "U [um],F [N]\n3e-05,0.9\n6e-05,1.7\n",
        # Would converge, to a q thousands of times too large (design_checks.py).
        ["line 3: the deepest displacement is U = 6e-05 um, below 0.0001 H", "U column's"],
    ),
    "NaN": ("U [um],F [N]\n30,0.9\n60,NaN\n", ["line 3", "F = 'NaN' is not a finite number"]),
    "infinity": ("U [um],F [N]\n30,inf\n", ["line 2", "F = 'inf' is not a finite number"]),
    "text in a number": (
        "U [um],F [N]\n30,0.9\n60,1.7 N\n",
        ["line 3", "F = '1.7 N' is not a number"],
    ),
    "digits with an underscore": (
        "U [um],F [N]\n30,0.9\n6_0,1.7\n",
        ["line 3", "U = '6_0' is not a number"],
    ),
    "full-width digits": ("U [um],F [N]\n\uff13\uff10,0.9\n", ["line 2", "is not a number"]),
    "decimal comma": ("U [um],F [N]\n30,0,9\n", ["line 2", "3 values, expected 2 (U, F)"]),
    "semicolons": ("U [um];F [N]\n30;0.9\n", ["line 1", "columns are separated by commas"]),
    "decreasing displacement": (
        "U [um],F [N]\n30,0.9\n90,1.6\n60,1.7\n",
        ["line 4: U = 60 um is below the previous 90 um (line 3)", "must not decrease"],
    ),
    "negative force": ("U [um],F [N]\n30,0.9\n60,-1.7\n", ["line 3: F = -1.7 N;"]),
    "wrong dC sign convention": (
        "# dC_convention: C - C0\nU [um],dC [fF]\n30,1.37\n60,2.5\n",
        [
            "line 1: '# dC_convention: C - C0' makes C - C0 positive at 2 of 2 points",
            "write '# dC_convention: C0 - C'",
        ],
    ),
    "negative displacement": ("U [um],F [N]\n-30,0.9\n", ["line 2", "must be positive"]),
    "dC without its sign convention": (
        "U [um],dC [fF]\n30,1.3\n",
        ["'dC_convention' = None", "'# dC_convention: C - C0' or '# dC_convention: C0 - C'"],
    ),
    "empty file": ("", ["empty file", "expected a header such as 'U [um],F [N],dC [fF]'"]),
    "header only": (CONV + "U [um],F [N],dC [fF]\n", ["no data rows after the header"]),
    "not UTF-8": (b"U [um],F [N]\n30,0.9\xff\n", ["not UTF-8 text"]),
}


@pytest.mark.parametrize("command", ["run", "fit"])
@pytest.mark.parametrize("case", list(BAD_DATA))
def test_bad_data_file(case, command, inputs, capsys):
    content, fragments = BAD_DATA[case]
    data = inputs / "data.csv"
    if isinstance(content, bytes):
        data.write_bytes(content)
    else:
        data.write_text(content, encoding="utf-8")
    argv = ["run", inputs / "run.toml"] if command == "run" else ["fit", "--data", data]
    line = refused(argv, inputs, capsys, prefix=f"bayes-tactile {command}: error: {data}: ")
    expect(line, *fragments)


def test_a_bom_from_a_spreadsheet_is_not_part_of_the_header(inputs):
    data = inputs / "data.csv"
    data.write_bytes(b"\xef\xbb\xbf" + TABLE1_CSV.encode())
    assert load_dataset(data).n == 5


def test_huge_data_file_is_refused_before_it_is_read(inputs, capsys):
    data = inputs / "data.csv"
    with open(data, "wb") as fh:
        fh.truncate(60_000_000)  # sparse: no disk space used, no bytes read
    line = refused(["run", inputs / "run.toml"], inputs, capsys)
    assert line.endswith(f"{data}: file is 60000000 bytes; data files are limited to 50000000")


@pytest.mark.parametrize("command", ["run", "fit"])
def test_data_path_that_is_a_directory_or_missing(command, inputs, capsys):
    for target, reason in (
        (inputs / "folder", "is a directory; give a data file (CSV)"),
        (inputs / "absent.csv", "data file not found (built-in datasets: ['paper-table1'])"),
    ):
        if target.name == "folder":
            target.mkdir(exist_ok=True)
        (inputs / "run.toml").write_text(run_toml(dataset=target.name), encoding="utf-8")
        argv = ["run", inputs / "run.toml"] if command == "run" else ["fit", "--data", target]
        line = refused(argv, inputs, capsys, prefix=f"bayes-tactile {command}: error: {target}: ")
        expect(line, reason)


_TOKENS = ["30", "60", "0.9", "-1", "0", "nan", "1e400", "x", "", " ", ",", "1_0", "\uff13", "1e-6"]


@st.composite
def spoiled_table(draw):
    """Table 1 with a few rows dropped, repeated, swapped or with a cell replaced."""
    header, rows = "U [um],F [N],dC [fF]", [line.split(",") for line in TABLE1_CSV.splitlines()[3:]]
    for _ in range(draw(st.integers(1, 4))):
        action = draw(st.sampled_from(["drop", "repeat", "swap", "cell", "header"]))
        i = draw(st.integers(0, max(len(rows) - 1, 0)))
        if action == "drop" and rows:
            rows.pop(i)
        elif action == "repeat" and rows:
            rows.insert(i, list(rows[i]))
        elif action == "swap" and len(rows) > 1:
            rows[i], rows[i - 1] = rows[i - 1], rows[i]
        elif action == "cell" and rows:
            rows[i][draw(st.integers(0, 2))] = draw(st.sampled_from(_TOKENS))
        elif action == "header":
            header = draw(
                st.sampled_from(
                    [
                        "U [um],F [N]",
                        "U [mm],F [N],dC [fF]",
                        "U [um],F,dC [fF]",
                        "u [um],F [N],dC [fF]",
                        "U [um],F [N],dC [fF],x [1]",
                    ]
                )
            )
    return CONV + header + "\n" + "".join(",".join(r) + "\n" for r in rows)


@settings(
    max_examples=60,
    suppress_health_check=[HealthCheck.function_scoped_fixture, HealthCheck.filter_too_much],
)
@given(text=spoiled_table())
def test_any_spoiled_table_is_refused_with_the_loaders_message(inputs, capsys, text):
    data = inputs / "data.csv"
    data.write_text(text, encoding="utf-8")
    try:
        dataset = load_dataset(data)
    except DataError as err:
        message = str(err)
    else:
        # Loadable (still increasing, finite): the run refuses only if U leaves the domain.
        assume(dataset.U.max() > 7e-4)
        message = None
    line = refused(["run", inputs / "run.toml"], inputs, capsys)
    if message is not None:
        assert line == f"bayes-tactile run: error: {message}"
    assert line.startswith(f"bayes-tactile run: error: {data}: ")


# --------------------------------------------------------------------------------------
# Prior files
# --------------------------------------------------------------------------------------

MATERIAL = """
[C1]
distribution = "normal"
mu = 140.5
sigma = 40
unit = "kPa"
[C2]
distribution = "normal"
mu = -79.06
sigma = 40
unit = "kPa"
[q]
distribution = "lognormal"
median = 0.25
sigma = 0.5
unit = "1"
[gamma]
distribution = "normal"
mu = -0.27
sigma = 0.2
unit = "1"
"""

BAD_PRIORS = {
    "unknown key": (
        MATERIAL.replace("sigma = 40\n", "sigma = 40\nmean = 3\n", 1),
        ["[C1] unknown key(s) ['mean']", "allowed"],
    ),
    "unknown parameter": (
        MATERIAL + '[E]\nfixed = 1\nunit = "Pa"\n',
        ["unknown parameter table [E]", "allowed"],
    ),
    "string for a number": (
        MATERIAL.replace("sigma = 40", 'sigma = "40"', 1),
        ["C1.sigma = '40': must be a number"],
    ),
    "impossible bounds": (
        MATERIAL.replace(
            'distribution = "normal"\nmu = -0.27\nsigma = 0.2',
            'distribution = "uniform"\nlower = 2\nupper = 1',
        ),
        ["[gamma] uniform: lower = 2.0 >= upper = 1.0"],
    ),
    "q allowed to be negative": (
        MATERIAL.replace(
            'distribution = "lognormal"\nmedian = 0.25', 'distribution = "normal"\nmu = 0.25'
        ),
        ["[q]", "includes q <= 0"],
    ),
    "a prior that excludes mu0 > 0": (
        MATERIAL.replace(
            'distribution = "normal"\nmu = 140.5\nsigma = 40',
            'distribution = "uniform"\nlower = 0\nupper = 10',
            1,
        ).replace(
            'distribution = "normal"\nmu = -79.06\nsigma = 40',
            'distribution = "uniform"\nlower = 50\nupper = 100',
            1,
        ),
        ["[C1]", "[C2]", "P(mu0 = C1 - C2 > 0) = 0 < 0.0001", "centre C1 above C2"],
    ),
    "invalid TOML": ("[C1\n", ["invalid TOML"]),
    "an empty file": ("", ["missing required parameter table [C1] (or [C10])"]),
}


@pytest.mark.parametrize("case", list(BAD_PRIORS))
def test_bad_prior_file(case, inputs, capsys):
    text, fragments = BAD_PRIORS[case]
    prior = inputs / "prior.toml"
    prior.write_text(textwrap.dedent(text), encoding="utf-8")
    (inputs / "run.toml").write_text(run_toml(prior="prior.toml"), encoding="utf-8")
    line = refused(
        ["run", inputs / "run.toml"], inputs, capsys, prefix=f"bayes-tactile run: error: {prior}: "
    )
    expect(line, *fragments)


def test_prior_file_missing_or_a_directory(inputs, capsys):
    (inputs / "priors").mkdir()
    for target, reason in (
        ("absent.toml", "prior file not found"),
        ("priors", "is a directory; give a prior file"),
    ):
        (inputs / "run.toml").write_text(run_toml(prior=target), encoding="utf-8")
        line = refused(
            ["run", inputs / "run.toml"],
            inputs,
            capsys,
            prefix=f"bayes-tactile run: error: {inputs / target}: ",
        )
        expect(line, reason)


def test_a_noise_scale_the_likelihood_samples_must_have_a_prior(inputs, capsys):
    (inputs / "prior.toml").write_text(MATERIAL, encoding="utf-8")
    likelihood = {"F": {"family": "normal", "sigma": "sampled"}}
    (inputs / "run.toml").write_text(
        run_toml(prior="prior.toml", likelihood=likelihood), encoding="utf-8"
    )
    line = refused(["run", inputs / "run.toml"], inputs, capsys)
    expect(line, str(inputs / "prior.toml"), "sigma_F")


def test_data_where_the_prior_has_no_mass_is_refused_before_anything_is_written(inputs, capsys):
    # A noise scale so small that every prior draw's residuals overflow: the
    # log-posterior is -inf wherever the prior has mass, so the sampler cannot start.
    likelihood = {**FAULT_LIKELIHOOD, "F": {"family": "normal", "sigma": 1e-200, "sigma_unit": "N"}}
    (inputs / "run.toml").write_text(run_toml(likelihood=likelihood), encoding="utf-8")
    line = refused(["run", inputs / "run.toml"], inputs, capsys)
    expect(
        line,
        str(inputs / "run.toml"),
        "the log-posterior is -inf at all 2000 draws from the prior",
        "widen the prior or the noise scale",
    )


# --------------------------------------------------------------------------------------
# Run files
# --------------------------------------------------------------------------------------

BAD_RUNS = {
    "unknown top-level key": (
        run_toml(top='nmae = "x"\n'),
        ["unknown key(s) ['nmae']", "allowed: ['data'"],
    ),
    "unknown sampler key": (
        run_toml(sampler={"walker": 8}),
        ["unknown key(s) ['walker'] in [sampler]", "'walkers'"],
    ),
    "walkers as text": (
        run_toml(sampler={"walkers": "8"}),
        ["sampler.walkers = '8': must be an integer >= 2"],
    ),
    "walkers as a float": (
        run_toml(sampler={"walkers": 8.0}),
        ["sampler.walkers = 8.0: must be an integer"],
    ),
    "odd walkers": (run_toml(sampler={"walkers": 9}), ["sampler.walkers = 9: must be even"]),
    "too few walkers for the parameters": (
        run_toml(sampler={"walkers": 6}),
        [
            "sampler.walkers = 6: emcee needs at least 2 * 4 = 8 walkers",
            "['C1', 'C2', 'q', 'gamma']",
        ],
    ),
    "negative seed": (
        run_toml(sampler={"seed": -1}),
        ["sampler.seed = -1: must be a non-negative integer"],
    ),
    "progress as text": (
        run_toml(sampler={"progress": "yes"}),
        ["sampler.progress = 'yes': must be true or false"],
    ),
    "chunk not a multiple of check_every": (
        run_toml(sampler={"chunk": 75}),
        ["sampler.chunk = 75 must be a multiple of sampler.check_every = 50"],
    ),
    "step cap below one chunk": (
        run_toml(sampler={"max_steps": 10}),
        ["sampler.max_steps = 10 is below sampler.chunk = 50"],
    ),
    "zero tau factor": (
        run_toml(sampler={"tau_factor": 0}),
        ["sampler.tau_factor = 0: must be a positive number"],
    ),
    "unknown stopping rule": (
        run_toml(sampler={"stop": "tau"}),
        ["sampler.stop = 'tau'; allowed: 'ess'"],
    ),
    "the tau-stable rule": (
        run_toml(sampler={"stop": "tau-stable"}),
        ["sampler.stop = 'tau-stable'; allowed: 'ess'"],
    ),
    "tau_rtol": (
        run_toml(sampler={"tau_rtol": 0.01}),
        ["unknown key(s) ['tau_rtol'] in [sampler]"],
    ),
    "zero ESS target": (
        run_toml(sampler={"ess_target": 0}),
        ["sampler.ess_target = 0: must be a positive number"],
    ),
    "unknown moves": (
        run_toml(sampler={"moves": "hmc"}),
        ["sampler.moves = 'hmc'; allowed: 'adaptive', 'de-snooker', 'stretch'"],
    ),
    "sampler not a table": (
        "sampler = 3\n" + run_toml().split("[sampler]")[0],
        ["[sampler] must be a table"],
    ),
    "no data table": (
        run_toml().replace('[data]\ndataset = "data.csv"\n', ""),
        ["[data] needs 'dataset'"],
    ),
    "dataset not a string": (
        run_toml().replace('dataset = "data.csv"', "dataset = 5"),
        ["data.dataset = 5: must be a non-empty string"],
    ),
    "description not a string": (
        run_toml(extra="").replace('name = "bad-input"', 'name = "bad-input"\ndescription = 3'),
        ["description = 3: must be a string"],
    ),
    "unknown design key": (
        run_toml(extra="[design]\nD_q = 3\n"),
        ["unknown design key(s) ['D_q']", "'D_e'"],
    ),
    "unknown likelihood family": (
        run_toml(likelihood={"F": {"family": "cauchy"}}),
        ["likelihood.F.family = 'cauchy'; allowed: 'normal', 'student_t'"],
    ),
    "invalid TOML": ('name = "x"\n[data\n', ["invalid TOML", "line 2"]),
    "an empty file": ("", ["name = None: must be 1-100 characters"]),
}


@pytest.mark.parametrize("case", list(BAD_RUNS))
def test_bad_run_file(case, inputs, capsys):
    text, fragments = BAD_RUNS[case]
    run_file = inputs / "run.toml"
    run_file.write_text(text, encoding="utf-8")
    line = refused(
        ["run", run_file], inputs, capsys, prefix=f"bayes-tactile run: error: {run_file}"
    )
    expect(line, *fragments)


def test_run_file_not_utf8_too_large_missing_or_a_directory(inputs, capsys):
    run_file = inputs / "run.toml"
    run_file.write_bytes(b'name = "caf\xe9"\n')
    expect(refused(["run", run_file], inputs, capsys), f"{run_file}: not UTF-8 text")
    with open(run_file, "wb") as fh:
        fh.truncate(2_000_000)
    expect(
        refused(["run", run_file], inputs, capsys),
        f"{run_file}: larger than 1000000 bytes; a run file is limited to 1000000",
    )
    expect(
        refused(["run", inputs / "absent.toml"], inputs, capsys),
        f"{inputs / 'absent.toml'}: run file not found",
    )
    expect(
        refused(["run", inputs], inputs, capsys),
        f"{inputs}: is a directory; give a run file",
    )


# --------------------------------------------------------------------------------------
# Command-line arguments
# --------------------------------------------------------------------------------------

BAD_ARGUMENTS = {
    "no subcommand": ([], "bayes-tactile: error: the following arguments are required: SUBCOMMAND"),
    "unknown subcommand": (
        ["calibrate"],
        "bayes-tactile: error: argument SUBCOMMAND: invalid choice: 'calibrate'",
    ),
    "run without a file": (
        ["run"],
        "bayes-tactile run: error: the following arguments are required: config",
    ),
    "unknown flag": (
        ["run", "{run}", "--forse"],
        "bayes-tactile run: error: unrecognized arguments: --forse",
    ),
    "bad choice": (
        ["run", "{run}", "--if-finished", "maybe"],
        "argument --if-finished: invalid choice: 'maybe'",
    ),
    "flag without its value": (["run", "{run}", "--out"], "argument --out: expected one argument"),
    "unknown fit flag": (
        ["fit", "--dat", "x.csv"],
        "bayes-tactile fit: error: unrecognized arguments: --dat",
    ),
}


@pytest.mark.parametrize("case", list(BAD_ARGUMENTS))
def test_bad_arguments_give_one_line(case, inputs, capsys):
    argv, message = BAD_ARGUMENTS[case]
    argv = [a.format(run=inputs / "run.toml") for a in argv]
    line = refused(argv, inputs, capsys, prefix="bayes-tactile")
    expect(line, message, "--help)")


def test_out_that_is_a_file(inputs, capsys):
    target = inputs / "results.txt"
    target.write_text("keep me\n")
    line = refused(["run", inputs / "run.toml", "--out", target], inputs, capsys)
    expect(
        line,
        f"{target}: a file, not a folder; give a new or empty folder as the run directory",
        "(nothing was written)",
    )


def test_design_file_missing(inputs, capsys):
    line = refused(
        ["fit", "--design", inputs / "absent.toml"],
        inputs,
        capsys,
        prefix="bayes-tactile fit: error: ",
    )
    expect(line, str(inputs / "absent.toml"))


def test_finished_run_is_refused_without_force(inputs, capsys):
    from bayes_tactile.workflows.run import run

    run(inputs / "run.toml")
    line = refused(["run", inputs / "run.toml"], inputs, capsys)
    expect(line, "holds a finished run (summary.json); pass --force")


SUBPROCESS_CASES = {
    "missing run file": (["run", "{dir}/absent.toml"], "{dir}/absent.toml: run file not found"),
    "bad flag": (["run", "{dir}/run.toml", "--bogus"], "unrecognized arguments: --bogus"),
    "text in the data": (
        ["fit", "--data", "{dir}/bad.csv"],
        "{dir}/bad.csv: line 3: F = 'heavy' is not a number",
    ),
    "a directory as data": (
        ["fit", "--data", "{dir}"],
        "{dir}: is a directory; give a data file (CSV)",
    ),
    "out is a file": (
        ["run", "{dir}/run.toml", "--out", "{dir}/data.csv"],
        "{dir}/data.csv: a file, not a folder; give a new or empty folder",
    ),
}


@pytest.mark.parametrize("case", list(SUBPROCESS_CASES))
def test_installed_script_gives_one_line_and_status_2(case, inputs):
    (inputs / "bad.csv").write_text("U [um],F [N]\n30,0.9\n60,heavy\n", encoding="utf-8")
    argv, message = SUBPROCESS_CASES[case]
    before = tree(inputs)
    proc = subprocess.run(
        [str(SCRIPT), *(a.format(dir=inputs) for a in argv)],
        capture_output=True,
        text=True,
        timeout=120,
        cwd=inputs,
    )
    assert proc.returncode == 2, proc
    assert proc.stdout == ""
    assert message.format(dir=inputs) in one_line(proc.stderr)
    assert "Traceback" not in proc.stderr
    assert tree(inputs) == before


# --------------------------------------------------------------------------------------
# Property: random [sampler] tables are accepted or refused with a ConfigError
# --------------------------------------------------------------------------------------

_SAMPLER_KEYS = [
    f.name for f in dataclasses.fields(bayes_tactile.workflows.config.SamplerSettings)
] + [
    "walker",
    "steps",
]
_VALUES = st.one_of(
    st.integers(-(2**63), 2**63 - 1),
    st.floats(allow_nan=True, allow_infinity=True),
    st.booleans(),
    st.text(max_size=10),
    st.sampled_from(["de-snooker", "stretch", 100, 1000, 50, 8, 16]),
    st.lists(st.integers(), max_size=3),
)


@settings(max_examples=150, suppress_health_check=[HealthCheck.function_scoped_fixture])
@given(table=st.dictionaries(st.sampled_from(_SAMPLER_KEYS), _VALUES, max_size=4))
def test_random_sampler_tables_are_accepted_or_refused_with_file_and_key(inputs, table):
    body = {**FAULT_SAMPLER, **table}
    text = run_toml(sampler={}).split("[sampler]")[0] + "[sampler]\n"
    text += "".join(f"{k} = {_toml_literal(v)}\n" for k, v in body.items())
    run_file = inputs / "run.toml"
    run_file.write_text(text, encoding="utf-8")
    try:
        cfg = load_run_config(run_file)
    except ConfigError as err:
        message = str(err)
        assert message.startswith(f"{run_file}: ") and "\n" not in message
        assert "sampler" in message or "invalid TOML" in message
        return
    assert cfg.sampler.walkers % 2 == 0 and cfg.sampler.chunk % cfg.sampler.check_every == 0


# --------------------------------------------------------------------------------------
# Output names stay inside their folder
# --------------------------------------------------------------------------------------

ESCAPES = [
    "../escape",
    "..",
    ".",
    "/tmp/escape",
    "a/b",
    "a\\b",
    "run\n",
    "",
    " run",
    ".hidden",
    "x" * 101,
    "\uff52\uff55\uff4e",
    "run\u0000",
    "~",
    "C:escape",
    "$HOME",
    "run/",
]


@pytest.mark.parametrize("name", ESCAPES)
def test_run_names_that_are_not_plain_folder_names_are_refused(name, inputs, capsys):
    (inputs / "run.toml").write_text(run_toml(name=name), encoding="utf-8")
    outside = tree(inputs.parent)
    line = refused(["run", inputs / "run.toml"], inputs, capsys)
    if "\x00" in name:  # refused by the TOML reader, before the name is looked at
        expect(line, "name = ", "a string cannot hold a NUL character")
    else:
        expect(
            line,
            "name = ",
            "must be 1-100 characters of letters, digits",
            "it names the run directory",
        )
    assert tree(inputs.parent) == outside
    assert not Path("/tmp/escape").exists()


@pytest.mark.parametrize("name", ["../escape", "..", ".", "/tmp/escape", "a/b"])
def test_a_parsed_configuration_cannot_name_a_folder_outside_either(name, inputs):
    cfg = dataclasses.replace(load_run_config(inputs / "run.toml"), name=name)
    with pytest.raises(ConfigError, match="it names the run directory"):
        run_directory(cfg)


@settings(max_examples=200)
@given(name=st.text(max_size=12))
def test_every_accepted_name_is_a_child_of_the_run_files_folder(tmp_path_factory, name):
    folder = tmp_path_factory.getbasetemp() / "names"
    folder.mkdir(exist_ok=True)
    run_file = folder / "run.toml"
    run_file.write_text(run_toml(name="ok"), encoding="utf-8")
    cfg = load_run_config(run_file)
    try:
        directory = run_directory(dataclasses.replace(cfg, name=name))
    except ConfigError:
        return
    assert directory.parent == folder.resolve() and directory.name == name


def test_campaign_names_and_labels_stay_inside_the_output_folder(tmp_path):
    from bayes_tactile.workflows.campaign.config import load_campaign

    for bad in (
        'name = "../x"',
        'name = "/tmp/x"',
        'name = "ok"\n[likelihoods."../x"]\nobservables = ["F"]',
    ):
        path = tmp_path / "c.toml"
        path.write_text(
            f'{bad}\ndatasets = ["paper-table1"]\npriors = ["paper-fe"]\n', encoding="utf-8"
        )
        with pytest.raises(ConfigError):
            load_campaign(path)
    assert sorted(p.name for p in tmp_path.iterdir()) == ["c.toml"]


# --------------------------------------------------------------------------------------
# Input is data, never code
# --------------------------------------------------------------------------------------


def _payloads(marker: Path) -> list[str]:
    return [
        f"__import__('pathlib').Path({str(marker)!r}).touch()",
        f"exec(\"open({str(marker)!r}, 'w')\")",
        "__import__('this')",
        "{{7*7}}",
        "$(touch " + str(marker) + ")",
        "!!python/object/apply:os.system ['true']",
    ]


def _string_fields(text: str) -> list[tuple[int, str]]:
    """(line index, key) of every 'key = "string"' line of a TOML text."""
    out = []
    for i, line in enumerate(text.splitlines()):
        if ' = "' in line:
            out.append((i, line.split(" = ")[0]))
    return out


def test_code_in_any_run_file_field_is_a_bad_value_or_plain_text(inputs, capsys):
    marker = inputs.parent / "executed"
    base = run_toml(extra='[design]\nunits = "um"\n').replace(
        'name = "bad-input"\n', 'name = "bad-input"\ndescription = "calibration"\n'
    )
    lines = base.splitlines()
    modules = set(sys.modules)
    refusals = 0
    for i, key in _string_fields(base):
        for payload in _payloads(marker):
            spoiled = list(lines)
            spoiled[i] = f"{key} = {_toml_literal(payload)}"
            run_file = inputs / "run.toml"
            run_file.write_text("\n".join(spoiled) + "\n", encoding="utf-8")
            try:
                cfg = load_run_config(run_file)
            except ValueError:  # ConfigError, or the likelihood's or design's own error
                refusals += 1
                refused(["run", run_file], inputs, capsys)
                continue
            # Accepted only where any text is allowed, kept verbatim as text; a path is
            # then just a file that does not exist.
            if key == "description":
                assert cfg.description == payload
            else:
                assert key in ("dataset", "file"), key
                refused(["run", run_file], inputs, capsys)
                refusals += 1
    assert refusals > 10
    assert not marker.exists()
    assert "this" not in set(sys.modules) - modules


def test_code_in_data_and_prior_files_is_a_bad_value(inputs, capsys):
    marker = inputs.parent / "executed"
    for payload in _payloads(marker):
        data = inputs / "data.csv"
        data.write_text(TABLE1_CSV.replace("0.9021", payload.replace(",", ";")), encoding="utf-8")
        refused(["run", inputs / "run.toml"], inputs, capsys)
        # Metadata is text: kept as the dataset's name, never run.
        data.write_text(TABLE1_CSV.replace("table1-copy", payload), encoding="utf-8")
        assert load_dataset(data).name == payload
        prior = inputs / "prior.toml"
        for old in ('"normal"', "140.5", '"kPa"'):
            prior.write_text(MATERIAL.replace(old, _toml_literal(payload), 1), encoding="utf-8")
            (inputs / "run.toml").write_text(run_toml(prior="prior.toml"), encoding="utf-8")
            refused(["run", inputs / "run.toml"], inputs, capsys)
        (inputs / "data.csv").write_text(TABLE1_CSV, encoding="utf-8")
        (inputs / "run.toml").write_text(run_toml(), encoding="utf-8")
    assert not marker.exists()


#: Calls that run text as code or rebuild objects from bytes.
_FORBIDDEN_CALLS = {"eval", "exec", "compile", "__import__", "breakpoint"}
_FORBIDDEN_MODULES = {
    "pickle",
    "_pickle",
    "cPickle",
    "dill",
    "cloudpickle",
    "marshal",
    "shelve",
    "yaml",
    "jsonpickle",
}


def test_the_package_never_evaluates_or_unpickles():
    root = Path(bayes_tactile.__file__).parent
    problems = []
    for path in sorted(root.rglob("*.py")):
        tree_ = ast.parse(path.read_text(encoding="utf-8"), filename=str(path))
        for node in ast.walk(tree_):
            where = f"{path.relative_to(root)}:{getattr(node, 'lineno', '?')}"
            if isinstance(node, ast.Call):
                func = node.func
                if isinstance(func, ast.Name) and func.id in _FORBIDDEN_CALLS:
                    problems.append(f"{where}: {func.id}()")
                if isinstance(func, ast.Attribute) and func.attr == "import_module":
                    # Only the CLI (its own fixed feature modules), the package face and
                    # the sampler package (each a fixed table of homes) import by name.
                    fixed_homes = ("cli/app.py", "__init__.py", "inference/sampler/__init__.py")
                    if path.relative_to(root).as_posix() not in fixed_homes:
                        problems.append(f"{where}: import_module()")
                if any(
                    k.arg == "allow_pickle"
                    and not (isinstance(k.value, ast.Constant) and k.value.value is False)
                    for k in node.keywords
                ):
                    problems.append(f"{where}: allow_pickle")
            if isinstance(node, ast.Import):
                problems += [
                    f"{where}: import {a.name}"
                    for a in node.names
                    if a.name.split(".")[0] in _FORBIDDEN_MODULES
                ]
            if (
                isinstance(node, ast.ImportFrom)
                and (node.module or "").split(".")[0] in _FORBIDDEN_MODULES
            ):
                problems.append(f"{where}: from {node.module} import")
    assert problems == []


def test_cli_imports_only_its_listed_feature_modules():
    from bayes_tactile.cli import app as cli

    assert all(
        isinstance(m, str) and all(p.isidentifier() for p in m.split("."))
        for m in cli.COMMAND_MODULES
    )
    source = Path(cli.__file__).read_text(encoding="utf-8")
    assert 'importlib.import_module(f"bayes_tactile.{module}")' in source
    assert Path(cli.__file__).parts[-2:] == ("cli", "app.py")


def test_the_package_face_imports_only_its_fixed_homes():
    source = Path(bayes_tactile.__file__).read_text(encoding="utf-8")
    assert 'importlib.import_module(f"bayes_tactile.{_HOME[name]}")' in source
    assert all(
        all(p.isidentifier() for p in home.split(".")) for home in bayes_tactile._HOME.values()
    )


# --------------------------------------------------------------------------------------
# Forces in the wrong unit: warned about, with the header to check
# --------------------------------------------------------------------------------------


@pytest.mark.parametrize(
    "factor, expected",
    [
        (1.0, None),
        (1000.0, "about 224 MPa (least squares of F on the model's force per unit mu0), above"),
        (1e-3, "about 0.224 kPa (least squares of F on the model's force per unit mu0), below"),
    ],
)
def test_forces_in_the_wrong_unit_are_warned_about(factor, expected):
    """The paper's forces (mu0 = 223.7 kPa by least squares, docs/paper.md) in mN under
    'F [N]' imply 224 MPa, beyond any elastomer; in N under 'F [mN]' 224 Pa, softer than
    the softest silicone gel."""
    from bayes_tactile.data.design_checks import force_scale_warnings
    from bayes_tactile.physics.design import PAPER

    table1 = load_dataset("paper-table1")
    dataset = dataclasses.replace(table1, F=table1.F * factor)
    warnings = force_scale_warnings(dataset, PAPER)
    if expected is None:
        assert warnings == []
        return
    (line,) = warnings
    assert expected in line
    assert line.endswith("check the unit in the F column's header")
    simulated = dataclasses.replace(dataset, metadata={**dataset.metadata, "simulated": "true"})
    assert force_scale_warnings(simulated, PAPER) == []
