"""What ``bayes-tactile`` does with an error and a signal, and what it imports to start.

* A :class:`~bayes_tactile.io.errors.UserError` is one line and exit status 2.
* Any other exception, a ``ValueError`` included, is a bug: its traceback and status 1.
* SIGINT and SIGTERM are one line and 130 / 143; what the interrupt leaves half-built
  reports nothing; an interrupt Python could only report (raised inside a ``__del__``)
  still ends the command. (Real processes signalled mid-run: tests/test_kills.py.)
* ``--help`` and ``fit`` import neither the sampler nor ArviZ, matplotlib, h5py or dask;
  a run neither ArviZ, matplotlib, emcee nor (without a progress bar) tqdm, and with a
  progress bar the plain one (``tqdm``, not ``tqdm.auto``).
"""

from __future__ import annotations

import importlib
import json
import os
import re
import signal
import subprocess
import sys
from pathlib import Path

import pytest

from bayes_tactile.cli.app import main
from bayes_tactile.data.measurements import DataError
from bayes_tactile.io.errors import ConfigError, UserError
from bayes_tactile.io.files import LockedError, OutputError
from bayes_tactile.physics import model
from bayes_tactile.physics.design import DesignError
from bayes_tactile.rundir.read import RunDirectoryError
from bayes_tactile.workflows.run import ResultExistsError

from .fault_helpers import one_line, write_fault_run

#: Packages --help and fit must not import (each costs 0.1-0.7 s of CPU at
#: start; scipy is 0.4 s for scipy.optimize, 0.7 s for scipy.stats).
HEAVY = ("arviz", "xarray", "matplotlib", "emcee", "h5py", "dask", "scipy", "pandas")


@pytest.mark.parametrize(
    ("cls", "base"),
    [
        (DataError, ValueError),
        (DesignError, ValueError),
        (ConfigError, ValueError),
        (RunDirectoryError, ValueError),
        (ResultExistsError, ValueError),
        (LockedError, RuntimeError),
    ],
)
def test_user_facing_errors_are_user_errors_and_keep_their_builtin_base(cls, base):
    assert issubclass(cls, UserError) and issubclass(cls, base)


def test_an_output_error_is_a_user_error_and_an_oserror():
    err = OutputError("/x/summary.json", OSError(28, "No space left on device"), "nothing")
    assert isinstance(err, UserError) and isinstance(err, OSError)
    assert str(err) == "/x/summary.json: cannot write (No space left on device); nothing"


def test_a_user_error_is_one_line_and_status_2(capsys, tmp_path):
    assert main(["fit", "--data", str(tmp_path / "absent.csv")]) == 2
    captured = capsys.readouterr()
    assert captured.out == ""
    assert one_line(captured.err).startswith(
        f"bayes-tactile fit: error: {tmp_path / 'absent.csv'}: data file not found"
    )


@pytest.mark.parametrize("error", [TypeError, ValueError, RuntimeError])
def test_a_bug_on_a_real_code_path_keeps_its_traceback_and_status_1(capsys, monkeypatch, error):
    # The model's force, deep inside the least-squares fit, fails as a bug would: a
    # ValueError that is no UserError is a bug too, not "bad input".
    def broken(U, design):
        raise error("injected bug in force_per_mu0")

    monkeypatch.setattr(model, "force_per_mu0", broken)
    assert main(["fit", "--quiet"]) == 1
    captured = capsys.readouterr()
    assert captured.out == ""
    lines = captured.err.splitlines()
    assert lines[0] == "Traceback (most recent call last):"
    assert f"{error.__name__}: injected bug in force_per_mu0" in lines
    assert any("inference/baseline.py" in line for line in lines)  # the real path
    assert lines[-1].startswith("bayes-tactile fit: internal error (a bug in bayes_tactile")


