"""Documented import path of :func:`run` (it lives in :mod:`bayes_tactile.workflows.run`)."""

from bayes_tactile.workflows.run import ResultExistsError, load_finished, run

__all__ = ["run", "load_finished", "ResultExistsError"]
