"""The error of an argument combination argparse cannot check by itself."""

from __future__ import annotations

from bayes_tactile.io.errors import UserError


class UsageError(UserError, ValueError):
    """Arguments that each parse but do not go together (``--unit fF`` with ``--force``)."""
