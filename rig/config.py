"""The rig configuration file (TOML, validated): instruments, camera, coil, limits, calibration.

Example for ``--rig bench``::

    [pwm]
    kind = "board"                 # or keysight-33500b, rigol-dg1000z, siglent-sdg1000x
    url = "/dev/ttyACM0"           # or socket://192.168.1.20:5025
    [supply]
    url = "/dev/ttyUSB0"
    [camera]
    source = 0                     # device index, video file or stream URL
    backend = "v4l2"               # any, v4l2, gstreamer, ffmpeg, dshow, msmf, avfoundation
    fourcc = "MJPG"
    fps = 60
    width = 1280
    height = 720
    exposure_ms = 2.0              # manual exposure
    gain = 0
    marker_mm = 10.0
    [coil]
    position_mm = 40.0             # magnet to coil mid-plane at the start mark
    force_min_mN = 1.0
    force_max_mN = 30.0
    resistance_ohm = 10.7
    inductance_H = 0.0136
    magnet_moment_A_m2 = 0.24
    [limits]
    voltage_max_V = 25.0
    current_max_A = 2.0
    [model]
    calibration = "calibration.json"   # calibrated model values and coil (capsule-rig calibrate)

``--rig sim`` needs no file; one may still give ``[twin]``, ``[coil]``, ``[limits]``.
"""

from __future__ import annotations

import tomllib
from pathlib import Path
from typing import Literal

from pydantic import BaseModel, ConfigDict, Field, ValidationError, field_validator

from calibration.file import CalibrationFile
from rig.engine.safety import SafetyLimits
from sim_bench.params import ModelParams


class ConfigError(ValueError):
    """A rig configuration that cannot be read or does not validate; names the field."""


class PwmConfig(BaseModel):
    model_config = ConfigDict(extra="forbid")
    kind: str = "board"
    url: str = Field(min_length=1)
    watchdog_s: float = Field(2.0, ge=0.05, le=60)

    @field_validator("kind")
    @classmethod
    def _registered(cls, kind: str) -> str:
        from rig.instruments.pwm_sources import PWM_SOURCES

        if kind not in PWM_SOURCES:
            raise ValueError(f"{kind!r} is not a PWM source; allowed: {', '.join(PWM_SOURCES)}")
        return kind


class SupplyConfig(BaseModel):
    model_config = ConfigDict(extra="forbid")
    url: str = Field(min_length=1)


CAMERA_BACKENDS = ("any", "v4l2", "gstreamer", "ffmpeg", "dshow", "msmf", "avfoundation")
"""OpenCV capture APIs by name (``cv2.CAP_ANY``, ``cv2.CAP_V4L2``, ...; ``rig.ports.camera.BACKENDS``)."""


class CameraSettings(BaseModel):
    """The bench camera. Each setting given is applied with ``VideoCapture.set`` and read
    back; one the driver ignores or rounds is logged as a warning naming it, asked and got."""

    model_config = ConfigDict(extra="forbid")
    source: int | str = Field(0, description="device index, video file or stream URL")
    backend: Literal[CAMERA_BACKENDS] = Field("any", description="OpenCV capture API (any: OpenCV's choice)")
    fourcc: str | None = Field(None, description="pixel format or codec as four characters, e.g. MJPG, YUYV")
    fps: float | None = Field(None, gt=0, le=10000, allow_inf_nan=False, description="frame rate [1/s]")
    width: int | None = Field(None, gt=0, le=16384, description="frame width [px]")
    height: int | None = Field(None, gt=0, le=16384, description="frame height [px]")
    exposure_ms: float | None = Field(None, gt=0, le=10000, allow_inf_nan=False,
                                      description="exposure time, manual exposure [ms]; the v4l2, dshow and msmf backends")
    gain: float | None = Field(None, allow_inf_nan=False,
                               description="sensor gain in the driver's own unit (device-specific; v4l2-ctl --list-ctrls gives its range)")
    marker_mm: float = Field(10.0, gt=0, description="edge of the ArUco markers [mm]")

    @field_validator("fourcc")
    @classmethod
    def _four_characters(cls, fourcc: str | None) -> str | None:
        if fourcc is not None and not (len(fourcc) == 4 and all(" " <= c <= "~" for c in fourcc)):
            raise ValueError(f"fourcc {fourcc!r} must be four printable ASCII characters, e.g. 'MJPG', 'YUYV'")
        return fourcc


