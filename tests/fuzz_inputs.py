"""Fuzzing every input the command line reads: mutations, readers and the verdict.

Each *kind* of input (run, prior, sensor, data files, comparison, plan, campaign and
SBC files, ``predict`` arguments and batch files) has a valid seed, a Hypothesis
strategy of mutations of it, and the reader the command line calls for it, run up to
the point where the command would start computing. A case ends in one of:

* ``refused``: a :class:`~bayes_tactile.io.errors.UserError` (the CLI's exit 2) whose
  message is one line naming the file (or the argument) -- correct;
* ``accepted``: the reader took the input and every value it returned lies inside
  what the format documents (the kind's *oracle*) -- correct;
* ``silent``: accepted, but the oracle finds a value outside the documented domain;
* ``traceback``: any other exception (the CLI's exit 1, a bug);
* ``hang``: the reader had not answered within :data:`CASE_TIMEOUT` seconds.

The readers run in one worker process (started by a fork server) that is killed
and replaced on a hang: a reader stuck in C code holding the GIL cannot stop a
thread, but a process is stopped by the kill. ``python -m tests.fuzz_inputs`` runs many
more cases than the suite and prints the counts per kind.
"""

from __future__ import annotations

import contextlib
import copy
import dataclasses
import math
import multiprocessing
import queue
import shutil
import string
import tempfile
import tomllib
import traceback
from collections.abc import Callable
from pathlib import Path
from typing import Any

import numpy as np
from hypothesis import strategies as st

ROOT = Path(__file__).resolve().parents[1]
SHIPPED = ROOT / "bayes_tactile" / "shipped"

#: Seconds a reader may take on one case before it counts as a hang. The readers
#: answer in well under a second; the bound only has to separate "slow machine" from
#: "never" (a loop over 10^9 replicates, a regex gone exponential).
CASE_TIMEOUT = 60.0

OUTCOMES = ("refused", "accepted", "traceback", "hang", "silent")

# --------------------------------------------------------------------------------------
# Hostile values
# --------------------------------------------------------------------------------------

HOSTILE_VALUES: list[Any] = [
    0, -1, 1, 2, 3, -0.0, 0.5, -1e-300, 1e-320, 1e308, -1e308, 2**63, -(2**63), 10**400,
    math.nan, math.inf, -math.inf, True, False, "", " ", "x", "nan", "1e3", "\x00",
    "../../etc/passwd", "a" * 5000, "é\u202e", [], [1, 2], [math.nan], ["x"], {}, {"a": 1},
    [[1]], 1.5, 0.999999, 1.000001, 100000, 10**9, -5,
]  # fmt: skip

HOSTILE_CELLS = [
    "", " ", "nan", "NaN", "inf", "-inf", "1e308", "1e309", "-1e308", "1e-400", "0", "-0",
    "1_0", "0x10", "1,5", "\u0663\u0660", "\uff13", "9" * 5000, "1e999999", "--1", "+5",
    "  30  ", "\t", "\"30\"", "'", "\x00", "\ufeff30", "30 um", "-30", "1e-30", "3.0e1",
    "NA", "null", "True", "1/2", ".", "e", "1e", "١٢٣",
]  # fmt: skip

TEXT_NOISE = ["\x00", "\ufeff", "\r", "\r\n", "\u2028", "[", "]", "=", '"', "'''", "#",
              "\\", "\xff", "{", "}", ",", "\t", "\n[a]\n", "\n\n", "é"]  # fmt: skip


@st.composite
def mutated_toml(draw, text: str) -> bytes:
    """A mutation of TOML ``text``: a value replaced, a key dropped or added, a table
    flattened, or a text edit (a line deleted, doubled, cut, noise inserted)."""
    doc = tomllib.loads(text)
    how = draw(st.sampled_from(["value", "value", "value", "drop", "add", "text", "two"]))
    if how in ("value", "two", "drop", "add"):
        for _ in range(2 if how == "two" else 1):
            path = draw(st.sampled_from(list(_leaf_paths(doc))))
            parent = _parent(doc, path)
            if parent is None:
                continue
            if how == "drop":
                del parent[path[-1]]
            elif how == "add":
                target = parent if isinstance(parent, dict) else doc
                target[draw(st.sampled_from(["extra", "Name", "seed ", "x"]))] = draw(
                    st.sampled_from(HOSTILE_VALUES).map(copy.deepcopy)
                )
            else:
                parent[path[-1]] = draw(
                    st.one_of(
                        st.sampled_from(HOSTILE_VALUES).map(copy.deepcopy),
                        st.floats(allow_nan=True, allow_infinity=True),
                        st.integers(-(2**70), 2**70),
                        st.text(max_size=8),
                    )
                )
        try:
            return _dump(doc).encode()
        except Exception:  # noqa: BLE001 - TOML cannot hold it: fall back to a text edit
            pass
    return draw(text_edit(text))


