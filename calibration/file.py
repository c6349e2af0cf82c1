"""The calibration file: every bench value with its uncertainty, method, date and source.

JSON, validated, versioned::

    {"format": "capsule-rig-calibration", "version": 1, "updated": "...",
     "values": {"k": {"value": 62.0, "uncertainty": 0.03, "unit": "N/m",
                      "method": "...", "date": "...", "source_file": "spring.csv",
                      "source_sha256": "..."}, ...}}

Names that are fields of :class:`sim_bench.params.ModelParams` (k, k1, k2, c, mu, ...)
replace the model's values; the ``coil_*`` and ``magnet_length`` entries describe the
coil drive the rig turns a wanted force into a supply voltage with. All values SI.
"""

from __future__ import annotations

import json
import os
import tempfile
from datetime import datetime, timezone
from pathlib import Path
from typing import Any, Literal

from pydantic import BaseModel, ConfigDict, Field, ValidationError, field_validator

from calibration.coil import drive_from_values
from calibration.errors import CalibrationError
from calibration.quantities import QUANTITIES, problem as out_of_range
from calibration.result import FitResult
from sim_bench.coil import CoilDrive
from sim_bench.params import ModelParams

FORMAT = "capsule-rig-calibration"
VERSION = 1

EXPECTED_UNITS: dict[str, str] = {name: quantity.unit for name, quantity in QUANTITIES.items()}
"""The SI unit each known value must carry."""


class CalibrationValue(BaseModel):
    """One calibrated value [SI ``unit``] with its standard uncertainty and provenance."""

    model_config = ConfigDict(extra="forbid")

    value: float = Field(allow_inf_nan=False)
    uncertainty: float | None = Field(None, ge=0, allow_inf_nan=False, description="standard (1 sigma)")
    unit: str
    method: str
    date: datetime
    source_file: str | None = None
    source_sha256: str | None = Field(None, pattern=r"^[0-9a-f]{64}$")
    dof: float | None = Field(None, gt=0, description="degrees of freedom of the uncertainty")
    details: dict[str, Any] = Field(default_factory=dict)


