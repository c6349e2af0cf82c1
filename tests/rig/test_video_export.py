"""``capsule-rig runs export ID --video DIR``: each trial's film from the recording's JPEGs as
a video file OpenCV decodes, at the recorded frame rate, with the tracked marker if asked."""

import cv2
import numpy as np
import pytest

from rig.data import video
from rig.data.recording import CampaignRecorder
from rig.data.store import RunStore, new_campaign_id
from rig.ports.analysis import TrackedTrial
from tests.rig.test_recording_read import spec

FPS = 25.0
FRAMES = {0: 12, 1: 9}
CENTRE_PX = (40.0, 30.0)
MM_PER_PX = 0.5
MARKER_MM = 10.0


def frame(k: int) -> np.ndarray:
    image = np.full((64, 96, 3), 40, np.uint8)
    image[:, (k * 5) % 96] = 200
    return image


def jpeg(k: int) -> bytes:
    return cv2.imencode(".jpg", frame(k), [cv2.IMWRITE_JPEG_QUALITY, 95])[1].tobytes()


def recorded_campaign(root, lost_frame: int | None = None, markers: bool = True) -> tuple[RunStore, str]:
    """A campaign of two trials filmed at ``FPS``, each frame tracked at ``CENTRE_PX`` (the
    frame ``lost_frame`` of trial 0 lost), recorded on /camera/annotations unless not ``markers``."""
    store = RunStore(root)
    campaign_id = new_campaign_id("films")
    row = store.create_campaign(campaign_id, "films", "sim", {"name": "films"}, len(FRAMES))
    recorder = CampaignRecorder(row.mcap_path, chunk_size=16384)
    epoch_ns = 1_800_000_000 * 10**9

    def wall_ns(t_host: float) -> int:
        return epoch_ns + int(round(t_host * 1e9))

    for trial, n in FRAMES.items():
        start = 10.0 * trial
        recorder.write("/trial/spec", spec(trial), wall_ns(start))
        times = start + 0.1 + np.arange(n) / FPS
        for k, t in enumerate(times):
            recorder.write_image(jpeg(k), wall_ns(t))
        lost = np.zeros(n, bool)
        if trial == 0 and lost_frame is not None:
            lost[lost_frame] = True
        tracked = TrackedTrial(t=times - times[0], x=np.zeros(n), y=np.zeros(n), confidence=np.ones(n),
                               uncertainty=np.full(n, 1e-5), lost=lost, velocity=0.0, velocity_uncertainty=0.0,
                               window=(0.0, 1.0), t0_host=float(times[0]), mm_per_px=MM_PER_PX,
                               x_px=np.full(n, CENTRE_PX[0]), y_px=np.full(n, CENTRE_PX[1]))
        if markers:
            recorder.write_markers(tracked, wall_ns, MARKER_MM)
        recorder.flush()
    recorder.close()
    store.set_state(campaign_id, "completed")
    return store, campaign_id


def decoded(path) -> tuple[list[np.ndarray], float]:
    capture = cv2.VideoCapture(str(path))
    frames = []
    while True:
        ok, image = capture.read()
        if not ok:
            break
        frames.append(image)
    fps = capture.get(cv2.CAP_PROP_FPS)
    capture.release()
    return frames, fps


def ring_pixel(image: np.ndarray) -> np.ndarray:
    """The pixel on the drawn circle straight above its centre."""
    radius = int(round(MARKER_MM / MM_PER_PX / 2))
    return image[int(CENTRE_PX[1]) - radius, int(CENTRE_PX[0])].astype(int)