def test_a_bug_in_the_installed_script_is_a_traceback_and_status_1(tmp_path):
    code = (
        "import sys\n"
        "from bayes_tactile.physics import model\n"
        "def broken(U, design):\n"
        "    raise TypeError('injected')\n"
        "model.force_per_mu0 = broken\n"
        "from bayes_tactile.cli import main\n"
        "sys.exit(main(['fit', '--quiet']))\n"
    )
    proc = subprocess.run(
        [sys.executable, "-c", code], cwd=tmp_path, capture_output=True, text=True, timeout=120
    )
    assert proc.returncode == 1
    assert proc.stderr.startswith("Traceback (most recent call last):")
    assert "TypeError: injected" in proc.stderr


def _signal_inside(monkeypatch, action):
    """Make the fit's force model call ``action()`` (which sends a signal) and then wait."""

    def signalled(U, design):
        action()
        for _ in range(10_000_000):  # the handler runs between bytecodes, within a few
            pass
        raise AssertionError("the signal did not stop the command")

    monkeypatch.setattr(model, "force_per_mu0", signalled)


@pytest.mark.parametrize(
    ("signum", "status", "line"),
    [
        (signal.SIGINT, 130, "bayes-tactile fit: interrupted; run the command again to resume"),
        (
            signal.SIGTERM,
            143,
            "bayes-tactile fit: terminated (SIGTERM); run the command again to resume",
        ),
    ],
)
def test_a_signal_is_one_line_and_128_plus_its_number(capsys, monkeypatch, signum, status, line):
    before = {s: signal.getsignal(s) for s in (signal.SIGINT, signal.SIGTERM)}
    hook = sys.unraisablehook

    def twice():  # the second signal, during the cleanup of the first, is ignored
        os.kill(os.getpid(), signum)
        os.kill(os.getpid(), signum)

    _signal_inside(monkeypatch, twice)
    assert main(["fit", "--quiet"]) == status
    captured = capsys.readouterr()
    assert captured.out == ""
    assert captured.err == line + "\n"
    # The caller's handlers are back (pytest's own Ctrl-C, the default SIGTERM).
    assert {s: signal.getsignal(s) for s in before} == before
    assert sys.unraisablehook is hook


class _HalfBuilt:
    """Like h5netcdf's File cut short in ``__init__``: its ``__del__`` fails."""

    def __init__(self):
        os.kill(os.getpid(), signal.SIGTERM)
        for _ in range(10_000_000):
            pass
        self._closed = False

    def __del__(self):
        if not self._closed:  # AttributeError: __init__ never got here
            pass


def test_what_an_interrupt_leaves_half_built_reports_nothing(capsys, monkeypatch):
    _signal_inside(monkeypatch, _HalfBuilt)
    assert main(["fit", "--quiet"]) == 143
    assert one_line(capsys.readouterr().err).startswith("bayes-tactile fit: terminated")


class _SignalledInDel:
    def __del__(self):
        # Python reports an exception raised in __del__ instead of raising it.
        os.kill(os.getpid(), signal.SIGINT)
        for _ in range(10_000_000):
            pass


def test_an_interrupt_that_lands_in_a_del_still_ends_the_command(capsys, monkeypatch):
    def drop_one():
        _SignalledInDel()  # collected at once, inside this call

    _signal_inside(monkeypatch, drop_one)
    assert main(["fit", "--quiet"]) == 130
    assert one_line(capsys.readouterr().err).startswith("bayes-tactile fit: interrupted")


#: Two ways a library's import takes a signal that lands inside it: an import-time
#: fallback that catches everything, and a C extension's initialisation, which turns
#: the exception into an ImportError (pybind11) or a SystemError.
_IMPORT_BODIES = {
    "swallows": "try:\n    SIGNAL_AND_WAIT\nexcept BaseException:\n    pass\n",
    "converts": (
        "try:\n    SIGNAL_AND_WAIT\n"
        "except BaseException as err:\n    raise ImportError('initialization failed') from err\n"
    ),
}


