"""Every record a campaign emits, defined once: the MCAP topic and its JSON schema, the
run index's columns and the REST API's models all come from these classes.

Edge units, named in the field (``period_ms``, ``force_mN``); ``t_s`` is the rig clock,
seconds since the campaign started, unless a field says otherwise. A record's
``TOPIC`` is its MCAP topic; :func:`json_schema` its schema there, named
``capsule_rig.<Class>``.
"""

from __future__ import annotations

import types
import typing
from typing import Annotated, Any, ClassVar, Literal

from pydantic import BaseModel, ConfigDict, Field, model_validator

Count = Annotated[int, Field(ge=0)]


class Record(BaseModel):
    """A document of the campaign stream; ``TOPIC`` is where the recording keeps it."""

    model_config = ConfigDict(extra="forbid")
    TOPIC: ClassVar[str]


class CampaignStart(Record):
    """The campaign's start: what ran, on what, under which limits and calibration."""

    TOPIC: ClassVar[str] = "/rig/config"
    campaign: str
    plan_name: str
    rig: Literal["sim", "bench"]
    instruments: dict[str, Any]
    limits: dict[str, Any]
    calibration: dict[str, Any]
    model_params: dict[str, Any]
    plan: dict[str, Any]
    trials: int = Field(ge=0, description="trials planned (an adaptive plan's budget)")


class TrialSetting(Record):
    """Which trial, which setting and repeat, and the excitation it asked for."""

    trial: Count
    setting: Count
    repeat: Count
    period_ms: float
    duty: float
    force_mN: float


class TrialSpecRecord(TrialSetting):
    """One trial as it is about to run, with the drive the limits allowed."""

    TOPIC: ClassVar[str] = "/trial/spec"
    cycles: Count
    duration_s: float
    settle_s: float
    rest_s: float
    label: str
    voltage_V: float
    current_limit_A: float
    heat_J: float


class PwmEvent(Record):
    """The PWM source configured, started or stopped."""

    TOPIC: ClassVar[str] = "/pwm/event"
    trial: Count
    event: Literal["configured", "started", "stopped"]
    t_s: float = Field(description="rig clock, seconds since the campaign started")
    period_ms: float | None
    duty: float | None
    cycles: int | None = Field(ge=0)
    reason: str | None
    source: str


class SupplyReadback(Record):
    """The supply's measured output."""

    TOPIC: ClassVar[str] = "/supply/readback"
    trial: int | None = Field(ge=0, description="null between trials and while paused")
    t_s: float
    voltage_V: float
    current_A: float
    output_on: bool
    set_voltage_V: float


class PowerDown(Record):
    """The coil de-energised: why, when, and whether both steps succeeded."""

    TOPIC: ClassVar[str] = "/rig/power"
    trial: int | None = Field(ge=0, description="the trial it ended, null between trials")
    t_s: float = Field(description="rig clock when de-energising began")
    done_t_s: float = Field(description="rig clock when both steps had been tried")
    reason: str = Field(description="what de-energised the coil")
    pwm_stopped: bool
    supply_output_off: bool
    failures: list[str]


class TrackedCapsule(Record):
    """The capsule in one camera frame."""

    TOPIC: ClassVar[str] = "/tracking/capsule"
    trial: Count
    t_s: float = Field(description="seconds since the first excitation pulse")
    x_mm: float | None = Field(description="capsule displacement along the coil axis")
    y_mm: float | None
    confidence: float | None
    uncertainty_mm: float | None
    lost: bool


class CameraTimestamp(Record):
    """When the camera says it took a frame, beside the host's timestamp of that frame."""

    TOPIC: ClassVar[str] = "/camera/timestamps"
    t_host_s: float = Field(description="the frame's timestamp on the host's monotonic clock, as tracked [s]")
    t_camera_s: float = Field(description="the camera's own timestamp of the frame, on ``clock`` [s]")
    clock: Literal["v4l2_buffer", "stream"] = Field(
        description="v4l2_buffer: the V4L2 driver's buffer timestamp (Linux's monotonic clock, the host's); "
                    "stream: the frame's position in the video stream since it began")


