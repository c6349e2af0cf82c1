"""The emergency stop over HTTP: never refused from loopback, never queued, recorded; and
``GET /rig`` telling the supply's state as the simulated supply itself has it."""

from __future__ import annotations

import io
import threading
import time

import httpx
import pytest
from mcap.reader import make_reader

from tests.api.conftest import (
    FINAL_STATES,
    LONG_PLAN_TOML,
    TOKEN,
    coil_deenergised,
    twin_devices,
    wait_for_state,
    wait_until,
)


def _start_long_campaign(server) -> str:
    board, supply = twin_devices(server.service)
    with server.client() as client:
        reply = client.post("/campaigns", files={"file": ("long.toml", LONG_PLAN_TOML.encode(), "application/toml")})
        assert reply.status_code == 202, reply.text
    wait_until(lambda: supply.state.output_on and board.output_runs() and board.output_runs()[-1].t_stop_s is None, 60)
    assert not coil_deenergised(board, supply)
    return reply.json()["id"]


def _finish(server, campaign_id: str) -> dict:
    with server.client() as client:
        return wait_for_state(client, campaign_id, FINAL_STATES)


@pytest.mark.parametrize("token", [None, "stale-token-from-yesterday", TOKEN + "x"], ids=["none", "stale", "wrong"])
def test_stop_from_loopback_deenergises_whatever_token_it_carries(twin_server, token):
    board, supply = twin_devices(twin_server.service)
    campaign_id = _start_long_campaign(twin_server)
    with twin_server.client(token=token) as client:
        reply = client.post("/rig/stop")
    assert reply.status_code == 200, reply.text
    assert coil_deenergised(board, supply)
    body = reply.json()
    assert body["state"] == "stopped" and body["stopped"] and body["campaign_id"] == campaign_id
    assert _finish(twin_server, campaign_id)["state"] == "aborted"


def test_wrong_token_is_still_refused_for_everything_else_on_loopback(twin_server):
    with twin_server.client(token="stale") as client:
        assert client.post("/rig/connect").status_code == 403
        assert client.get("/rig").status_code == 403


def test_concurrent_stops_do_not_queue_and_the_first_one_deenergises(twin_server):
    board, supply = twin_devices(twin_server.service)
    campaign_id = _start_long_campaign(twin_server)
    count = 20
    clients = [httpx.Client(base_url=twin_server.url, timeout=10) for _ in range(count)]
    for client in clients:
        assert client.get("/health").status_code == 200
    barrier = threading.Barrier(count)
    replies: list[tuple[float, httpx.Response]] = [None] * count

    def stop(k: int) -> None:
        barrier.wait()
        began = time.monotonic()
        reply = clients[k].post("/rig/stop")
        replies[k] = (time.monotonic() - began, reply)

    threads = [threading.Thread(target=stop, args=(k,)) for k in range(count)]
    for thread in threads:
        thread.start()
    for thread in threads:
        thread.join(10)
    for client in clients:
        client.close()
    deenergised = coil_deenergised(board, supply)
    final = _finish(twin_server, campaign_id)
    assert deenergised
    assert all(reply.status_code == 200 for _, reply in replies), [r.text for _, r in replies]
    bodies = [reply.json() for _, reply in replies]
    assert sum(not body["joined"] for body in bodies) >= 1
    assert all(body["state"] in ("stopped", "stopping") for body in bodies)
    slowest = max(elapsed for elapsed, _ in replies)
    working = max(elapsed for (elapsed, _), body in zip(replies, bodies) if not body["joined"])
    assert slowest <= count / 4 * working + 1.0, (f"the slowest of {count} concurrent stops answered after {slowest:.2f} s, "
                                           f"the one that de-energised after {working:.2f} s: they queued")
    assert final["state"] == "aborted"
    supply_off = [entry.t_s for entry in supply.history() if not entry.output_on]
    assert supply_off, "the simulated supply never switched off"


def test_the_recording_shows_the_power_down_itself(twin_server):
    campaign_id = _start_long_campaign(twin_server)
    with twin_server.client() as client:
        stopped_at = time.time()
        assert client.post("/rig/stop").status_code == 200
        _finish(twin_server, campaign_id)
        recording = client.get(f"/campaigns/{campaign_id}/recording")
    assert recording.status_code == 200
    import json

    power = [json.loads(message.data) for _, channel, message in make_reader(io.BytesIO(recording.content)).iter_messages()
             if channel.topic == "/rig/power"]
    emergency = [p for p in power if "emergency stop" in p["reason"]]
    assert emergency, power
    first = emergency[0]
    assert first["pwm_stopped"] and first["supply_output_off"] and first["failures"] == []
    assert first["trial"] == 0 and 0 <= first["t_s"] <= first["done_t_s"]
    readbacks = [json.loads(message.data) for _, channel, message in make_reader(io.BytesIO(recording.content)).iter_messages()
                 if channel.topic == "/supply/readback"]
    assert readbacks[-1]["output_on"] is False and readbacks[-1]["t_s"] >= first["t_s"]
    assert stopped_at > 0


PAUSE_PLAN = {
    "name": "api-pause-readback",
    "defaults": {"duty": 0.8, "force_mN": 6.8, "cycles": 30, "settle_s": 0.3, "rest_s": 0.2},
    "trials": [{"period_ms": 30.0}, {"period_ms": 35.0}],
}


def _rig_matches_supply(client: httpx.Client, supply) -> dict:
    """The rig's status once its supply reading (polled in the background) shows the output
    off, as the simulated supply is: asserted after up to 10 s."""
    def settled():
        reading = client.get("/rig").json()["supply"]
        return reading["output_on"] is False and reading["age_s"] is not None and reading["age_s"] < 3.0

    try:
        wait_until(settled, 10)
    except AssertionError:
        pass
    rig = client.get("/rig").json()
    reading = rig["supply"]
    assert reading["output_on"] is supply.state.output_on is False, reading
    assert reading["age_s"] is not None and reading["age_s"] < 3.0, reading
    assert reading["voltage_V"] == pytest.approx(0.0, abs=0.05), reading
    return rig


def test_rig_status_after_a_pause_and_after_a_campaign_is_the_supplys_own_state(twin_server):
    board, supply = twin_devices(twin_server.service)
    with twin_server.client() as client:
        reply = client.post("/campaigns", json=PAUSE_PLAN)
        assert reply.status_code == 202, reply.text
        campaign_id = reply.json()["id"]
        wait_until(lambda: supply.state.output_on, 60)
        assert client.post(f"/campaigns/{campaign_id}/pause").status_code == 202
        assert wait_for_state(client, campaign_id, {"paused"} | FINAL_STATES)["state"] == "paused"
        _rig_matches_supply(client, supply)
        assert client.post(f"/campaigns/{campaign_id}/resume").status_code == 202
        assert wait_for_state(client, campaign_id, FINAL_STATES)["state"] == "completed"
        _rig_matches_supply(client, supply)
