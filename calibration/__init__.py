"""Bench calibrations: spring and constraint stiffness, damping, friction, coil force.

Fits take bench CSV files (unit-suffixed headers) and return values with standard
uncertainties, a lab-notebook plot, and entries for the calibration file that the model
(:meth:`CalibrationFile.model_params`) and the rig (:meth:`CalibrationFile.coil`) load.
The names below are imported on first use, so that ``calibration.options`` or
``calibration.quantities`` alone does not load every fit.
"""

import importlib

_WHERE = {
    "CalibrationError": "calibration.errors",
    "CalibrationFile": "calibration.file",
    "CalibrationValue": "calibration.file",
    "FITS": "calibration.fits",
    "fit_file": "calibration.fits",
    "Estimate": "calibration.result",
    "FitResult": "calibration.result",
}

__all__ = sorted(_WHERE)


def __getattr__(name: str):
    if name in _WHERE:
        return getattr(importlib.import_module(_WHERE[name]), name)
    raise AttributeError(f"module 'calibration' has no attribute {name!r}")
