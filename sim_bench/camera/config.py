"""Settings of the synthetic bench camera (pixels, frames, optics, degradations)."""

from __future__ import annotations

from pydantic import BaseModel, ConfigDict, Field


class CameraConfig(BaseModel):
    """What the simulated camera looks like and how it degrades the picture.

    Lengths of the scene are in mm here because they describe printed and physical
    objects (marker edge, capsule size); positions handed to the camera are SI (m).
    """

    model_config = ConfigDict(extra="forbid", frozen=True)

    width: int = Field(1280, ge=64, le=7680, description="frame width [px]")
    height: int = Field(720, ge=64, le=4320, description="frame height [px]")
    fps: float = Field(60.0, gt=0, le=10000, description="frame rate [1/s]")
    px_per_mm: float = Field(10.0, gt=0.5, le=100, description="scale of the bench plane at the optical centre [px/mm]")
    axis_deg: float = Field(0.0, ge=-180, le=180, description="direction of the coil axis in the image, counter-clockwise from +x [deg]")
    origin_px: tuple[float, float] | None = Field(
        None, description="image position of the capsule centre at Xc = 0 on the bench plane [px]; default the frame centre"
    )
    capsule_length_mm: float = Field(26.0, gt=0, description="capsule length [mm]")
    capsule_diameter_mm: float = Field(11.0, gt=0, description="capsule diameter [mm]")
    marker_mm: float = Field(10.0, gt=0, description="edge length of the black ArUco square [mm]")
    marker_dictionary: str = Field("DICT_4X4_50", description="OpenCV ArUco dictionary of the markers")
    marker_ids: tuple[int, int, int, int] = Field((0, 1, 2, 3), description="ids of the four corner markers")
    tilt_deg: float = Field(0.0, ge=-45, le=45, description="camera pitch about the image x axis (perspective) [deg]")
    focal_px: float | None = Field(None, gt=0, description="focal length for tilt and distortion [px]; default the frame width")
    distortion: tuple[float, float] = Field((0.0, 0.0), description="radial lens distortion k1, k2 (OpenCV model) [-]")
    noise_sigma: float = Field(0.0, ge=0, le=64, description="sensor noise standard deviation [grey levels]")
    exposure_s: float | None = Field(None, ge=0, description="exposure time for motion blur [s]; default 1/fps, 0 = sharp")
    flicker_amplitude: float = Field(0.0, ge=0, lt=1, description="relative amplitude of lighting flicker [-]")
    flicker_hz: float = Field(100.0, gt=0, description="lighting flicker frequency (mains: 100 or 120) [Hz]")
    jpeg_quality: int | None = Field(
        None, ge=1, le=100, description="re-encode every generated frame as JPEG of this quality (compression in live frames)"
    )
    led_radius_mm: float = Field(2.5, gt=0, description="radius of the sync LED spot [mm]")
    seed: int = Field(0, description="seed of the texture and of the noise")

    @property
    def exposure(self) -> float:
        """Exposure time actually used [s]."""
        return 1.0 / self.fps if self.exposure_s is None else self.exposure_s

    @property
    def focal(self) -> float:
        """Focal length used for perspective and distortion [px]."""
        return float(self.width) if self.focal_px is None else self.focal_px

    @property
    def origin(self) -> tuple[float, float]:
        """Image position of Xc = 0 [px]."""
        if self.origin_px is None:
            return ((self.width - 1) / 2.0, (self.height - 1) / 2.0)
        return self.origin_px
