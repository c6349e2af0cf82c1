"""The one error type of the calibration package."""

from __future__ import annotations


class CalibrationError(ValueError):
    """Bench data or a calibration file that cannot give a trustworthy value.

    The message names the file, column, row and value where they are known.
    """
