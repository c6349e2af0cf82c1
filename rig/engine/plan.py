"""Campaign plans: the pure-data description of a series of trials, and the plan as a procedure.

A plan file (TOML or JSON) names defaults and either a grid over ``period_ms``, ``duty``
and ``force_mN`` with explicit trials, or an ``[adaptive]`` search over a box of them.
:func:`expand` turns a grid plan into the concrete, ordered list of :class:`TrialSpec`
(SI units); :func:`procedure` runs any plan as a generator that proposes trials and
receives their results; :func:`envelope` is what the engine safety-checks before the
first trial. Nothing here touches hardware.
"""

from __future__ import annotations

import dataclasses
import itertools
import json
import math
import random
import reprlib
import tomllib
from dataclasses import dataclass
from pathlib import Path
from typing import TYPE_CHECKING, Callable, Generator, Literal

from pydantic import BaseModel, ConfigDict, Field, ValidationError, ValidationInfo, field_validator, model_validator
from pydantic_core import PydanticCustomError

if TYPE_CHECKING:
    from rig.ports.analysis import Prediction

MAX_TRIALS = 2000
MAX_PLAN_BYTES = 1_000_000
MAX_RANGE_POINTS = 10_000
STRICT = ConfigDict(extra="forbid", strict=True, allow_inf_nan=False)


class PlanError(ValueError):
    """A plan file that cannot be read or does not validate; the message names the field."""


class Range(BaseModel):
    """An inclusive arithmetic range ``start, start+step, ... <= stop`` (edge units)."""

    model_config = STRICT

    start: float
    stop: float
    step: float = Field(gt=0)

    @model_validator(mode="after")
    def _ordered(self) -> "Range":
        if self.stop < self.start:
            raise ValueError(f"stop={self.stop} is below start={self.start}; stop must be >= start")
        if (self.stop - self.start) / self.step >= MAX_RANGE_POINTS:
            raise ValueError(f"range from {self.start} to {self.stop} by {self.step} has more than {MAX_RANGE_POINTS} points")
        return self

    @property
    def count(self) -> int:
        """Number of points, the stop included when it lies on the grid."""
        return int(math.floor((self.stop - self.start) / self.step + 1e-9)) + 1

    def values(self) -> list[float]:
        """The points of the range, the stop included when it lies on the grid."""
        return [round(self.start + i * self.step, 12) for i in range(self.count)]


Axis = Range | list[float] | float


def _axis_count(axis: Axis | None) -> int:
    if axis is None:
        return 1
    if isinstance(axis, Range):
        return axis.count
    return len(axis) if isinstance(axis, list) else 1


def _axis_values(axis: Axis | None) -> list[float] | None:
    if axis is None:
        return None
    if isinstance(axis, Range):
        return axis.values()
    if isinstance(axis, list):
        return [float(v) for v in axis]
    return [float(axis)]


DAY_S = 86_400.0


class TrialSettings(BaseModel):
    """Settings a trial may carry; every field may be left to the plan's defaults. The
    bounds are what a plan can express; the rig's safety limits narrow them further."""

    model_config = STRICT

    period_ms: float | None = Field(None, gt=0, le=10_000, description="excitation period T [ms]")
    duty: float | None = Field(None, gt=0, lt=1, description="duty cycle D [-]")
    force_mN: float | None = Field(None, ge=0, le=10_000, description="excitation amplitude P_d [mN]")
    cycles: int | None = Field(None, gt=0, le=10_000_000, description="trial length in excitation periods")
    duration_s: float | None = Field(None, gt=0, le=DAY_S, description="trial length [s] (alternative to cycles)")
    settle_s: float | None = Field(None, ge=0, le=DAY_S, description="start of the trial excluded from v_avg [s]")
    repeats: int | None = Field(None, gt=0, le=100, description="repetitions of each setting")
    rest_s: float | None = Field(None, ge=0, le=DAY_S, description="pause after the trial, coil de-energised [s]")
    label: str | None = Field(None, max_length=80, description="free text shown in reports")


