"""JSON schemas of every MCAP topic a campaign records (jsonschema draft 2020-12).

Camera frames and logs use Foxglove's well-known schemas so Foxglove opens the file with
no set-up; every other topic has its own schema named ``capsule_rig.<Name>``.
"""

from __future__ import annotations

_TIME = {
    "type": "object",
    "title": "time",
    "properties": {
        "sec": {"type": "integer", "minimum": 0},
        "nsec": {"type": "integer", "minimum": 0, "maximum": 999999999},
    },
    "required": ["sec", "nsec"],
}

FOXGLOVE_COMPRESSED_IMAGE = {
    "title": "foxglove.CompressedImage",
    "description": "A compressed image",
    "type": "object",
    "properties": {
        "timestamp": {**_TIME, "description": "Timestamp of image"},
        "frame_id": {"type": "string", "description": "Frame of reference for the image."},
        "data": {"type": "string", "contentEncoding": "base64", "description": "Compressed image data"},
        "format": {"type": "string", "description": "Image format: jpeg, png, webp or avif"},
    },
    "required": ["timestamp", "frame_id", "data", "format"],
}

FOXGLOVE_LOG = {
    "title": "foxglove.Log",
    "description": "A log message",
    "type": "object",
    "properties": {
        "timestamp": {**_TIME, "description": "Timestamp of log message"},
        "level": {
            "title": "foxglove.LogLevel",
            "description": "Log level",
            "oneOf": [
                {"title": "UNKNOWN", "const": 0},
                {"title": "DEBUG", "const": 1},
                {"title": "INFO", "const": 2},
                {"title": "WARNING", "const": 3},
                {"title": "ERROR", "const": 4},
                {"title": "FATAL", "const": 5},
            ],
        },
        "message": {"type": "string", "description": "Log message"},
        "name": {"type": "string", "description": "Process or node name"},
        "file": {"type": "string", "description": "Filename"},
        "line": {"type": "integer", "minimum": 0, "description": "Line number in the file"},
    },
    "required": ["timestamp", "level", "message", "name", "file", "line"],
}

_NUM = {"type": "number"}
_OPT_NUM = {"type": ["number", "null"]}
_INT = {"type": "integer", "minimum": 0}
_STATUS = {"type": "string", "enum": ["ok", "failed", "aborted"]}


def _schema(title: str, properties: dict, required: list[str] | None = None) -> dict:
    return {
        "$schema": "https://json-schema.org/draft/2020-12/schema",
        "title": title,
        "type": "object",
        "properties": properties,
        "required": list(properties) if required is None else required,
    }


RIG_CONFIG = _schema(
    "capsule_rig.RigConfig",
    {
        "campaign": {"type": "string"},
        "plan_name": {"type": "string"},
        "rig": {"type": "string", "enum": ["sim", "bench"]},
        "instruments": {"type": "object"},
        "limits": {"type": "object"},
        "calibration": {"type": "object"},
        "model_params": {"type": "object"},
        "plan": {"type": "object"},
        "trials": _INT,
    },
)

TRIAL_SPEC = _schema(
    "capsule_rig.TrialSpec",
    {
        "trial": _INT,
        "setting": _INT,
        "repeat": _INT,
        "period_ms": _NUM,
        "duty": _NUM,
        "force_mN": _NUM,
        "cycles": _INT,
        "duration_s": _NUM,
        "settle_s": _NUM,
        "rest_s": _NUM,
        "label": {"type": "string"},
        "voltage_V": _NUM,
        "current_limit_A": _NUM,
        "heat_J": _NUM,
    },
)

PWM_EVENT = _schema(
    "capsule_rig.PwmEvent",
    {
        "trial": _INT,
        "event": {"type": "string", "enum": ["configured", "started", "stopped"]},
        "t_s": {**_NUM, "description": "rig clock, seconds since the campaign started"},
        "period_ms": _OPT_NUM,
        "duty": _OPT_NUM,
        "cycles": {"type": ["integer", "null"], "minimum": 0},
        "reason": {"type": ["string", "null"]},
        "source": {"type": "string"},
    },
)

SUPPLY_READBACK = _schema(
    "capsule_rig.SupplyReadback",
    {
        "trial": {"type": ["integer", "null"], "minimum": 0, "description": "null between trials and while paused"},
        "t_s": _NUM,
        "voltage_V": _NUM,
        "current_A": _NUM,
        "output_on": {"type": "boolean"},
        "set_voltage_V": _NUM,
    },
)

