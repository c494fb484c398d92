"""Command line: ``bayes-tactile SUBCOMMAND ...``, a thin layer over the library.

Every bad input ends with one line on stderr naming the file, the key or line and
what is allowed, and exit status 2; so do bad arguments (without argparse's usage
block: ``--help`` shows it) and a file that cannot be written (disk full, read-only
file system, no permission: the line names the file and what is intact). An
interrupt (Ctrl-C) ends with one line and status 130.
"""

from __future__ import annotations

import argparse
import json
import os
import sys
from collections.abc import Sequence

from bayes_tactile import __version__

__all__ = ["main", "build_parser"]

EXIT_USAGE = 2
EXIT_INTERRUPTED = 130

#: Modules under bayes_tactile that add a subcommand through ``register(subparsers)``.
COMMAND_MODULES: tuple[str, ...] = (
    "workflows.compare.core",
    "reporting.report",
    "cli.predict",
    "cli.campaign",
    "cli.sbc",
)


def _cmd_fit(args: argparse.Namespace) -> int:
    from bayes_tactile.data.dataset import check_domain, load_dataset
    from bayes_tactile.inference.baseline import fit_baseline
    from bayes_tactile.physics import paper
    from bayes_tactile.physics.design import PAPER, load_design

    dataset = load_dataset(args.data)
    design = load_design(args.design) if args.design else PAPER
    check_domain(dataset, design.H)
    fit = fit_baseline(dataset, design)
    if args.json:
        print(json.dumps(fit.to_dict(), indent=2))
        return 0
    rows = [
        (
            "mu0 = C1 - C2",
            f"{fit.mu0_Pa / 1e3:.2f}",
            f"{fit.mu0_Pa_se / 1e3:.2f}",
            "kPa",
            f"{paper.PARAMETERS['mu0'] / 1e3:.2f} (eq. 18)",
        ),
        (
            "q * eps_r",
            f"{fit.q_eps_r:.4f}",
            f"{fit.q_eps_r_se:.4f}",
            "-",
            f"{paper.Q * design.eps_r:.4f}",
        ),
        (f"q (eps_r = {design.eps_r:g})", f"{fit.q:.4f}", f"{fit.q_se:.4f}", "-", f"{paper.Q}"),
        ("gamma", f"{fit.gamma:.4f}", f"{fit.gamma_se:.4f}", "-", f"{paper.GAMMA:.4f}"),
    ]
    print(f"Deterministic least-squares baseline on {dataset.name} ({dataset.n} points, all used)")
    header = ("parameter", "estimate", "std. error", "unit", "paper")
    widths = [max(len(str(r[i])) for r in (header, *rows)) for i in range(5)]
    for row in (header, *rows):
        print("  ".join(str(c).ljust(w) for c, w in zip(row, widths, strict=True)))
    print(
        f"force rms residual: {fit.force_rms_N:.4f} N; capacitance rms residual: "
        f"{fit.capacitance_rms_F * 1e15:.4f} fF"
    )
    print("note: the 90 um force (1.5792 N) lies below the 60 um force; see the data file's note.")
    return 0


def _cmd_run(args: argparse.Namespace) -> int:
    from bayes_tactile.workflows.run import ResultExistsError, load_finished, run

    try:
        # --no-progress turns the bar off; without it the run file's setting holds.
        outcome = run(
            args.config,
            out=args.out,
            force=args.force,
            progress=False if args.no_progress else None,
            command=["bayes-tactile", *sys.argv[1:]],
            on_message=lambda message: print(message, flush=True),
        )
    except ResultExistsError as err:
        if args.if_finished != "skip":
            raise
        outcome = load_finished(args.config, out=args.out)
        print(f"{err}\nkeeping it (--if-finished skip); its summary:")
    summary = outcome.summary
    if summary is None:
        print(f"{outcome.directory}: stopped before convergence; run again to resume")
        return 0
    if not summary["converged"]:
        print(
            f"WARNING: NOT CONVERGED after {summary['steps']} steps per ensemble "
            f"(tau_max = {summary['tau_max']:.1f}); do not use these results"
        )
    print(f"run directory: {outcome.directory}")
    print(
        f"status: {summary['status']}; {summary['ensembles']} ensembles x "
        f"{summary['walkers']} walkers x {summary['steps']} steps; "
        f"burn-in {summary['burn_in']}, thin {summary['thin']}"
    )
    print(_parameter_table(summary))
    return 0


_DISPLAY = {"Pa": (1e-3, "kPa"), "N": (1.0, "N"), "F": (1e15, "fF"), "1": (1.0, "")}