_BOUND_TEXT = {"gt": ">", "ge": ">=", "lt": "<", "le": "<="}


def _bounds(name: str) -> dict[str, float]:
    """The numeric bounds TrialSettings declares for field ``name`` (``gt``, ``le``, ...)."""
    return {key: getattr(item, key) for item in TrialSettings.model_fields[name].metadata
            for key in _BOUND_TEXT if getattr(item, key, None) is not None}


def bounds_text(bounds: dict[str, float]) -> str:
    """``{"gt": 0, "lt": 1}`` → ``> 0 and < 1``."""
    return " and ".join(f"{_BOUND_TEXT[key]} {value:g}" for key, value in bounds.items())


def _within(value: float, bounds: dict[str, float]) -> bool:
    checks = {"gt": value > bounds.get("gt", -math.inf), "ge": value >= bounds.get("ge", -math.inf),
              "lt": value < bounds.get("lt", math.inf), "le": value <= bounds.get("le", math.inf)}
    return all(checks.values())


class Defaults(TrialSettings):
    """Plan-wide defaults, plus the ordering of the expanded trials."""

    order: Literal["as-written", "shuffled"] = "as-written"
    seed: int | None = None


class Grid(BaseModel):
    """A full factorial grid; each axis is a range, a list, or one value (edge units),
    every value within the bounds of the same field of a trial."""

    model_config = STRICT

    period_ms: Axis | None = None
    duty: Axis | None = None
    force_mN: Axis | None = None

    @field_validator("period_ms", "duty", "force_mN")
    @classmethod
    def _in_bounds(cls, axis: Axis | None, info: ValidationInfo) -> Axis | None:
        bounds = _bounds(info.field_name)
        ends = [axis.start, axis.stop] if isinstance(axis, Range) else axis if isinstance(axis, list) else [axis]
        for value in [] if axis is None else ends:
            if not _within(value, bounds):
                raise PydanticCustomError("out_of_range", "{value} is outside the allowed range {allowed}",
                                          {"value": value, "allowed": bounds_text(bounds)})
        return axis

    @model_validator(mode="after")
    def _not_empty(self) -> "Grid":
        if self.period_ms is None and self.duty is None and self.force_mN is None:
            raise ValueError("a grid needs at least one of period_ms, duty, force_mN")
        return self


Bounds = list[float]
_OBJECTIVE_FIELDS = {
    "max_velocity": ("max_force_mN", "relative_tolerance"),
    "boundary": ("regime", "period_columns", "duty_tolerance"),
}


