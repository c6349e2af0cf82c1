"""A small campaign on the digital twin through the command line, read back from MCAP."""

import base64
import csv
import io
import re
import subprocess
import sys

import cv2
import numpy as np

from campaign_helpers import capsule_rig, write_plan
from rig.data.recording import read_recording
from tests.recording_checks import assert_messages_match_their_schemas
from rig.data.schemas import TOPICS
from rig.data.store import RunStore

FRAME_PRECISION_PX = 0.05


def truth_velocity(truth, trial, window, exposure_s):
    """Twin ground truth v_avg over the window, positions averaged over the camera's exposure."""
    rows = [m for m in truth if m["trial"] == trial]
    t = np.array([m["t_s"] for m in rows])
    x = np.array([m["x_mm"] for m in rows])

    def seen(tc):
        return np.interp(np.linspace(tc - exposure_s / 2, tc + exposure_s / 2, 21), t, x).mean()

    return (seen(window[1]) - seen(window[0])) / (window[1] - window[0])


def test_small_campaign_on_the_twin(tmp_path):
    plan = write_plan(tmp_path / "small.toml", "e2e small", [30.0, 45.0], duration_s=1.2, repeats=2)
    out = tmp_path / "data"
    run = capsule_rig("run", plan, "--rig", "sim", "--data", out)
    stdout, stderr = run.communicate(timeout=170)
    assert run.returncode == 0, stderr
    assert len(re.findall(r"^trial +\d \(\d/4\) .* v = ", stdout, re.M)) == 4
    compiled = stdout.index("preparing: the model's kernels ready in")
    assert stdout.index("preparing: the twin world's integrator ready in") < compiled < stdout.index("trial   0 (1/4)")
    assert "completed" in stdout and "report:" in stdout

    store = RunStore(out)
    [campaign] = store.campaigns()
    assert campaign.state == "completed"
    trials = store.trials(campaign.id)
    assert [t["status"] for t in trials] == ["ok"] * 4

    recording = read_recording(campaign.mcap_path)
    assert recording.complete
    seen = {m.topic for m in recording.messages}
    assert {t for t in TOPICS if not t.startswith("/control/")} <= seen
    assert_messages_match_their_schemas(recording)
    assert recording.schemas["foxglove.CompressedImage"]["title"] == "foxglove.CompressedImage"
    assert {"software", "firmware", "calibration"} <= set(recording.metadata)
    images = recording.on("/camera/image")
    for image in images[:: max(1, len(images) // 10)]:
        frame = cv2.imdecode(np.frombuffer(base64.b64decode(image["data"]), np.uint8), cv2.IMREAD_COLOR)
        assert frame is not None and frame.shape == (360, 640, 3)

    results = recording.on("/trial/result")
    assert [r["trial"] for r in results] == [t["trial"] for t in trials]
    camera = recording.on("/rig/config")[0]["instruments"]["camera"]
    truth = recording.on("/twin/truth")
    for result in results:
        assert abs(result["actual_period_ms"] - result["period_ms"]) < 1e-3
        window = (result["window_start_s"], result["window_end_s"])
        expected = truth_velocity(truth, result["trial"], window, camera["exposure_s"])
        # the tracker's per-trial uncertainty, with its per-frame precision on rendered video
        # (0.05 px, its clean-video acceptance) at the two frames that end the window
        span = window[1] - window[0]
        frame_term = np.sqrt(2) * FRAME_PRECISION_PX / camera["px_per_mm"] / span
        sigma = np.hypot(result["velocity_uncertainty_mm_s"], frame_term)
        assert abs(result["velocity_mm_s"] - expected) <= 3 * sigma, (result, expected)
        assert result["model_velocity_mm_s"] is not None and result["model_impacting"] is not None

    report = campaign.report_path
    folder = tmp_path / "data" / campaign.id / "report"
    assert report == str(folder / "index.html")
    page = (folder / "index.html").read_text()
    assert "velocity.png" in page and "histories.png" in page
    for name in ("velocity.png", "histories.png"):
        assert cv2.imread(str(folder / name)) is not None
    rows = list(csv.DictReader(io.StringIO((folder / "settings.csv").read_text())))
    assert [float(r["period_ms"]) for r in rows] == [30.0, 45.0]

    listing = subprocess.run([sys.executable, "-m", "rig.cli", "runs", "list", "--data", out], capture_output=True, text=True)
    assert campaign.id in listing.stdout and "completed" in listing.stdout
    shown = subprocess.run([sys.executable, "-m", "rig.cli", "runs", "show", campaign.id, "--data", out], capture_output=True, text=True)
    assert shown.returncode == 0 and "30.000" in shown.stdout
    exported = subprocess.run([sys.executable, "-m", "rig.cli", "runs", "export", campaign.id, "--csv", "--data", out],
                              capture_output=True, text=True)
    assert list(csv.DictReader(io.StringIO(exported.stdout)))[0]["status"] == "ok"
    bad = subprocess.run([sys.executable, "-m", "rig.cli", "runs", "show", "../../etc", "--data", out], capture_output=True, text=True)
    assert bad.returncode == 2 and len(bad.stderr.strip().splitlines()) == 1
