"""Request and response bodies of the operator API (edge units: ms, mN, mm/s, V, A)."""

from __future__ import annotations

from typing import Any, Literal

from pydantic import BaseModel, ConfigDict, Field, model_validator

from rig.data.records import TrialResult

CAMPAIGN_ID_PATTERN = r"^[A-Za-z0-9][A-Za-z0-9_-]{0,63}$"
CampaignState = Literal["queued", "running", "paused", "completed", "aborted", "failed", "stopped"]
RigState = Literal["disconnected", "connecting", "idle", "running", "stopped", "fault"]


class Health(BaseModel):
    status: Literal["ok"] = "ok"
    version: str
    uptime_s: float
    backend: Literal["sim", "bench"]
    rig_state: RigState
    active_campaign_id: str | None = None


class DeviceInfo(BaseModel):
    role: str = Field(description="pwm_board, supply, camera, function_generator")
    identity: str = Field(description="what the device says it is")
    firmware_version: str | None = None
    port: str | None = Field(None, description="serial port or URL")


class SupplyReadback(BaseModel):
    voltage_V: float | None = None
    current_A: float | None = None
    output_on: bool | None = None
    set_voltage_V: float | None = None
    time_s: float | None = Field(None, description="when read, seconds since the epoch")
    age_s: float | None = Field(None, description="how old the reading was when this status was made [s]")


class PwmStatus(BaseModel):
    state: str | None = Field(None, description="idle, running or fault as the board reports it")
    period_ms: float | None = None
    duty: float | None = None


class StopReport(BaseModel):
    """What the emergency stop did. The stop that de-energises answers once PWM and supply
    output are off (or says which failed); a stop that arrives while another is under way
    answers at once with that one's outcome, or with ``state`` ``stopping``."""

    state: Literal["stopped", "stopping", "incomplete"] = Field(
        description="stopped: PWM stopped and supply off; stopping: another stop is de-energising now; incomplete: a step failed")
    stopped: bool = Field(description="PWM stopped and supply output off, both confirmed")
    pwm_stopped: bool | None = Field(description="null while another stop is still de-energising")
    supply_output_off: bool | None = Field(description="null while another stop is still de-energising")
    joined: bool = Field(False, description="this request found a stop already under way and did not repeat it")
    campaign_id: str | None = Field(None, description="the campaign that was running, now stopped")
    time_s: float = Field(description="when the stop was done (or requested, while stopping), seconds since the epoch")
    message: str


class RigStatus(BaseModel):
    backend: Literal["sim", "bench"] = Field(description="the backend this server drives")
    backends: list[Literal["sim", "bench"]] = Field(["sim", "bench"], description="the backends `capsule-rig serve --rig` offers")
    state: RigState
    connected: bool
    devices: list[DeviceInfo] = []
    safety_limits: dict[str, float] = {}
    supply: SupplyReadback = SupplyReadback()
    pwm: PwmStatus = PwmStatus()
    active_campaign_id: str | None = None
    last_stop: StopReport | None = None
    fault: str | None = None


class Progress(BaseModel):
    done: int = Field(ge=0, description="trials finished (any status)")
    total: int = Field(ge=0)
    current_trial: int | None = None


class Sweep(BaseModel):
    """The swept parameter of a campaign and the values held fixed, for plotting."""

    parameter: Literal["period_ms", "duty", "force_mN"]
    start: float
    stop: float
    fixed: dict[str, float]


class TrialEntry(BaseModel):
    model_config = ConfigDict(extra="allow")

    trial: int = Field(ge=0)
    status: Literal["pending", "running", "ok", "failed", "aborted", "stopped"]
    spec: dict[str, Any] = Field(description="the trial as planned: period_ms, duty, force_mN, cycles, ...")
    result: TrialResult | None = Field(None, description="the /trial/result record once finished")


class CampaignAccepted(BaseModel):
    id: str
    url: str
    state: CampaignState
    trials: int


class PlanChecked(BaseModel):
    """A plan that passed validation and the safety check; nothing was started."""

    name: str
    trials: int = Field(ge=0, description="trials it expands to (an adaptive plan: its budget)")
    excitation_s: float = Field(ge=0, description="total excitation time of its trials [s] (an adaptive plan: of the "
                                                  "trials checked, its box's corners and its budget at the worst one)")
    rest_s: float = Field(ge=0, description="total rest between trials [s]")


class ControlAccepted(BaseModel):
    """A pause, resume or abort request; it takes effect at the next trial boundary."""

    id: str
    action: Literal["pause", "resume", "abort"]
    state: CampaignState
    message: str


