"""The calibration file: every bench value with its uncertainty, method, date and source.

JSON, validated, versioned::

    {"format": "capsule-rig-calibration", "version": 1, "updated": "...",
     "values": {"k": {"value": 62.0, "uncertainty": 0.03, "unit": "N/m",
                      "method": "...", "date": "...", "source_file": "spring.csv",
                      "source_sha256": "..."}, ...}}

Optional per entry (files without them load unchanged): ``spread``, the trial-to-trial
standard deviation [SI ``unit``] of a value measured as a mean over repeated trials
(mu from the tilt test; a prediction of one trial draws from it, the mean's
``uncertainty`` beside it); ``correlation``, the correlation coefficient with each value
fitted jointly with this one (``{"coil_axial_offset": -0.93}``, stated on both entries);
``details``, the fit's figures, with ``adequate`` / ``adequacy_reason`` (the fit's own
model check) and ``uncertainty_budget`` (type A, each type-B term, combined) per entry.
A value without a stated correlation is uncorrelated with the others.

Optional ``identified``: values fitted to recorded campaigns by ``capsule-rig identify``
(``{"values": {name: {"value", "uncertainty", "unit"}}, "correlation", "friction_law",
"campaigns", "software_version", "date", ...}``). They take precedence over the bench
values of the same name wherever the file is used; ``force_scale`` multiplies the coil's
force (its magnet moment), the velocity law's coefficients are kept for the record.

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
    spread: float | None = Field(None, ge=0, allow_inf_nan=False,
                                 description="trial-to-trial standard deviation [unit] (a mean over trials)")
    correlation: dict[str, float] | None = Field(
        None, description="correlation coefficient with each value fitted jointly with this one")
    details: dict[str, Any] = Field(default_factory=dict)

    @field_validator("correlation")
    @classmethod
    def _coefficients(cls, correlation: dict[str, float] | None) -> dict[str, float] | None:
        for name, r in (correlation or {}).items():
            if not (isinstance(r, (int, float)) and -1.0 <= r <= 1.0):
                raise ValueError(f"correlation with {name!r} = {r!r} is outside the allowed range >= -1 and <= 1")
        return correlation


class IdentifiedValue(BaseModel):
    """A value fitted to recorded campaigns [SI ``unit``] with its standard uncertainty."""

    model_config = ConfigDict(extra="forbid")

    value: float = Field(allow_inf_nan=False)
    uncertainty: float = Field(ge=0, allow_inf_nan=False, description="standard (1 sigma)")
    unit: str


class IdentifiedSection(BaseModel):
    """What ``capsule-rig identify --save`` wrote: the values, how they were found and from what."""

    model_config = ConfigDict(extra="forbid")

    values: dict[str, IdentifiedValue]
    correlation: dict[str, dict[str, float | None]] = Field(default_factory=dict)
    friction_law: Literal["coulomb", "velocity"]
    campaigns: list[str]
    software_version: str
    date: datetime
    method: str = ""
    rms_mm: float | None = None
    heldout_rms_mm_s: float | None = None

    @field_validator("values")
    @classmethod
    def _possible(cls, values: dict[str, IdentifiedValue]) -> dict[str, IdentifiedValue]:
        for name, entry in values.items():
            reason = out_of_range(name, entry.value)
            if reason is not None:
                raise ValueError(f"identified value {reason}")
            if name == "force_scale" and not entry.value > 0:
                raise ValueError(f"identified value force_scale = {entry.value:g} is outside the allowed range > 0")
        return values


class CalibrationFile(BaseModel):
    """All bench calibrations in force; an empty one means nominal values throughout."""

    model_config = ConfigDict(extra="forbid")

    format: Literal["capsule-rig-calibration"] = FORMAT
    version: Literal[1] = VERSION
    updated: datetime | None = None
    values: dict[str, CalibrationValue] = Field(default_factory=dict)
    identified: IdentifiedSection | None = None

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
            for other, r in (entry.correlation or {}).items():
                if other == name or other not in values:
                    raise ValueError(f"value {name!r}: correlation with {other!r}: there is no other value {other!r} "
                                     f"in the file")
                stated = (values[other].correlation or {}).get(name)
                if stated is not None and abs(stated - r) > 1e-9:
                    raise ValueError(f"value {name!r}: correlation with {other!r} = {r:g}, but {other!r} states "
                                     f"{stated:g} (they must agree)")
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
        replaced = {estimate.name for estimate in result.estimates}
        values = {}
        for name, entry in self.values.items():
            kept = {o: r for o, r in (entry.correlation or {}).items() if o not in replaced}
            if kept != (entry.correlation or {}):
                entry = entry.model_copy(update={"correlation": kept or None})
            values[name] = entry
        budgets = result.details.get("uncertainty_budget", {})
        for n, estimate in enumerate(result.estimates):
            if n == 0:
                details = result.details
            elif estimate.name in budgets:
                details = {key: result.details[key] for key in ("adequate", "adequacy_reason") if key in result.details}
                details["uncertainty_budget"] = {estimate.name: budgets[estimate.name]}
            else:
                details = {}
            values[estimate.name] = CalibrationValue(
                value=estimate.value,
                uncertainty=estimate.uncertainty,
                unit=estimate.unit,
                method=estimate.method or result.method,
                date=date,
                source_file=result.source_file,
                source_sha256=result.source_sha256,
                dof=estimate.dof,
                spread=estimate.spread,
                correlation=result.correlations_of(estimate.name) or None,
                details=details,
            )
        return CalibrationFile(values=values, updated=date, identified=self.identified)

    def uncertainties(self) -> dict[str, float]:
        """Standard uncertainty [SI] of every value, by name (0 for a value stated without one)."""
        return {name: entry.uncertainty or 0.0 for name, entry in self.values.items()}

    def spreads(self) -> dict[str, float]:
        """Trial-to-trial standard deviation [SI] of every value that states one, by name."""
        return {name: entry.spread for name, entry in self.values.items() if entry.spread is not None}

    def correlation(self, a: str, b: str) -> float:
        """Correlation coefficient of values ``a`` and ``b`` (1 for a value with itself, 0 when
        not stated)."""
        if a == b:
            return 1.0
        for first, second in ((a, b), (b, a)):
            entry = self.values.get(first)
            if entry is not None and entry.correlation and second in entry.correlation:
                return float(entry.correlation[second])
        return 0.0

    def value(self, name: str, default: float | None = None) -> float:
        """The value [SI] called ``name``, or ``default`` when absent (KeyError if no default)."""
        if name in self.values:
            return self.values[name].value
        if default is None:
            raise KeyError(name)
        return default

    def model_params(self, base: ModelParams | None = None) -> ModelParams:
        """``base`` (Table 2 by default) with every calibrated model field replaced, the
        identified ones taking precedence."""
        merged = (base or ModelParams()).model_dump()
        merged.update({n: e.value for n, e in self.values.items() if n in ModelParams.model_fields})
        if self.identified is not None:
            merged.update({n: e.value for n, e in self.identified.values.items() if n in ModelParams.model_fields})
        return ModelParams(**merged)

    def coil(self) -> CoilDrive:
        """The coil drive (force from current, supply voltage for a force) as calibrated,
        its force multiplied by an identified ``force_scale``.

        Entries that are absent keep the nominal bench coil of :mod:`sim_bench.coil`.
        """
        drive = drive_from_values({n: e.value for n, e in self.values.items()})
        scale = self.identified.values.get("force_scale") if self.identified is not None else None
        return drive if scale is None else drive.with_moment(drive.magnet.moment * scale.value)

    def magnet_position(self, default: float) -> float:
        """Calibrated magnet position on the bench [m] (balance datum), else ``default``."""
        return self.value("coil_magnet_position", default)

    def rows(self) -> list[dict[str, Any]]:
        """One plain row per value for display: name, value, uncertainty, unit, method, date, source,
        spread, correlation, adequate (None where the entry does not say)."""
        out = []
        for name in sorted(self.values):
            entry = self.values[name]
            out.append({
                "name": name, "value": entry.value, "uncertainty": entry.uncertainty, "unit": entry.unit,
                "method": entry.method, "date": entry.date.isoformat(timespec="seconds"),
                "source_file": entry.source_file, "source_sha256": entry.source_sha256,
                "spread": entry.spread, "correlation": entry.correlation, "adequate": entry.details.get("adequate"),
            })
        return out
