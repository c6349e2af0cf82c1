"""The bench camera: ``[camera]`` settings applied and read back, and the camera's own
timestamps recorded beside the host's, against a real video file as the source."""

import logging
import threading

import cv2
import pytest

from rig.config import CAMERA_BACKENDS, ConfigError, load_rig_config
from rig.data.recording import read_recording
from rig.engine.runner import CampaignEngine
from rig.data.store import RunStore
from rig.ports.camera import BACKENDS, CameraError, OpenCvCamera
from sim_bench.camera import CameraConfig, SyntheticCamera, Trajectory, write_video
from tests.rig.engine_fakes import FakeBench
from tests.rig.test_engine import grid, ridge

FPS = 25.0


@pytest.fixture(scope="module")
def film(tmp_path_factory):
    """A 4 s MJPG film, 160 x 120 px at 25 frames per second."""
    path = tmp_path_factory.mktemp("film") / "film.avi"
    camera = SyntheticCamera(CameraConfig(width=160, height=120, fps=FPS, px_per_mm=2.0))
    write_video(camera, Trajectory([0.0, 10.0], [0.0, 1e-3]), path, duration_s=4.0, codec="MJPG")
    return str(path)


def warnings_of(caplog) -> dict[str, str]:
    """The camera's warnings by the setting each names first."""
    return {r.getMessage().split()[1].rstrip(":"): r.getMessage() for r in caplog.records
            if r.name == "rig.ports.camera" and r.levelno == logging.WARNING}


def test_each_setting_is_read_back_and_one_the_backend_ignores_is_a_warning_with_asked_and_got(film, caplog):
    caplog.set_level(logging.WARNING, "rig.ports.camera")
    camera = OpenCvCamera(film, fps=60.0, width=160, height=96, backend="ffmpeg", fourcc="YUYV", exposure_ms=4.0, gain=2.0)
    try:
        assert camera.backend == "FFMPEG" and camera.clock == "stream" and camera.fps == FPS
        assert camera.settings == {"fourcc": "MJPG", "width": 160.0, "height": 120.0, "fps": FPS, "exposure_ms": None,
                                   "gain": -1.0}
        warned = warnings_of(caplog)
        assert set(warned) == {"fourcc", "height", "fps", "exposure_ms", "gain"}
        assert "asked YUYV, got MJPG" in warned["fourcc"] and "ignored" in warned["fourcc"]
        assert "asked 96, got 120.0" in warned["height"]
        assert "asked 60.0, got 25.0" in warned["fps"]
        assert "asked 4 ms, not applied: the FFMPEG backend" in warned["exposure_ms"]
        assert "asked 2.0, got -1.0" in warned["gain"]
    finally:
        camera.close()


def test_settings_the_file_has_give_no_warning(film, caplog):
    caplog.set_level(logging.WARNING, "rig.ports.camera")
    camera = OpenCvCamera(film, fps=FPS, width=160, height=120, fourcc="MJPG")
    camera.close()
    assert camera.settings == {"fourcc": "MJPG", "width": 160.0, "height": 120.0, "fps": FPS}
    assert warnings_of(caplog) == {}


def test_each_frame_keeps_the_stream_timestamp_of_the_camera_beside_the_host_time(film):
    camera = OpenCvCamera(film, backend="ffmpeg")
    frames, enough = [], threading.Event()

    def sink(frame):
        frames.append(frame)
        if len(frames) == 12:
            enough.set()

    camera.start(sink)
    assert enough.wait(timeout=60), "the film delivered fewer than 12 frames"
    camera.stop()
    camera.close()
    stamps = [camera.camera_time(frame.t) for frame in frames[:12]]
    assert [clock for _, clock in stamps] == ["stream"] * 12
    assert [t for t, _ in stamps] == pytest.approx([k / FPS for k in range(12)], abs=1e-6)
    assert camera.camera_time(frames[0].t - 1.0) is None