class CalibrationFile(BaseModel):
    """All bench calibrations in force; an empty one means nominal values throughout."""

    model_config = ConfigDict(extra="forbid")

    format: Literal["capsule-rig-calibration"] = FORMAT
    version: Literal[1] = VERSION
    updated: datetime | None = None
    values: dict[str, CalibrationValue] = Field(default_factory=dict)

    @field_validator("values")
    @classmethod
    def _names_and_units(cls, values: dict[str, CalibrationValue]) -> dict[str, CalibrationValue]:
        for name, entry in values.items():
            if not name or not name.replace("_", "a").isalnum() or not name[0].isalpha():
                raise ValueError(f"value name {name!r} must be letters, digits and '_', starting with a letter")
            expected = EXPECTED_UNITS.get(name)
            if expected is not None and entry.unit != expected:
                raise ValueError(f"value {name!r} has unit {entry.unit!r}, it must be {expected!r}")
            reason = out_of_range(name, entry.value)
            if reason is not None:
                raise ValueError(f"value {reason}")
        params = {n: e.value for n, e in values.items() if n in ModelParams.model_fields}
        try:
            ModelParams(**params)
        except ValidationError as exc:
            problem = exc.errors()[0]
            raise ValueError(f"value {problem['loc'][0]!r} = {problem['input']}: {problem['msg']}") from None
        return values

    @classmethod
    def nominal(cls) -> "CalibrationFile":
        """No calibration: the model's Table 2 values and the nominal bench coil."""
        return cls()

    @property
    def is_nominal(self) -> bool:
        """True when nothing has been calibrated."""
        return not self.values

    @classmethod
    def load(cls, path: str | Path) -> "CalibrationFile":
        """Read and validate a calibration file; errors name the file and the field."""
        path = Path(path)
        try:
            text = path.read_text(encoding="utf-8")
        except OSError as exc:
            raise CalibrationError(f"{path}: cannot read the calibration file ({exc.strerror or exc})") from exc
        try:
            data = json.loads(text)
        except json.JSONDecodeError as exc:
            raise CalibrationError(f"{path}: not JSON (line {exc.lineno}, column {exc.colno}: {exc.msg})") from exc
        try:
            return cls.model_validate(data)
        except ValidationError as exc:
            problem = exc.errors()[0]
            field = ".".join(str(part) for part in problem["loc"]) or "file"
            value = problem.get("input")
            shown = "" if isinstance(value, dict) else f" (value {value!r})"
            reason = str(problem["ctx"]["error"]) if problem["type"] == "value_error" else problem["msg"]
            raise CalibrationError(f"{path}: field '{field}'{shown}: {reason}") from None

    @classmethod
    def load_or_nominal(cls, path: str | Path | None) -> "CalibrationFile":
        """The file at ``path``, or the nominal calibration when ``path`` is None."""
        return cls.nominal() if path is None else cls.load(path)

    def save(self, path: str | Path) -> Path:
        """Write atomically (a crash leaves the old file or the new one, never half)."""
        path = Path(path)
        text = self.model_dump_json(indent=2, exclude_none=True) + "\n"
        handle, temporary = tempfile.mkstemp(dir=path.parent or Path("."), prefix=f".{path.name}.", suffix=".tmp")
        try:
            with os.fdopen(handle, "w", encoding="utf-8") as stream:
                stream.write(text)
            os.replace(temporary, path)
        except BaseException:
            Path(temporary).unlink(missing_ok=True)
            raise
        return path

    def with_result(self, result: FitResult, date: datetime | None = None) -> "CalibrationFile":
        """A copy with every estimate of ``result`` added or replaced."""
        date = date or datetime.now(timezone.utc)
        values = dict(self.values)
        for n, estimate in enumerate(result.estimates):
            values[estimate.name] = CalibrationValue(
                value=estimate.value,
                uncertainty=estimate.uncertainty,
                unit=estimate.unit,
                method=estimate.method or result.method,
                date=date,
                source_file=result.source_file,
                source_sha256=result.source_sha256,
                dof=estimate.dof,
                details=result.details if n == 0 else {},
            )
        return CalibrationFile(values=values, updated=date)

    def value(self, name: str, default: float | None = None) -> float:
        """The value [SI] called ``name``, or ``default`` when absent (KeyError if no default)."""
        if name in self.values:
            return self.values[name].value
        if default is None:
            raise KeyError(name)
        return default

    def model_params(self, base: ModelParams | None = None) -> ModelParams:
        """``base`` (Table 2 by default) with every calibrated model field replaced."""
        merged = (base or ModelParams()).model_dump()
        merged.update({n: e.value for n, e in self.values.items() if n in ModelParams.model_fields})
        return ModelParams(**merged)

    def coil(self) -> CoilDrive:
        """The coil drive (force from current, supply voltage for a force) as calibrated.

        Entries that are absent keep the nominal bench coil of :mod:`sim_bench.coil`.
        """
        return drive_from_values({n: e.value for n, e in self.values.items()})

    def magnet_position(self, default: float) -> float:
        """Calibrated magnet position on the bench [m] (balance datum), else ``default``."""
        return self.value("coil_magnet_position", default)

    def rows(self) -> list[dict[str, Any]]:
        """One plain row per value for display: name, value, uncertainty, unit, method, date, source."""
        out = []
        for name in sorted(self.values):
            entry = self.values[name]
            out.append({
                "name": name, "value": entry.value, "uncertainty": entry.uncertainty, "unit": entry.unit,
                "method": entry.method, "date": entry.date.isoformat(timespec="seconds"),
                "source_file": entry.source_file, "source_sha256": entry.source_sha256,
            })
        return out
