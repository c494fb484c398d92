"""A finished run directory: its files' formats, reading and verifying them, and using them.

* :mod:`.posterior_file`: ``posterior.nc`` (ArviZ InferenceData) built from a
  sampling result and read back in SI units;
* :mod:`.read`: :func:`load_run`, a run directory verified on load (schemas and the
  hashes tying summary, posterior and configuration together);
* :mod:`.readout`: the calibrated sensor in use: the force behind a reading, the
  reading at a force, one at a time or in batches.

``bayes_tactile.rundir.load_run`` is the documented import path.
"""

from bayes_tactile.rundir.read import Run, RunDirectoryError, load_run

__all__ = ["Run", "RunDirectoryError", "load_run"]
