"""Occlusion is reported as lost frames; frame iterators, CSV export and bad input."""

from __future__ import annotations

import csv

import cv2
import numpy as np
import pytest

from sim_bench.camera import CameraConfig, SyntheticCamera, Trajectory
from tracking import TrackingError, track_video
from tracking_films import film, ramp

SMALL = dict(width=640, height=360, px_per_mm=5.0, marker_mm=8.0)


def test_occlusion_reported_as_lost_frames_and_track_resumes(films_dir):
    t, x = ramp(5e-3, 0.0)
    f = film(films_dir, "occluded", CameraConfig(**SMALL), t, x, 0.0, 1.5, occlusions=[(0.5, 0.8)])
    r = track_video(f.path, marker_mm=8.0)
    assert np.array_equal(r.lost, f.occluded)
    assert r.frames_lost == int(f.occluded.sum()) > 10
    (start, end), = r.lost_intervals()
    assert start == pytest.approx(0.5, abs=1 / 60) and end == pytest.approx(0.8, abs=1 / 60)
    assert np.all(np.isnan(r.x_mm[r.lost]))
    after = ~r.lost & (f.truth_t > 0.8)
    truth = f.truth_mm - f.truth_mm[0]
    assert np.max(np.abs(r.x_mm[after] - truth[after])) < 0.03
    assert r.summary()["frames_lost"] == r.frames_lost


def test_frame_iterator_with_given_scale_and_csv(tmp_path):
    cam = SyntheticCamera(CameraConfig(**SMALL))
    t, x = ramp(4e-3, 0.0)
    frames = cam.frames(Trajectory(t, x), duration_s=0.5)
    r = track_video(frames, mm_per_px=0.2, axis_deg=0.0, sync=False)
    assert r.scale_source == "given" and r.mm_per_px == pytest.approx(0.2)
    assert r.fps == pytest.approx(60.0)
    assert r.v_avg_mm_s == pytest.approx(4.0, rel=0.02)
    path = r.to_csv(tmp_path / "track.csv")
    rows = list(csv.DictReader(path.open()))
    assert list(rows[0]) == ["t", "x", "y", "confidence", "sigma_x", "lost"]
    assert len(rows) == r.frames
    assert float(rows[-1]["x"]) == pytest.approx(r.x_mm[-1], abs=1e-4)


def test_given_roi_and_known_length(films_dir):
    t, x = ramp(5e-3, 0.0)
    f = film(films_dir, "roi", CameraConfig(**SMALL), t, x, 0.0, 0.6)
    cx, cy = f.truth_px[0]
    roi = (int(cx - 70), int(cy - 32), 140, 64)
    corners = f.camera.marker_corners_px()[0]
    r = track_video(f.path, roi=roi, known_length=(corners[0], corners[1], 8.0), axis_deg=0.0)
    assert r.mm_per_px == pytest.approx(0.2, rel=0.005)
    assert r.v_avg_mm_s == pytest.approx(5.0, rel=0.02)


def test_unopenable_and_markerless_videos_raise(tmp_path):
    bad = tmp_path / "bad.avi"
    bad.write_bytes(b"not a video at all")
    with pytest.raises(TrackingError, match="cannot be opened|no decodable"):
        track_video(bad)
    with pytest.raises(TrackingError, match="does not exist"):
        track_video(tmp_path / "missing.avi")
    plain = tmp_path / "plain.avi"
    writer = cv2.VideoWriter(str(plain), cv2.VideoWriter_fourcc(*"MJPG"), 30.0, (320, 240))
    rng = np.random.default_rng(0)
    for _ in range(5):
        writer.write(cv2.GaussianBlur((rng.random((240, 320, 3)) * 255).astype(np.uint8), (0, 0), 3))
    writer.release()
    with pytest.raises(TrackingError, match="no DICT_4X4_50 markers"):
        track_video(plain)
    with pytest.raises(TrackingError, match="dictionary='DICT_NOPE'"):
        track_video(plain, dictionary="DICT_NOPE")


def test_isolated_false_position_is_rejected_as_outlier():
    cam = SyntheticCamera(CameraConfig(**SMALL))
    t, x = ramp(3e-3, 0.0)
    trajectory = Trajectory(t, x)
    frames = list(cam.frames(trajectory, duration_s=0.5))
    jumped, _ = cam.render(frames[12][1], Trajectory(t, x + 3e-3))
    frames[12] = (jumped, frames[12][1])
    r = track_video(iter(frames), mm_per_px=0.2, axis_deg=0.0, sync=False)
    assert np.flatnonzero(r.lost).tolist() == [12]
    assert r.v_avg_mm_s == pytest.approx(3.0, rel=0.03)


def test_camera_model_file_is_checked(tmp_path):
    from tracking import load_camera_model

    good = tmp_path / "cam.json"
    good.write_text('{"camera_matrix": [[900, 0, 320], [0, 900, 180], [0, 0, 1]], "dist_coeffs": [-0.05, 0, 0, 0, 0]}')
    k, d = load_camera_model(good)
    assert k.shape == (3, 3) and d.tolist() == [-0.05, 0, 0, 0, 0]
    bad = tmp_path / "bad.json"
    bad.write_text('{"camera_matrix": [[1, 0], [0, 1]], "dist_coeffs": [0, 0, 0, 0]}')
    with pytest.raises(TrackingError, match="camera_matrix shape"):
        load_camera_model(bad)
    with pytest.raises(TrackingError, match="does not exist"):
        load_camera_model(tmp_path / "none.json")