class Adaptive(BaseModel):
    """A search that reacts to what it measures, over a box of one ``[min, max]`` per free
    parameter (edge units, each within the bounds of the same field of a trial); the
    parameters not in the box come from ``[defaults]``.

    ``objective = "max_velocity"`` looks for the fastest setting (at most ``budget``
    trials, earlier when the optimum's 95 % interval is within ``relative_tolerance`` of
    its velocity and nothing in the box may beat it by more); ``objective = "boundary"``
    with ``regime = "impacting"`` locates D*(T), the duty where the orbit starts or stops
    impacting, at ``period_columns`` periods across the box, each to ``duty_tolerance``.
    """

    model_config = STRICT

    objective: Literal["max_velocity", "boundary"]
    period_ms: Bounds | None = Field(None, min_length=2, max_length=2, description="[min, max] excitation period T [ms]")
    duty: Bounds | None = Field(None, min_length=2, max_length=2, description="[min, max] duty cycle D [-]")
    force_mN: Bounds | None = Field(None, min_length=2, max_length=2, description="[min, max] excitation amplitude P_d [mN]")
    budget: int = Field(gt=0, le=MAX_TRIALS, description="trials at most")
    seed: int | None = Field(None, description="seed of the search (else the plan's seed, else 0)")
    max_force_mN: float | None = Field(None, gt=0, le=10_000,
                                       description="max_velocity: the highest model-predicted A_f a proposed setting may have [mN]")
    relative_tolerance: float = Field(0.02, gt=0, lt=1,
                                      description="max_velocity: stop when the optimum is known to this fraction of its velocity")
    regime: Literal["impacting"] | None = Field(None, description="boundary: the regime whose edge is sought")
    period_columns: int = Field(7, gt=0, le=1000, description="boundary: periods, evenly spaced over the box, each with its D*")
    duty_tolerance: float = Field(0.02, gt=0, lt=0.5, description="boundary: half-width of the final duty bracket [-]")

    @field_validator("period_ms", "duty", "force_mN")
    @classmethod
    def _box_in_bounds(cls, pair: Bounds | None, info: ValidationInfo) -> Bounds | None:
        if pair is None:
            return None
        bounds = _bounds(info.field_name)
        for value in pair:
            if not _within(value, bounds):
                raise PydanticCustomError("out_of_range", "{value} is outside the allowed range {allowed}",
                                          {"value": value, "allowed": bounds_text(bounds)})
        if pair[0] >= pair[1]:
            raise PydanticCustomError("empty_box", "[{low}, {high}] is not a [min, max] pair; allowed: min < max",
                                      {"low": pair[0], "high": pair[1]})
        return pair

    @model_validator(mode="after")
    def _fits_objective(self) -> "Adaptive":
        foreign = [name for other, names in _OBJECTIVE_FIELDS.items() if other != self.objective
                   for name in names if name in self.model_fields_set
                   and getattr(self, name) != type(self).model_fields[name].default]
        if foreign:
            raise ValueError(f"{', '.join(foreign)}: not a field of objective = {self.objective!r} "
                             f"(its own: {', '.join(_OBJECTIVE_FIELDS[self.objective])})")
        if not self.free:
            raise ValueError("the box is empty; give at least one of period_ms, duty, force_mN as [min, max]")
        if self.objective == "boundary":
            if self.regime is None:
                raise ValueError('objective = "boundary" needs regime; allowed: "impacting"')
            if self.period_ms is None or self.duty is None or self.force_mN is not None:
                raise ValueError("a boundary box is period_ms and duty, each [min, max], the force from [defaults]")
            if self.period_columns > self.budget:
                raise ValueError(f"period_columns={self.period_columns} exceeds budget={self.budget}; "
                                 f"allowed: at most one column per trial")
        return self

    @property
    def free(self) -> dict[str, tuple[float, float]]:
        """The box: ``{field: (min, max)}`` in edge units, in the order period_ms, duty, force_mN."""
        return {name: (float(pair[0]), float(pair[1])) for name in _REQUIRED if (pair := getattr(self, name)) is not None}


ACTUATED = {"duty": "duty", "period": "period_ms"}