@st.composite
def text_edit(draw, text: str) -> bytes:
    lines = text.splitlines(keepends=True)
    op = draw(st.sampled_from(["delete", "double", "cut", "noise", "swap", "bytes"]))
    i = draw(st.integers(0, max(len(lines) - 1, 0)))
    if op == "delete" and lines:
        del lines[i]
    elif op == "double" and lines:
        lines.insert(i, lines[i])
    elif op == "swap" and len(lines) > 1:
        j = draw(st.integers(0, len(lines) - 1))
        lines[i], lines[j] = lines[j], lines[i]
    elif op == "cut":
        joined = "".join(lines)
        return joined[: draw(st.integers(0, len(joined)))].encode()
    elif op == "bytes":
        joined = "".join(lines).encode()
        k = draw(st.integers(0, len(joined)))
        return joined[:k] + draw(st.binary(min_size=1, max_size=4)) + joined[k:]
    elif lines:
        k = draw(st.integers(0, len(lines[i])))
        noise = draw(st.sampled_from(TEXT_NOISE))
        lines[i] = lines[i][:k] + noise + lines[i][k:]
    return "".join(lines).encode("utf-8", "surrogatepass")


def _leaf_paths(doc: Any, prefix: tuple = ()):
    if isinstance(doc, dict):
        yield prefix  # the table itself may be replaced too
        for key, value in doc.items():
            yield from _leaf_paths(value, (*prefix, key))
    elif isinstance(doc, list):
        yield prefix
        for i, value in enumerate(doc):
            yield from _leaf_paths(value, (*prefix, i))
    else:
        yield prefix


def _parent(doc: Any, path: tuple):
    if not path:
        return None
    node = doc
    for key in path[:-1]:
        node = node[key]
    return node


def _dump(doc: dict) -> str:
    import tomli_w

    return tomli_w.dumps(doc)


@st.composite
def mutated_csv(draw, text: str) -> bytes:
    """A mutation of CSV ``text``: a cell replaced by a hostile token, a header cell or
    comment changed, a row dropped, doubled or given a cell too many, or a text edit."""
    lines = text.splitlines()
    data_rows = [i for i, line in enumerate(lines) if line and not line.startswith("#")]
    header = data_rows[0]
    body = data_rows[1:]
    how = draw(st.sampled_from(["cell", "cell", "cell", "header", "comment", "row", "text"]))
    if how == "cell":
        for _ in range(draw(st.integers(1, 3))):
            i = draw(st.sampled_from(body))
            cells = lines[i].split(",")
            j = draw(st.integers(0, len(cells) - 1))
            cells[j] = draw(
                st.one_of(
                    st.sampled_from(HOSTILE_CELLS),
                    st.floats(allow_nan=True, allow_infinity=True).map(repr),
                    st.text(alphabet=string.printable, max_size=6),
                )
            )
            lines[i] = ",".join(cells)
    elif how == "header":
        cells = lines[header].split(",")
        j = draw(st.integers(0, len(cells) - 1))
        cells[j] = draw(
            st.sampled_from(
                ["U [m]", "U [mm]", "F [mN]", "F [kN]", "dC [pF]", "C [fF]", "C [F]", "U",
                 "U [um]", "F [N]", "dC [fF]", "test", "repeat", "direction", "", "U [um] ",
                 " F [N]", "dC [fF", "C [pF]", "C [aF]"]
            )
        )  # fmt: skip
        lines[header] = ",".join(cells)
    elif how == "comment":
        comment = draw(
            st.sampled_from(
                ["# dC_convention: C - C0", "# dC_convention: C0 - C", "# dC_convention: bogus",
                 "# dC_convention:", "# name:", "# name: " + "x" * 300, "# bayes_tactile dataset v9",
                 "# C0: 1.8 pF", "# units: mm", "#", "# name: a\x00b"]
            )
        )  # fmt: skip
        lines.insert(draw(st.integers(0, header)), comment)
    elif how == "row":
        i = draw(st.sampled_from(body))
        op = draw(st.sampled_from(["drop", "double", "extra", "short", "blank-all"]))
        if op == "drop":
            del lines[i]
        elif op == "double":
            lines.insert(i, lines[i])
        elif op == "extra":
            lines[i] += ",1"
        elif op == "short":
            lines[i] = lines[i].rsplit(",", 1)[0]
        else:
            lines = lines[: header + 1]
    else:
        return draw(text_edit(text + "\n"))
    return ("\n".join(lines) + "\n").encode("utf-8", "surrogatepass")


