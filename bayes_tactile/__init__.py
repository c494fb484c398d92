"""bayes_tactile: Bayesian calibration of an all-elastomer in-plane capacitive tactile sensor.

The forward model is the semi-analytical one of Kalayeh & Charalambides (Sensors
2018): flat-punch indentation of a Mooney-Rivlin PDMS layer and a parallel-plate
capacitance with the correction q (U/D_e)^gamma.
"""

from .baseline import BaselineFit, fit_baseline
from .data import Dataset, load_dataset
from .design import PAPER, SensorDesign, load_design
from .model import capacitance_change, contact_force, electrode_geometry

__version__ = "0.2.0"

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