class Control(BaseModel):
    """A run under closed-loop control from live video: one excitation that the controller
    retunes at period boundaries to hold a speed (``mode = "velocity"``, ``target_mm_s``,
    for ``duration_s``) or to move a distance and stop (``mode = "position"``,
    ``target_mm``, within ``timeout_s``).

    ``actuate`` names the parameter the controller moves; it is given as its box
    ``[min, max]`` (``duty = [0.3, 0.9]``), the others as one value here or in
    ``[defaults]`` (edge units, each within the bounds of the same field of a trial). A
    position run cruises at ``speed_mm_s``. The controller may trim the amplitude slowly
    within ``force_trim_mN`` (default 0.8 to 1.25 times ``force_mN``; ``[P, P]`` for none),
    taking up what drifts beyond the actuated parameter's reach (the coil's pull falling as
    the capsule moves away, a lasting change of friction). The run stops, coil de-energised, when the
    tracker's confidence drops below ``min_confidence`` or the measured speed stays off its
    target by more than ``max_error_mm_s`` for ``max_error_s``.
    """

    model_config = STRICT

    mode: Literal["velocity", "position"]
    target_mm_s: float | None = Field(None, gt=-100, lt=100, description="velocity mode: speed to hold [mm/s]")
    target_mm: float | None = Field(None, gt=-1000, lt=1000, description="position mode: distance to move [mm]")
    duration_s: float | None = Field(None, gt=0, le=DAY_S, description="velocity mode: length of the run [s]")
    timeout_s: float | None = Field(None, gt=0, le=DAY_S, description="position mode: give up after [s]")
    speed_mm_s: float = Field(2.5, gt=0, lt=100, description="position mode: cruising speed [mm/s]")
    tolerance_mm: float = Field(0.5, gt=0, le=100, description="position mode: arrived within [mm]")
    actuate: Literal["duty", "period"]
    period_ms: Bounds | float | None = Field(None, description="excitation period T [ms], or its [min, max] when actuated")
    duty: Bounds | float | None = Field(None, description="duty cycle D [-], or its [min, max] when actuated")
    force_mN: float | None = Field(None, description="excitation amplitude P_d [mN]")
    force_trim_mN: Bounds | None = Field(None, min_length=2, max_length=2,
                                         description="[min, max] the amplitude P_d may be trimmed within [mN]")
    max_force_mN: float | None = Field(None, gt=0, le=10_000, description="highest model-predicted A_f a command may have [mN]")
    min_confidence: float = Field(0.5, gt=0, lt=1, description="stop when the tracker's confidence drops below this")
    max_error_mm_s: float | None = Field(None, gt=0, lt=100,
                                         description="stop when the measured speed stays this far off its target [mm/s]")
    max_error_s: float = Field(1.0, gt=0, le=DAY_S, description="... for this long [s]")

    @field_validator("period_ms", "duty", "force_mN")
    @classmethod
    def _in_bounds(cls, value: Bounds | float | None, info: ValidationInfo) -> Bounds | float | None:
        if value is None:
            return None
        bounds = _bounds(info.field_name)
        values = value if isinstance(value, list) else [value]
        if isinstance(value, list) and (len(value) != 2 or value[0] >= value[1]):
            raise PydanticCustomError("empty_box", "{value} is not a [min, max] pair; allowed: min < max", {"value": value})
        for v in values:
            if not _within(v, bounds):
                raise PydanticCustomError("out_of_range", "{value} is outside the allowed range {allowed}",
                                          {"value": v, "allowed": bounds_text(bounds)})
        return value

    @model_validator(mode="after")
    def _consistent(self) -> "Control":
        target, length = ("target_mm_s", "duration_s") if self.mode == "velocity" else ("target_mm", "timeout_s")
        other_target, other_length = ("target_mm", "timeout_s") if self.mode == "velocity" else ("target_mm_s", "duration_s")
        for name in (target, length):
            if getattr(self, name) is None:
                raise ValueError(f"mode = {self.mode!r} needs {name}")
        for name in (other_target, other_length):
            if getattr(self, name) is not None:
                raise ValueError(f"{name}: not a field of mode = {self.mode!r} (it takes {target} and {length})")
        actuated = ACTUATED[self.actuate]
        if not isinstance(getattr(self, actuated), list):
            raise ValueError(f"actuate = {self.actuate!r} needs {actuated} as its box [min, max]")
        for name in ("period_ms", "duty"):
            if name != actuated and isinstance(getattr(self, name), list):
                raise ValueError(f"{name}: only the actuated parameter ({actuated}) takes a [min, max] box")
        if self.force_trim_mN is not None:
            low, high = self.force_trim_mN
            bounds = _bounds("force_mN")
            if not (_within(low, bounds) and _within(high, bounds) and low <= high):
                raise ValueError(f"force_trim_mN={self.force_trim_mN}: allowed [min, max] with min <= max, each "
                                 f"{bounds_text(bounds)}")
        return self

    def trim_box_mN(self, force_mN: float) -> tuple[float, float]:
        """The amplitude's trim range [mN] around ``force_mN``, the run's P_d."""
        if self.force_trim_mN is not None:
            low, high = self.force_trim_mN
            if not low <= force_mN <= high:
                raise PlanError(f"control.force_trim_mN={self.force_trim_mN} must contain force_mN={force_mN:g}")
            return float(low), float(high)
        return 0.8 * force_mN, 1.25 * force_mN

    @property
    def box(self) -> tuple[float, float]:
        """The actuated parameter's [min, max] in edge units (ms or -)."""
        low, high = getattr(self, ACTUATED[self.actuate])
        return float(low), float(high)

    @property
    def length_s(self) -> float:
        """The longest the run may excite [s]: ``duration_s`` or ``timeout_s``."""
        return float(self.duration_s if self.mode == "velocity" else self.timeout_s)