# --------------------------------------------------------------------------------------
# The inputs shared by every case: a finished run directory
# --------------------------------------------------------------------------------------


@dataclasses.dataclass
class Context:
    """Paths every case may point at: a finished run (compare, plan, predict)."""

    run_dir: Path


def make_context(root: Path) -> Context:
    """A small finished run of Table 1 (seconds: 2 ensembles x 16 walkers x 400 steps)."""
    from bayes_tactile.workflows.run import run

    (root / "run.toml").write_text(
        'name = "fuzz-run"\n[data]\ndataset = "paper-table1"\n[prior]\n'
        'file = "weakly-informative"\n[sampler]\nensembles = 2\nwalkers = 16\n'
        "max_steps = 400\nchunk = 200\ncheck_every = 100\nprior_draws = 500\nseed = 3\n"
        "progress = false\n",
        encoding="utf-8",
    )
    outcome = run(root / "run.toml", out=root / "fuzz-run", progress=False, command=["fuzz"])
    assert outcome.summary is not None
    return Context(outcome.directory)


# --------------------------------------------------------------------------------------
# Kinds: seed, mutation, reader, oracle
# --------------------------------------------------------------------------------------


class Silent(Exception):
    """The oracle's finding: the reader took a value outside the documented domain."""


def _finite_positive(value: float, what: str) -> None:
    if not (isinstance(value, (int, float)) and math.isfinite(value) and value > 0):
        raise Silent(f"{what} = {value!r} accepted")


def check_design(design, what: str) -> None:
    for field in dataclasses.fields(design):
        value = getattr(design, field.name)
        if isinstance(value, float):
            _finite_positive(value, f"{what}.{field.name}")


def check_prior(prior, what: str) -> None:
    draws = prior.sample(np.random.default_rng(0), 200)
    for name, values in draws.items():
        if not np.all(np.isfinite(values)):
            raise Silent(f"{what}: prior draws of {name} not finite")
    logp = prior.log_prob(draws) if hasattr(prior, "log_prob") else None
    if logp is not None and not np.all(np.isfinite(logp)):
        raise Silent(f"{what}: prior log density not finite at its own draws")


def check_dataset(ds, what: str) -> None:
    U = np.asarray(ds.U)
    if U.size == 0 or not np.all(np.isfinite(U)) or np.any(U < 0):
        raise Silent(f"{what}: U = {U!r}")
    for name in ("F", "dC"):
        values = getattr(ds, name, None)
        if values is not None and not np.all(np.isfinite(np.asarray(values, dtype=float))):
            raise Silent(f"{what}: {name} not finite")


def check_sampler(s, what: str) -> None:
    for field in dataclasses.fields(s):
        value = getattr(s, field.name)
        if isinstance(value, float) and not math.isfinite(value):
            raise Silent(f"{what}: sampler.{field.name} = {value!r}")
        if isinstance(value, int) and not isinstance(value, bool) and value < 0:
            raise Silent(f"{what}: sampler.{field.name} = {value!r}")


@dataclasses.dataclass(frozen=True)
class Kind:
    """One kind of input: the file the mutation goes to and the reader of it."""

    name: str
    filename: str
    seed: Callable[[Context], bytes]
    mutate: Callable[[str], st.SearchStrategy[bytes]]
    read: Callable[[Path, Context], None]  # raises UserError, Silent, or returns


def _text(path: Path) -> str:
    return path.read_text(encoding="utf-8")


