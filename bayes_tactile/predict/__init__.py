"""Predictions from a posterior: curves, bands, and readings turned into forces.

:mod:`.curves` holds the mean curves, :mod:`.bands` the quantiles over draws and the
bands of new observations, :mod:`.inversion` the force behind a reading and the
reading at a force (all re-exported here and by :mod:`.core`); :mod:`.batch` many
readings at once, :mod:`.checks` the posterior predictive checks.
"""

from bayes_tactile.predict import core
from bayes_tactile.predict.core import *  # noqa: F403

__all__ = core.__all__