class Plan(BaseModel):
    """A campaign plan as written in a TOML or JSON file; it expands to at most
    :data:`MAX_TRIALS` trials."""

    model_config = STRICT

    name: str = Field(min_length=1, max_length=120, pattern=r"^[A-Za-z0-9][A-Za-z0-9_.\- ]*$")
    description: str = ""
    defaults: Defaults = Field(default_factory=Defaults)
    grid: Grid | None = None
    adaptive: Adaptive | None = None
    control: Control | None = None
    trials: list[TrialSettings] = Field(default_factory=list)
    order: Literal["as-written", "shuffled"] | None = None
    seed: int | None = None

    @model_validator(mode="after")
    def _has_trials(self) -> "Plan":
        if self.control is not None:
            return self._control_fits()
        if self.adaptive is not None:
            return self._adaptive_fits()
        if self.grid is None and not self.trials:
            raise ValueError("a plan needs a [grid], an [adaptive] section or at least one [[trials]] entry")
        count = self.trial_count
        if count == 0:
            raise ValueError("the plan expands to no trial (an empty grid axis); give at least one value per axis")
        if count > MAX_TRIALS:
            raise PydanticCustomError("too_many_trials", "the plan expands to {count} trials; allowed: {allowed}",
                                      {"count": count, "allowed": f"at most {MAX_TRIALS} trials"})
        return self

    def _control_fits(self) -> "Plan":
        if self.grid is not None or self.trials or self.adaptive is not None:
            raise ValueError("[control] is one controlled run; it cannot be combined with [grid], [adaptive] or [[trials]]")
        if self.defaults.repeats is not None or self.defaults.cycles is not None or self.defaults.duration_s is not None:
            raise ValueError("a controlled run's length is control.duration_s or control.timeout_s; "
                             "remove defaults.repeats, defaults.cycles and defaults.duration_s")
        control_trial(self)
        return self

    def _adaptive_fits(self) -> "Plan":
        if self.grid is not None or self.trials:
            raise ValueError("[adaptive] chooses its own trials; it cannot be combined with [grid] or [[trials]]")
        if self.defaults.repeats is not None:
            raise ValueError(f"defaults.repeats={self.defaults.repeats}: an adaptive plan repeats a setting when its "
                             f"noise needs it; remove repeats")
        if self.effective_order != "as-written":
            raise ValueError(f"order={self.effective_order!r}: an adaptive plan runs its trials in the order it chooses "
                             f"them; allowed: \"as-written\"")
        from rig.adaptive.search_box import SearchBox

        SearchBox.of(self)
        return self

    @property
    def trial_count(self) -> int:
        """Trials the plan expands to (settings times repeats), counted without expanding it;
        an adaptive plan's budget."""
        if self.control is not None:
            return 1
        if self.adaptive is not None:
            return self.adaptive.budget

        def repeats(trial: TrialSettings | None) -> int:
            own = None if trial is None else trial.repeats
            return own or self.defaults.repeats or 1

        grid = 0
        if self.grid is not None:
            grid = math.prod(_axis_count(getattr(self.grid, name)) for name in _REQUIRED) * repeats(None)
        return grid + sum(repeats(trial) for trial in self.trials)

    @property
    def effective_order(self) -> str:
        """Top-level ``order`` wins over ``defaults.order``."""
        return self.order or self.defaults.order

    @property
    def effective_seed(self) -> int | None:
        """Top-level ``seed`` wins over ``defaults.seed``."""
        return self.seed if self.seed is not None else self.defaults.seed


