"""Bench calibrations: spring and constraint stiffness, damping, friction, coil force.

Fits take bench CSV files (unit-suffixed headers) and return values with standard
uncertainties, a lab-notebook plot, and entries for the calibration file that the model
(:meth:`CalibrationFile.model_params`) and the rig (:meth:`CalibrationFile.coil`) load.
"""

from calibration.errors import CalibrationError
from calibration.file import CalibrationFile, CalibrationValue
from calibration.fits import FITS, fit_file
from calibration.result import Estimate, FitResult

__all__ = ["FITS", "CalibrationError", "CalibrationFile", "CalibrationValue", "Estimate", "FitResult", "fit_file"]