class TrialResult(TrialSetting):
    """One trial measured, analysed and predicted; ``status`` ok, failed or aborted."""

    TOPIC: ClassVar[str] = "/trial/result"
    actual_period_ms: float | None = None
    actual_duty: float | None = None
    voltage_V: float | None = None
    velocity_mm_s: float | None = None
    velocity_uncertainty_mm_s: float | None = None
    delivered_force_mN: float | None = Field(
        None, description="force of the settled coil current, from the supply readback and the coil calibration")
    delivered_force_uncertainty_mN: float | None = Field(None, description="its standard uncertainty")
    coil_time_constant_ms: float | None = Field(None, description="L/R of the coil, the rise and fall of the delivered force")
    model_velocity_mm_s: float | None = Field(
        None, description="the model over the trial's window from rest, with the delivered excitation")
    model_steady_state_mm_s: float | None = Field(None, description="the model's steady state with the delivered excitation")
    model_max_force_mN: float | None = None
    model_impacting: bool | None = None
    impacting_measured: bool | None = Field(
        None, description="impacting orbit, told from the tracked displacement alone; null when it cannot be told")
    impacting_confidence: float | None = Field(
        None, description="impacting: 1 - p of the backward step; not impacting: the power to have seen one (rig.data.regime)")
    frames: int = Field(0, ge=0)
    frames_lost: int = Field(0, ge=0)
    window_start_s: float | None = Field(None, description="start of the v_avg window, seconds since the first pulse")
    window_end_s: float | None = Field(None, description="its end")
    status: Literal["ok", "failed", "aborted", "stopped"] = Field(
        "ok", description="stopped: a controlled run its guard ended (the tracker lost the capsule, a lasting speed error)")
    message: str = ""
    started_s: float | None = None
    finished_s: float | None = None

    @model_validator(mode="before")
    @classmethod
    def _window_pair(cls, data: Any) -> Any:
        """Recordings before ``window_start_s``/``window_end_s`` kept the window as ``window_s: [start, end]``."""
        if isinstance(data, dict) and "window_s" in data:
            data = dict(data)
            start, end = data.pop("window_s") or (None, None)
            data.setdefault("window_start_s", start)
            data.setdefault("window_end_s", end)
        return data


class CampaignStop(Record):
    """The campaign's end: its final state and what an adaptive plan concluded."""

    TOPIC: ClassVar[str] = "/campaign/stop"
    campaign: str
    t_s: float
    state: Literal["completed", "failed", "aborted"]
    message: str
    trials_done: Count
    optimum: dict[str, Any] | None = Field(None, description="max_velocity plans: the best measured setting")
    boundary: list[dict[str, Any]] | None = Field(None, description="boundary plans: D*(T) points")

    def outcome(self) -> dict:
        """``optimum`` and/or ``boundary``, those the plan concluded."""
        return {name: value for name in ("optimum", "boundary") if (value := getattr(self, name)) is not None}


def outcome_lines(outcome: dict) -> list[str]:
    """What an adaptive plan concluded (a :class:`CampaignStop`'s optimum and boundary), as text lines."""
    lines = []
    if optimum := outcome.get("optimum"):
        lines.append(f"optimum:   T = {optimum['period_ms']:.2f} ms, D = {optimum['duty']:.3f}, P_d = {optimum['force_mN']:.2f} mN: "
                     f"v = {optimum['velocity_mm_s']:.3f} ± {optimum['velocity_uncertainty_mm_s']:.3f} mm/s")
    if boundary := outcome.get("boundary"):
        points = ", ".join(f"T = {p['period_ms']:.1f} ms: " + (f"D* = {p['duty']:.3f}" if p.get("duty") is not None
                                                               else f"{p.get('regime') or 'one regime'} throughout")
                           for p in boundary)
        lines.append(f"boundary:  {points}")
    return lines


class TwinTruth(Record):
    """The twin's true motion, one sample."""

    TOPIC: ClassVar[str] = "/twin/truth"
    trial: Count
    t_s: float = Field(description="seconds since the first excitation pulse")
    x_mm: float = Field(description="true capsule displacement")
    xr_mm: float = Field(description="true magnet displacement relative to the capsule")
    force_mN: float = Field(description="coil force on the magnet")


class TwinTrial(Record):
    """The physical values the twin used in one trial."""

    TOPIC: ClassVar[str] = "/twin/trial"
    trial: Count
    m_magnet_g: float
    m_capsule_g: float
    k_N_m: float
    c_N_s_m: float
    k1_N_m: float
    k2_N_m: float
    gap1_mm: float
    gap2_mm: float
    static_friction_mN: float = Field(description="break-away friction of this trial, its scatter included")
    friction_factor: float = Field(description="this trial's friction relative to the nominal")
    friction: str
    falloff: str
    coil_dynamics: bool
    pull_per_amp_mN_A: float = Field(description="coil pull per ampere at the start mark")
    coil_time_constant_ms: float
    delivered_force_mN: float = Field(description="force of the settled coil current the world applied")