@pytest.mark.parametrize("how", sorted(_IMPORT_BODIES))
def test_a_signal_inside_an_import_ends_the_command_once_the_import_is_done(
    capsys, monkeypatch, tmp_path, how
):
    wait = "import os, signal; os.kill(os.getpid(), signal.SIGTERM); [0 for _ in range(3_000_000)]"
    name = f"library_that_{how}"
    (tmp_path / f"{name}.py").write_text(
        _IMPORT_BODIES[how].replace("SIGNAL_AND_WAIT", wait) + "IMPORTED = True\n"
    )
    monkeypatch.syspath_prepend(str(tmp_path))
    imported = []

    def import_it():
        imported.append(importlib.import_module(name).IMPORTED)

    _signal_inside(monkeypatch, import_it)
    assert main(["fit", "--quiet"]) == 143
    assert imported == [True]  # the import finished, then the signal was raised
    assert capsys.readouterr().err == (
        "bayes-tactile fit: terminated (SIGTERM); run the command again to resume\n"
    )
    monkeypatch.delitem(sys.modules, name)


def _modules_after(argv: list[str], tmp_path, *, top_level: bool = True) -> set[str]:
    """The modules a fresh interpreter holds after ``main(argv)`` (top-level packages only)."""
    code = (
        "import json, sys\n"
        "from bayes_tactile.cli import main\n"
        f"status = main({argv!r})\n"
        "print(json.dumps([status, sorted(sys.modules)]), file=sys.stderr)\n"
    )
    proc = subprocess.run(
        [sys.executable, "-c", code], cwd=tmp_path, capture_output=True, text=True, timeout=120
    )
    status, modules = json.loads(proc.stderr.splitlines()[-1])
    assert status == 0, proc.stderr
    return {name.split(".")[0] for name in modules} if top_level else set(modules)


@pytest.mark.parametrize("argv", [["--help"], ["fit", "--json"], ["fit"]])
def test_help_and_fit_import_no_sampler_arviz_matplotlib_h5py_dask_or_scipy(tmp_path, argv):
    loaded = _modules_after(argv, tmp_path)
    assert "bayes_tactile" in loaded
    assert loaded.isdisjoint(HEAVY), sorted(loaded & set(HEAVY))


def test_a_run_writes_its_files_without_the_plotting_libraries(tmp_path):
    # posterior.nc is written with xarray (io.inference_data); the run's ArviZ calls
    # are statistics (the proposal's Pareto k, the quantiles' ESS and MCSE), the
    # figures are the report's. emcee (which imports scipy.stats and tqdm) and
    # scipy.optimize are the sampler's: its EnsembleSampler, the MAP search's
    # Nelder-Mead. ArviZ 0.23 imports matplotlib's pyplot with itself; 1.x's
    # arviz_stats does not, so there a run loads no matplotlib at all.
    run_file = write_fault_run(tmp_path)
    loaded = _modules_after(["run", str(run_file), "--no-progress"], tmp_path, top_level=False)
    assert (tmp_path / "fault-run" / "posterior.nc").exists()
    assert (tmp_path / "fault-run" / "chain.h5").exists()
    assert "bayes_tactile.inference.likelihood" in loaded  # the listing holds submodules
    top = {name.split(".")[0] for name in loaded}
    unwanted = {"corner", "arviz_plots"}
    if "arviz_stats" in top:
        unwanted.add("matplotlib")
    assert top.isdisjoint(unwanted), sorted(top & unwanted)
    assert not any(name.startswith("bayes_tactile.reporting") for name in loaded)


_SHIPPED_RUN = r"""
import json, sys
import bayes_tactile.workflows.run
import bayes_tactile.inference.autocorr, bayes_tactile.inference.convergence
import bayes_tactile.inference.likelihood, bayes_tactile.inference.posterior
import bayes_tactile.inference.priors.joint, bayes_tactile.inference.priors.files
import bayes_tactile.inference.sampler.driver
import bayes_tactile.rundir.posterior_file
imported = sorted(sys.modules)
from bayes_tactile.cli import main
status = main(["run", sys.argv[1], "--out", sys.argv[2]])
print(json.dumps([status, imported, sorted(sys.modules)]), file=sys.stderr)
"""


