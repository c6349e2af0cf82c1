"""A twin campaign's recording as Foxglove and a video player get it: every frame with its
tracked-capsule annotation, the plan, calibration and report summary attached, and each
trial's film exported as a video OpenCV decodes."""

import json
from pathlib import Path

import cv2
import pytest
from mcap.reader import make_reader

from campaign_helpers import capsule_rig, write_plan
from rig.data.recording import read_recording, spans_by_trial
from rig.data.store import RunStore


@pytest.mark.slow
def test_a_twin_campaign_opens_in_foxglove_and_exports_its_films(tmp_path):
    plan = write_plan(tmp_path / "films.toml", "e2e films", [30.0, 45.0], duration_s=1.2)
    out = tmp_path / "data"
    run = capsule_rig("run", plan, "--rig", "sim", "--out", out)
    _, stderr = run.communicate(timeout=170)
    assert run.returncode == 0, stderr
    [campaign] = RunStore(out).campaigns()

    recording = read_recording(campaign.mcap_path, ["/camera/image", "/camera/annotations", "/trial/result", "/trial/spec"])
    images = [m.log_time for m in recording.messages if m.topic == "/camera/image"]
    annotations = {m.log_time: m.data for m in recording.messages if m.topic == "/camera/annotations"}
    assert images and set(images) == set(annotations)
    seen = [a["circles"][0]["position"] for a in annotations.values() if a["circles"]]
    assert len(seen) > 0.9 * len(images)
    assert all(0 <= p["x"] < 640 and 0 <= p["y"] < 360 for p in seen)

    with open(campaign.mcap_path, "rb") as f:
        attached = {a.name: a.data for a in make_reader(f).iter_attachments()}
    assert json.loads(attached["plan.json"])["name"] == "e2e films"
    assert "coil" in json.loads(attached["calibration.json"])
    report = Path(campaign.report_path).parent
    assert json.loads(attached["report/summary.json"]) == json.loads((report / "summary.json").read_text())

    export = capsule_rig("runs", "export", campaign.id, "--out", out, "--video", tmp_path / "films", "--marker")
    stdout, stderr = export.communicate(timeout=120)
    assert export.returncode == 0, stderr
    frames = {r["trial"]: r["frames"] for r in recording.on("/trial/result")}
    spans = spans_by_trial((m.log_time, m.data["trial"]) for m in recording.messages if m.topic == "/trial/spec")
    for trial, count in frames.items():
        filmed = [t for t in images if any(start <= t < (end or t + 1) for start, end in spans[trial])]
        capture = cv2.VideoCapture(str(tmp_path / "films" / f"{campaign.id}_trial{trial:03d}.avi"))
        decoded = 0
        while capture.read()[0]:
            decoded += 1
        assert decoded == count
        mean_rate = (len(filmed) - 1) / ((filmed[-1] - filmed[0]) * 1e-9)     # 30 fps less what the twin dropped
        assert capture.get(cv2.CAP_PROP_FPS) == pytest.approx(mean_rate, rel=0.01) and mean_rate <= 30.0 * 1.05