def _parameter_table(summary: dict) -> str:
    rows = [("parameter", "median", "90% interval", "unit", "r_hat", "ess_bulk")]
    for name, p in summary["parameters"].items():
        scale, unit = _DISPLAY.get(p["unit"], (1.0, p["unit"]))
        rhat = "-" if p["r_hat"] is None else f"{p['r_hat']:.3f}"
        ess = "-" if p["ess_bulk"] is None else f"{p['ess_bulk']:.0f}"
        rows.append(
            (
                name,
                f"{p['q50'] * scale:.4g}",
                f"[{p['q05'] * scale:.4g}, {p['q95'] * scale:.4g}]",
                unit,
                rhat,
                ess,
            )
        )
    widths = [max(len(r[i]) for r in rows) for i in range(len(rows[0]))]
    return "\n".join("  ".join(c.ljust(w) for c, w in zip(r, widths, strict=True)) for r in rows)


class _Parser(argparse.ArgumentParser):
    """An argument parser whose errors are one line (subparsers inherit the class).

    Abbreviated options are refused: ``--dat`` silently meaning ``--data`` would change
    meaning the day another option starts with the same letters.
    """

    def __init__(self, *args, **kwargs) -> None:
        kwargs.setdefault("allow_abbrev", False)
        super().__init__(*args, **kwargs)

    def error(self, message: str):  # noqa: D102 - argparse's hook
        line = f"{self.prog}: error: {_one_line(message)} (see {self.prog} --help)"
        self.exit(EXIT_USAGE, line + "\n")


def _one_line(text: str) -> str:
    return " ".join(part.strip() for part in str(text).splitlines() if part.strip())


def build_parser() -> argparse.ArgumentParser:
    """The argument parser with one subparser per job."""
    parser = _Parser(
        prog="bayes-tactile",
        description="Bayesian uncertainty quantification for the all-elastomer in-plane "
        "capacitive tactile sensor of Kalayeh & Charalambides (Sensors 2018).",
    )
    parser.add_argument("--version", action="version", version=f"bayes_tactile {__version__}")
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
        help="TOML file with a [design] table (default: the paper's sensor)",
    )
    fit.add_argument("--json", action="store_true", help="print one JSON object instead of a table")
    fit.set_defaults(handler=_cmd_fit)

    run = sub.add_parser(
        "run",
        help="Bayesian calibration with emcee (resumable)",
        description="Sample the posterior of C1, C2, q, gamma and the noise scales for a run file "
        "(TOML, see runs/paper-table1.toml) with K independent emcee ensembles until every "
        "ensemble is longer than 50 autocorrelation times. Writes chain.h5 (checkpoint), "
        "posterior.nc (ArviZ), summary.json and the resolved config into the run directory. "
        "An interrupted run resumes from its checkpoint; a finished one is kept unless --force.",
    )
    run.add_argument("config", help="run file (TOML)")
    run.add_argument(
        "--out",
        default=None,
        help="run directory (default: beside the run file, named after the run)",
    )
    run.add_argument(
        "--force", action="store_true", help="move a finished result aside and run again"
    )
    run.add_argument("--no-progress", action="store_true", help="no progress bar")
    run.add_argument(
        "--if-finished",
        choices=("error", "skip"),
        default="error",
        help="what to do when the run directory holds a finished run: refuse (default) or keep it "
        "and print its summary",
    )
    run.set_defaults(handler=_cmd_run)

    # Each feature module registers its own subcommand: register(subparsers) adds a
    # parser whose defaults carry handler=callable(args) -> exit status.
    import importlib

    for module in COMMAND_MODULES:
        importlib.import_module(f"bayes_tactile.{module}").register(sub)
    return parser


def main(argv: Sequence[str] | None = None) -> int:
    """Run the command line; returns the exit status.

    0 on success; 2 for bad input, a refused run (a finished result in the way, another
    process on the directory) and a file that cannot be written (``OSError``: disk
    full, read-only, no permission), each with one line on stderr; 130 on Ctrl-C.
    """
    parser = build_parser()
    try:
        args, extra = parser.parse_known_args(argv)
    except SystemExit as stop:  # --help, --version, or a bad argument (already reported)
        return stop.code if isinstance(stop.code, int) else EXIT_USAGE
    if extra:
        # Reported by the subcommand, whose --help lists what it takes.
        prog = f"bayes-tactile {args.command}"
        print(
            f"{prog}: error: unrecognized arguments: {' '.join(extra)} (see {prog} --help)",
            file=sys.stderr,
        )
        return EXIT_USAGE
    try:
        return int(args.handler(args))
    except BrokenPipeError:
        # The reader of stdout went away (``| head``): the job itself is done. As the
        # Python documentation advises, point stdout at devnull so the exit is quiet.
        os.dup2(os.open(os.devnull, os.O_WRONLY), sys.stdout.fileno())
        return 1
    except (ValueError, OSError, RuntimeError) as err:
        print(f"bayes-tactile {args.command}: error: {_one_line(err)}", file=sys.stderr)
        return EXIT_USAGE
    except KeyboardInterrupt:
        print(
            f"bayes-tactile {args.command}: interrupted; run the command again to resume",
            file=sys.stderr,
        )
        return EXIT_INTERRUPTED


if __name__ == "__main__":  # pragma: no cover
    sys.exit(main())
