"""bayes_tactile: Bayesian calibration of an all-elastomer in-plane capacitive tactile sensor.

The forward model is the semi-analytical one of Kalayeh & Charalambides (Sensors
2018): flat-punch indentation of a Mooney-Rivlin PDMS layer and a parallel-plate
capacitance with the correction q (U/D_e)^gamma.
"""

__version__ = "0.2.0"

from bayes_tactile.data.dataset import Dataset, load_dataset
from bayes_tactile.inference.baseline import BaselineFit, fit_baseline
from bayes_tactile.physics.design import PAPER, SensorDesign, load_design
from bayes_tactile.physics.model import capacitance_change, contact_force, electrode_geometry

__all__ = [
    "__version__",
    "PAPER",
    "SensorDesign",
    "load_design",
    "Dataset",
    "load_dataset",
    "BaselineFit",
    "fit_baseline",
    "contact_force",
    "electrode_geometry",
    "capacitance_change",
]
