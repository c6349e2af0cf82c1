"""Coil force on the balance: the magnet on the pan, the coil above it at a series of positions.

At each position the balance is read at 0 A (the zero reading), then at every current
of the plan through the supply, in both polarities. The KA3005P cannot reverse its
output, so the operator swaps the coil's leads at a prompt; the positions are walked so
that the leads are swapped once per position (``+`` then ``-``, next position ``-``
then ``+``), each polarity group opened by its own zero reading, and the run closed by a
final one. The supply drives the coil in constant current: its voltage set to the
plan's limit, its current limit to the wanted current; its output is on only while a
loaded reading is taken, and off between readings and on any error or interrupt. A
lost or garbled supply reply is retried (:func:`rig.ports.rig.retried`); the driver has
switched the output off before the retry.

Rows (:data:`HEADER`) are what :func:`calibration.coil.coil_from_table` reads: the
current and voltage the supply measured (>= 0), the ``polarity`` of the leads, and the
plan ``step`` the row belongs to. A resumed run starts at the first step not in the file,
with an extra zero reading (step ``resume``) when that step is a loaded one.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Any

from rig.acquire.data_log import DataLog, DataLogError
from rig.acquire.operator import Operator
from rig.instruments.balance import Balance
from rig.instruments.errors import InstrumentError
from rig.instruments.ka3005p import Ka3005pSupply
from rig.ports.rig import retried

HEADER = ["position_mm", "current_A", "mass_g", "voltage_V", "polarity", "step"]
CURRENT_RANGE_A = (0.0, Ka3005pSupply.CURRENT_RANGE_A[1])
VOLTAGE_LIMIT_RANGE_V = (0.0, Ka3005pSupply.VOLTAGE_RANGE_V[1])
REPEATS_RANGE = (1, 100)
SHORT_CURRENT_FRACTION = 0.97
"""A measured current below this fraction of the wanted one is reported (supply at its voltage limit)."""
LEADS = {"+": "as wired (+)", "-": "swapped (-), so that the current reverses"}


class SupplyNotSwitchedOff(InstrumentError):
    """The acquisition failed and the supply did not confirm that its output is off."""


class CoilPlanError(ValueError):
    """A plan value outside its allowed range: ``field``, ``value`` and ``allowed`` (the range),
    also said in the message."""

    def __init__(self, field: str, value: Any, allowed: str, message: str):
        super().__init__(message)
        self.field, self.value, self.allowed = field, value, allowed


@dataclass(frozen=True)
class CoilPlan:
    """Positions [m] (from the balance datum), currents [A] (> 0), repeats per reading,
    ``reverse`` (both polarities) and the supply's voltage limit [V]."""

    positions_m: tuple[float, ...]
    currents_A: tuple[float, ...]
    repeats: int = 1
    reverse: bool = True
    voltage_limit_V: float = 12.0

    def __post_init__(self) -> None:
        if not self.positions_m:
            raise CoilPlanError("positions_mm", [], "at least one position", "positions_mm: at least one position is needed")
        for position in self.positions_m:
            if not math.isfinite(position):
                raise CoilPlanError("positions_mm", position * 1e3, "finite positions",
                                    f"positions_mm: {position * 1e3} is not a finite position")
        if not self.currents_A:
            raise CoilPlanError("currents_A", [], "at least one current", "currents_A: at least one current is needed")
        low, high = CURRENT_RANGE_A
        for current in self.currents_A:
            if not low < current <= high:
                allowed = f"{low:g} < I <= {high:g} A"
                raise CoilPlanError("currents_A", current, allowed,
                                    f"currents_A: {current:g} A is outside the allowed range {allowed} "
                                    f"(the supply's; give magnitudes, the leads set the sign)")
        if not (isinstance(self.repeats, int) and REPEATS_RANGE[0] <= self.repeats <= REPEATS_RANGE[1]):
            allowed = f"{REPEATS_RANGE[0]}..{REPEATS_RANGE[1]} (an integer)"
            raise CoilPlanError("repeats", self.repeats, allowed,
                                f"repeats: {self.repeats!r} is outside the allowed range {allowed}")
        low, high = VOLTAGE_LIMIT_RANGE_V
        if not low < self.voltage_limit_V <= high:
            allowed = f"{low:g} < V <= {high:g} V"
            raise CoilPlanError("voltage_limit_V", self.voltage_limit_V, allowed,
                                f"voltage_limit_V: {self.voltage_limit_V:g} V is outside the allowed range {allowed}")

    def to_json(self) -> dict[str, Any]:
        """The plan as stored in the file's plan line (edge units, named with them)."""
        return {"positions_mm": [round(p * 1e3, 9) for p in self.positions_m], "currents_A": list(self.currents_A),
                "repeats": self.repeats, "reverse": self.reverse, "voltage_limit_V": self.voltage_limit_V}

    def matches(self, other: "CoilPlan") -> bool:
        """True when ``other`` is this plan (positions and currents to 1e-9 relative)."""
        def close(a: tuple[float, ...], b: tuple[float, ...]) -> bool:
            return len(a) == len(b) and all(math.isclose(x, y, rel_tol=1e-9, abs_tol=1e-12) for x, y in zip(a, b))
        return (close(self.positions_m, other.positions_m) and close(self.currents_A, other.currents_A)
                and (self.repeats, self.reverse) == (other.repeats, other.reverse)
                and math.isclose(self.voltage_limit_V, other.voltage_limit_V))

    @classmethod
    def from_json(cls, data: dict[str, Any]) -> "CoilPlan":
        try:
            return cls(tuple(p * 1e-3 for p in data["positions_mm"]), tuple(data["currents_A"]), data["repeats"],
                       data["reverse"], data["voltage_limit_V"])
        except (KeyError, TypeError) as exc:
            raise CoilPlanError("plan", data, "the plan line an acquisition wrote",
                                f"the plan {data!r} lacks or mistypes {exc}") from exc


