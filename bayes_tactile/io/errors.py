"""The one base class of the errors a user can cause.

Every error that means "this input (file, key, value, directory) is not acceptable"
derives from :class:`UserError`; the command line prints such an error as one line
and exits with status 2. Anything else that escapes a command is a bug: it keeps its
traceback and exit status 1.
"""

from __future__ import annotations


class UserError(Exception):
    """An input the package refuses, with a message naming file, key, value and what is allowed.

    A mixin base: concrete errors also derive from :class:`ValueError` or :class:`OSError`.
    """


class ConfigError(UserError, ValueError):
    """An invalid run, comparison or campaign file or sampler setting."""