@dataclass(frozen=True)
class TrialSpec:
    """One concrete trial, SI units: ``period``, ``settle`` and ``rest`` [s], ``force`` [N],
    ``duty`` [-]. ``index`` is its position in the run order, ``setting`` the distinct
    (T, D, P_d) it repeats, ``repeat`` which repetition of that setting it is."""

    index: int
    setting: int
    repeat: int
    period: float
    duty: float
    force: float
    cycles: int
    settle: float
    rest: float
    label: str = ""

    @property
    def duration(self) -> float:
        """Excitation time cycles * T [s]."""
        return self.cycles * self.period

    @property
    def period_ms(self) -> float:
        """Excitation period T [ms]."""
        return self.period * 1e3

    @property
    def force_mN(self) -> float:
        """Excitation amplitude P_d [mN]."""
        return self.force * 1e3

    def to_edge(self) -> dict:
        """The spec in edge units, as recorded on ``/trial/spec``."""
        return {
            "trial": self.index,
            "setting": self.setting,
            "repeat": self.repeat,
            "period_ms": self.period_ms,
            "duty": self.duty,
            "force_mN": self.force_mN,
            "cycles": self.cycles,
            "duration_s": self.duration,
            "settle_s": self.settle,
            "rest_s": self.rest,
            "label": self.label,
        }

    @classmethod
    def from_edge(cls, data: dict) -> "TrialSpec":
        """Inverse of :meth:`to_edge`."""
        return cls(
            index=int(data["trial"]),
            setting=int(data["setting"]),
            repeat=int(data["repeat"]),
            period=float(data["period_ms"]) * 1e-3,
            duty=float(data["duty"]),
            force=float(data["force_mN"]) * 1e-3,
            cycles=int(data["cycles"]),
            settle=float(data["settle_s"]),
            rest=float(data["rest_s"]),
            label=str(data.get("label", "")),
        )


_REQUIRED = ("period_ms", "duty", "force_mN")
_FALLBACK = {"settle_s": 0.0, "repeats": 1, "rest_s": 0.0, "label": ""}


def merged_settings(defaults: Defaults, overrides: dict, where: str) -> dict:
    """A trial's settings: ``overrides`` over the plan's defaults, the trial length resolved
    (cycles or duration_s) and the optional fields filled (edge units); :class:`PlanError`
    naming ``where`` when a required one is missing."""
    merged = {k: v for k, v in defaults.model_dump().items() if k in TrialSettings.model_fields and v is not None}
    merged.update({k: v for k, v in overrides.items() if v is not None})
    for name in _REQUIRED:
        if name not in merged:
            raise PlanError(f"{where}: {name} is missing (give it in the trial, the grid or [defaults])")
    given_cycles, given_duration = overrides.get("cycles"), overrides.get("duration_s")
    if given_cycles is not None and given_duration is None:
        merged.pop("duration_s", None)
    if given_duration is not None and given_cycles is None:
        merged.pop("cycles", None)
    if merged.get("cycles") is not None and merged.get("duration_s") is not None:
        raise PlanError(f"{where}: give either cycles or duration_s, not both")
    if merged.get("cycles") is None and merged.get("duration_s") is None:
        raise PlanError(f"{where}: the trial length is missing (cycles or duration_s)")
    for name, value in _FALLBACK.items():
        merged.setdefault(name, value)
    return merged


def _settings(plan: Plan) -> list[tuple[dict, str]]:
    """Every distinct setting (merged with defaults) and where it came from."""
    settings: list[tuple[dict, str]] = []
    if plan.grid is not None:
        axes = {name: _axis_values(getattr(plan.grid, name)) for name in _REQUIRED}
        names = [n for n, v in axes.items() if v is not None]
        for combo in itertools.product(*(axes[n] for n in names)):
            where = "grid point " + ", ".join(f"{n}={v:g}" for n, v in zip(names, combo))
            settings.append((merged_settings(plan.defaults, dict(zip(names, combo)), where), where))
    for i, trial in enumerate(plan.trials):
        where = f"trials[{i}]"
        settings.append((merged_settings(plan.defaults, trial.model_dump(), where), where))
    return settings