@dataclass(frozen=True)
class CoilStep:
    """One reading of the plan: ``index``, coil position [m], lead polarity, current [A] (0: zero reading)."""

    index: int
    position_m: float
    polarity: str
    current_A: float


def coil_steps(plan: CoilPlan) -> list[CoilStep]:
    """Every reading of ``plan`` in the order taken (see the module docstring)."""
    steps: list[tuple[float, str, float]] = []
    leads = "+"
    for position in plan.positions_m:
        order = [leads, "-" if leads == "+" else "+"] if plan.reverse else ["+"]
        for polarity in order:
            steps.append((position, polarity, 0.0))
            steps.extend((position, polarity, current) for current in plan.currents_A for _ in range(plan.repeats))
        leads = order[-1]
    steps.append((plan.positions_m[-1], leads, 0.0))
    return [CoilStep(index, *step) for index, step in enumerate(steps)]


def steps_done(log: DataLog) -> int:
    """Number of plan steps already in the file: one more than the highest step number."""
    numbers = [int(row["step"]) for row in log.rows if row["step"].isdigit()]
    return max(numbers) + 1 if numbers else 0


class CoilAcquisition:
    """Runs a :class:`CoilPlan` on a supply and a balance, writing rows to ``log``."""

    def __init__(self, plan: CoilPlan, supply: Ka3005pSupply, balance: Balance, operator: Operator, log: DataLog,
                 stable_timeout_s: float = 20.0):
        self.plan = plan
        self.supply = supply
        self.balance = balance
        self.operator = operator
        self.log = log
        self.stable_timeout_s = stable_timeout_s
        self.steps = coil_steps(plan)
        self._position: float | None = None
        self._leads: str | None = None
        self._current_limit: float | None = None

    def run(self) -> None:
        """Take every step not yet in the file; the supply output is off whenever this returns or raises."""
        steps = self.steps
        start = steps_done(self.log)
        if start >= len(steps):
            self.operator.say(f"all {len(steps)} readings of the plan are in {self.log.path}")
            return
        if start:
            self.operator.say(f"resuming {self.log.path} at reading {start + 1} of {len(steps)}")
        try:
            retried(self.supply.output_off)
            for step in steps[start:]:
                self._place(step)
                if step.index == start and start and step.current_A:
                    self._record(step, self._zero_reading(), label="resume")
                self._record(step, self._loaded_reading(step) if step.current_A else self._zero_reading())
        except BaseException as error:
            try:
                self.supply.output_off()
            except InstrumentError as off_error:
                raise SupplyNotSwitchedOff(f"{error or type(error).__name__}; the supply did not confirm its output "
                                           f"off ({off_error}): switch it off by hand") from error
            raise
        retried(self.supply.output_off)
        self.operator.say(f"all {len(steps)} readings taken; supply output off")

    def _place(self, step: CoilStep) -> None:
        """Ask the operator to move the coil and set the leads where the step needs them."""
        if step.position_m != self._position:
            self.operator.confirm(f"move the coil to {step.position_m * 1e3:g} mm (leads {LEADS[step.polarity]})"
                                  if self._position is None else f"move the coil to {step.position_m * 1e3:g} mm")
            self._position = step.position_m
            if self._leads is None:
                self._leads = step.polarity
        if self.plan.reverse and step.polarity != self._leads:
            self.operator.confirm(f"supply output is off: set the coil leads {LEADS[step.polarity]}")
            self._leads = step.polarity

    def _zero_reading(self) -> tuple[float, float, float]:
        """(mass [kg], current [A], voltage [V]) with the output off."""
        return self.balance.stable_weight(self.stable_timeout_s).mass_kg, 0.0, 0.0

    def _loaded_reading(self, step: CoilStep) -> tuple[float, float, float]:
        """(mass [kg], measured current [A], measured voltage [V]) with the output on at the step's current."""
        if self._current_limit != step.current_A:
            retried(self.supply.set_voltage, self.plan.voltage_limit_V)
            retried(self.supply.set_current_limit, step.current_A)
            self._current_limit = step.current_A
        retried(self.supply.output_on)
        try:
            mass = self.balance.stable_weight(self.stable_timeout_s).mass_kg
            voltage, current = retried(self.supply.measure)
        finally:
            retried(self.supply.output_off)
        if current < SHORT_CURRENT_FRACTION * step.current_A:
            self.operator.say(f"warning: the supply delivered {current:.3f} A of {step.current_A:g} A at "
                              f"{voltage:.2f} V: it is at its voltage limit, raise --voltage-limit-V")
        return mass, current, voltage

    def _record(self, step: CoilStep, reading: tuple[float, float, float], label: str | None = None) -> None:
        mass, current, voltage = reading
        self.log.append({"position_mm": step.position_m * 1e3, "current_A": current, "mass_g": mass * 1e3,
                         "voltage_V": voltage, "polarity": step.polarity,
                         "step": label or step.index})
        what = "zero" if not current else f"{step.polarity}{current:.3f} A, {voltage:.2f} V"
        self.operator.say(f"[{step.index + 1}/{len(self.steps)}] {step.position_m * 1e3:g} mm {what}: "
                          f"{mass * 1e3:.4f} g")


def coil_notes(supply_identity: str, balance_identity: str) -> list[str]:
    """The note lines a new coil file starts with: the set-up and the instruments."""
    return ["coil above the magnet on a balance; rows at 0 A are the zero reading, polarity - : leads swapped",
            f"supply {supply_identity}; balance {balance_identity}"]


def open_coil_log(path, plan: CoilPlan | None, resume: bool, notes: list[str]) -> tuple[DataLog, CoilPlan]:
    """The file to write and the plan to run: a new file for ``plan``, or the resumed file's
    own plan (``plan``, when given, must be the same)."""
    if not resume:
        return DataLog.create(path, HEADER, plan.to_json(), notes), plan
    log = DataLog.resume(path, HEADER)
    stored = CoilPlan.from_json(log.plan)
    if plan is not None and not plan.matches(stored):
        log.close()
        raise DataLogError(f"{path}: the plan given ({plan.to_json()}) differs from the file's ({stored.to_json()}); "
                           f"leave out the plan options to resume it")
    return log, stored
