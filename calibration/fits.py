"""One entry point for every bench fit: kind and CSV file in, :class:`FitResult` out."""

from __future__ import annotations

from pathlib import Path

from calibration.coil import coil_from_table
from calibration.damping import damping_from_table
from calibration.errors import CalibrationError
from calibration.friction import friction_from_table
from calibration.result import FitResult
from calibration.spring import spring_from_table
from calibration.table import BenchTable, read_bench_csv

FITS = {
    "spring": spring_from_table,
    "damping": damping_from_table,
    "friction": friction_from_table,
    "coil": coil_from_table,
}
"""Kind -> fit of a :class:`calibration.table.BenchTable`; options are the fit's keywords."""


def _fit(kind: str):
    if kind not in FITS:
        raise CalibrationError(f"calibration kind must be one of {', '.join(FITS)}, got {kind!r}")
    return FITS[kind]


def fit_table(kind: str, table: BenchTable, **options) -> FitResult:
    """Run the ``kind`` fit with ``options`` on a bench table.

    Bookkeeping columns (no unit) the fit does not read are ignored, and the result says
    so once: ``details["ignored_columns"]`` and one line in ``notes``.
    """
    result = _fit(kind)(table, **options)
    ignored = table.ignored_labels()
    if ignored:
        result.details["ignored_columns"] = ignored
        result.notes.append(f"ignored columns without a unit: {', '.join(ignored)}")
    return result


def fit_file(kind: str, path: str | Path, **options) -> FitResult:
    """Read the bench CSV at ``path`` and run the ``kind`` fit on it with ``options``."""
    _fit(kind)
    return fit_table(kind, read_bench_csv(path), **options)
