"""The twin camera's own clock (``camera_time``): each frame's time since filming began,
frame index over frame rate, with the gaps of the frames it dropped."""

import time

import numpy as np
import pytest

from tests.sim_bench.test_twin_camera import camera


def test_each_frame_filmed_to_a_list_has_its_index_over_the_frame_rate():
    cam = camera(cost_s=0.0)
    cam.start()
    time.sleep(0.2)
    frames = cam.stop()
    stamps = [cam.camera_time(t) for _, t in frames]
    assert [clock for _, clock in stamps] == ["stream"] * len(frames)
    assert [t for t, _ in stamps] == pytest.approx([k / 100.0 for k in range(len(frames))])
    assert cam.camera_time(frames[1][1] - 0.005) is None


def test_frames_dropped_into_a_live_sink_leave_whole_frame_gaps_in_the_camera_clock():
    cam, delivered = camera(cost_s=0.03), []
    cam.start(lambda frame: delivered.append(frame[1]))
    time.sleep(0.5)
    cam.stop()
    t_camera = np.array([cam.camera_time(t)[0] for t in delivered])
    assert cam.dropped > 0
    steps = np.diff(t_camera) * 100.0
    assert np.allclose(steps, np.round(steps)) and steps.max() > 1.5
    assert np.allclose(t_camera - t_camera[0], np.array(delivered) - delivered[0])
