"""Command line: ``bayes-tactile SUBCOMMAND ...``, a thin layer over the library.

Exit statuses:

* 0: done; also when the reader of stdout goes away first (``bayes-tactile fit |
  head -1``): nothing more is written and nothing is said.
* 2: the input is refused (a :class:`~bayes_tactile.io.errors.UserError`), a bad
  argument, or an ``OSError`` the package did not name: one line on stderr naming the
  file, the key or line and what is allowed.
* 1: anything else is a bug in this package: Python's traceback, kept whole.
* 130 (SIGINT) and 143 (SIGTERM), from the moment :func:`main` starts until the
  process exits: one line; every cleanup has run, so a run resumes from its last
  checkpoint (see :mod:`bayes_tactile.cli.signals`).

Only the subcommand that runs is imported: ``--help`` and ``fit`` load neither the
sampler, nor ArviZ, h5py, matplotlib or dask.
"""

from __future__ import annotations

import argparse
import os
import signal
import sys
from collections.abc import Sequence
from typing import Any

from bayes_tactile import __version__
from bayes_tactile.cli.output import add_json_argument, add_out_argument, add_quiet_argument
from bayes_tactile.cli.signals import EXIT_SIGNAL, WHAT, Signals, Terminated, exit_now
from bayes_tactile.io.errors import UserError

EXIT_OK = 0
EXIT_BUG = 1
EXIT_USAGE = 2

#: The commands this module defines itself (no feature module needed to run them).
OWN_COMMANDS = ("fit", "run")

#: Modules under bayes_tactile that add a subcommand through ``register(subparsers)``
#: (each imports its workflow inside the handler).
COMMAND_MODULES: tuple[str, ...] = (
    "cli.compare",
    "cli.report",
    "cli.predict",
    "cli.campaign",
    "cli.sbc",
    "cli.plan",
    "cli.example",
    "cli.model_check",
)


def _cmd_fit(args: Any) -> int:
    from bayes_tactile.cli.fit import run_fit

    return run_fit(args.data, args.design, as_json=args.json, quiet=args.quiet)


def _cmd_run(args: Any) -> int:
    from bayes_tactile.cli.output import note, notes, print_json
    from bayes_tactile.workflows.run import ResultExistsError, load_finished, run

    show = notes(args)
    try:
        outcome = run(
            args.config,
            out=args.out,
            force=args.force,
            progress=False if (args.no_progress or args.quiet) else None,
            command=["bayes-tactile", *sys.argv[1:]],
            on_message=show,
        )
    except ResultExistsError as err:
        if args.if_finished != "skip":
            raise
        outcome = load_finished(args.config, out=args.out)
        show(f"{err}\nkeeping it (--if-finished skip)")
    summary = outcome.summary
    if args.json:
        print_json({"directory": outcome.directory, "status": outcome.status, "summary": summary})
        if summary is not None and not summary["converged"]:
            note(_not_converged(summary))
        return 0
    if summary is None:
        print(f"{outcome.directory}: stopped before convergence; run again to resume")
        return 0
    if not summary["converged"]:
        print(_not_converged(summary))
    print(f"run directory: {outcome.directory}")
    print(
        f"status: {summary['status']}; {summary['ensembles']} ensembles x "
        f"{summary['walkers']} walkers x {summary['steps']} steps; "
        f"burn-in {summary['burn_in']}, thin {summary['thin']}"
    )
    print(_parameter_table(summary))
    return 0


def _not_converged(summary: dict) -> str:
    reason = summary.get("stop_reason")
    return (
        f"WARNING: NOT CONVERGED after {summary['steps']} steps per ensemble "
        f"(tau_max = {summary['tau_max']:.1f})"
        + (f", {reason}" if reason else "")
        + "; do not use these results"
    )


def _parameter_table(summary: dict) -> str:
    """The headline table of a run (:mod:`bayes_tactile.rundir.display`) with R-hat and ESS."""
    from bayes_tactile.rundir import display

    rows = []
    for row, p in zip(display.parameter_rows(summary), summary["parameters"].values(), strict=True):
        rhat = "-" if p["r_hat"] is None else f"{p['r_hat']:.3f}"
        ess = "-" if p["ess_bulk"] is None else f"{p['ess_bulk']:.0f}"
        rows.append((*row, rhat, ess))
    return display.text_table(rows, (*display.HEADER, "r_hat", "ess_bulk"))


