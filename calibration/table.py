"""Bench CSV files whose header names carry the unit (``displacement_mm,force_N``).

Every column is converted to SI on reading. Names match case-insensitively; the part
before the unit suffix is the quantity (``Time_ms`` is quantity ``time`` in seconds).
"""

from __future__ import annotations

import csv
import hashlib
import math
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from calibration.errors import CalibrationError

UNIT_FACTORS: dict[str, tuple[str, float]] = {
    "m": ("m", 1.0),
    "mm": ("m", 1e-3),
    "um": ("m", 1e-6),
    "n": ("N", 1.0),
    "kn": ("N", 1e3),
    "mn": ("N", 1e-3),
    "s": ("s", 1.0),
    "ms": ("s", 1e-3),
    "rad": ("rad", 1.0),
    "deg": ("rad", math.pi / 180.0),
    "a": ("A", 1.0),
    "ma": ("A", 1e-3),
    "kg": ("kg", 1.0),
    "g": ("kg", 1e-3),
    "v": ("V", 1.0),
    "mv": ("V", 1e-3),
    "ohm": ("ohm", 1.0),
}
"""Header unit suffix (lower case) -> (SI unit, factor to SI)."""


@dataclass(frozen=True)
class Column:
    """One CSV column in SI: ``quantity`` name, SI ``unit``, the header as written, values."""

    quantity: str
    unit: str
    header: str
    values: np.ndarray


@dataclass
class BenchTable:
    """The columns of one bench CSV file, in SI, keyed by quantity name (lower case)."""

    path: Path
    sha256: str
    line_numbers: np.ndarray
    columns: dict[str, Column] = field(default_factory=dict)

    def __len__(self) -> int:
        return len(self.line_numbers)

    def row_of(self, index: int) -> int:
        """The file's line number of data row ``index`` (0-based)."""
        return int(self.line_numbers[index])

    def has(self, quantity: str) -> bool:
        """True when a column for ``quantity`` exists."""
        return quantity in self.columns

    def get(self, quantity: str, unit: str) -> np.ndarray:
        """The values [SI ``unit``] of ``quantity``; refuses a missing column or a wrong unit."""
        column = self.columns.get(quantity)
        if column is None:
            available = ", ".join(c.header for c in self.columns.values())
            raise CalibrationError(f"{self.path}: column '{quantity}_<unit>' is missing (columns: {available})")
        if column.unit != unit:
            raise CalibrationError(
                f"{self.path}: column '{column.header}' is in {column.unit}, but {quantity} must be a {unit} quantity"
            )
        return column.values

    def require(self, quantity: str, unit: str, check, what: str) -> np.ndarray:
        """Values of ``quantity`` where every value must satisfy ``check``; names the first offender."""
        values = self.get(quantity, unit)
        bad = np.flatnonzero(~check(values))
        if bad.size:
            row = int(bad[0])
            raise CalibrationError(
                f"{self.path}: column '{self.columns[quantity].header}' row {self.line_numbers[row]}: "
                f"value {self._raw(quantity, row)} {what}"
            )
        return values

    def require_increasing(self, quantity: str, unit: str) -> np.ndarray:
        """Values of ``quantity`` that must rise strictly from row to row (a time column)."""
        values = self.get(quantity, unit)
        bad = np.flatnonzero(np.diff(values) <= 0)
        if bad.size:
            row = int(bad[0]) + 1
            raise CalibrationError(
                f"{self.path}: column '{self.columns[quantity].header}' row {self.line_numbers[row]}: value "
                f"{self._raw(quantity, row)} does not exceed the previous row's {self._raw(quantity, row - 1)} "
                f"(the column must increase strictly)"
            )
        return values

    def _raw(self, quantity: str, row: int) -> str:
        column = self.columns[quantity]
        factor = UNIT_FACTORS[column.header.rsplit("_", 1)[1].lower()][1]
        return f"{column.values[row] / factor:g}"