class CoilSettings(BaseModel):
    model_config = ConfigDict(extra="forbid")
    position_mm: float = Field(40.0, gt=0)
    force_min_mN: float = Field(1.0, ge=0)
    force_max_mN: float = Field(30.0, gt=0)
    resistance_ohm: float | None = Field(None, gt=0)
    inductance_H: float | None = Field(None, gt=0)
    magnet_moment_A_m2: float | None = Field(None, gt=0)
    axial_offset_mm: float = 0.0


class ModelSettings(BaseModel):
    model_config = ConfigDict(extra="forbid")
    calibration: str | None = Field(None, description="calibration file (JSON), relative to the configuration file")


class TwinSettings(BaseModel):
    """Options of the digital twin (``--rig sim``)."""

    model_config = ConfigDict(extra="forbid")
    world: dict = Field(default_factory=dict, description="fields of sim_bench.world.WorldConfig")
    camera: dict = Field(default_factory=dict, description="fields of sim_bench.camera.CameraConfig")
    occlusions_s: list[tuple[float, float]] = Field(
        default_factory=list, description="intervals [start, end] [s after filming starts] in which the capsule is hidden")


class RigConfig(BaseModel):
    model_config = ConfigDict(extra="forbid")
    pwm: PwmConfig | None = None
    supply: SupplyConfig | None = None
    camera: CameraSettings = Field(default_factory=CameraSettings)
    coil: CoilSettings = Field(default_factory=CoilSettings)
    limits: SafetyLimits = Field(default_factory=SafetyLimits)
    model: ModelSettings = Field(default_factory=ModelSettings)
    twin: TwinSettings = Field(default_factory=TwinSettings)
    base_dir: Path = Field(Path("."), exclude=True)

    def calibration_file(self) -> CalibrationFile | None:
        """The calibration file in force (``[model] calibration``), or None for nominal values."""
        if self.model.calibration is None:
            return None
        path = Path(self.model.calibration)
        path = path if path.is_absolute() else self.base_dir / path
        try:
            return CalibrationFile.load(path)
        except (OSError, ValueError) as error:
            raise ConfigError(f"model.calibration: cannot load {path}: {error}") from None

    def model_params(self) -> ModelParams:
        """Table 2 with every calibrated value of the calibration file replaced."""
        calibration = self.calibration_file()
        return ModelParams() if calibration is None else calibration.model_params()

    def require_bench(self) -> None:
        """The sections ``--rig bench`` cannot do without."""
        missing = [name for name in ("pwm", "supply") if getattr(self, name) is None]
        if missing:
            raise ConfigError(f"--rig bench needs the section(s) {', '.join('[' + m + ']' for m in missing)} in the rig configuration")


def load_rig_config(path: str | Path | None) -> RigConfig:
    """Read a rig configuration file (None: every default, for the twin)."""
    if path is None:
        return RigConfig()
    path = Path(path)
    try:
        data = tomllib.loads(path.read_text(encoding="utf-8"))
    except OSError as error:
        raise ConfigError(f"{path}: cannot read the rig configuration ({error.strerror})") from None
    except tomllib.TOMLDecodeError as error:
        raise ConfigError(f"{path}: not valid TOML: {error}") from None
    try:
        config = RigConfig.model_validate(data)
    except ValidationError as error:
        problems = "; ".join(
            f"{'.'.join(str(p) for p in e['loc'])}: {e['msg']}" + ("" if isinstance(e.get("input"), dict) else f" (got {e.get('input')!r})")
            for e in error.errors()
        )
        raise ConfigError(f"{path}: {problems}") from None
    config.base_dir = path.resolve().parent
    return config
