"""bayes_tactile: Bayesian calibration of an all-elastomer in-plane capacitive tactile sensor.

The forward model is the semi-analytical one of Kalayeh & Charalambides (Sensors
2018): flat-punch indentation of a Mooney-Rivlin PDMS layer and a parallel-plate
capacitance with the correction q (U/D_e)^gamma.
"""

__version__ = "0.7.1"

# The re-exports are loaded on first use (PEP 562): ``import bayes_tactile``, which the
# command line does before anything else, then costs no numpy or scipy and
# ``bayes-tactile --help`` starts at once.
_EXPORTS = {
    "data.dataset": ("Dataset", "load_dataset"),
    "inference.baseline": ("BaselineFit", "fit_baseline"),
    "physics.design": ("PAPER", "SensorDesign", "load_design"),
    "physics.model": ("capacitance_change", "contact_force", "electrode_geometry"),
}


def __getattr__(name: str):
    # Fixed imports, no import by name (see tests/test_bad_input.py).
    if name in _EXPORTS["data.dataset"]:
        from bayes_tactile.data import dataset as module
    elif name in _EXPORTS["inference.baseline"]:
        from bayes_tactile.inference import baseline as module
    elif name in _EXPORTS["physics.design"]:
        from bayes_tactile.physics import design as module
    elif name in _EXPORTS["physics.model"]:
        from bayes_tactile.physics import model as module
    else:
        raise AttributeError(f"module 'bayes_tactile' has no attribute {name!r}")
    value = getattr(module, name)
    globals()[name] = value
    return value


def __dir__() -> list[str]:
    return sorted({*globals(), *(n for names in _EXPORTS.values() for n in names)})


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
