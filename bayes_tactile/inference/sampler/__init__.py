"""The emcee driver: MAP start, K independent ensembles, run-until-converged, exact resume.

* :mod:`.driver`: :func:`run_ensembles` (the MAP start, the lockstep sampling loop and
  its convergence decisions), :func:`burn_and_thin`;
* :mod:`.moves`: emcee's moves and sample loop reproduced draw for draw, for emcee
  3.1.6 only (:func:`~.moves.check_emcee_version`);
* :mod:`.checkpoint`: ``chain.h5``, written, read, verified and recovered;
* :mod:`.settings`: :class:`SamplerSettings`, checked against the machine's memory.

The names of the former module ``bayes_tactile.inference.sampler`` are importable
from here.
"""

from bayes_tactile.inference.sampler.checkpoint import (
    CHECKSUM_ATTR,
    CheckpointError,
    EnsembleChain,
    check_checksum,
    ensemble_checksum,
    read_checkpoint,
    recover_checkpoint,
    verify_checkpoint,
    write_checkpoint,
)
from bayes_tactile.inference.sampler.driver import (
    SamplingResult,
    autocorr_times,
    burn_and_thin,
    find_map,
    initial_ball,
    run_ensembles,
)
from bayes_tactile.inference.sampler.settings import SamplerSettings

__all__ = [
    "SamplingResult",
    "SamplerSettings",
    "CheckpointError",
    "EnsembleChain",
    "CHECKSUM_ATTR",
    "find_map",
    "initial_ball",
    "run_ensembles",
    "autocorr_times",
    "read_checkpoint",
    "write_checkpoint",
    "verify_checkpoint",
    "recover_checkpoint",
    "ensemble_checksum",
    "check_checksum",
    "burn_and_thin",
]