def test_the_shipped_run_shows_the_plain_progress_bar(tmp_path):
    # Not tqdm.auto (it imports tqdm.asyncio). asyncio itself is imported by xarray's
    # Dataset (async loading), which writes posterior.nc.
    repo = Path(__file__).resolve().parents[1]
    proc = subprocess.run(
        [
            sys.executable,
            "-c",
            _SHIPPED_RUN,
            str(repo / "runs" / "paper-table1.toml"),
            str(tmp_path / "paper-table1"),
        ],
        cwd=tmp_path,
        capture_output=True,
        text=True,
        timeout=300,
    )
    status, imported, loaded = json.loads(proc.stderr.splitlines()[-1])
    assert status == 0, proc.stderr
    assert (tmp_path / "paper-table1" / "summary.json").exists()
    for modules in (imported, loaded):
        assert "bayes_tactile.inference.likelihood" in modules
    # The progress bar was shown: its description, the run's name (tqdm itself is
    # imported by emcee either way).
    assert "paper-table1: " in proc.stderr
    assert "tqdm.auto" not in loaded and "tqdm.asyncio" not in loaded
    # Its total is the steps the run made once it converged (not the step cap times
    # the ensembles), and it says what the stopping rule waited for.
    summary = json.loads((tmp_path / "paper-table1" / "summary.json").read_text())
    steps = summary["tau_history"][-1]["steps"]
    assert f"{steps}/{steps}" in proc.stderr
    assert "finding the MAP start" in proc.stderr
    assert re.search(r"ESS \d+ of 400", proc.stderr)


@pytest.mark.parametrize(
    ("argv", "line"),
    [
        (["compare", "{tmp}/absent.toml"], "{tmp}/absent.toml: comparison file not found"),
        (["report", "{tmp}/absent-run"], "{tmp}/absent-run: no such run directory"),
    ],
)
def test_compare_and_report_refuse_through_their_cli_modules(capsys, tmp_path, argv, line):
    command = argv[0]
    assert main([a.format(tmp=tmp_path) for a in argv]) == 2
    captured = capsys.readouterr()
    assert captured.out == ""
    assert one_line(captured.err) == f"bayes-tactile {command}: error: " + line.format(tmp=tmp_path)


_ENTRY_POINT = r"""
import atexit, pathlib, sys
from bayes_tactile.cli.app import main
atexit.register(pathlib.Path(sys.argv[1]).write_text, "shut down")
sys.argv = ["bayes-tactile", "--version"]
sys.exit(main())
"""

_LATE_SIGNAL = r"""
import os, sys, time
from bayes_tactile.cli import signals
signals.Signals().finish("bayes-tactile run: {what}; run the command again to resume")
print("ready", flush=True)
time.sleep(30)
"""


def test_the_entry_point_ends_the_process_without_a_shutdown(tmp_path):
    # No interpreter shutdown after main: nothing runs in which a signal would find
    # Python's handlers gone (status -15 and no message).
    marker = tmp_path / "atexit"
    done = subprocess.run(
        [sys.executable, "-c", _ENTRY_POINT, str(marker)], capture_output=True, text=True
    )
    assert (done.returncode, done.stderr) == (0, "")
    assert done.stdout.startswith("bayes_tactile ")  # the version, flushed before the exit
    assert not marker.exists()


@pytest.mark.parametrize("signum, status", [(signal.SIGTERM, 143), (signal.SIGINT, 130)])
def test_a_signal_after_the_work_is_done_still_gives_one_line(signum, status):
    proc = subprocess.Popen(
        [sys.executable, "-c", _LATE_SIGNAL],
        stdout=subprocess.PIPE,
        stderr=subprocess.PIPE,
        text=True,
    )
    with proc:
        assert proc.stdout.readline().strip() == "ready"
        proc.send_signal(signum)
        _, err = proc.communicate(timeout=30)
    what = "terminated (SIGTERM)" if signum == signal.SIGTERM else "interrupted"
    assert (proc.returncode, err) == (
        status,
        f"bayes-tactile run: {what}; run the command again to resume\n",
    )