class ControlTarget(Record):
    """A controlled run's target, at its start and at each live change."""

    TOPIC: ClassVar[str] = "/control/target"
    trial: Count
    t_s: float = Field(description="seconds since the first excitation pulse")
    mode: Literal["velocity", "position"]
    target_mm_s: float | None = Field(None, description="velocity mode: the speed to hold")
    target_mm: float | None = Field(None, description="position mode: the distance to move from the start")


class ControlState(Record):
    """The controller at one tracked frame: what it measured and what it wants."""

    TOPIC: ClassVar[str] = "/control/state"
    trial: Count
    t_s: float = Field(description="the frame's time, seconds since the first excitation pulse")
    position_mm: float | None = Field(description="tracked capsule displacement from the start")
    velocity_mm_s: float | None = Field(description="the controller's filtered measured velocity")
    confidence: float | None = Field(description="the tracker's match confidence (0..1)")
    error: float | None = Field(description="target minus measured, in the target's unit (mm/s or mm)")
    feedforward: float | None = Field(description="the model's value of the actuated parameter for the target (ms or -)")
    command: float | None = Field(description="the actuated parameter the controller wants (period ms or duty)")
    saturated: bool = Field(description="the command sits at an end of the plan's box")
    detail: dict[str, float | None] = Field(default_factory=dict, description="the controller's own state variables")


class ControlCommand(Record):
    """One retune of the running PWM source, with the frame that caused it."""

    TOPIC: ClassVar[str] = "/control/command"
    trial: Count
    t_s: float = Field(description="when the source acknowledged, seconds since the first excitation pulse")
    frame_t_s: float = Field(description="the tracked frame the command answers, seconds since the first pulse")
    latency_ms: float = Field(ge=0, description="from that frame's timestamp to the acknowledgement")
    rig_latency_ms: float | None = Field(None, ge=0, description="from the frame reaching the rig to the acknowledgement: "
                                                                 "tracking, the controller and the source's reply")
    period_ms: float
    duty: float
    actual_period_ms: float
    actual_duty: float
    force_mN: float = Field(description="the amplitude P_d commanded (the supply follows within a second)")


class ControlStop(Record):
    """How a controlled run ended."""

    TOPIC: ClassVar[str] = "/control/stop"
    trial: Count
    t_s: float = Field(description="when the stop was decided, seconds since the first excitation pulse")
    reason: Literal["duration", "arrived", "timeout", "lost", "deviation", "limit", "operator", "failed"]
    message: str
    drive_stopped_t_s: float | None = Field(None, description="when the PWM source reported its output stopped, "
                                                              "seconds since the first excitation pulse")
    position_mm: float | None = Field(description="the last tracked displacement from the start")


RECORDS: tuple[type[Record], ...] = (
    CampaignStart, TrialSpecRecord, PwmEvent, SupplyReadback, PowerDown, TrackedCapsule, CameraTimestamp, TrialResult,
    CampaignStop, TwinTruth, TwinTrial, ControlTarget, ControlState, ControlCommand, ControlStop,
)


def _nullable_as_type_list(prop: dict) -> dict:
    """``anyOf: [{type: X, ...}, {type: null}]`` as ``type: [X, "null"]``, the form Foxglove's
    schema reader turns into a typed field."""
    options = prop.get("anyOf")
    if not options or len(options) != 2 or {"type": "null"} not in options:
        return prop
    (kind,) = [o for o in options if o != {"type": "null"}]
    if "type" not in kind or not isinstance(kind["type"], str):
        return prop
    rest = {k: v for k, v in prop.items() if k != "anyOf"}
    return {**kind, **rest, "type": [kind["type"], "null"]}


def json_schema(record: type[Record]) -> dict:
    """The record's JSON schema (draft 2020-12) as the recording registers it."""
    schema = record.model_json_schema()
    schema["properties"] = {name: _nullable_as_type_list(prop) for name, prop in schema["properties"].items()}
    name = record.__name__.removesuffix("Record")
    return {"$schema": "https://json-schema.org/draft/2020-12/schema", **schema, "title": f"capsule_rig.{name}"}


_SQL_TYPES = {int: "INTEGER", float: "REAL", bool: "INTEGER", str: "TEXT"}


def sql_columns(record: type[Record]) -> dict[str, str]:
    """The record's scalar fields as SQLite column types, in field order."""
    columns = {}
    for name, field in record.model_fields.items():
        annotation = field.annotation
        if typing.get_origin(annotation) in (typing.Union, types.UnionType):
            annotation = next(a for a in typing.get_args(annotation) if a is not type(None))
        if typing.get_origin(annotation) is Literal:
            annotation = type(typing.get_args(annotation)[0])
        columns[name] = _SQL_TYPES[annotation]
    return columns
