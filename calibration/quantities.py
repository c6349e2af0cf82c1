"""The SI unit and the physically possible range of every calibrated quantity.

A value outside its range (a negative resistance, a zero inductance, a NaN position) is
a bench or file error, refused where it enters: a fit's inputs, its results, a
calibration file, the coil drive the rig uses.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

from calibration.errors import CalibrationError

INF = math.inf


@dataclass(frozen=True)
class Range:
    """Finite numbers between ``low`` and ``high``; an open end excludes its bound."""

    low: float = -INF
    high: float = INF
    low_open: bool = False
    high_open: bool = False

    def contains(self, value: float) -> bool:
        """True for a finite ``value`` inside the range."""
        if not math.isfinite(value):
            return False
        above = value > self.low if self.low_open else value >= self.low
        below = value < self.high if self.high_open else value <= self.high
        return above and below

    def text(self, unit: str = "") -> str:
        """The range as a person reads it: '> 0 and <= 1e+06 ohm'."""
        shown = "" if unit in ("", "1") else f" {unit}"
        bounds = []
        if self.low > -INF:
            bounds.append(f"{'>' if self.low_open else '>='} {self.low:g}")
        if self.high < INF:
            bounds.append(f"{'<' if self.high_open else '<='} {self.high:g}")
        return (" and ".join(bounds) + shown) if bounds else "any finite number"

    def problem(self, value: float, unit: str = "") -> str | None:
        """Why ``value`` is refused (None when it is inside the range)."""
        if self.contains(value):
            return None
        shown = "" if unit in ("", "1") else f" {unit}"
        if not math.isfinite(value):
            return f"{value:g} is not a finite number (allowed: {self.text(unit)})"
        return f"{value:g}{shown} is outside the allowed range {self.text(unit)}"


@dataclass(frozen=True)
class Quantity:
    """A calibrated quantity: its SI unit and physically possible range."""

    unit: str
    range: Range


def _q(unit: str, low: float = -INF, high: float = INF, low_open: bool = False) -> Quantity:
    return Quantity(unit, Range(low, high, low_open))


QUANTITIES: dict[str, Quantity] = {
    "m_magnet": _q("kg", 0.0, 1.0, True),
    "m_capsule": _q("kg", 0.0, 1.0, True),
    "mu": _q("1", 0.0, 10.0),
    "gap1": _q("m", 0.0, 1.0),
    "gap2": _q("m", 0.0, 1.0),
    "k": _q("N/m", 0.0, 1e9, True),
    "k1": _q("N/m", 0.0, 1e9, True),
    "k2": _q("N/m", 0.0, 1e9, True),
    "c": _q("N s/m", 0.0, 1e3),
    "g": _q("m/s^2", 0.0, 100.0, True),
    "k_contact_offset": _q("m", -1.0, 1.0),
    "k1_contact_offset": _q("m", -1.0, 1.0),
    "k2_contact_offset": _q("m", -1.0, 1.0),
    "coil_moment": _q("A m^2", 0.0, 100.0, True),
    "coil_axial_offset": _q("m", -1.0, 1.0),
    "coil_resistance": _q("ohm", 0.0, 1e6, True),
    "coil_inductance": _q("H", 0.0, 1e3, True),
    "coil_inner_radius": _q("m", 0.0, 1.0),
    "coil_outer_radius": _q("m", 0.0, 1.0, True),
    "coil_length": _q("m", 0.0, 1.0, True),
    "coil_turns": _q("1", 1.0, 1e6),
    "magnet_length": _q("m", 0.0, 1.0),
    "coil_magnet_position": _q("m", -1.0, 1.0),
    "coil_force_per_amp": _q("N/A", 0.0, 1e3, True),
    "amplifier_drop": _q("V", 0.0, 100.0),
    "mass": _q("kg", 0.0, 10.0, True),
    "mass_uncertainty": _q("kg", 0.0, 1.0),
}
"""Name (as in a calibration file or a fit's keyword) -> SI unit and allowed range."""

UNCERTAINTY = Range(0.0)
"""A standard uncertainty: finite and >= 0."""


def problem(name: str, value: float) -> str | None:
    """'name = value unit is outside ...' when ``name`` is a known quantity out of its range, else None."""
    quantity = QUANTITIES.get(name)
    if quantity is None:
        return None
    reason = quantity.range.problem(float(value), quantity.unit)
    return None if reason is None else f"{name} = {reason}"


def check(name: str, value: float, where: str = "") -> float:
    """``value`` when inside the range of quantity ``name``; :class:`CalibrationError` otherwise."""
    reason = problem(name, value)
    if reason is not None:
        raise CalibrationError(f"{where}{reason}")
    return value


def check_estimates(estimates, where: str = "") -> None:
    """Refuse a fit whose estimate or uncertainty is impossible; names the value and its range."""
    for estimate in estimates:
        reason = problem(estimate.name, estimate.value)
        if reason is None and not UNCERTAINTY.contains(estimate.uncertainty):
            reason = f"uncertainty of {estimate.name} = {UNCERTAINTY.problem(estimate.uncertainty, estimate.unit)}"
        spread = getattr(estimate, "spread", None)
        if reason is None and spread is not None and not UNCERTAINTY.contains(spread):
            reason = f"spread of {estimate.name} = {UNCERTAINTY.problem(spread, estimate.unit)}"
        if reason is not None:
            raise CalibrationError(f"{where}{reason} ({estimate.method or 'fitted'})")
