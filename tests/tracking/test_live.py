"""Tracking frame by frame as they arrive gives what tracking the whole film gives."""

import cv2
import numpy as np
import pytest

from tracking import track_video
from tracking.live import LiveTracker


@pytest.fixture(scope="module")
def frames(degraded_film):
    """The degraded film decoded, with timestamps at its frame rate [s]."""
    capture = cv2.VideoCapture(str(degraded_film.path))
    fps = capture.get(cv2.CAP_PROP_FPS)
    frames = []
    while True:
        ok, image = capture.read()
        if not ok:
            return frames
        frames.append((image, len(frames) / fps))


def test_live_fixes_and_final_result_match_tracking_the_whole_film(frames):
    whole = track_video(iter(frames))
    live = LiveTracker()
    fixes = [live.add(image, t) for image, t in frames]
    final = live.result()
    assert live.frames == len(frames) == whole.frames
    for name in ("t_s", "x_mm", "y_mm", "sigma_x_mm", "confidence", "lost", "x_px", "y_px"):
        np.testing.assert_array_equal(getattr(final, name), getattr(whole, name), err_msg=name)
    assert final.sync_time_s == whole.sync_time_s and final.v_avg_mm_s == whole.v_avg_mm_s
    good = ~whole.lost
    x_live = np.array([f.x_mm for f in fixes])
    assert [f.frame for f in fixes] == list(range(len(frames)))
    np.testing.assert_allclose(x_live[good], whole.x_mm[good], atol=1e-12)
    sigma_live = np.array([f.sigma_x_mm for f in fixes])[good][1:]
    assert np.all(sigma_live > 0) and np.all(sigma_live <= whole.sigma_x_mm[good][1:] + 1e-12)


def test_the_sync_search_keeps_only_its_first_frames(frames):
    live = LiveTracker(sync_frames=40)
    for image, t in frames:
        live.add(image, t)
    assert len(live._leds.samples) == 40
    assert live.result().sync_time_s == pytest.approx(track_video(iter(frames)).sync_time_s, abs=1e-4)


def test_a_tracker_without_frames_says_so():
    with pytest.raises(Exception, match="no frames"):
        LiveTracker().result()


def test_a_track_stored_across_many_blocks_reads_back_whole(frames, monkeypatch):
    import tracking.live as live_module

    whole = track_video(iter(frames))
    monkeypatch.setattr(live_module, "_BLOCK_FRAMES", 7)
    live = LiveTracker()
    for image, t in frames:
        live.add(image, t)
    assert len(live._blocks) == -(-len(frames) // 7)
    final = live.result()
    for name in ("t_s", "x_mm", "sigma_x_mm", "confidence", "lost"):
        np.testing.assert_array_equal(getattr(final, name), getattr(whole, name), err_msg=name)