def _one_line(text: object) -> str:
    return " ".join(part.strip() for part in str(text).splitlines() if part.strip())


class _Parser(argparse.ArgumentParser):
    """An argument parser whose errors are one line (subparsers inherit the class).

    Abbreviated options are refused: ``--dat`` silently meaning ``--data`` would
    change meaning the day another option starts with the same letters.
    """

    def __init__(self, *args, **kwargs) -> None:
        kwargs.setdefault("allow_abbrev", False)
        super().__init__(*args, **kwargs)

    def error(self, message: str):  # noqa: D102 - argparse's hook
        line = f"{self.prog}: error: {_one_line(message)} (see {self.prog} --help)"
        self.exit(EXIT_USAGE, line + "\n")


def build_parser(command: str | None = None) -> Any:
    """The argument parser with one subparser per job.

    ``command`` is the subcommand about to run: one of :data:`OWN_COMMANDS` imports
    none of the feature modules; any other value (or None) builds the whole parser.
    """
    parser = _Parser(
        prog="bayes-tactile",
        description="Bayesian uncertainty quantification for the all-elastomer in-plane "
        "capacitive tactile sensor of Kalayeh & Charalambides (Sensors 2018).",
    )
    parser.add_argument("--version", action="version", version=f"bayes_tactile {__version__}")
    add_quiet_argument(parser, default=False)
    sub = parser.add_subparsers(dest="command", required=True, metavar="SUBCOMMAND")

    fit = sub.add_parser(
        "fit",
        help="deterministic least-squares baseline (the paper's method)",
        description="Least squares of eq. 10 for mu0 on the force data and non-linear least "
        "squares of eq. 12 for q*eps_r and gamma on the capacitance data, with standard "
        "errors from the Jacobian. Uses every data point.",
    )
    fit.add_argument(
        "--data", default="paper-table1", help="dataset name or CSV path (default: paper-table1)"
    )
    fit.add_argument(
        "--design",
        default=None,
        help="sensor file (sensors/*.toml, a [sensor] table) or a TOML file with a [design] "
        "table (default: the paper's sensor, sensors/paper-20um.toml)",
    )
    add_json_argument(fit, "the estimates")
    fit.set_defaults(handler=_cmd_fit)

    run = sub.add_parser(
        "run",
        help="Bayesian calibration with emcee (resumable)",
        description="Sample the posterior of C1, C2, q, gamma and the noise scales for a run file "
        "(TOML, see runs/paper-table1.toml) with K independent emcee ensembles until every "
        "ensemble is longer than 50 autocorrelation times. Writes chain.h5 (checkpoint), "
        "posterior.nc (ArviZ), summary.json and the resolved config into the run directory. "
        "An interrupted run resumes from its checkpoint; a finished one is kept unless --force. "
        "Your own sensor: [data] dataset = a CSV, [sensor] file = a sensor file "
        "(sensors/*.toml, units required); see runs/example-own-sensor.toml and the README, "
        "'Your own sensor'. Before sampling it prints what it understood.",
    )
    run.add_argument("config", help="run file (TOML)")
    add_out_argument(
        run,
        "run directory (default: beside the run file, named after the run)",
        force="move a finished result aside and run again",
    )
    run.add_argument("--no-progress", action="store_true", help="no progress bar")
    run.add_argument(
        "--if-finished",
        choices=("error", "skip"),
        default="error",
        help="what to do when the run directory holds a finished run: refuse (default) or keep it "
        "and print its summary",
    )
    add_json_argument(run, "the run directory, its status and summary.json")
    run.set_defaults(handler=_cmd_run)

    if command not in OWN_COMMANDS:
        import importlib  # each register(sub) sets handler=callable(args) -> exit status

        for module in COMMAND_MODULES:
            importlib.import_module(f"bayes_tactile.{module}").register(sub)
    # --quiet after the subcommand too; absent there, the main parser's value holds.
    for subparser in sub.choices.values():
        add_quiet_argument(subparser, default=argparse.SUPPRESS)
    return parser