def test_frame_count_checked_against_the_container(films_dir, tmp_path):
    t, x = ramp(5e-3, 0.0)
    f = film(films_dir, "to_truncate", CameraConfig(**SMALL), t, x, 0.0, 1.0)
    data = f.path.read_bytes()
    cut = tmp_path / "truncated.avi"
    cut.write_bytes(data[: len(data) * 2 // 3])
    r = track_video(cut, marker_mm=8.0)
    assert 20 < r.frames < 60
    assert any("container says 60 frames" in w for w in r.warnings)
    assert r.fps == pytest.approx(60.0)


def test_mcap_export_reads_back(tmp_path):
    from mcap.reader import make_reader
    import json

    cam = SyntheticCamera(CameraConfig(**SMALL))
    t, x = ramp(4e-3, 0.0)
    r = track_video(cam.frames(Trajectory(t, x), duration_s=0.3), mm_per_px=0.2, axis_deg=0.0, sync=False)
    path = r.to_mcap(tmp_path / "track.mcap")
    with path.open("rb") as fh:
        messages = [(ch.topic, json.loads(msg.data)) for _, ch, msg in make_reader(fh).iter_messages()]
    assert len(messages) == r.frames and {topic for topic, _ in messages} == {"/tracking/capsule"}
    assert messages[-1][1]["x_mm"] == pytest.approx(r.x_mm[-1])
    assert messages[0][1]["lost"] is False


def test_reading_can_stop_early(films_dir):
    from tracking.video import VideoFile

    t, x = ramp(5e-3, 0.0)
    f = film(films_dir, "early_stop", CameraConfig(**SMALL), t, x, 0.0, 0.5)
    video = VideoFile(f.path)
    frames = iter(video)
    first = [next(frames) for _ in range(3)]
    frames.close()
    assert [round(ts * 60) for _, ts in first] == [0, 1, 2]


def test_sync_onset_between_short_exposures_is_bracketed():
    cfg = CameraConfig(width=640, height=360, fps=30.0, px_per_mm=3.0, marker_mm=12.0, exposure_s=0.004, noise_sigma=2.0)
    cam = SyntheticCamera(cfg)
    trajectory = Trajectory.from_functions(lambda t: 5e-3 * np.clip(t - 0.5, 0, None), lambda t: t >= 0.5123)
    r = track_video(list(cam.frames(trajectory, duration_s=1.2)), marker_mm=12.0, exposure_s=0.004)
    dark_end, lit_start = 0.5 + 0.002, 16 / 30 - 0.002
    assert dark_end < r.sync_time_s < lit_start
    assert r.sync_time_s == pytest.approx((dark_end + lit_start) / 2, abs=1e-4)


@pytest.mark.parametrize("codec", ["MJPG", "MP4V"])
def test_luma_frames_are_the_brightness_of_the_colour_frames(films_dir, codec):
    from tracking.video import VideoFile

    t, x = ramp(5e-3, 0.0)
    f = film(films_dir, f"luma_{codec}", CameraConfig(**SMALL), t, x, 0.0, 0.2, codec=codec)
    video = VideoFile(f.path, luma=True)
    frames = [frame for frame, _ in video]
    colour = [frame for frame, _ in VideoFile(f.path)]
    assert video.luma and video.first_bgr.shape == (360, 640, 3)
    assert len(frames) == len(colour) == video.info.frame_count
    for plane, bgr in zip(frames, colour):
        assert plane.shape == (360, 640) and plane.dtype == np.uint8
        grey = cv2.cvtColor(bgr, cv2.COLOR_BGR2GRAY).astype(np.float64)
        gain, offset = np.polyfit(grey.ravel(), plane.ravel().astype(np.float64), 1)
        assert 0.8 < gain < 1.05 and np.std(plane - (gain * grey + offset)) < 2.0


def test_codec_without_luma_plane_falls_back_to_colour(films_dir):
    from tracking.video import VideoFile

    t, x = ramp(5e-3, 0.0)
    f = film(films_dir, "ffv1", CameraConfig(**SMALL), t, x, 0.0, 0.3, codec="FFV1")
    video = VideoFile(f.path, luma=True)
    frames = [frame for frame, _ in video]
    assert not video.luma and all(frame.shape == (360, 640, 3) for frame in frames)
    r = track_video(f.path, marker_mm=8.0, sync=False)
    assert r.frames == len(frames) and r.frames_lost == 0
    truth = f.truth_px - f.truth_px[0]
    assert np.max(np.abs(r.x_px - r.x_px[0] - truth[:, 0])) < 0.1


def test_sparse_search_while_lost_gives_the_rows_of_a_search_in_every_frame(films_dir, monkeypatch):
    import tracking.pipeline as pipeline

    t, x = ramp(5e-3, 0.0)
    f = film(films_dir, "occluded_twice", CameraConfig(**SMALL), t, x, 0.0, 1.6, occlusions=[(0.3, 0.62), (0.9, 1.23)])
    sparse = track_video(f.path, marker_mm=8.0)
    monkeypatch.setattr(pipeline, "_SPARSE_EVERY", 1)
    dense = track_video(f.path, marker_mm=8.0)
    assert np.array_equal(sparse.lost, f.occluded) and sparse.frames_lost > 30
    assert np.array_equal(sparse.x_mm, dense.x_mm, equal_nan=True)
    assert np.array_equal(sparse.lost, dense.lost)
