"""Campaigns on the digital twin through the REST API, over a real uvicorn server."""

from __future__ import annotations

import io
from concurrent.futures import ThreadPoolExecutor

import cv2
import numpy as np
from mcap.reader import make_reader

from rig.api.frames import MARK_COLOUR

from tests.api.conftest import (
    FINAL_STATES as FINAL,
    LONG_PLAN_TOML,
    EventReader,
    coil_deenergised,
    twin_devices,
    wait_for_state,
    wait_until,
)

SWEEP_PLAN = {
    "name": "api-sweep",
    "defaults": {"duty": 0.8, "force_mN": 6.8, "cycles": 30, "settle_s": 0.3, "repeats": 1, "rest_s": 0.2},
    "grid": {"period_ms": {"start": 25.0, "stop": 35.0, "step": 5.0}},
}


def test_whole_campaign_submit_events_pause_resume_recording_report(twin_server):
    events = EventReader(twin_server.url).start()
    with twin_server.client() as client:
        reply = client.post("/campaigns", json=SWEEP_PLAN)
        assert reply.status_code == 202, reply.text
        accepted = reply.json()
        campaign_id = accepted["id"]
        assert accepted["url"] == f"/campaigns/{campaign_id}" == reply.headers["location"]
        assert accepted["trials"] == 3

        wait_until(lambda: any(e["campaign_id"] == campaign_id for e in events.named("trial_started")), 30)
        assert client.post(f"/campaigns/{campaign_id}/pause").status_code == 202
        paused = wait_for_state(client, campaign_id, {"paused"} | FINAL)
        assert paused["state"] == "paused"
        done_while_paused = paused["progress"]["done"]
        assert 1 <= done_while_paused < 3                  # the running trial finishes first
        assert client.get(f"/campaigns/{campaign_id}").json()["progress"]["done"] == done_while_paused
        assert client.post(f"/campaigns/{campaign_id}/resume").status_code == 202

        final = wait_for_state(client, campaign_id, FINAL)
        assert final["state"] == "completed", final
        wait_until(lambda: len(events.named("trial_finished")) >= 3
                   and (states := [e["state"] for e in events.named("campaign") if e["id"] == campaign_id])
                   and states[-1] == "completed", 10)
        assert final["progress"] == {"done": 3, "total": 3, "current_trial": None}
        assert [t["status"] for t in final["trials"]] == ["ok", "ok", "ok"]
        assert final["sweep"]["parameter"] == "period_ms"
        assert (final["sweep"]["start"], final["sweep"]["stop"]) == (25.0, 35.0)
        for trial in final["trials"]:
            assert trial["result"]["velocity_mm_s"] is not None
            assert trial["result"]["model_velocity_mm_s"] is not None

        one = client.get(f"/campaigns/{campaign_id}/trials/1").json()
        assert one["trial"] == 1 and one["status"] == "ok" and one["spec"]["cycles"] == 30
        missing = client.get(f"/campaigns/{campaign_id}/trials/3")
        assert missing.status_code == 404 and missing.json()["error"] == "not_found"

        listed = client.get("/campaigns").json()
        assert campaign_id in [c["id"] for c in listed]

        recording = client.get(f"/campaigns/{campaign_id}/recording")
        assert recording.status_code == 200
        reader = make_reader(io.BytesIO(recording.content))
        topics = {channel.topic for _, channel, _ in reader.iter_messages()}
        for topic in ("/rig/config", "/trial/spec", "/pwm/event", "/supply/readback", "/camera/image", "/tracking/capsule", "/trial/result", "/log"):
            assert topic in topics

        report = client.get(f"/campaigns/{campaign_id}/report")
        assert report.status_code == 307
        page = client.get(report.headers["location"])
        assert page.status_code == 200 and "html" in page.headers["content-type"]

        frame = client.get("/rig/frame.jpg")
        assert frame.status_code == 200 and frame.content[:2] == b"\xff\xd8"
        image = cv2.imdecode(np.frombuffer(frame.content, np.uint8), cv2.IMREAD_COLOR)
        position = events.named("position")[-1]
        ring = image[int(round(position["y_px"])), int(round(position["x_px"])) + 16].astype(int)
        assert np.abs(ring - np.array(MARK_COLOUR)).max() < 80, ring

    events.stop()
    assert events.content_type.startswith("text/event-stream")
    started = [e for e in events.named("trial_started") if e["campaign_id"] == campaign_id]
    finished = [e for e in events.named("trial_finished") if e["campaign_id"] == campaign_id]
    assert [e["trial"] for e in started] == [0, 1, 2]
    assert [e["trial"] for e in finished] == [0, 1, 2]
    assert {"done": 3, "total": 3} == {k: events.named("progress")[-1][k] for k in ("done", "total")}
    states = [e["state"] for e in events.named("campaign") if e["id"] == campaign_id]
    assert "paused" in states and states[-1] == "completed"
    assert any(e["campaign_id"] == campaign_id for e in events.named("position"))
    assert events.named("supply")
    mine = [(name, data) for name, data in events.events if data.get("campaign_id") == campaign_id]
    for trial, result in enumerate(final["trials"]):
        ended = next(k for k, (name, data) in enumerate(mine) if name == "trial_finished" and data["trial"] == trial)
        live = [data for name, data in mine[:ended] if name == "position" and data["trial"] == trial and data.get("live")]
        seconds = result["spec"]["cycles"] * result["spec"]["period_ms"] * 1e-3
        assert len(live) >= 10 * seconds, (trial, len(live), seconds)
        assert all(data["velocity_mm_s"] is not None for data in live[len(live) // 2:])


def test_second_campaign_is_409_and_emergency_stop_mid_trial_deenergises(twin_server):
    board, supply = twin_devices(twin_server.service)
    with twin_server.client() as client:
        reply = client.post("/campaigns", files={"file": ("long.toml", LONG_PLAN_TOML.encode(), "application/toml")})
        assert reply.status_code == 202, reply.text
        campaign_id = reply.json()["id"]

        second = client.post("/campaigns", json=SWEEP_PLAN)
        assert second.status_code == 409
        assert second.json()["running_campaign_id"] == campaign_id
        assert second.json()["running_campaign_url"] == f"/campaigns/{campaign_id}"

        wait_until(lambda: supply.state.output_on and board.output_runs() and board.output_runs()[-1].t_stop_s is None, 30)
        assert not coil_deenergised(board, supply)
        stop = client.post("/rig/stop")
        assert coil_deenergised(board, supply)
        assert stop.status_code == 200
        body = stop.json()
        assert body["pwm_stopped"] and body["supply_output_off"] and body["campaign_id"] == campaign_id

        with ThreadPoolExecutor(3) as pool:
            again = list(pool.map(lambda _: client.post("/rig/stop"), range(3)))
        assert all(r.status_code == 200 and r.json()["pwm_stopped"] and r.json()["supply_output_off"] for r in again)
        assert coil_deenergised(board, supply)

        final = wait_for_state(client, campaign_id, FINAL)
        assert final["state"] == "aborted"
        assert final["trials"][0]["status"] == "aborted"
        rig = client.get("/rig").json()
        assert rig["last_stop"]["campaign_id"] == campaign_id
        assert rig["supply"]["output_on"] is False
        assert coil_deenergised(board, supply)


def test_state_changes_need_the_token(twin_server):
    with twin_server.client(token=None) as anonymous, twin_server.client(token="not-the-token") as wrong:
        for method, path in (("post", "/rig/connect"), ("post", "/rig/disconnect"), ("post", "/campaigns"),
                             ("post", "/campaigns/20260101T000000Z-x-abcdef/abort")):
            refused = getattr(anonymous, method)(path, json=SWEEP_PLAN) if path == "/campaigns" else getattr(anonymous, method)(path)
            assert refused.status_code == 401, path
            assert refused.headers["www-authenticate"] == "Bearer"
            assert refused.json()["error"] == "unauthorized"
            forbidden = getattr(wrong, method)(path)
            assert forbidden.status_code == 403, path
            assert forbidden.json()["error"] == "forbidden"
        assert anonymous.get("/rig").status_code == 200
        assert anonymous.get("/campaigns").status_code == 200


def test_ids_and_file_names_cannot_leave_the_data_folder(twin_server):
    secret = twin_server.service.data_dir.parent / "secret.txt"
    secret.write_text("must not be served")
    with twin_server.client() as client:
        for path in (
            "/campaigns/..%2F..%2Fsecret.txt",
            "/campaigns/%2e%2e/recording",
            "/campaigns/..%2Fsecret.txt/recording",
            "/campaigns/20260101T000000Z-x-abcdef%2F..%2F..%2Fsecret.txt/report",
            "/campaigns/20260101T000000Z-x-abcdef/report/..%2F..%2Fsecret.txt",
            "/campaigns/20260101T000000Z-x-abcdef/report/%2e%2e",
            "/static/..%2F..%2F..%2Fsecret.txt",
        ):
            reply = client.get(path)
            assert reply.status_code in (404, 422), (path, reply.status_code)
            assert "must not be served" not in reply.text
            assert reply.headers["content-type"].startswith("application/json"), path
        unknown = client.get("/campaigns/20260101T000000Z-x-abcdef")
        assert unknown.status_code == 404 and unknown.json()["error"] == "not_found"
        bad = client.get("/campaigns/not-an-id")
        assert bad.status_code == 422 and bad.json()["errors"][0]["field"] == "campaign_id"
        with client.stream("GET", "/rig/frame.jpg") as frame:
            assert frame.status_code in (200, 204)


def test_plan_errors_are_422_with_field_value_and_range(twin_server):
    with twin_server.client() as client:
        bad = client.post("/campaigns", json={**SWEEP_PLAN, "defaults": {**SWEEP_PLAN["defaults"], "duty": 1.5}})
        assert bad.status_code == 422
        error = bad.json()["errors"][0]
        assert error["field"] == "defaults.duty" and error["value"] == 1.5 and error["allowed"] == "> 0 and < 1"
        unsafe_plan = {**SWEEP_PLAN, "defaults": {**SWEEP_PLAN["defaults"], "cycles": 200}, "grid": {"period_ms": [5.0, 30.0]}}
        unsafe = client.post("/campaigns", json=unsafe_plan)
        assert unsafe.status_code == 422
        offending = [e for e in unsafe.json()["errors"] if e["field"].endswith("period_ms")]
        assert offending and offending[0]["value"] == 5.0 and "ms" in offending[0]["allowed"]
        garbage = client.post("/campaigns", files={"file": ("plan.toml", b"name = [unclosed", "application/toml")})
        assert garbage.status_code == 422 and garbage.json()["errors"][0]["field"] == "file"
        wrong_type = client.post("/campaigns", content=b"name=x", headers={"content-type": "text/plain"})
        assert wrong_type.status_code == 415


def test_browser_tricks_are_refused(twin_server):
    with twin_server.client() as client:
        foreign = client.get("/rig", headers={"Host": "rebound.example"})
        assert foreign.status_code == 400 and foreign.json()["error"] == "invalid_host"
        cross = client.post("/rig/stop", headers={"Origin": "http://attacker.example"})
        assert cross.status_code == 403 and cross.json()["error"] == "cross_origin"
        same = client.post("/rig/stop", headers={"Origin": twin_server.url})
        assert same.status_code == 200
        assert client.get("/rig", headers={"Host": f"localhost:{twin_server.port}"}).status_code == 200
