"""The emcee driver: MAP start, K independent ensembles, run-until-converged, exact resume.

* :mod:`.driver`: :func:`run_ensembles` (the MAP start or the resume, then the run in
  one ``emcee.EnsembleSampler``), :func:`burn_and_thin`;
* :mod:`.moves`: emcee's red-blue moves within each ensemble's block of walkers;
* :mod:`.adapt`: the default ``"adaptive"`` moves' second phase, an independence
  Student-t proposal fitted to each ensemble's first phase (an ``emcee.moves.MHMove``);
* :mod:`.schedule`: when tau is estimated and the stopping rule;
* :mod:`.checkpoint`: ``chain.h5``, written, read, verified and recovered;
* :mod:`.settings`: :class:`SamplerSettings`, checked against the machine's memory.
"""

import importlib
from typing import Any

#: Where each public name lives. Loaded on first use (PEP 562), so importing
#: :mod:`.settings` (the run-file parser does) does not pull in emcee and h5py.
_HOME = {
    **dict.fromkeys(
        (
            "CHECKSUM_ATTR",
            "CheckpointError",
            "EnsembleChain",
            "check_checksum",
            "ensemble_checksum",
            "read_checkpoint",
            "recover_checkpoint",
            "verify_checkpoint",
            "write_checkpoint",
        ),
        "checkpoint",
    ),
    **dict.fromkeys(
        (
            "SamplingResult",
            "autocorr_times",
            "burn_and_thin",
            "find_map",
            "initial_ball",
            "run_ensembles",
        ),
        "driver",
    ),
    "SamplerSettings": "settings",
}


def __getattr__(name: str) -> Any:
    if name not in _HOME:
        raise AttributeError(f"module {__name__!r} has no attribute {name!r}")
    return getattr(importlib.import_module(f"{__name__}.{_HOME[name]}"), name)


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