def _table1_csv() -> str:
    from bayes_tactile.data.csv_reader import BUILTIN_DATASETS

    return (
        ROOT / "bayes_tactile" / "data" / "datasets" / BUILTIN_DATASETS["paper-table1"]
    ).read_text(encoding="utf-8")


RUN_SEED = """\
name = "fuzz"
description = "a run file to mutate"
[data]
dataset = "paper-table1"
[sensor]
file = "sensor.toml"
[prior]
file = "weakly-informative"
[likelihood]
observables = ["F", "dC"]
[likelihood.F]
family = "student_t"
nu = 4
noise = "absolute"
sigma = "sampled"
[likelihood.dC]
family = "normal"
noise = "absolute"
sigma = "sampled"
[sampler]
ensembles = 2
walkers = 16
chunk = 200
max_steps = 400
seed = 1430
"""


def _read_run_file(path: Path, ctx: Context) -> None:
    from bayes_tactile.workflows.config import load_run_config
    from bayes_tactile.workflows.run import _inputs, run_directory

    cfg = load_run_config(path)
    run_directory(cfg, path.parent / "out")
    dataset, prior, _ = _inputs(cfg)
    check_design(cfg.design, str(path))
    check_sampler(cfg.sampler, str(path))
    check_dataset(dataset, str(path))
    check_prior(prior, str(path))
    if not cfg.name.strip():
        raise Silent(f"{path}: empty name")


def _prepare_run_folder(folder: Path) -> None:
    shutil.copy(SHIPPED / "sensors" / "paper-20um.toml", folder / "sensor.toml")


def _read_prior(path: Path, ctx: Context) -> None:
    from bayes_tactile.inference.priors.files import load_prior
    from bayes_tactile.workflows.config import load_run_config
    from bayes_tactile.workflows.run import _inputs

    prior = load_prior(path)
    check_prior(prior, str(path))
    # What a run does with it: the run file below points at the mutated prior.
    run_file = path.parent / "prior-run.toml"
    run_file.write_text(
        RUN_SEED.replace('"weakly-informative"', f'"{path.name}"').replace(
            'file = "sensor.toml"\n', 'file = "sensor.toml"\n'
        ),
        encoding="utf-8",
    )
    _inputs(load_run_config(run_file))


def _read_sensor(path: Path, ctx: Context) -> None:
    from bayes_tactile.physics.design import load_sensor

    spec = load_sensor(path)
    check_design(spec.design, str(path))


def _read_data(design_file: str) -> Callable[[Path, Context], None]:
    def read(path: Path, ctx: Context) -> None:
        from bayes_tactile.data.csv_reader import load_dataset
        from bayes_tactile.data.design_checks import check_against_design
        from bayes_tactile.physics.design import load_sensor

        dataset = load_dataset(path)
        check_against_design(dataset, load_sensor(SHIPPED / "sensors" / design_file).design)
        check_dataset(dataset, str(path))

    return read


def _compare_seed(ctx: Context) -> bytes:
    text = _text(SHIPPED / "runs" / "compare-gaps.toml")
    return text.replace('run = "paper-table1"', f"run = {str(ctx.run_dir)!r}").encode()


def _read_compare(path: Path, ctx: Context) -> None:
    from bayes_tactile.workflows.compare.compute import read_inputs
    from bayes_tactile.workflows.compare.config import load_compare_config

    cfg = read_inputs(load_compare_config(path)).config  # designs on the run's sensor
    for spec in cfg.designs:
        check_design(spec.design, str(path))
    m = cfg.metrics
    for field in dataclasses.fields(m):
        value = getattr(m, field.name)
        if isinstance(value, float) and not math.isfinite(value):
            raise Silent(f"{path}: metrics.{field.name} = {value!r}")


PLAN_SEED = """\
name = "fuzz-plan"
[belief]
prior = "weakly-informative"
sensor = "sensor.toml"
[candidates]
units = "um"
start = 10
stop = 200
count = 5
[budget]
readings = 2
[target]
parameters = ["mu0", "q_eps_r", "gamma"]
[monte_carlo]
outer = 100
inner = 100
max_outer = 200
max_se_fraction = 0.25
seed = 2027
"""