def parse_header(name: str, path: Path, index: int) -> tuple[str, str, float]:
    """(quantity, SI unit, factor) from a header name such as ``Displacement_mm``."""
    stripped = name.strip()
    if "_" not in stripped:
        raise CalibrationError(
            f"{path}: header column {index + 1} '{stripped}' has no unit suffix "
            f"(write it as name_unit, unit one of {', '.join(sorted(UNIT_FACTORS))})"
        )
    quantity, suffix = stripped.rsplit("_", 1)
    unit = UNIT_FACTORS.get(suffix.lower())
    if unit is None or not quantity:
        raise CalibrationError(
            f"{path}: header column {index + 1} '{stripped}': unit '{suffix}' is not known "
            f"(allowed: {', '.join(sorted(UNIT_FACTORS))})"
        )
    return quantity.lower(), unit[0], unit[1]


def _column_specs(header: list[str], path: Path) -> list[tuple[str, str, float]]:
    """(quantity, SI unit, factor) per header name; refuses two columns of one quantity."""
    specs = [parse_header(name, path, i) for i, name in enumerate(header)]
    seen: dict[str, str] = {}
    for (quantity, _, _), name in zip(specs, header):
        if quantity in seen:
            raise CalibrationError(f"{path}: columns '{seen[quantity]}' and '{name.strip()}' are the same quantity")
        seen[quantity] = name.strip()
    return specs


def read_bench_csv(path: str | Path) -> BenchTable:
    """Read a bench CSV with unit-suffixed headers into SI columns (see :func:`parse_bench_csv`)."""
    path = Path(path)
    try:
        raw = path.read_bytes()
    except OSError as exc:
        raise CalibrationError(f"{path}: cannot read the file ({exc.strerror or exc})") from exc
    return parse_bench_csv(raw, path)


def parse_bench_csv(raw: bytes, path: str | Path) -> BenchTable:
    """The bench CSV ``raw`` (its bytes), known as ``path``, in SI columns.

    Blank lines and lines starting with ``#`` are skipped. Every cell must be a finite
    number; the error names the file (as ``path``), column, row (as a spreadsheet numbers
    it) and value.
    """
    path = Path(path)
    try:
        text = raw.decode("utf-8-sig")
    except UnicodeDecodeError as exc:
        raise CalibrationError(f"{path}: not a UTF-8 text file (byte {exc.start})") from exc
    lines = [(n, line) for n, line in enumerate(text.splitlines(), start=1)
             if line.strip() and not line.lstrip().startswith("#")]
    if not lines:
        raise CalibrationError(f"{path}: the file has no header row")
    header = next(csv.reader([lines[0][1]]))
    _column_specs(header, path)
    data = np.empty((len(lines) - 1, len(header)))
    for r, (line_number, line) in enumerate(lines[1:]):
        cells = next(csv.reader([line]))
        if len(cells) != len(header):
            raise CalibrationError(
                f"{path}: row {line_number} has {len(cells)} values, the header has {len(header)} columns"
            )
        for c, cell in enumerate(cells):
            try:
                value = float(cell)
            except ValueError:
                value = math.nan
            if not math.isfinite(value):
                raise CalibrationError(
                    f"{path}: column '{header[c].strip()}' row {line_number}: value '{cell.strip()}' is not a finite number"
                )
            data[r, c] = value
    return bench_table(header, data, path, hashlib.sha256(raw).hexdigest(), [n for n, _ in lines[1:]])


def bench_table(header: list[str], rows: np.ndarray, path: str | Path, sha256: str,
                line_numbers: list[int] | None = None) -> BenchTable:
    """A table from unit-suffixed ``header`` names and ``rows`` in those units (converted to SI).

    ``line_numbers`` are the rows' lines in the file (default: header on line 1).
    """
    path = Path(path)
    rows = np.asarray(rows, dtype=float).reshape(-1, len(header))
    specs = _column_specs(header, path)
    numbers = np.arange(2, rows.shape[0] + 2) if line_numbers is None else np.asarray(line_numbers, dtype=int)
    table = BenchTable(path=path, sha256=sha256, line_numbers=numbers)
    for c, ((quantity, unit, factor), name) in enumerate(zip(specs, header)):
        table.columns[quantity] = Column(quantity, unit, name.strip(), rows[:, c] * factor)
    return table