def _command_word(argv: Sequence[str]) -> str | None:
    """The subcommand named in ``argv`` (its first word that is not an option)."""
    return next((a for a in argv if not a.startswith("-")), None)


def main(argv: Sequence[str] | None = None) -> int:
    """Run the command line; returns the exit status (see the module's docstring).

    With ``argv`` None (the process entry point) the process ends here once stdout and
    stderr are flushed, without the interpreter's shutdown (where a signal would find
    Python's handlers gone): every file is closed and every pool joined by then.
    """
    entry_point = argv is None
    argv = sys.argv[1:] if argv is None else list(argv)
    line = f"bayes-tactile {_command_word(argv) or ''}".rstrip() + (
        ": {what}; run the command again to resume"
    )
    signals = Signals()
    try:
        status = _interruptible(argv, line, signals)
    except BrokenPipeError:
        # Outside a subcommand's handler: writing an argparse message, or a line above.
        status = _pipe_closed()
    finally:
        if entry_point:
            signals.finish(line)
        else:
            signals.restore()
    if entry_point:
        exit_now(status)
    return status


def _interruptible(argv: list[str], line: str, signals: Signals) -> int:
    """:func:`_dispatch`, with SIGINT and SIGTERM (even one a library swallowed) as 130 / 143."""
    try:
        status = _dispatch(argv)
    except KeyboardInterrupt as err:
        signum: int = signal.SIGTERM if isinstance(err, Terminated) else signal.SIGINT
    else:
        if (received := signals.received()) is None:
            return status
        signum = received
    print(line.format(what=WHAT[signum]), file=sys.stderr)
    status = EXIT_SIGNAL[signum]
    import gc  # half-built objects collected while the unraisable hook drops their reports

    gc.collect()
    return status


def _reader_gone() -> bool:
    """Whether stdout is a pipe whose reader has closed it (a broken pipe elsewhere, not)."""
    import select

    try:
        poller = select.poll()
        poller.register(sys.stdout.fileno(), select.POLLOUT)
        events = poller.poll(0)
    except (AttributeError, OSError, ValueError):  # no poll() (Windows), or no fd
        return True
    return any(mask & (select.POLLERR | select.POLLHUP) for _fd, mask in events)


def _pipe_closed() -> int:
    """The reader of stdout went away (``| head``): stdout to devnull, a quiet exit 0.

    As the signal module's "Note on SIGPIPE" advises: the flush at exit finds no pipe.
    """
    devnull = os.open(os.devnull, os.O_WRONLY)
    try:
        os.dup2(devnull, sys.stdout.fileno())
    except (OSError, ValueError):  # stdout replaced by an object without a descriptor
        pass
    finally:
        os.close(devnull)
    return EXIT_OK


def _dispatch(argv: list[str]) -> int:
    command = _command_word(argv)
    parser = build_parser(command)
    try:
        args, extra = parser.parse_known_args(argv)
    except SystemExit as stop:  # --help, --version, or a bad argument (already reported)
        return stop.code if isinstance(stop.code, int) else EXIT_USAGE
    prog = f"bayes-tactile {args.command}"
    if extra:
        print(
            f"{prog}: error: unrecognized arguments: {' '.join(extra)} (see {prog} --help)",
            file=sys.stderr,
        )
        return EXIT_USAGE
    try:
        return int(args.handler(args))
    except BrokenPipeError as err:
        if _reader_gone():
            return _pipe_closed()
        print(f"{prog}: error: {_one_line(err)}", file=sys.stderr)
        return EXIT_USAGE
    except (UserError, OSError) as err:
        print(f"{prog}: error: {_one_line(err)}", file=sys.stderr)
        return EXIT_USAGE
    except Exception:
        import traceback

        traceback.print_exc()
        print(
            f"{prog}: internal error (a bug in bayes_tactile {__version__}, not in your input); "
            "please report it with the traceback above",
            file=sys.stderr,
        )
        return EXIT_BUG


if __name__ == "__main__":  # pragma: no cover
    sys.exit(main())
