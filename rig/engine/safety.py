"""Safety limits of the rig and the check a plan must pass before anything moves.

Every trial is checked against the limits of the PWM source, the supply, the coil
(voltage, steady current V/R, heat D·V²/R per trial and within any minute) and the
calibrated force range. A plan with any offending trial is refused whole; the refusal
lists every trial and field that broke a limit.
"""

from __future__ import annotations

import bisect
from dataclasses import dataclass
from typing import Protocol, Sequence

from pydantic import BaseModel, ConfigDict, Field, model_validator

from rig.engine.plan import TrialSpec

HEAT_WINDOW_S = 60.0


class ForceToVoltage(Protocol):
    """What the safety check needs of the coil calibration."""

    coil_resistance: float  # [ohm]

    def voltage_for_force(self, force: float, period: float, duty: float) -> float:
        """Supply voltage [V] giving the mean on-phase force ``force`` [N]."""

    def force_range(self) -> tuple[float, float]:
        """The calibrated force range [N]."""


class SafetyLimits(BaseModel):
    """Limits of the rig, edge units (they are written in the rig configuration file)."""

    model_config = ConfigDict(extra="forbid", frozen=True)

    period_min_ms: float = Field(10.0, gt=0, description="shortest excitation period [ms]")
    period_max_ms: float = Field(200.0, gt=0, description="longest excitation period [ms]")
    duty_min: float = Field(0.05, gt=0, lt=1, description="smallest duty cycle [-]")
    duty_max: float = Field(0.95, gt=0, lt=1, description="largest duty cycle [-]")
    voltage_min_V: float = Field(0.6, ge=0, description="lowest supply voltage the amplifier follows [V]")
    voltage_max_V: float = Field(25.0, gt=0, description="highest supply voltage [V]")
    current_max_A: float = Field(2.0, gt=0, description="highest steady coil current V/R [A]")
    trial_heat_max_J: float = Field(600.0, gt=0, description="coil heat D·V²/R·t of one trial [J]")
    minute_heat_max_J: float = Field(900.0, gt=0, description="coil heat within any 60 s [J]")
    trial_duration_max_s: float = Field(300.0, gt=0, description="longest excitation of one trial [s]")

    @model_validator(mode="after")
    def _ordered(self) -> "SafetyLimits":
        for low, high in (("period_min_ms", "period_max_ms"), ("duty_min", "duty_max"), ("voltage_min_V", "voltage_max_V")):
            if getattr(self, low) >= getattr(self, high):
                raise ValueError(f"{low}={getattr(self, low)} must be below {high}={getattr(self, high)}")
        return self


@dataclass(frozen=True)
class Violation:
    """One trial field outside its allowed range."""

    trial: int
    setting: int
    repeat: int
    field: str
    value: float
    allowed: str

    def __str__(self) -> str:
        return f"trial {self.trial} (setting {self.setting}, repeat {self.repeat}): {self.field}={self.value:.6g} outside {self.allowed}"


class PlanRefused(ValueError):
    """A plan with at least one trial outside the safety limits; nothing was started."""

    def __init__(self, violations: Sequence[Violation]):
        self.violations = list(violations)
        lines = "\n  ".join(str(v) for v in self.violations)
        super().__init__(f"plan refused, {len(self.violations)} limit violation(s):\n  {lines}")


@dataclass(frozen=True)
class TrialDrive:
    """The electrical operating point of one trial."""

    voltage: float  # supply voltage [V]
    current: float  # steady coil current V/R [A]
    power: float  # mean coil heating D·V²/R [W]
    heat: float  # heat over the trial [J]
    current_limit: float  # supply current limit to set [A]


def trial_drive(trial: TrialSpec, coil: ForceToVoltage, limits: SafetyLimits) -> TrialDrive:
    """Voltage, current and heat of a trial; the supply's current limit with 20 % headroom."""
    voltage = coil.voltage_for_force(trial.force, trial.period, trial.duty)
    current = voltage / coil.coil_resistance
    power = trial.duty * voltage**2 / coil.coil_resistance
    limit = min(limits.current_max_A, max(0.05, 1.2 * current))
    return TrialDrive(voltage, current, power, power * trial.duration, limit)


