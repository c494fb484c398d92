"""A finished run directory: its files' formats, reading and verifying them, and using them.

:mod:`.posterior_file` builds and reads ``posterior.nc``, :mod:`.read` holds
:func:`load_run` (verified on load), :mod:`.readout` the calibrated sensor in use.
"""

from bayes_tactile.rundir.read import Run, RunDirectoryError, load_run

__all__ = ["Run", "RunDirectoryError", "load_run"]
