"""Campaign plans: the pure-data description of a series of trials and its expansion.

A plan file (TOML or JSON) names defaults, an optional grid over ``period_ms``, ``duty``
and ``force_mN``, and explicit trials. :func:`expand` turns it into the concrete, ordered
list of :class:`TrialSpec` (SI units) that the engine runs; nothing here touches hardware.
"""

from __future__ import annotations

import itertools
import json
import math
import random
import tomllib
from dataclasses import dataclass
from pathlib import Path
from typing import Literal

from pydantic import BaseModel, ConfigDict, Field, ValidationError, model_validator


class PlanError(ValueError):
    """A plan file that cannot be read or does not validate; the message names the field."""


class Range(BaseModel):
    """An inclusive arithmetic range ``start, start+step, ... <= stop`` (edge units)."""

    model_config = ConfigDict(extra="forbid")

    start: float
    stop: float
    step: float = Field(gt=0)

    @model_validator(mode="after")
    def _ordered(self) -> "Range":
        if self.stop < self.start:
            raise ValueError(f"stop={self.stop} is below start={self.start}; stop must be >= start")
        if (self.stop - self.start) / self.step > 10_000:
            raise ValueError(f"range from {self.start} to {self.stop} by {self.step} has more than 10000 points")
        return self

    def values(self) -> list[float]:
        """The points of the range, the stop included when it lies on the grid."""
        count = int(math.floor((self.stop - self.start) / self.step + 1e-9)) + 1
        return [round(self.start + i * self.step, 12) for i in range(count)]


Axis = Range | list[float] | float


def _axis_values(axis: Axis | None) -> list[float] | None:
    if axis is None:
        return None
    if isinstance(axis, Range):
        return axis.values()
    if isinstance(axis, list):
        return [float(v) for v in axis]
    return [float(axis)]


class TrialSettings(BaseModel):
    """Settings a trial may carry; every field may be left to the plan's defaults."""

    model_config = ConfigDict(extra="forbid")

    period_ms: float | None = Field(None, gt=0, description="excitation period T [ms]")
    duty: float | None = Field(None, gt=0, lt=1, description="duty cycle D [-]")
    force_mN: float | None = Field(None, ge=0, description="excitation amplitude P_d [mN]")
    cycles: int | None = Field(None, gt=0, description="trial length in excitation periods")
    duration_s: float | None = Field(None, gt=0, description="trial length [s] (alternative to cycles)")
    settle_s: float | None = Field(None, ge=0, description="start of the trial excluded from v_avg [s]")
    repeats: int | None = Field(None, gt=0, le=100, description="repetitions of each setting")
    rest_s: float | None = Field(None, ge=0, description="pause after the trial, coil de-energised [s]")
    label: str | None = Field(None, max_length=80, description="free text shown in reports")


class Defaults(TrialSettings):
    """Plan-wide defaults, plus the ordering of the expanded trials."""

    order: Literal["as-written", "shuffled"] = "as-written"
    seed: int | None = None


class Grid(BaseModel):
    """A full factorial grid; each axis is a range, a list, or one value (edge units)."""

    model_config = ConfigDict(extra="forbid")

    period_ms: Axis | None = None
    duty: Axis | None = None
    force_mN: Axis | None = None

    @model_validator(mode="after")
    def _not_empty(self) -> "Grid":
        if self.period_ms is None and self.duty is None and self.force_mN is None:
            raise ValueError("a grid needs at least one of period_ms, duty, force_mN")
        return self


class Plan(BaseModel):
    """A campaign plan as written in a TOML or JSON file."""

    model_config = ConfigDict(extra="forbid")

    name: str = Field(min_length=1, max_length=120, pattern=r"^[A-Za-z0-9][A-Za-z0-9_.\- ]*$")
    description: str = ""
    defaults: Defaults = Field(default_factory=Defaults)
    grid: Grid | None = None
    trials: list[TrialSettings] = Field(default_factory=list)
    order: Literal["as-written", "shuffled"] | None = None
    seed: int | None = None

    @model_validator(mode="after")
    def _has_trials(self) -> "Plan":
        if self.grid is None and not self.trials:
            raise ValueError("a plan needs a [grid] or at least one [[trials]] entry")
        return self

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


def _merged(defaults: Defaults, overrides: dict, where: str) -> dict:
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
            settings.append((_merged(plan.defaults, dict(zip(names, combo)), where), where))
    for i, trial in enumerate(plan.trials):
        where = f"trials[{i}]"
        settings.append((_merged(plan.defaults, trial.model_dump(), where), where))
    return settings


def expand(plan: Plan) -> list[TrialSpec]:
    """The concrete trial list in run order: settings x repeats, shuffled with the seed if asked."""
    rows: list[tuple[int, int, dict]] = []
    for setting, (merged, where) in enumerate(_settings(plan)):
        period = merged["period_ms"] * 1e-3
        cycles = merged.get("cycles") or max(1, math.ceil(merged["duration_s"] / period - 1e-9))
        if merged["settle_s"] >= cycles * period:
            raise PlanError(
                f"{where}: settle_s={merged['settle_s']:g} must be shorter than the trial "
                f"({cycles} cycles = {cycles * period:g} s)"
            )
        merged["cycles"] = int(cycles)
        for repeat in range(int(merged["repeats"])):
            rows.append((setting, repeat, merged))
    if plan.effective_order == "shuffled":
        random.Random(plan.effective_seed).shuffle(rows)
    return [
        TrialSpec(
            index=i,
            setting=setting,
            repeat=repeat,
            period=m["period_ms"] * 1e-3,
            duty=float(m["duty"]),
            force=m["force_mN"] * 1e-3,
            cycles=m["cycles"],
            settle=float(m["settle_s"]),
            rest=float(m["rest_s"]),
            label=m["label"] or "",
        )
        for i, (setting, repeat, m) in enumerate(rows)
    ]


def _format_validation(error: ValidationError, source: str) -> str:
    problems = []
    for item in error.errors():
        field = ".".join(str(p) for p in item["loc"]) or "(plan)"
        value = item.get("input")
        shown = "" if isinstance(value, dict) else f" (got {value!r})"
        problems.append(f"{field}: {item['msg']}{shown}")
    return f"{source}: " + "; ".join(problems)


def parse_plan(data: dict, source: str = "plan") -> Plan:
    """Validate a plan mapping; raises :class:`PlanError` naming every bad field."""
    try:
        return Plan.model_validate(data)
    except ValidationError as error:
        raise PlanError(_format_validation(error, source)) from None


def load_plan(path: str | Path) -> Plan:
    """Read a TOML (``.toml``) or JSON plan file."""
    path = Path(path)
    try:
        text = path.read_text(encoding="utf-8")
    except OSError as error:
        raise PlanError(f"{path}: cannot read the plan file ({error.strerror})") from None
    try:
        data = json.loads(text) if path.suffix.lower() == ".json" else tomllib.loads(text)
    except (tomllib.TOMLDecodeError, json.JSONDecodeError) as error:
        raise PlanError(f"{path}: not valid {'JSON' if path.suffix.lower() == '.json' else 'TOML'}: {error}") from None
    if not isinstance(data, dict):
        raise PlanError(f"{path}: a plan must be a table/object at the top level")
    plan = parse_plan(data, str(path))
    expand(plan)
    return plan
