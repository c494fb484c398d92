"""Posterior predictions in one namespace: curves, bands, and the calibration curve inverted.

A re-export of :mod:`.curves`, :mod:`.bands` and :mod:`.inversion` for the importers
of this path (``from bayes_tactile.predict import core as predict``); posterior draws,
units and sign conventions are described in :mod:`.curves`.
"""

from bayes_tactile.inference.draws import Draws
from bayes_tactile.inference.noise import NoiseModel, noise_parameters, observation_noise
from bayes_tactile.predict.bands import (
    DEFAULT_PROBS,
    DisplacementBands,
    FixedForceBands,
    ResidualBands,
    bands,
    bands_at_fixed_force,
    calibration_curve_bands,
    dC_bands_at_fixed_force,
    displacement_bands,
    interpolate_to_force,
    nan_bands,
    prob_index,
    residual_bands,
)
from bayes_tactile.predict.curves import PAPER_PARAMETERS, curves, default_U_grid
from bayes_tactile.predict.inversion import (
    Predictive,
    predict_dC_from_force,
    predict_force_from_dC,
    predict_measured_force_from_dC,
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
    "prob_index",
    "calibration_curve_bands",
    "ResidualBands",
    "residual_bands",
    "predict_force_from_dC",
    "predict_measured_force_from_dC",
    "predict_dC_from_force",
]
