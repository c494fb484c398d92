"""bayes_tactile: Bayesian calibration of an all-elastomer in-plane capacitive tactile sensor.

The forward model is the semi-analytical one of Kalayeh & Charalambides (Sensors
2018): flat-punch indentation of a Mooney-Rivlin PDMS layer and a parallel-plate
capacitance with the correction q (U/D_e)^gamma.

The public API is the names of ``__all__``, the functions a notebook calls; each is
what one command of ``bayes-tactile`` does. Everything else in the package is internal
and may change between releases.
"""

import importlib

__version__ = "0.8.0"

#: Each public name and the module it lives in. Loaded on first use (PEP 562), so
#: ``import bayes_tactile`` (the command line's first step) stays light.
_HOME = {
    # A calibration run, and a finished one read back.
    "run": "workflows.run",
    "load_run": "rundir.read",
    "Run": "rundir.read",
    # A calibrated sensor in use: the force behind readings, the reading at forces.
    "forces_from_capacitances": "rundir.readout",
    "capacitances_from_forces": "rundir.readout",
    # Designs compared, readings planned, campaigns of runs, simulation-based calibration.
    "compare": "workflows.compare.core",
    "plan": "workflows.plan.core",
    "run_campaign": "workflows.campaign.runner",
    "run_sbc": "workflows.sbc.runner",
    # The paper's least-squares fits.
    "fit_baseline": "inference.baseline",
    # The forward model (eqs. 10, 12-14).
    "contact_force": "physics.model",
    "capacitance_change": "physics.model",
    "electrode_geometry": "physics.model",
    # The sensor and the data.
    "PAPER": "physics.design",
    "SensorDesign": "physics.design",
    "load_design": "physics.design",
    "Dataset": "data.measurements",
    "load_dataset": "data.csv_reader",
    "dataset_from_arrays": "data.measurements",
}


def __getattr__(name: str):
    if name not in _HOME:
        raise AttributeError(f"module 'bayes_tactile' has no attribute {name!r}")
    value = getattr(importlib.import_module(f"bayes_tactile.{_HOME[name]}"), name)
    globals()[name] = value
    return value


def __dir__() -> list[str]:
    return sorted({*globals(), *_HOME})


__all__ = ["__version__", *_HOME]