PLAN_DESIGN_SEED = """\
name = "fuzz-plan-sensor"
[belief]
prior = "weakly-informative"
sensor = "sensor.toml"
[monte_carlo]
seed = 2027
[spec]
force_range = [0.5, 2.0]
resolution = 0.05
capacitance_noise = 0.05
dynamic_range = 2.0
sensitivity_fraction = 0.5
[designs]
assumptions = ["transfer", "trend"]
trend_sd = 1.0
outer = 100
inner = 100
[[designs.list]]
label = "paper"
units = "um"
D_e = 20
[designs.sweep]
field = "D_e"
units = "um"
values = [10, 30, 50]
[designs.calibration]
units = "um"
depths = [30, 60, 90]
"""

PLAN_FORCE_SEED = (
    PLAN_SEED.replace(
        'parameters = ["mu0", "q_eps_r", "gamma"]',
        "force_interval = {range = [0.5, 4.0], forces = 4, level = 0.90}",
    )
    .replace('prior = "weakly-informative"\n', "run = RUN_DIR\n")
    .replace('sensor = "sensor.toml"\n', "")
)


def _plan_force_seed(ctx: Context) -> bytes:
    """The read-back target needs a belief as narrow as a run's posterior."""
    return PLAN_FORCE_SEED.replace("RUN_DIR", repr(str(ctx.run_dir))).encode()


def _read_plan(path: Path, ctx: Context) -> None:
    from bayes_tactile.workflows.plan.config import (
        check_depths,
        check_design_depths,
        load_plan_config,
    )
    from bayes_tactile.workflows.plan.core import load_belief
    from bayes_tactile.workflows.plan.decision import check_force_interval

    cfg = load_plan_config(path)
    if cfg.max_outer + cfg.inner > 10**6:
        raise Silent(f"{path}: {cfg.max_outer + cfg.inner} prior draws accepted")
    draws, design, likelihood, _, _ = load_belief(cfg)
    check_depths(cfg, design)
    check_design_depths(cfg)
    if cfg.force_interval is not None and cfg.readings:
        check_force_interval(cfg, draws, design, likelihood)
    for value in cfg.depths:
        _finite_positive(value, f"{path}: depth")


CAMPAIGN_SEED = """\
name = "fuzz-campaign"
base = "base.toml"
datasets = ["paper-table1"]
priors = ["weakly-informative", "pdms-literature"]
seeds = [1430, 7]
[likelihoods.student_t]
observables = ["F", "dC"]
F = { family = "student_t", nu = 4, noise = "absolute", sigma = "sampled" }
dC = { family = "normal", noise = "absolute", sigma = "sampled" }
[likelihoods.normal]
observables = ["F", "dC"]
F = { family = "normal", noise = "absolute", sigma = "sampled" }
dC = { family = "normal", noise = "absolute", sigma = "sampled" }
[sampler]
progress = false
"""


def _prepare_campaign_folder(folder: Path) -> None:
    _prepare_run_folder(folder)
    (folder / "base.toml").write_text(RUN_SEED, encoding="utf-8")


def _read_campaign(path: Path, ctx: Context) -> None:
    from bayes_tactile.workflows.campaign.config import load_campaign

    campaign = load_campaign(path, out=path.parent / "out")
    if not campaign.members:
        raise Silent(f"{path}: a campaign of no members accepted")
    for member in campaign.members:
        config = getattr(member, "config", None)
        if config is not None:
            check_sampler(config.sampler, str(path))
            check_design(config.design, str(path))


SBC_SEED = """\
name = "fuzz-sbc"
run = "base.toml"
replicates = 20
draws = 99
seed = 20180705
parameters = ["C1", "C2", "q", "gamma", "sigma_F", "sigma_dC", "mu0"]
alpha = 0.01
keep_checkpoints = false
[sampler]
progress = false
"""


def _read_sbc(path: Path, ctx: Context) -> None:
    from bayes_tactile.workflows.sbc.config import load_sbc_config
    from bayes_tactile.workflows.sbc.simulate import plan_replicates

    cfg = load_sbc_config(path, out=path.parent / "out")
    if cfg.replicates > 100_000:
        # Planned one by one before the first word; 10^9 of them never finish.
        raise Silent(f"{path}: replicates = {cfg.replicates} accepted")
    if not 0 < cfg.alpha < 1:
        raise Silent(f"{path}: alpha = {cfg.alpha!r} accepted")
    # Planning is linear in the replicate count, which the reader bounds; 20 of them
    # exercise every path.
    replicates = plan_replicates(dataclasses.replace(cfg, replicates=min(cfg.replicates, 20)))
    if not replicates:
        raise Silent(f"{path}: no replicates")


