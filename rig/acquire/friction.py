"""Tilt trials typed in at the bench until the friction coefficient is known well enough.

For each trial the operator tilts the surface slowly until the capsule starts to slide
and types what they read: the angle [deg] (0 < angle < 90), or the height [mm] and the
horizontal base [mm], or the height and the length along the slope [mm] (height below
it). A value outside its range is refused with the reason and asked again. After each
trial from ``min_trials`` on, the trials so far are fitted
(:func:`calibration.friction.friction_from_table`); once the half-width of mu's 95 %
interval is at most ``tolerance`` the acquisition says so and stops, and at
``max_trials`` it stops and says that the interval is still wider. The operator may
stop earlier by typing q.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, replace
from typing import Any

from calibration import CalibrationError, fit_file
from rig.acquire.data_log import DataLog, DataLogError, read_plan
from rig.acquire.operator import AcquisitionStopped, Operator

FORMS = {
    "angle": (("angle_deg", "angle at which the capsule starts to slide [deg]"),),
    "base": (("height_mm", "height of the raised end [mm]"), ("base_mm", "horizontal base [mm]")),
    "slope": (("height_mm", "height of the raised end [mm]"), ("slope_mm", "length along the slope [mm]")),
}
"""Form -> the columns typed per trial (header, prompt)."""
TRIALS_RANGE = (3, 1000)


@dataclass(frozen=True)
class FrictionPlan:
    """How trials are read (``form``), the wanted half-width of mu's 95 % interval, trial limits."""

    form: str = "angle"
    tolerance: float = 0.01
    min_trials: int = 5
    max_trials: int = 30

    def __post_init__(self) -> None:
        if self.form not in FORMS:
            raise ValueError(f"form: {self.form!r} is not one of {', '.join(FORMS)}")
        if not (math.isfinite(self.tolerance) and 0 < self.tolerance < 1):
            raise ValueError(f"tolerance: {self.tolerance!r} is outside the allowed range 0 < tolerance < 1")
        low, high = TRIALS_RANGE
        if not low <= self.min_trials <= self.max_trials <= high:
            raise ValueError(f"min_trials={self.min_trials}, max_trials={self.max_trials}: need "
                             f"{low} <= min_trials <= max_trials <= {high}")

    @property
    def header(self) -> list[str]:
        return ["trial", *(name for name, _ in FORMS[self.form])]

    def to_json(self) -> dict[str, Any]:
        return dict(self.__dict__)


def check_trial(form: str, values: dict[str, float]) -> str | None:
    """Why one trial's values [deg, mm] are impossible, or None when they are fine."""
    for name, value in values.items():
        if not math.isfinite(value) or value <= 0:
            return f"{name}={value:g} must be > 0"
    if form == "angle" and values["angle_deg"] >= 90:
        return f"angle_deg={values['angle_deg']:g} is outside the allowed range 0 < angle < 90 deg"
    if form == "slope" and values["height_mm"] >= values["slope_mm"]:
        return f"height_mm={values['height_mm']:g} must be below slope_mm={values['slope_mm']:g}"
    return None


class TiltTrials:
    """Asks for trials and writes them to ``log`` until the interval is tight enough."""

    def __init__(self, plan: FrictionPlan, operator: Operator, log: DataLog):
        self.plan = plan
        self.operator = operator
        self.log = log

    def run(self) -> str:
        """Take trials; returns why it stopped (tight enough, the trial limit, the operator)."""
        while True:
            trials = len(self.log.rows)
            if trials >= self.plan.min_trials:
                verdict = self._verdict(trials)
                if verdict is not None:
                    self.operator.say(verdict)
                    return verdict
            try:
                values = self._ask_trial(trials + 1)
            except AcquisitionStopped:
                reason = f"stopped by the operator after {trials} trials"
                self.operator.say(reason)
                return reason
            self.log.append({"trial": trials + 1, **values})

    def _verdict(self, trials: int) -> str | None:
        try:
            mu = fit_file("friction", self.log.path).headline
        except CalibrationError as error:
            self.operator.say(f"after {trials} trials the fit fails ({error}); more trials are needed")
            return None
        low, high = mu.interval95
        half = (high - low) / 2
        text = f"mu = {mu.value:.4f}, 95 % interval ±{half:.4f} after {trials} trials"
        if half <= self.plan.tolerance:
            return f"{text}: within the tolerance ±{self.plan.tolerance:g}, enough trials"
        if trials >= self.plan.max_trials:
            return f"{text}: still wider than ±{self.plan.tolerance:g} at the limit of {self.plan.max_trials} trials"
        self.operator.say(f"{text}: wider than ±{self.plan.tolerance:g}, another trial")
        return None

    def _ask_trial(self, number: int) -> dict[str, float]:
        while True:
            values = {}
            for name, prompt in FORMS[self.plan.form]:
                values[name] = self._ask_number(f"trial {number}: {prompt}:", name)
            problem = check_trial(self.plan.form, values)
            if problem is None:
                return values
            self.operator.say(f"refused: {problem}; type the trial again")

    def _ask_number(self, prompt: str, name: str) -> float:
        while True:
            text = self.operator.ask(prompt)
            try:
                return float(text)
            except ValueError:
                self.operator.say(f"refused: {name}={text!r} is not a number")


def open_friction_log(path, plan: FrictionPlan, resume: bool, notes: list[str]) -> tuple[DataLog, FrictionPlan]:
    """A new file for ``plan``, or the file to resume: read in the form it was started
    with, stopped by ``plan``'s tolerance and trial limits."""
    if not resume:
        return DataLog.create(path, plan.header, plan.to_json(), notes), plan
    stored = read_plan(path).get("form")
    if stored not in FORMS:
        raise DataLogError(f"{path}: cannot resume: the plan's form {stored!r} is not one of {', '.join(FORMS)}")
    plan = replace(plan, form=stored)
    return DataLog.resume(path, plan.header), plan