def trial_spec(merged: dict, index: int, setting: int, repeat: int, where: str) -> TrialSpec:
    """The :class:`TrialSpec` of settings from :func:`merged_settings`; :class:`PlanError`
    naming ``where`` when the settling time is not shorter than the trial."""
    period = merged["period_ms"] * 1e-3
    cycles = int(merged.get("cycles") or max(1, math.ceil(merged["duration_s"] / period - 1e-9)))
    if merged["settle_s"] >= cycles * period:
        raise PlanError(
            f"{where}: settle_s={merged['settle_s']:g} must be shorter than the trial "
            f"({cycles} cycles = {cycles * period:g} s)"
        )
    return TrialSpec(index=index, setting=setting, repeat=repeat, period=period, duty=float(merged["duty"]),
                     force=merged["force_mN"] * 1e-3, cycles=cycles, settle=float(merged["settle_s"]),
                     rest=float(merged["rest_s"]), label=merged["label"] or "")


def control_trial(plan: Plan, command: float | None = None, force_mN: float | None = None) -> TrialSpec:
    """A controlled run as one trial: the fixed parameters, the actuated one at ``command``
    (edge units; default the top of its box, the worst case for the limits), the amplitude
    at ``force_mN`` (default the plan's) and as many cycles as the run's length needs at
    the box's shortest period."""
    control = plan.control
    fixed = {name: value for name in _REQUIRED if (value := getattr(control, name)) is not None}
    low, high = control.box
    actuated = ACTUATED[control.actuate]
    fixed[actuated] = high if command is None else command
    if force_mN is not None:
        fixed["force_mN"] = force_mN
    merged = merged_settings(plan.defaults, {**fixed, "duration_s": control.length_s}, "control")
    shortest = low if actuated == "period_ms" else merged["period_ms"]
    merged["cycles"] = max(1, math.ceil(control.length_s / (shortest * 1e-3) - 1e-9))
    merged["settle_s"] = min(merged["settle_s"], 0.5 * control.length_s)
    return trial_spec(merged, 0, 0, 0, "control")


def expand(plan: Plan) -> list[TrialSpec]:
    """The concrete trial list of a grid plan in run order: settings x repeats, shuffled
    with the seed if asked. An adaptive plan has none (see :func:`procedure`); a
    controlled run is its one :func:`control_trial`."""
    if plan.control is not None:
        return [control_trial(plan)]
    if plan.adaptive is not None:
        raise PlanError(f"plan {plan.name!r} is adaptive: its trials are chosen as it runs (see procedure)")
    rows: list[tuple[int, int, dict, str]] = []
    for setting, (merged, where) in enumerate(_settings(plan)):
        trial_spec(merged, 0, setting, 0, where)
        rows.extend((setting, repeat, merged, where) for repeat in range(int(merged["repeats"])))
    if plan.effective_order == "shuffled":
        random.Random(plan.effective_seed).shuffle(rows)
    return [trial_spec(merged, i, setting, repeat, where) for i, (setting, repeat, merged, where) in enumerate(rows)]


Prior = Callable[[float, float, float], "Prediction"]
"""The calibrated model's steady state at (period [s], duty [-], force [N])."""


def procedure(plan: Plan, prior: Prior) -> Generator[TrialSpec, dict, dict]:
    """The plan as a procedure: it yields each trial to run, receives that trial's result
    (the ``/trial/result`` row, edge units) and returns what it concluded: ``{}`` for a
    grid (its :func:`expand`, in order), ``{"optimum": ...}`` for ``max_velocity``,
    ``{"boundary": [...]}`` for ``boundary``. ``prior`` is the search's first guess."""
    if plan.adaptive is None:
        for trial in expand(plan):
            yield trial
        return {}
    from rig.adaptive.search_box import SearchBox

    box = SearchBox.of(plan)
    if plan.adaptive.objective == "boundary":
        from rig.adaptive.boundary_search import boundary_search

        return (yield from boundary_search(box, prior))
    from rig.adaptive.velocity_search import fastest_setting

    return (yield from fastest_setting(box, prior))