BATCH_SEED = "# readings\ndC [fF]\n1.0\n2.5\n3.0\n4.0\n"


def _read_batch(path: Path, ctx: Context) -> None:
    from bayes_tactile.data.csv_reader import _NUMBER as NUMBER
    from bayes_tactile.rundir import readout

    quantity, unit, values = readout.read_values_csv(path)
    text = path.read_bytes().decode("utf-8")
    lines = [
        line.strip()
        for line in text.splitlines()
        if line.strip() and not line.lstrip().startswith("#")
    ][1:]
    for line in lines:
        if NUMBER.fullmatch(line) is None:
            raise Silent(f"{path}: {line!r} read as a number")
    rows = (
        readout.forces_from_capacitances(ctx.run_dir, values, unit=unit)
        if quantity == "dC"
        else readout.capacitances_from_forces(ctx.run_dir, values, unit=unit)
    )
    for row in rows.to_dict("records"):
        if row["status"] == "ok" and not all(
            math.isfinite(row[k]) for k in ("median", "lower", "upper")
        ):
            raise Silent(f"{path}: a non-finite prediction marked ok: {row}")


def _read_predict_args(path: Path, ctx: Context) -> None:
    """The ``predict`` command line (one argument per line of ``path``) through main."""
    import io

    from bayes_tactile.cli.app import main

    argv = ["predict", str(ctx.run_dir), *path.read_text(encoding="utf-8").split("\n")]
    argv = [a for a in argv if a != ""]
    err, out = io.StringIO(), io.StringIO()
    with contextlib.redirect_stderr(err), contextlib.redirect_stdout(out):
        try:
            status = main(argv)
        except SystemExit as exit_:
            status = exit_.code
    if status == 2:
        from bayes_tactile.io.errors import UserError

        lines = [line for line in err.getvalue().splitlines() if line.strip()]
        raise UserError(lines[-1] if lines else "")
    if status != 0:
        raise RuntimeError(f"exit {status}: {err.getvalue()}")
    text = out.getvalue()
    import re

    numbers = [float(x) for x in re.findall(r"[-+]?(?:\d+\.?\d*(?:e[-+]?\d+)?|nan|inf)", text)]
    if any(not math.isfinite(x) for x in numbers):
        raise Silent(f"predict {argv[2:]}: printed a non-finite number: {text!r}")
    from bayes_tactile.data.csv_reader import _NUMBER

    for name in ("--dC", "--force", "--level"):
        value = _option(argv, name)
        if value is not None and _NUMBER.fullmatch(value.strip()) is None:
            raise Silent(f"predict {name} {value!r} read as a number")
    level = _option(argv, "--level")
    if level is not None and not (0 < float(level) < 1):
        raise Silent(f"predict --level {level} accepted")


def _option(argv: list[str], name: str) -> str | None:
    for i, arg in enumerate(argv):
        if arg == name and i + 1 < len(argv):
            return argv[i + 1]
        if arg.startswith(name + "="):
            return arg.split("=", 1)[1]
    return None


PREDICT_OPTIONS = ["--dC", "--force", "--unit", "--signed", "--level", "--seed", "--json"]
PREDICT_VALUES = ["3.0", "-3.0", "0", "-0", "1e-30", "1e308", "nan", "inf", "-inf", "fF",
                  "pF", "N", "mN", "kN", "0.9", "1", "0", "1.5", "-1", "2**64", "5", "-5",
                  "18446744073709551616", "1e3", "abc", "", "0.5", "0.999999", "\uff13",
                  "1_0", "0x1", " 3", "\u0663"]  # fmt: skip


@st.composite
def predict_argv(draw, _seed: str) -> bytes:
    """A predict command line: one of --dC / --force with a value, and optional others."""
    given = draw(st.sampled_from(["--dC", "--force"]))
    argv = [given, draw(st.one_of(st.sampled_from(PREDICT_VALUES), st.floats().map(repr)))]
    for _ in range(draw(st.integers(0, 3))):
        option = draw(st.sampled_from(PREDICT_OPTIONS))
        argv.append(option)
        if option not in ("--signed", "--json"):
            argv.append(draw(st.sampled_from(PREDICT_VALUES)))
    return "\n".join(argv).encode()


