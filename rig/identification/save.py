"""An identification written into a calibration file's ``identified`` section."""

from __future__ import annotations

from datetime import datetime, timezone
from pathlib import Path

from calibration.file import CalibrationFile, IdentifiedSection, IdentifiedValue
from rig import software_version
from rig.identification.fit import UNITS
from rig.identification.identified import Identification


def identified_section(result: Identification) -> IdentifiedSection:
    """The identifiable values of ``result`` with their provenance."""
    document = result.to_json()
    return IdentifiedSection(
        values={name: IdentifiedValue(value=value, uncertainty=sigma, unit=UNITS[name])
                for name, (value, sigma) in result.identified_values().items()},
        correlation={a: row for a, row in document["correlation"].items() if result.estimate.identifiable[a]},
        friction_law=result.friction_law,
        campaigns=result.campaigns,
        software_version=software_version(),
        date=datetime.now(timezone.utc),
        method=result.uncertainty_method,
        rms_mm=document["rms_mm"],
        heldout_rms_mm_s=document["heldout_rms_mm_s"],
    )


def save_identified(path: str | Path, result: Identification) -> Path:
    """Write ``result`` as the ``identified`` section of the calibration file at ``path``
    (created when absent; its bench values are kept)."""
    path = Path(path)
    calibration = CalibrationFile.load(path) if path.exists() else CalibrationFile.nominal()
    return calibration.model_copy(update={"identified": identified_section(result)}).save(path)
