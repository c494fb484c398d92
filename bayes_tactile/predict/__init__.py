"""Predictions from a posterior: curves, bands, and readings turned into forces.

:mod:`.curves` holds the mean curves, :mod:`.bands` the quantiles over draws and the
bands of new observations, :mod:`.inversion` the force
behind a reading and the reading at a force (all re-exported by :mod:`.core`);
:mod:`.batch` many readings at once, :mod:`.checks` the posterior predictive checks.
"""

from bayes_tactile.predict.core import (
    DEFAULT_PROBS,
    PAPER_PARAMETERS,
    DisplacementBands,
    Draws,
    FixedForceBands,
    NoiseModel,
    Predictive,
    bands,
    bands_at_fixed_force,
    curves,
    dC_bands_at_fixed_force,
    default_U_grid,
    displacement_bands,
    interpolate_to_force,
    nan_bands,
    noise_parameters,
    observation_noise,
    predict_dC_from_force,
    predict_force_from_dC,
)

__all__ = [
    "DEFAULT_PROBS",
    "PAPER_PARAMETERS",
    "NoiseModel",
    "Predictive",
    "FixedForceBands",
    "DisplacementBands",
    "Draws",
    "noise_parameters",
    "default_U_grid",
    "curves",
    "observation_noise",
    "bands",
    "nan_bands",
    "interpolate_to_force",
    "bands_at_fixed_force",
    "displacement_bands",
    "dC_bands_at_fixed_force",
    "predict_force_from_dC",
    "predict_dC_from_force",
]