def _own_csv() -> str:
    return _text(SHIPPED / "data" / "example-own-sensor.csv")


KINDS: dict[str, Kind] = {
    k.name: k
    for k in (
        Kind("run", "run.toml", lambda c: RUN_SEED.encode(), mutated_toml, _read_run_file),
        Kind(
            "prior",
            "prior.toml",
            lambda c: _text(SHIPPED / "priors" / "weakly-informative.toml").encode(),
            mutated_toml,
            _read_prior,
        ),
        Kind(
            "sensor",
            "sensor.toml",
            lambda c: _text(SHIPPED / "sensors" / "example-50um.toml").encode(),
            mutated_toml,
            _read_sensor,
        ),
        Kind(
            "data-table1",
            "data.csv",
            lambda c: _table1_csv().encode(),
            mutated_csv,
            _read_data("paper-20um.toml"),
        ),
        Kind(
            "data-own",
            "data.csv",
            lambda c: _own_csv().encode(),
            mutated_csv,
            _read_data("example-50um.toml"),
        ),
        Kind("compare", "compare.toml", _compare_seed, mutated_toml, _read_compare),
        Kind("plan", "plan.toml", lambda c: PLAN_SEED.encode(), mutated_toml, _read_plan),
        Kind(
            "plan-force",
            "plan.toml",
            _plan_force_seed,
            mutated_toml,
            _read_plan,
        ),
        Kind(
            "plan-designs",
            "plan.toml",
            lambda c: PLAN_DESIGN_SEED.encode(),
            mutated_toml,
            _read_plan,
        ),
        Kind(
            "campaign",
            "campaign.toml",
            lambda c: CAMPAIGN_SEED.encode(),
            mutated_toml,
            _read_campaign,
        ),
        Kind("sbc", "sbc.toml", lambda c: SBC_SEED.encode(), mutated_toml, _read_sbc),
        Kind("batch", "readings.csv", lambda c: BATCH_SEED.encode(), mutated_csv, _read_batch),
        Kind(
            "predict-args", "argv.txt", lambda c: b"--dC\n3.0\n", predict_argv, _read_predict_args
        ),
    )
}


def _never_returns(path: Path, ctx: Context) -> None:
    """A reader that hangs: it waits for a file nothing writes."""
    import time

    while not (path.parent / "never-written").exists():
        time.sleep(0.05)


#: Readers that test the harness itself (not inputs of the command line).
PROBES = {"hang": Kind("hang", "x.txt", lambda c: b"", lambda t: st.just(b""), _never_returns)}


def strategy(kind: str, ctx: Context) -> st.SearchStrategy[bytes]:
    k = KINDS[kind]
    return k.mutate(k.seed(ctx).decode("utf-8"))


# --------------------------------------------------------------------------------------
# One case, in the worker
# --------------------------------------------------------------------------------------


def _names_input(message: str, path: Path, kind: str) -> bool:
    if kind == "predict-args":
        return message.startswith("bayes-tactile predict") or "--" in message or "run" in message
    # The mutated file, or a file it points at (a run's sensor file, named first).
    head = message.split(":", 1)[0].split(" (")[0]
    return path.name in message or str(path.parent) in message or Path(head).exists()


def attempt(kind: str, content: bytes, ctx: Context) -> tuple[str, str]:
    """Read one mutated input; return (outcome, detail). Runs in the worker."""
    import warnings

    from bayes_tactile.io.errors import UserError

    with tempfile.TemporaryDirectory(prefix="fuzz-") as tmp:
        folder = Path(tmp)
        _prepare_campaign_folder(folder)
        reader = KINDS.get(kind) or PROBES[kind]
        path = folder / reader.filename
        path.write_bytes(content)
        try:
            with warnings.catch_warnings():
                warnings.simplefilter("ignore")
                reader.read(path, ctx)
        except Silent as err:
            return "silent", str(err)
        except UserError as err:
            message = str(err)
            if "\n" in message.strip() or not message.strip():
                return "traceback", f"refusal not one line: {message!r}"
            if not _names_input(message, path, kind):
                return "traceback", f"refusal names no file: {message!r}"
            return "refused", message
        except OSError as err:
            # The CLI prints an OSError it did not name as one line, exit 2.
            return "refused", f"OSError: {err}"
        except RecursionError:
            return "traceback", traceback.format_exc()
        except Exception:  # noqa: BLE001 - any other exception is the CLI's exit 1
            return "traceback", traceback.format_exc()
        return "accepted", ""