class ControlTargetRequest(BaseModel):
    """A controlled run's new target: ``target_mm_s`` for a velocity run, ``target_mm`` (from
    the run's start) for a position run."""

    model_config = ConfigDict(extra="forbid", json_schema_extra={"examples": [{"target_mm_s": 3.0}, {"target_mm": 12.0}]})

    target_mm_s: float | None = Field(None, gt=-100, lt=100, description="velocity run: the speed to hold [mm/s]")
    target_mm: float | None = Field(None, gt=-1000, lt=1000, description="position run: the distance from the start [mm]")

    @model_validator(mode="after")
    def _one(self) -> "ControlTargetRequest":
        if (self.target_mm_s is None) == (self.target_mm is None):
            raise ValueError("give exactly one of target_mm_s (velocity run) and target_mm (position run)")
        return self


class ControlTargetAccepted(BaseModel):
    """The new target is in force from the controller's next decision (within one drive period)."""

    id: str
    mode: Literal["velocity", "position"]
    target_mm_s: float | None = None
    target_mm: float | None = None


class CampaignSummary(BaseModel):
    id: str
    name: str
    state: CampaignState
    created_s: float = Field(description="seconds since the epoch")
    finished_s: float | None = None
    progress: Progress
    url: str


class CampaignDetail(CampaignSummary):
    trials: list[TrialEntry] = Field(description="the planned trials (an adaptive plan's: those it has proposed so far)")
    optimum: dict[str, Any] | None = Field(None, description="max_velocity plans: the best measured setting, once finished")
    boundary: list[dict[str, Any]] | None = Field(None, description="boundary plans: D*(T), once finished")
    sweep: Sweep | None = None
    recording_url: str | None = None
    report_url: str | None = None
    message: str | None = None


class ModelPrediction(BaseModel):
    period_ms: float
    duty: float
    force_mN: float
    velocity_mm_s: float | None = Field(description="steady-state average capsule velocity V_avg (eq. 12); null when not finite")
    max_force_mN: float | None = Field(description="A_f: largest interaction force on the capsule (eq. 13); null when not finite")
    impacting: bool = Field(description="whether the magnet touches a constraint")
    period_multiplicity: int = Field(ge=1, description="n of a period-n orbit")
    converged: bool
    message: str = Field("", description="why the orbit did not converge, else empty")


class ModelSweepResult(BaseModel):
    parameter: Literal["period_ms", "duty", "force_mN"]
    points: list[ModelPrediction]


class CalibrationState(BaseModel):
    path: str = Field(description="the calibration file in force (it may not exist yet: nominal values)")
    calibration: dict[str, Any] = Field(description="its content: format, version, updated, values with uncertainties")
    model_params: dict[str, float] = Field(description="the model parameters in force, SI")


class CalibrationFit(BaseModel):
    kind: Literal["spring", "damping", "friction", "coil"]
    result: dict[str, Any] = Field(description="the fit: headline value, uncertainty, unit, 95 % interval, every estimate")
    saved_to: str = Field(description="the calibration file the result was merged into")
    data_file: str = Field(description="where the uploaded CSV is kept")
    applies: Literal["now", "at the next connect"] = Field(description="when the rig's model and coil use the new values")


class SettingComparison(BaseModel):
    """One setting (the repeats of one period, duty and force) against the model (ms, -, mN, mm/s)."""

    setting: int = Field(ge=0)
    period_ms: float = Field(description="actual period, mean over the setting's trials")
    duty: float = Field(description="actual duty, mean over the setting's trials")
    force_mN: float = Field(description="as requested")
    delivered_force_mN: float | None = Field(description="mean delivered force; null for trials recorded without it (the model then uses the requested one)")
    n: int = Field(ge=1, description="trials compared")
    measured_mean_mm_s: float
    measured_sd_mm_s: float | None = Field(description="sample standard deviation; null with n = 1")
    measured_sem_mm_s: float = Field(description="standard uncertainty of the mean (repeats and tracker; the tracker's alone with n = 1)")
    measured_ci95_mm_s: tuple[float, float] = Field(description="t-based 95 % interval; the tracker's ±1.96σ with n = 1")
    measured_uncertainty_from: Literal["repeats", "tracker"]
    model_mm_s: float = Field(description="the model predicted as measured: delivered RL excitation, from rest, the trials' window")
    model_steady_state_mm_s: float | None = Field(description="the model's steady state at the delivered excitation")
    model_sd_mm_s: float = Field(description="standard deviation of the model over the calibration's uncertainties")
    model_band68_mm_s: tuple[float, float] = Field(description="68 % band one trial falls in (Monte Carlo)")
    model_band95_mm_s: tuple[float, float] = Field(description="95 % band one trial falls in (Monte Carlo)")
    z: float | None = Field(description="(measured mean - model) / combined standard uncertainty")


class CampaignComparison(BaseModel):
    """A recorded campaign against the model, as ``capsule-rig runs compare ID --json`` prints it."""

    settings: list[SettingComparison]
    chi2_per_dof: float | None = Field(description="sum of z squared over the settings, per setting; null with none")
    dof: int = Field(ge=0, description="settings compared (nothing is fitted)")
    p_value: float | None = Field(description="probability of a chi2 at least this large if the model were right")
    agree: bool
    criterion: str = Field(description="the rule the verdict applies")
    band: str = Field(description="how the model band was made")
