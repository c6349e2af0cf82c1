"""The options a bench fit takes beyond its CSV file, in edge units, and their conversion to SI.

The REST API takes them as query parameters and ``capsule-rig calibrate`` as command-line
options; both turn them into a fit's keyword arguments with :meth:`FitOptions.for_kind`.
"""

from __future__ import annotations

import math
from typing import Any, Literal

import annotated_types
from pydantic import BaseModel, ConfigDict, Field

from calibration.budget import Instruments
from calibration.quantities import Range
from sim_bench.coil import AxialMagnet, SolenoidGeometry

Kind = Literal["spring", "damping", "friction", "coil"]

DEG = math.pi / 180.0

INSTRUMENT_OPTIONS: dict[str, tuple[str, float, tuple[str, ...], str]] = {
    "force_resolution_mN": ("force_resolution", 1e-3, ("spring",), "load-cell resolution [mN]"),
    "force_accuracy_percent": ("force_accuracy", 1e-2, ("spring",), "load-cell accuracy class [% of reading]"),
    "displacement_resolution_mm": ("displacement_resolution", 1e-3, ("spring", "damping"),
                                   "displacement sensor resolution [mm]"),
    "displacement_accuracy_percent": ("displacement_accuracy", 1e-2, ("spring",),
                                      "displacement sensor accuracy [% of reading]"),
    "mass_resolution_g": ("mass_resolution", 1e-3, ("damping", "coil"), "balance resolution (readability) [g]"),
    "mass_accuracy_percent": ("mass_accuracy", 1e-2, ("damping", "coil"), "balance accuracy [% of reading]"),
    "current_accuracy_percent": ("current_accuracy", 1e-2, ("coil",), "ammeter accuracy [% of reading]"),
    "position_resolution_mm": ("position_resolution", 1e-3, ("coil",), "coil position scale resolution [mm]"),
    "angle_resolution_deg": ("angle_resolution", DEG, ("friction",), "protractor / inclinometer resolution [deg]"),
    "angle_accuracy_deg": ("angle_accuracy", DEG, ("friction",), "protractor / inclinometer accuracy, +- [deg]"),
    "length_resolution_mm": ("length_resolution", 1e-3, ("friction",), "ruler resolution [mm]"),
    "length_accuracy_mm": ("length_accuracy", 1e-3, ("friction",), "ruler accuracy, +- [mm]"),
}
"""Type-B option (edge unit) -> (:class:`Instruments` field, factor to SI, kinds it applies to, help).
A resolution is the instrument's step (uncertainty step/sqrt 12), an accuracy its limits
of error (+-a, uncertainty a/sqrt 3); see :mod:`calibration.budget`."""


class FitOptionError(ValueError):
    """A fit option that is missing or impossible for the kind; names the field, value and what is allowed."""

    def __init__(self, field: str, value: Any, allowed: str, message: str) -> None:
        super().__init__(message)
        self.field, self.value, self.allowed = field, value, allowed