POWER_DOWN = _schema(
    "capsule_rig.PowerDown",
    {
        "trial": {"type": ["integer", "null"], "minimum": 0, "description": "the trial it ended, null between trials"},
        "t_s": {**_NUM, "description": "rig clock when de-energising began"},
        "done_t_s": {**_NUM, "description": "rig clock when both steps had been tried"},
        "reason": {"type": "string", "description": "what de-energised the coil"},
        "pwm_stopped": {"type": "boolean"},
        "supply_output_off": {"type": "boolean"},
        "failures": {"type": "array", "items": {"type": "string"}},
    },
)

TRACKING_CAPSULE = _schema(
    "capsule_rig.TrackedCapsule",
    {
        "trial": _INT,
        "t_s": {**_NUM, "description": "seconds since the first excitation pulse"},
        "x_mm": {**_NUM, "description": "capsule displacement along the coil axis"},
        "y_mm": _NUM,
        "confidence": _NUM,
        "uncertainty_mm": _NUM,
        "lost": {"type": "boolean"},
    },
)

TRIAL_RESULT = _schema(
    "capsule_rig.TrialResult",
    {
        "trial": _INT,
        "setting": _INT,
        "repeat": _INT,
        "period_ms": _NUM,
        "duty": _NUM,
        "force_mN": _NUM,
        "actual_period_ms": _OPT_NUM,
        "actual_duty": _OPT_NUM,
        "voltage_V": _OPT_NUM,
        "velocity_mm_s": _OPT_NUM,
        "velocity_uncertainty_mm_s": _OPT_NUM,
        "delivered_force_mN": {**_OPT_NUM, "description": "force of the settled coil current, from the supply readback and the coil calibration"},
        "delivered_force_uncertainty_mN": {**_OPT_NUM, "description": "its standard uncertainty"},
        "coil_time_constant_ms": {**_OPT_NUM, "description": "L/R of the coil, the rise and fall of the delivered force"},
        "model_velocity_mm_s": {**_OPT_NUM, "description": "the model over the trial's window from rest, with the delivered excitation"},
        "model_steady_state_mm_s": {**_OPT_NUM, "description": "the model's steady state with the delivered excitation"},
        "model_max_force_mN": _OPT_NUM,
        "model_impacting": {"type": ["boolean", "null"]},
        "frames": _INT,
        "frames_lost": _INT,
        "window_s": {"type": "array", "items": _NUM},
        "status": _STATUS,
        "message": {"type": "string"},
        "started_s": _NUM,
        "finished_s": _NUM,
    },
    required=[
        "trial", "setting", "repeat", "period_ms", "duty", "force_mN", "actual_period_ms", "actual_duty",
        "velocity_mm_s", "velocity_uncertainty_mm_s", "model_velocity_mm_s", "model_max_force_mN",
        "model_impacting", "status", "message",
    ],
)

TWIN_TRUTH = _schema(
    "capsule_rig.TwinTruth",
    {
        "trial": _INT,
        "t_s": {**_NUM, "description": "seconds since the first excitation pulse"},
        "x_mm": {**_NUM, "description": "true capsule displacement"},
        "xr_mm": {**_NUM, "description": "true magnet displacement relative to the capsule"},
        "force_mN": {**_NUM, "description": "coil force on the magnet"},
    },
)

TWIN_TRIAL = _schema(
    "capsule_rig.TwinTrial",
    {
        "trial": _INT,
        "m_magnet_g": _NUM, "m_capsule_g": _NUM, "k_N_m": _NUM, "c_N_s_m": _NUM, "k1_N_m": _NUM, "k2_N_m": _NUM,
        "gap1_mm": _NUM, "gap2_mm": _NUM,
        "static_friction_mN": {**_NUM, "description": "break-away friction of this trial, its scatter included"},
        "friction_factor": {**_NUM, "description": "this trial's friction relative to the nominal"},
        "friction": {"type": "string"}, "falloff": {"type": "string"}, "coil_dynamics": {"type": "boolean"},
        "pull_per_amp_mN_A": {**_NUM, "description": "coil pull per ampere at the start mark"},
        "coil_time_constant_ms": _NUM,
        "delivered_force_mN": {**_NUM, "description": "force of the settled coil current the world applied"},
    },
)

TOPICS: dict[str, dict] = {
    "/rig/config": RIG_CONFIG,
    "/trial/spec": TRIAL_SPEC,
    "/pwm/event": PWM_EVENT,
    "/supply/readback": SUPPLY_READBACK,
    "/rig/power": POWER_DOWN,
    "/camera/image": FOXGLOVE_COMPRESSED_IMAGE,
    "/tracking/capsule": TRACKING_CAPSULE,
    "/trial/result": TRIAL_RESULT,
    "/log": FOXGLOVE_LOG,
    "/twin/truth": TWIN_TRUTH,
    "/twin/trial": TWIN_TRIAL,
}

REQUIRED_TOPICS = tuple(t for t in TOPICS if not t.startswith("/twin/"))
