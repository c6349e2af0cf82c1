"""The synthetic camera: geometry of what it draws, its sync LED, and real video files."""

from __future__ import annotations

import csv

import cv2
import numpy as np
import pytest
from pydantic import ValidationError

from sim_bench.camera import CODECS, CameraConfig, SyntheticCamera, Trajectory, write_video

SMALL = dict(width=480, height=270, px_per_mm=3.75, marker_mm=8.0)


def _capsule_center(frame: np.ndarray) -> np.ndarray:
    hsv = cv2.cvtColor(frame, cv2.COLOR_BGR2HSV)
    pale = ((hsv[..., 1] < 70) & (hsv[..., 2] > 90)).astype(np.uint8)
    n, labels, stats, centroids = cv2.connectedComponentsWithStats(pale)
    big = 1 + int(np.argmax(stats[1:, cv2.CC_STAT_AREA]))
    return centroids[big], stats[big]


def test_capsule_drawn_at_real_size_and_position():
    cam = SyntheticCamera(CameraConfig(**SMALL, exposure_s=0.0))
    frame, truth = cam.render(0.0, Trajectory([0.0, 1.0], [2e-3, 2e-3]))
    moved, moved_truth = cam.render(0.0, Trajectory([0.0, 1.0], [6e-3, 6e-3]))
    assert frame.shape == (270, 480, 3) and frame.dtype == np.uint8
    center, stats = _capsule_center(frame)
    assert (truth.x_px, truth.y_px) == pytest.approx((239.5 + 2.0 * 3.75, 134.5))
    assert center == pytest.approx((truth.x_px, truth.y_px), abs=3.0)
    assert _capsule_center(moved)[0] - center == pytest.approx((4.0 * 3.75, 0.0), abs=0.2)
    assert stats[cv2.CC_STAT_WIDTH] == pytest.approx(26 * 3.75, abs=3)
    assert stats[cv2.CC_STAT_HEIGHT] == pytest.approx(11 * 3.75, abs=3)


def test_led_lit_fraction_follows_sync_over_the_exposure():
    cam = SyntheticCamera(CameraConfig(**SMALL, fps=50.0))
    trajectory = Trajectory.from_functions(lambda t: 0 * t, lambda t: t >= 0.1)
    truths = [truth for _, truth in cam.frames_with_truth(trajectory, duration_s=0.2)]
    fractions = [r.sync_fraction for r in truths]
    assert fractions[:4] == [0.0] * 4
    assert fractions[5] == pytest.approx(0.5, abs=0.02)
    assert fractions[6:] == [1.0] * (len(fractions) - 6)
    frames = [f for f, _ in cam.frames(trajectory, duration_s=0.2)]
    cx, cy = np.round(cam.scene.led_center).astype(int)
    assert frames[8][cy, cx].mean() > frames[0][cy, cx].mean() + 100


def test_markers_decode_at_the_drawn_corners():
    cam = SyntheticCamera(CameraConfig(**SMALL))
    frame, _ = cam.render(0.0, Trajectory([0.0, 1.0], [0.0, 0.0]))
    detector = cv2.aruco.ArucoDetector(cv2.aruco.getPredefinedDictionary(cv2.aruco.DICT_4X4_50))
    corners, ids, _ = detector.detectMarkers(cv2.cvtColor(frame, cv2.COLOR_BGR2GRAY))
    assert sorted(ids.ravel().tolist()) == [0, 1, 2, 3]
    truth = cam.marker_corners_px()
    for c, i in zip(corners, ids.ravel()):
        assert np.max(np.abs(c.reshape(4, 2) - truth[int(i)])) < 1.5