def test_each_trial_becomes_a_video_with_its_frames_at_the_recorded_rate(tmp_path, cli_in_process):
    store, campaign_id = recorded_campaign(tmp_path / "data")
    run = cli_in_process("runs", "export", campaign_id, "--out", tmp_path / "data", "--video", tmp_path / "films")
    assert run.returncode == 0, run.stderr
    assert "trial,setting" not in run.stdout
    files = sorted((tmp_path / "films").iterdir())
    assert [f.name for f in files] == [f"{campaign_id}_trial000.avi", f"{campaign_id}_trial001.avi"]
    for trial, path in enumerate(files):
        frames, fps = decoded(path)
        assert len(frames) == FRAMES[trial]
        assert fps == pytest.approx(FPS, rel=1e-3)
        assert frames[0].shape == (64, 96, 3)
        assert abs(int(frames[3][32, 15, 1]) - 200) < 30 and abs(int(frames[3][32, 60, 1]) - 40) < 30
        assert abs(ring_pixel(frames[3]) - 40).max() < 30


def test_the_marker_is_drawn_where_the_capsule_was_tracked_and_lost_frames_say_so(tmp_path, cli_in_process):
    store, campaign_id = recorded_campaign(tmp_path / "data", lost_frame=4)
    run = cli_in_process("runs", "export", campaign_id, "--out", tmp_path / "data", "--video", tmp_path / "films",
                         "--marker")
    assert run.returncode == 0, run.stderr
    assert "marker drawn" in run.stdout
    frames, _ = decoded(tmp_path / "films" / f"{campaign_id}_trial000.avi")
    b, g, r = ring_pixel(frames[3])
    assert g > 150 and b < 120 and r < 120
    b, g, r = ring_pixel(frames[4])
    assert g < 120
    assert frames[4][12:28, 8:50, 2].max() > 200


def test_ffv1_keeps_the_recorded_frames_exactly(tmp_path, cli_in_process):
    if not video.writable("ffv1"):
        pytest.skip(f"OpenCV {cv2.__version__} here cannot write FFV1")
    store, campaign_id = recorded_campaign(tmp_path / "data")
    run = cli_in_process("runs", "export", campaign_id, "--out", tmp_path / "data", "--video", tmp_path / "films",
                         "--codec", "ffv1")
    assert run.returncode == 0, run.stderr
    frames, _ = decoded(tmp_path / "films" / f"{campaign_id}_trial001.mkv")
    assert len(frames) == FRAMES[1]
    for k, image in enumerate(frames):
        assert np.array_equal(image, cv2.imdecode(np.frombuffer(jpeg(k), np.uint8), cv2.IMREAD_COLOR))


def test_without_ffv1_in_opencv_the_films_are_mjpg_and_the_note_says_so(tmp_path, cli_in_process, monkeypatch):
    monkeypatch.setattr(video, "writable", lambda codec: False)
    store, campaign_id = recorded_campaign(tmp_path / "data")
    run = cli_in_process("runs", "export", campaign_id, "--out", tmp_path / "data", "--video", tmp_path / "films",
                         "--codec", "ffv1")
    assert run.returncode == 0, run.stderr
    assert "cannot write FFV1" in run.stderr and "MJPG" in run.stderr
    assert sorted(f.suffix for f in (tmp_path / "films").iterdir()) == [".avi", ".avi"]


def test_the_csv_still_goes_to_stdout_beside_the_films_when_asked(tmp_path, cli_in_process):
    store, campaign_id = recorded_campaign(tmp_path / "data")
    run = cli_in_process("runs", "export", campaign_id, "--out", tmp_path / "data", "--video", tmp_path / "films",
                         "--csv")
    assert run.returncode == 0, run.stderr
    assert run.stdout.startswith("trial,") and "wrote" in run.stderr


def test_a_recording_without_tracked_positions_gives_films_without_a_marker_and_says_so(tmp_path, cli_in_process):
    store, campaign_id = recorded_campaign(tmp_path / "data", markers=False)
    run = cli_in_process("runs", "export", campaign_id, "--out", tmp_path / "data", "--video", tmp_path / "films",
                         "--marker")
    assert run.returncode == 0, run.stderr
    assert run.stderr.count("no tracked positions") == 1 and "marker drawn" not in run.stdout
    frames, _ = decoded(tmp_path / "films" / f"{campaign_id}_trial000.avi")
    assert len(frames) == FRAMES[0] and abs(ring_pixel(frames[3]) - 40).max() < 30