def envelope(plan: Plan) -> list[TrialSpec]:
    """The trials to safety-check before the first one runs: a grid plan's own; for an
    adaptive plan, each corner of its box once, then ``budget`` trials at its worst corner
    (highest force and duty, the longest trial), so that whatever it proposes inside the
    box is within the per-trial limits and the heat per minute. A controlled run: its one
    trial at the top of a duty box and of the amplitude's trim; for a period box at both
    ends, as if run back to back."""
    if plan.control is not None:
        control = plan.control
        top = control.trim_box_mN(control_trial(plan).force_mN)[1]
        if control.actuate == "duty":
            return [control_trial(plan, force_mN=top)]
        low, high = control.box
        return [control_trial(plan, low, top), dataclasses.replace(control_trial(plan, high, top), index=1)]
    if plan.adaptive is None:
        return expand(plan)
    from rig.adaptive.search_box import SearchBox

    return SearchBox.of(plan).envelope()


_SHOWN = reprlib.Repr()
_SHOWN.maxlevel, _SHOWN.maxlist, _SHOWN.maxdict, _SHOWN.maxstring, _SHOWN.maxother = 2, 4, 4, 60, 60


def shown_value(value: object) -> str:
    """A short, always printable rendering of an input value (deep or huge ones cut)."""
    return _SHOWN.repr(value)


def _format_validation(error: ValidationError, source: str) -> str:
    problems = []
    for item in error.errors(include_url=False, include_input=True)[:10]:
        field = ".".join(str(p) for p in item["loc"]) or "(plan)"
        value = item.get("input")
        shown = "" if isinstance(value, dict) else f" (got {shown_value(value)})"
        problems.append(f"{field}: {item['msg']}{shown}")
    more = error.error_count() - len(problems)
    return f"{source}: " + "; ".join(problems) + (f"; and {more} more" if more > 0 else "")


def parse_plan_text(text: str, as_json: bool, source: str) -> dict:
    """The mapping of a plan's TOML or JSON text; :class:`PlanError` naming the source."""
    kind = "JSON" if as_json else "TOML"
    try:
        data = json.loads(text) if as_json else tomllib.loads(text)
    except (tomllib.TOMLDecodeError, json.JSONDecodeError) as error:
        raise PlanError(f"{source}: not valid {kind}: {error}") from None
    except RecursionError:
        raise PlanError(f"{source}: not a plan: nested too deeply") from None
    if not isinstance(data, dict):
        raise PlanError(f"{source}: a plan must be a table/object at the top level")
    return data


def parse_plan(data: dict, source: str = "plan") -> Plan:
    """Validate a plan mapping; raises :class:`PlanError` naming every bad field."""
    try:
        return Plan.model_validate(data)
    except ValidationError as error:
        raise PlanError(_format_validation(error, source)) from None
    except RecursionError:
        raise PlanError(f"{source}: not a plan: nested too deeply") from None


def load_plan(path: str | Path) -> Plan:
    """Read a TOML (``.toml``) or JSON plan file."""
    path = Path(path)
    try:
        if path.stat().st_size > MAX_PLAN_BYTES:
            raise PlanError(f"{path}: a plan file may be at most {MAX_PLAN_BYTES} bytes")
        text = path.read_text(encoding="utf-8")
    except OSError as error:
        raise PlanError(f"{path}: cannot read the plan file ({error.strerror})") from None
    except UnicodeDecodeError as error:
        raise PlanError(f"{path}: not UTF-8 text (byte {error.start}); a plan is a UTF-8 TOML or JSON file") from None
    data = parse_plan_text(text, path.suffix.lower() == ".json", str(path))
    plan = parse_plan(data, str(path))
    envelope(plan)
    return plan