def test_motion_blur_flicker_noise_and_jpeg_change_the_picture():
    trajectory = Trajectory([0.0, 1.0], [0.0, 50e-3])
    sharp, _ = SyntheticCamera(CameraConfig(**SMALL, exposure_s=0.0)).render(0.5, trajectory)
    blurred, _ = SyntheticCamera(CameraConfig(**SMALL, exposure_s=0.02)).render(0.5, trajectory)
    row = int(SyntheticCamera(CameraConfig(**SMALL)).image_position_px([25e-3])[0, 1])
    edge = lambda img: np.abs(np.diff(img[row, :, 1].astype(float))).max()
    assert edge(blurred) < 0.6 * edge(sharp)
    noisy, _ = SyntheticCamera(CameraConfig(**SMALL, exposure_s=0.0, noise_sigma=5.0)).render(0.5, trajectory)
    assert np.std(noisy.astype(float) - sharp) == pytest.approx(5.0, rel=0.2)
    flick = SyntheticCamera(CameraConfig(**SMALL, flicker_amplitude=0.2, flicker_hz=100.0, exposure_s=0.001))
    a, _ = flick.render(0.0025, trajectory)
    b, _ = flick.render(0.0075, trajectory)
    assert a.mean() > 1.2 * b.mean()
    jpeg, _ = SyntheticCamera(CameraConfig(**SMALL, exposure_s=0.0, jpeg_quality=30)).render(0.5, trajectory)
    assert 0 < np.abs(jpeg.astype(float) - sharp).mean() < 10


def test_tilt_and_distortion_move_points_as_the_optics_say():
    cam = SyntheticCamera(CameraConfig(**SMALL, tilt_deg=8.0, distortion=(-0.08, 0.01), exposure_s=0.0))
    flat = SyntheticCamera(CameraConfig(**SMALL, exposure_s=0.0))
    bent, straight = cam.marker_corners_px(), flat.marker_corners_px()
    assert min(np.abs(bent[i] - straight[i]).max() for i in bent) > 1.0
    p = cam.image_position_px([10e-3])[0]
    frame, truth = cam.render(0.0, Trajectory([0.0, 1.0], [10e-3, 10e-3]))
    center, _ = _capsule_center(frame)
    assert center == pytest.approx(p, abs=2.0)


@pytest.mark.parametrize("codec", ["MJPG", "MP4V"])
def test_write_video_and_truth_csv(tmp_path, codec):
    cam = SyntheticCamera(CameraConfig(**SMALL, fps=30.0))
    t = np.linspace(0.0, 1.0, 11)
    written = write_video(cam, Trajectory(t, 3e-3 * t, sync=t >= 0.2), tmp_path / f"film{CODECS[codec]}",
                          duration_s=0.5, codec=codec, occlusions=[(0.31, 0.39)])
    cap = cv2.VideoCapture(str(written.path))
    assert cap.get(cv2.CAP_PROP_FPS) == pytest.approx(30.0)
    n = 0
    while cap.read()[0]:
        n += 1
    assert n == written.frames == 15
    rows = list(csv.DictReader(written.truth_csv.open()))
    assert list(rows[0]) == ["frame", "t_s", "xc_mm", "x_px", "y_px", "sync_fraction", "occluded"]
    assert float(rows[-1]["t_s"]) == pytest.approx(14 / 30)
    assert float(rows[-1]["xc_mm"]) == pytest.approx(3.0 * 14 / 30, rel=1e-6)
    assert [int(r["occluded"]) for r in rows].count(1) == 2


def test_bad_settings_are_refused(tmp_path):
    with pytest.raises(ValidationError, match="noise_sigma"):
        CameraConfig(noise_sigma=-1)
    with pytest.raises(ValueError, match="codec='H265'"):
        write_video(SyntheticCamera(CameraConfig(**SMALL)), Trajectory([0, 1], [0, 0]), tmp_path / "x.avi", codec="H265")
    with pytest.raises(ValueError, match="strictly increasing"):
        Trajectory([0.0, 0.0], [0.0, 1.0])
    with pytest.raises(ValueError, match="marker_dictionary"):
        SyntheticCamera(CameraConfig(**SMALL, marker_dictionary="DICT_NOPE"))
    with pytest.raises(ValueError, match="duration_s"):
        next(SyntheticCamera(CameraConfig(**SMALL)).frames(Trajectory.from_functions(lambda t: 0 * t)))
