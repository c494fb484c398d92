"""Documented import path of :func:`compare` (moved to :mod:`bayes_tactile.workflows.compare`)."""

from bayes_tactile.workflows.compare.core import compare

__all__ = ["compare"]
