"""The emcee driver: MAP start, K independent ensembles, run-until-converged, exact resume."""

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
            "find_map",
            "initial_ball",
            "run_ensembles",
        ),
        "driver",
    ),
    "SamplerSettings": "settings",
    "burn_and_thin": "kept",
}


def __getattr__(name: str) -> Any:
    if name not in _HOME:
        raise AttributeError(f"module {__name__!r} has no attribute {name!r}")
    return getattr(importlib.import_module(f"{__name__}.{_HOME[name]}"), name)


__all__ = list(_HOME)