def test_a_campaign_records_the_camera_timestamp_of_every_recorded_frame(film, tmp_path):
    bench = FakeBench(ridge)
    bench.rig.camera = camera = OpenCvCamera(film)
    try:
        engine = CampaignEngine(bench.rig, RunStore(tmp_path / "data"), bench.tracker, bench.predictor)
        status = engine.run(grid("filmed", [30.0, 40.0]))
    finally:
        camera.close()
    assert status.state == "completed", status.message
    recording = read_recording(status.mcap_path, topics=["/camera/image", "/camera/timestamps"])
    images = [m.log_time for m in recording.messages if m.topic == "/camera/image"]
    stamps = [m for m in recording.messages if m.topic == "/camera/timestamps"]
    assert len(images) > 4 and [m.log_time for m in stamps] == images
    assert {m.data["clock"] for m in stamps} == {"stream"}
    t_camera = [m.data["t_camera_s"] for m in stamps]
    assert t_camera == pytest.approx([k / FPS for k in range(len(stamps))], abs=1e-6)
    t_host = [m.data["t_host_s"] for m in stamps]
    assert t_host == sorted(t_host)


def test_the_configuration_names_the_backends_the_camera_maps():
    assert set(CAMERA_BACKENDS) == set(BACKENDS)
    assert BACKENDS["v4l2"] == cv2.CAP_V4L2 and BACKENDS["dshow"] == cv2.CAP_DSHOW


def test_a_backend_that_cannot_open_the_source_is_named(film):
    with pytest.raises(CameraError, match="cannot be opened with the v4l2 backend"):
        OpenCvCamera(film, backend="v4l2")
    with pytest.raises(ValueError, match="'v4l' is not an OpenCV capture API; allowed: any, v4l2, gstreamer"):
        OpenCvCamera(film, backend="v4l")


@pytest.mark.parametrize("text, words", [
    ('backend = "v4l"', ["camera.backend", "'v4l'", "'v4l2'", "'avfoundation'"]),
    ('fourcc = "MJPEG"', ["camera.fourcc", "'MJPEG'", "four printable ASCII characters"]),
    ("exposure_ms = 0", ["camera.exposure_ms", "greater than 0", "got 0"]),
    ("fps = 0", ["camera.fps", "greater than 0"]),
    ("gain = nan", ["camera.gain", "finite"]),
    ("width = 0", ["camera.width", "greater than 0"]),
])
def test_a_bad_camera_setting_names_the_field_the_value_and_the_range(tmp_path, text, words):
    path = tmp_path / "rig.toml"
    path.write_text(f"[camera]\n{text}\n")
    with pytest.raises(ConfigError) as error:
        load_rig_config(path)
    for word in words:
        assert word in str(error.value)


class DriverCapture:
    """A capture device of a backend this machine has no camera for: it stores each
    property rounded to whole driver units, as V4L2 and DirectShow drivers do."""

    def __init__(self, backend: str):
        self.backend, self.values = backend, {}

    def isOpened(self):
        return True

    def getBackendName(self):
        return self.backend

    def set(self, prop, value):
        self.values[prop] = float(round(value))
        return True

    def get(self, prop):
        return self.values.get(prop, 0.0)

    def release(self):
        pass


@pytest.mark.parametrize("backend, asked_ms, driver_value, got_ms", [
    ("V4L2", 2.55, 26.0, 2.6),            # steps of 100 us
    ("V4L2", 2.5, 25.0, None),
    ("DSHOW", 20.0, -6.0, 15.625),        # log2 of seconds, whole numbers
    ("MSMF", 31.25, -5.0, None),
])
def test_exposure_is_given_to_the_driver_in_its_unit_and_read_back_in_ms(monkeypatch, caplog, backend, asked_ms,
                                                                          driver_value, got_ms):
    capture = DriverCapture(backend)
    monkeypatch.setattr(cv2, "VideoCapture", lambda source, api: capture)
    caplog.set_level(logging.WARNING, "rig.ports.camera")
    camera = OpenCvCamera(0, exposure_ms=asked_ms)
    assert capture.values[cv2.CAP_PROP_EXPOSURE] == driver_value
    assert camera.settings["exposure_ms"] == pytest.approx(asked_ms if got_ms is None else got_ms)
    warned = warnings_of(caplog)
    if got_ms is None:
        assert warned == {}
    else:
        assert set(warned) == {"exposure_ms"} and f"asked {asked_ms}, got {got_ms}" in warned["exposure_ms"]
        assert "rounded or limited" in warned["exposure_ms"]
    if backend == "V4L2":
        assert camera.settings["auto_exposure"] == 1.0
