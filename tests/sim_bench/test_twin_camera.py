"""The twin camera films live: a renderer slower than real time drops frames into a live
sink rather than falling behind, and keeps every frame when filming to a list."""

import time
from types import SimpleNamespace

import numpy as np

from sim_bench.twin_camera import LIVE_BUFFER_FRAMES, TwinCamera


class SlowRenderer:
    """Takes ``cost_s`` of wall time per frame; its frames are tiny."""

    def __init__(self, fps: float, cost_s: float):
        self.config = SimpleNamespace(fps=fps, exposure=1.0 / fps)
        self.cost_s = cost_s

    def render(self, t, trajectory, occluded=False, index=0):
        time.sleep(self.cost_s)
        return np.full((4, 4, 3), 255 if occluded else 0, np.uint8), None


def camera(cost_s: float, fps: float = 100.0, occlusions=()):
    world = SimpleNamespace(capsule_position=lambda t: np.zeros_like(np.asarray(t, dtype=float)))
    return TwinCamera(SlowRenderer(fps, cost_s), world, lambda t: np.zeros(np.shape(t), bool), occlusions)


def test_a_live_sink_gets_current_frames_when_rendering_is_too_slow():
    cam, delivered = camera(cost_s=0.03), []
    cam.start(lambda frame: delivered.append((frame[1], time.monotonic())))
    time.sleep(1.0)
    cam.stop()
    lags = [arrived - t for t, arrived in delivered]
    assert cam.dropped > 30
    assert np.median(lags) < (LIVE_BUFFER_FRAMES + 2) / 100.0 + 0.03 + 0.02    # a queue would lag 0.7 s by the end
    assert np.median(lags[-10:]) < 0.3
    steps = np.diff([t for t, _ in delivered]) * 100.0
    assert np.allclose(steps, np.round(steps)) and steps.min() > 1 - 1e-6


def test_filming_to_a_list_keeps_every_frame_and_its_timestamp():
    cam = camera(cost_s=0.015)
    cam.start()
    time.sleep(0.3)
    frames = cam.stop()
    steps = np.diff([t for _, t in frames])
    assert cam.dropped == 0 and np.allclose(steps, 0.01)


def test_an_occlusion_hides_the_capsule_in_its_interval_of_every_film():
    cam, seen = camera(cost_s=0.0, occlusions=[(0.1, 0.2)]), []
    cam.start(lambda frame: seen.append(frame))
    time.sleep(0.35)
    cam.stop()
    start = seen[0][1]
    hidden = [t - start for image, t in seen if image[0, 0, 0] == 255]
    assert hidden and 0.1 - 1e-9 <= min(hidden) and max(hidden) <= 0.2 + 1e-9
