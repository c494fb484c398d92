"""The command line: ``bayes-tactile SUBCOMMAND``. argparse lives here and nowhere else."""

from bayes_tactile.cli.app import main

__all__ = ["main"]
