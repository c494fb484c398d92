"""Documented import path of :func:`load_run` (moved to :mod:`bayes_tactile.workflows.rundir`)."""

from bayes_tactile.workflows.rundir import Run, load_run

__all__ = ["Run", "load_run"]
