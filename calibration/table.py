"""Bench CSV files whose header names carry the unit (``displacement_mm,force_N``).

Every column is converted to SI on reading. Names match case-insensitively; the part
before the unit suffix is the quantity (``Time_ms`` is quantity ``time`` in seconds).
A column whose name has no known unit suffix (``trial``, ``sample``, ``operator_note``)
is a bookkeeping column: kept as text, never refused, and ignored by a fit that does
not need it (the fit says which it ignored).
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


@dataclass(frozen=True)
class Label:
    """A bookkeeping column without a known unit: the header as written, its cells as text."""

    header: str
    values: tuple[str, ...]

    @property
    def stem(self) -> str:
        """The name before an unknown suffix, lower case (``force`` for ``force_nN``)."""
        return self.header.rsplit("_", 1)[0].strip().lower() if "_" in self.header else self.header.strip().lower()


@dataclass
class BenchTable:
    """The columns of one bench CSV file, in SI, keyed by quantity name (lower case).

    ``labels`` are the bookkeeping columns without a unit, in file order; ``used_labels``
    the headers of those a fit read (:meth:`label`).
    """

    path: Path
    sha256: str
    line_numbers: np.ndarray
    columns: dict[str, Column] = field(default_factory=dict)
    labels: list[Label] = field(default_factory=list)
    used_labels: set[str] = field(default_factory=set)

    def label(self, name: str) -> Label | None:
        """The bookkeeping column called ``name`` (case-insensitive), marked as used; None if absent."""
        for label in self.labels:
            if label.header.strip().lower() == name:
                self.used_labels.add(label.header)
                return label
        return None

    def ignored_labels(self) -> list[str]:
        """Headers of the bookkeeping columns no fit has read."""
        return [label.header for label in self.labels if label.header not in self.used_labels]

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
            for label in self.labels:
                if label.stem == quantity:
                    raise CalibrationError(
                        f"{self.path}: column '{label.header}' has no known unit, so it cannot be the {quantity} "
                        f"(write it as {quantity}_<unit>, unit one of {', '.join(sorted(UNIT_FACTORS))})"
                    )
            available = ", ".join(c.header for c in self.columns.values())
            unitless = ", ".join(label.header for label in self.labels)
            raise CalibrationError(
                f"{self.path}: column '{quantity}_<unit>' is missing (columns: {available or 'none'}"
                f"{'; without a unit: ' + unitless if unitless else ''})"
            )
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


def parse_header(name: str) -> tuple[str, str, float] | None:
    """(quantity, SI unit, factor) from a header name such as ``Displacement_mm``; None for a
    bookkeeping column (no unit suffix, or a suffix that is not a known unit)."""
    stripped = name.strip()
    if "_" not in stripped:
        return None
    quantity, suffix = stripped.rsplit("_", 1)
    unit = UNIT_FACTORS.get(suffix.lower())
    if unit is None or not quantity:
        return None
    return quantity.lower(), unit[0], unit[1]


def _column_specs(header: list[str], path: Path) -> list[tuple[str, str, float] | None]:
    """(quantity, SI unit, factor) per header name (None: bookkeeping); refuses two columns of one quantity."""
    specs = [parse_header(name) for name in header]
    seen: dict[str, str] = {}
    for spec, name in zip(specs, header):
        if spec is None:
            continue
        if spec[0] in seen:
            raise CalibrationError(f"{path}: columns '{seen[spec[0]]}' and '{name.strip()}' are the same quantity")
        seen[spec[0]] = name.strip()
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

    Blank lines and lines starting with ``#`` are skipped. Every cell of a column with a
    unit must be a finite number (the error names the file (as ``path``), column, row (as
    a spreadsheet numbers it) and value); bookkeeping columns hold any text.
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
    header = [name if name.strip() else f"column {c + 1}" for c, name in enumerate(header)]
    specs = _column_specs(header, path)
    data = np.empty((len(lines) - 1, len(header)), dtype=object)
    for r, (line_number, line) in enumerate(lines[1:]):
        cells = next(csv.reader([line]))
        if len(cells) != len(header):
            raise CalibrationError(
                f"{path}: row {line_number} has {len(cells)} values, the header has {len(header)} columns"
            )
        for c, cell in enumerate(cells):
            if specs[c] is None:
                data[r, c] = cell.strip()
                continue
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

    ``line_numbers`` are the rows' lines in the file (default: header on line 1). Columns
    without a known unit are kept as text (:class:`Label`).
    """
    path = Path(path)
    rows = np.asarray(rows, dtype=object).reshape(-1, len(header))
    specs = _column_specs(header, path)
    numbers = np.arange(2, rows.shape[0] + 2) if line_numbers is None else np.asarray(line_numbers, dtype=int)
    table = BenchTable(path=path, sha256=sha256, line_numbers=numbers)
    for c, (spec, name) in enumerate(zip(specs, header)):
        if spec is None:
            table.labels.append(Label(name.strip(), tuple(str(v) for v in rows[:, c])))
            continue
        quantity, unit, factor = spec
        table.columns[quantity] = Column(quantity, unit, name.strip(), rows[:, c].astype(float) * factor)
    return table