class FitOptions(BaseModel):
    """What a fit needs beyond the CSV file, in edge units; each kind reads its own."""

    model_config = ConfigDict(extra="forbid", allow_inf_nan=False)

    name: Literal["k", "k1", "k2"] = Field("k", description="spring: the stiffness measured (helical spring k, constraint k1 or k2)")
    mass_g: float | None = Field(None, gt=0, le=10_000, description="damping: the vibrating mass [g] (required)")
    mass_uncertainty_g: float = Field(0.0, ge=0, le=1_000, description="damping: its standard uncertainty [g]")
    inner_radius_mm: float | None = Field(None, gt=0, le=1_000, description="coil: winding inner radius [mm]")
    outer_radius_mm: float | None = Field(None, gt=0, le=1_000, description="coil: winding outer radius [mm]")
    length_mm: float | None = Field(None, gt=0, le=1_000, description="coil: winding length [mm]")
    turns: int | None = Field(None, ge=1, le=1_000_000, description="coil: number of turns")
    magnet_length_mm: float = Field(AxialMagnet().length * 1e3, ge=0, le=1_000, description="coil: magnet length [mm]")
    resistance_ohm: float | None = Field(None, gt=0, le=1e6, description="coil: measured resistance [ohm]")
    inductance_mH: float | None = Field(None, gt=0, le=1e6, description="coil: measured inductance [mH]")
    magnet_position_mm: float | None = Field(None, ge=-1_000, le=1_000, description="coil: magnet position on the bench [mm]")
    amplifier_drop_V: float | None = Field(None, ge=0, le=100, description="coil: amplifier voltage drop [V]")
    force_resolution_mN: float | None = Field(None, ge=0, le=1e6, description="spring: load-cell resolution [mN]")
    force_accuracy_percent: float | None = Field(None, ge=0, le=100, description="spring: load-cell accuracy class [% of reading]")
    displacement_resolution_mm: float | None = Field(None, ge=0, le=1_000, description="spring, damping: displacement sensor resolution [mm]")
    displacement_accuracy_percent: float | None = Field(None, ge=0, le=100, description="spring: displacement sensor accuracy [% of reading]")
    mass_resolution_g: float | None = Field(None, ge=0, le=10_000, description="damping, coil: balance resolution [g]")
    mass_accuracy_percent: float | None = Field(None, ge=0, le=100, description="damping, coil: balance accuracy [% of reading]")
    current_accuracy_percent: float | None = Field(None, ge=0, le=100, description="coil: ammeter accuracy [% of reading]")
    position_resolution_mm: float | None = Field(None, ge=0, le=1_000, description="coil: position scale resolution [mm]")
    angle_resolution_deg: float | None = Field(None, ge=0, le=90, description="friction: protractor resolution [deg]")
    angle_accuracy_deg: float | None = Field(None, ge=0, le=90, description="friction: protractor accuracy, +- [deg]")
    length_resolution_mm: float | None = Field(None, ge=0, le=1_000, description="friction: ruler resolution [mm]")
    length_accuracy_mm: float | None = Field(None, ge=0, le=1_000, description="friction: ruler accuracy, +- [mm]")

    @classmethod
    def allowed(cls, name: str) -> Range:
        """The range field ``name`` accepts (its bounds as declared above)."""
        bounds = {"low": -float("inf"), "high": float("inf"), "low_open": False, "high_open": False}
        for constraint in cls.model_fields[name].metadata:
            if isinstance(constraint, annotated_types.Gt):
                bounds.update(low=float(constraint.gt), low_open=True)
            elif isinstance(constraint, annotated_types.Ge):
                bounds.update(low=float(constraint.ge), low_open=False)
            elif isinstance(constraint, annotated_types.Lt):
                bounds.update(high=float(constraint.lt), high_open=True)
            elif isinstance(constraint, annotated_types.Le):
                bounds.update(high=float(constraint.le), high_open=False)
        return Range(**bounds)

    def instruments(self, kind: Kind) -> Instruments:
        """The type-B figures declared, SI; refuses one that does not apply to ``kind``."""
        declared = {}
        for option, (attribute, factor, kinds, _) in INSTRUMENT_OPTIONS.items():
            value = getattr(self, option)
            if value is None:
                continue
            if kind not in kinds:
                raise FitOptionError(option, value, f"a {' or '.join(kinds)} fit",
                                     f"{option}={value:g} does not apply to a {kind} fit (it applies to: {', '.join(kinds)})")
            declared[attribute] = value * factor
        return Instruments(**declared)

    def for_kind(self, kind: Kind) -> dict[str, Any]:
        """The fit's keyword options, SI. :class:`FitOptionError` names a missing or impossible option."""
        instruments = {"instruments": self.instruments(kind)}
        if kind == "spring":
            return {"name": self.name, **instruments}
        if kind == "damping":
            if self.mass_g is None:
                raise FitOptionError("mass_g", None, "required", "mass_g is required for a damping fit")
            return {"mass": self.mass_g * 1e-3, "mass_uncertainty": self.mass_uncertainty_g * 1e-3, **instruments}
        if kind == "friction":
            return instruments
        nominal = SolenoidGeometry()
        inner = _si(self.inner_radius_mm, 1e-3, nominal.inner_radius)
        outer = _si(self.outer_radius_mm, 1e-3, nominal.outer_radius)
        if inner >= outer:
            raise FitOptionError(
                "inner_radius_mm", inner * 1e3, f"< outer_radius_mm = {outer * 1e3:g}",
                f"inner_radius_mm={inner * 1e3:g} must be below outer_radius_mm={outer * 1e3:g}",
            )
        geometry = SolenoidGeometry(
            inner_radius=inner,
            outer_radius=outer,
            length=_si(self.length_mm, 1e-3, nominal.length),
            turns=self.turns if self.turns is not None else nominal.turns,
        )
        return {
            "geometry": geometry,
            "magnet_length": self.magnet_length_mm * 1e-3,
            "resistance": self.resistance_ohm,
            "inductance": _si(self.inductance_mH, 1e-3, None),
            "magnet_position": _si(self.magnet_position_mm, 1e-3, None),
            "amplifier_drop": self.amplifier_drop_V,
            **instruments,
        }


def _si(value: float | None, factor: float, default: float | None) -> float | None:
    """``value`` times ``factor`` (edge unit to SI), or ``default`` when not given."""
    return default if value is None else value * factor