def _range(value: float, low: float, high: float) -> bool:
    """``low <= value <= high`` with a 1e-12 allowance for values converted between units."""
    return low - 1e-12 <= value <= high + 1e-12


def check_trials(trials: Sequence[TrialSpec], coil: ForceToVoltage, limits: SafetyLimits) -> list[Violation]:
    """Every limit violation of every trial (empty when the plan is safe)."""
    violations: list[Violation] = []
    f_low, f_high = coil.force_range()
    drives: list[TrialDrive | None] = []

    def bad(trial: TrialSpec, field: str, value: float, allowed: str) -> None:
        violations.append(Violation(trial.index, trial.setting, trial.repeat, field, value, allowed))

    for trial in trials:
        drivable = True
        if not _range(trial.period_ms, limits.period_min_ms, limits.period_max_ms):
            bad(trial, "period_ms", trial.period_ms, f"[{limits.period_min_ms:g}, {limits.period_max_ms:g}] ms")
            drivable = False
        if not _range(trial.duty, limits.duty_min, limits.duty_max):
            bad(trial, "duty", trial.duty, f"[{limits.duty_min:g}, {limits.duty_max:g}]")
            drivable = False
        if trial.duration > limits.trial_duration_max_s:
            bad(trial, "duration_s", trial.duration, f"<= {limits.trial_duration_max_s:g} s")
        if not _range(trial.force, f_low, f_high):
            bad(trial, "force_mN", trial.force_mN, f"calibrated range [{f_low * 1e3:g}, {f_high * 1e3:g}] mN")
            drivable = False
        if not drivable:
            drives.append(None)
            continue
        drive = trial_drive(trial, coil, limits)
        drives.append(drive)
        if not _range(drive.voltage, limits.voltage_min_V, limits.voltage_max_V):
            bad(trial, "voltage_V", drive.voltage, f"[{limits.voltage_min_V:g}, {limits.voltage_max_V:g}] V")
        if drive.current > limits.current_max_A:
            bad(trial, "current_A", drive.current, f"<= {limits.current_max_A:g} A")
        if drive.heat > limits.trial_heat_max_J:
            bad(trial, "heat_J", drive.heat, f"<= {limits.trial_heat_max_J:g} J per trial")
    for trial, heat in zip(trials, minute_heat(trials, drives)):
        if heat > limits.minute_heat_max_J:
            bad(trial, "heat_per_minute_J", heat, f"<= {limits.minute_heat_max_J:g} J within {HEAT_WINDOW_S:g} s")
    violations.sort(key=lambda v: v.trial)
    return violations


def minute_heat(trials: Sequence[TrialSpec], drives: Sequence[TrialDrive | None]) -> list[float]:
    """For each trial, the largest coil heat [J] in a 60 s window that begins at its start
    or ends at its end, for the trials run back to back with their rests (the worst case:
    time spent tracking between trials only cools the coil further)."""
    segments: list[tuple[float, float, float]] = []
    before: list[float] = []
    t = total = 0.0
    for trial, drive in zip(trials, drives):
        power = drive.power if drive is not None else 0.0
        segments.append((t, t + trial.duration, power))
        before.append(total)
        total += power * trial.duration
        t += trial.duration + trial.rest
    starts = [s for s, _, _ in segments]

    def heat_until(time: float) -> float:
        i = bisect.bisect_right(starts, time) - 1
        if i < 0:
            return 0.0
        s, e, p = segments[i]
        return before[i] + p * (min(time, e) - s)

    return [max(heat_until(s + HEAT_WINDOW_S) - heat_until(s), heat_until(e) - heat_until(e - HEAT_WINDOW_S))
            for s, e, _ in segments]


def check_plan(trials: Sequence[TrialSpec], coil: ForceToVoltage, limits: SafetyLimits) -> None:
    """Raise :class:`PlanRefused` listing every violation; return quietly when safe."""
    violations = check_trials(trials, coil, limits)
    if violations:
        raise PlanRefused(violations)