def _serve(tasks, results, ctx: Context) -> None:
    while True:
        task = tasks.get()
        if task is None:
            return
        kind, content = task
        results.put(attempt(kind, content, ctx))


class Worker:
    """One reader process; :meth:`run` kills and replaces it on a hang.

    Started by a fork server, never by forking the caller: a test process may hold
    threads (a lock held by one of them at the fork would hang the child).
    """

    def __init__(self, ctx: Context, timeout: float = CASE_TIMEOUT) -> None:
        self.ctx = ctx
        self.timeout = timeout
        self.mp = multiprocessing.get_context("forkserver")
        self._start()

    def _start(self) -> None:
        self.tasks = self.mp.Queue()
        self.results = self.mp.Queue()
        self.process = self.mp.Process(
            target=_serve, args=(self.tasks, self.results, self.ctx), daemon=True
        )
        self.process.start()

    def run(self, kind: str, content: bytes) -> tuple[str, str]:
        self.tasks.put((kind, content))
        try:
            return self.results.get(timeout=self.timeout)
        except queue.Empty:
            self.process.kill()
            self.process.join()
            self._start()
            return "hang", f"no answer in {self.timeout} s"

    def close(self) -> None:
        with contextlib.suppress(Exception):
            self.tasks.put(None)
            self.process.join(timeout=10)
        if self.process.is_alive():
            self.process.kill()
            self.process.join()


# --------------------------------------------------------------------------------------
# Many cases, outside the suite
# --------------------------------------------------------------------------------------


def campaign_counts(examples: int, seed: int, kinds: list[str]) -> dict[str, dict[str, int]]:
    """Run ``examples`` cases per kind (Hypothesis-generated, fixed ``seed``)."""
    from hypothesis import HealthCheck, given, settings
    from hypothesis import seed as hseed

    with tempfile.TemporaryDirectory(prefix="fuzz-ctx-") as tmp:
        ctx = make_context(Path(tmp))
        worker = Worker(ctx)
        counts: dict[str, dict[str, int]] = {}
        try:
            for kind in kinds:
                tally = dict.fromkeys(OUTCOMES, 0)
                tally["cases"] = 0
                found: dict[str, list[str]] = {}

                @hseed(seed)
                @settings(
                    max_examples=examples,
                    database=None,
                    deadline=None,
                    suppress_health_check=list(HealthCheck),
                )
                @given(content=strategy(kind, ctx))
                def one(content):
                    outcome, detail = worker.run(kind, content)  # noqa: B023 - called at once
                    tally["cases"] += 1  # noqa: B023
                    tally[outcome] += 1  # noqa: B023
                    if outcome in ("traceback", "hang", "silent"):
                        found.setdefault(outcome, []).append((content, detail))  # noqa: B023

                one()
                counts[kind] = tally
                for outcome, cases in found.items():
                    for content, detail in cases[:6]:
                        last = detail.strip().splitlines()[-1] if detail.strip() else ""
                        print(f"[{kind}] {outcome}: {content[:300]!r}\n    {last[:400]}")
                print(kind, tally, flush=True)
        finally:
            worker.close()
    return counts


def table(counts: dict[str, dict[str, int]]) -> str:
    head = "| kind | cases | refused | accepted | traceback | hang | silent |"
    lines = [head, "|---|---|---|---|---|---|---|"]
    for kind, t in counts.items():
        lines.append(
            f"| {kind} | {t['cases']} | {t['refused']} | {t['accepted']} | "
            f"{t['traceback']} | {t['hang']} | {t['silent']} |"
        )
    return "\n".join(lines)


if __name__ == "__main__":
    import argparse

    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--examples", type=int, default=300)
    parser.add_argument("--seed", type=int, default=2024)
    parser.add_argument("kinds", nargs="*", default=list(KINDS))
    args = parser.parse_args()
    print(table(campaign_counts(args.examples, args.seed, args.kinds)))
