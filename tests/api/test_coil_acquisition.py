"""The coil calibration acquisition over the operator API: a real uvicorn server, the simulated
balance and KA3005P on ptys; the test is the operator's hands, moving the simulated coil and
swapping its leads at each prompt before confirming it over HTTP."""

from __future__ import annotations

import math
import re

import pytest

from calibration import CalibrationFile
from rig.acquire.coil import HEADER, CoilPlan, coil_steps, steps_done
from rig.acquire.data_log import DataLog
from rig.api.service import RigService
from sim_bench.coil import CoilDrive
from sim_bench.devices.balance import SimulatedBalance
from sim_bench.devices.coil_on_balance import TWIN_AXIAL_OFFSET, CoilOnBalance, SimulatedCoilCalibrationBench
from tests.api.conftest import (FINAL_STATES, LONG_PLAN_TOML, EventReader, coil_deenergised, serve, twin_devices,
                                wait_for_state, wait_until)
from tests.calibration.test_acquire import TWIN_MOMENT, data_rows, output_on_spans

POSITIONS_MM = [2.0, 11.0, 20.0, 29.0]
FINAL = ("completed", "cancelled", "failed")


@pytest.fixture
def bench():
    with SimulatedCoilCalibrationBench(settling_s=0.01, seed=5) as simulated:
        yield simulated


@pytest.fixture
def server(data_dir):
    """A server over a rig that is not connected: the acquisition opens its own supply."""
    service = RigService("sim", data_dir)
    live = serve(service)
    live.service = service
    yield live
    live.stop()


def plan_body(balance_path: str, supply_path: str | None, **changes) -> dict:
    body = {"positions_mm": POSITIONS_MM, "currents_A": [0.5], "balance_url": balance_path, **changes}
    if supply_path is not None:
        body["supply_url"] = supply_path
    return body


def status(client, ident: str) -> dict:
    reply = client.get(f"/acquisitions/{ident}")
    assert reply.status_code == 200, reply.text
    return reply.json()


def hands(setup, prompt: str) -> None:
    """Do what the prompt asks on the simulated set-up."""
    if match := re.search(r"move the coil to ([-\d.]+) mm", prompt):
        setup.position_m = float(match[1]) * 1e-3
    if "swapped (-)" in prompt:
        setup.leads_swapped = True
    elif "as wired (+)" in prompt:
        setup.leads_swapped = False


def operate(client, setup, ident: str, until=lambda body: body["state"] not in ("running", "waiting"),
            prompts: list | None = None) -> dict:
    """Answer each prompt of acquisition ``ident`` until ``until(status)``; that status."""

    def step():
        body = status(client, ident)
        if until(body):
            return body
        if body["prompt"] is not None:
            hands(setup, body["prompt"]["message"])
            if prompts is not None:
                prompts.append(body["prompt"]["message"])
            reply = client.post(f"/acquisitions/{ident}/confirm", json={"prompt": body["prompt"]["id"]})
            assert reply.status_code == 200, reply.text
        return None

    return wait_until(step, 120, 0.02)


def test_coil_acquisition_from_the_console_recovers_the_twins_moment(server, bench):
    events = EventReader(server.url).start()
    with server.client() as client:
        reply = client.post("/acquisitions/coil", params={"magnet_position_mm": 32},
                            json=plan_body(bench.balance_path, bench.supply_path))
        assert reply.status_code == 202, reply.text
        started = reply.json()
        ident = started["id"]
        plan_steps = coil_steps(CoilPlan(tuple(p * 1e-3 for p in POSITIONS_MM), (0.5,)))
        assert started["progress"]["readings_total"] == len(plan_steps) and started["progress"]["positions_total"] == 4

        first = wait_until(lambda: (body := status(client, ident))["prompt"] and body)
        assert first["state"] == "waiting" and first["prompt"]["message"].startswith("move the coil to 2 mm")
        bench.balance.tare_kg += 1e-3                       # a 1 g weight on the pan while the prompt waits
        wait_until(lambda: any(abs(e["reading_g"] - 26.31) < 0.01 for e in events.named("balance")
                               if e.get("acquisition_id") == ident))
        bench.balance.tare_kg -= 1e-3

        prompts = []
        done = operate(client, bench.setup, ident, prompts=prompts)
        final = wait_for_state_of(client, ident)
    wait_until(lambda: (states := [e["state"] for e in events.named("acquisition") if e["id"] == ident])
               and states[-1] in FINAL, 10)
    events.stop()

    assert done["state"] in ("fitting", "completed") and final["state"] == "completed", final["error"]
    assert sum("set the coil leads" in p for p in prompts) == 4          # one lead swap per position
    result = final["fit"]["result"]
    assert result["name"] == "coil_moment"
    assert abs(result["value"] - TWIN_MOMENT) <= 3 * result["uncertainty"], result
    offset = result["estimates"]["coil_axial_offset"]
    assert abs(offset["value"] - TWIN_AXIAL_OFFSET) <= 3 * offset["uncertainty"], offset
    saved = CalibrationFile.load(final["fit"]["saved_to"])
    assert saved.values["coil_moment"].value == pytest.approx(result["value"])

    rows = data_rows(server.service.acquisitions.get(ident).path)
    assert len(rows) == len(plan_steps) == final["progress"]["rows_written"] and final["progress"]["step"] is None
    assert len(output_on_spans(bench.supply)) == 8 and not bench.supply.state.output_on

    shown = [e["reading_g"] for e in events.named("balance") if e.get("stable")]
    recorded = [float(row.split(",")[2]) for row in rows]
    assert all(any(math.isclose(mass, g, abs_tol=1e-6) for g in shown) for mass in recorded)
    written = [e["progress"]["rows_written"] for e in events.named("acquisition") if e["id"] == ident]
    assert written == sorted(written) and written[-1] == len(plan_steps)
    assert events.named("acquisition")[-1]["state"] == "completed"

    with server.client() as client:
        plot = client.get(final["plot_url"])
        assert plot.status_code == 200 and plot.headers["content-type"] == "image/png" and plot.content[:4] == b"\x89PNG"
        data = client.get(final["data_url"])
        assert data.status_code == 200 and data.text.splitlines()[-1] == rows[-1]
        in_force = client.get("/calibration").json()
        assert in_force["calibration"]["values"]["coil_moment"]["value"] == pytest.approx(result["value"])
        assert client.get("/acquisitions").json()[0]["id"] == ident


def wait_for_state_of(client, ident: str) -> dict:
    return wait_until(lambda: (body := status(client, ident))["state"] in FINAL and body, 120, 0.05)


def test_cancel_during_a_loaded_reading_switches_the_supply_off_and_keeps_the_rows(server, bench):
    with server.client() as client:
        reply = client.post("/acquisitions/coil", json=plan_body(bench.balance_path, bench.supply_path))
        assert reply.status_code == 202, reply.text
        ident = reply.json()["id"]
        operate(client, bench.setup, ident, until=lambda body: body["progress"]["rows_written"] == 1)
        bench.balance.faults.never_settle = True               # the loaded reading now waits, energised
        wait_until(lambda: bench.supply.state.output_on, 30, 0.005)

        cancelled = client.post(f"/acquisitions/{ident}/cancel")
        assert cancelled.status_code == 200, cancelled.text
        assert not bench.supply.state.output_on
        assert cancelled.json()["state"] in ("cancelling", "cancelled")
        final = wait_for_state_of(client, ident)
        again = client.post(f"/acquisitions/{ident}/cancel")

    assert final["state"] == "cancelled"
    assert "cancelled by the operator" in final["error"] and "supply output off" in final["error"]
    path = server.service.acquisitions.get(ident).path
    assert f"--resume {path}" in final["error"]
    assert len(data_rows(path)) == final["progress"]["rows_written"] == 1
    with DataLog.resume(path, HEADER) as log:
        assert steps_done(log) == 1 and CoilPlan.from_json(log.plan).positions_m[0] == pytest.approx(2e-3)
    output_on_spans(bench.supply)
    assert again.status_code == 409 and again.json()["error"] == "acquisition_not_running"


def test_cancel_at_a_prompt_and_a_stale_confirmation(server, bench):
    with server.client() as client:
        ident = client.post("/acquisitions/coil", json=plan_body(bench.balance_path, bench.supply_path)).json()["id"]
        waiting = wait_until(lambda: (body := status(client, ident))["prompt"] and body)
        prompt = waiting["prompt"]["id"]
        assert client.post(f"/acquisitions/{ident}/confirm", json={"prompt": prompt + 1}).status_code == 409
        assert client.post(f"/acquisitions/{ident}/cancel").status_code == 200
        final = wait_for_state_of(client, ident)
        stale = client.post(f"/acquisitions/{ident}/confirm", json={"prompt": prompt})
    assert final["state"] == "cancelled" and "at: move the coil to 2 mm" in final["error"]
    assert final["progress"]["rows_written"] == 0 and final["prompt"] is None
    assert stale.status_code == 409 and stale.json()["error"] == "no_such_prompt"
    assert bench.supply.history() and not any(s.output_on for s in bench.supply.history())


def test_one_acquisition_or_campaign_drives_the_rigs_supply_and_the_stop_ends_it(twin_server):
    board, twin_supply = twin_devices(twin_server.service)
    setup = CoilOnBalance(CoilDrive(axial_offset=TWIN_AXIAL_OFFSET), twin_supply)
    with SimulatedBalance(setup.pan_force_N, settling_s=0.01, seed=2) as balance, twin_server.client() as client:
        reply = client.post("/acquisitions/coil", json=plan_body(balance.path, None))
        assert reply.status_code == 202, reply.text
        ident = reply.json()["id"]
        assert reply.json()["supply"].startswith("the rig's supply")

        campaign = client.post("/campaigns", files={"file": ("long.toml", LONG_PLAN_TOML.encode(), "application/toml")})
        assert campaign.status_code == 409 and campaign.json()["error"] == "acquisition_running", campaign.text
        assert ident in campaign.json()["message"]
        assert client.post("/rig/disconnect").status_code == 409
        second = client.post("/acquisitions/coil", json=plan_body(balance.path, None))
        assert second.status_code == 409 and second.json()["error"] == "acquisition_running"

        operate(client, setup, ident, until=lambda body: body["progress"]["rows_written"] == 1)
        balance.faults.never_settle = True
        wait_until(lambda: twin_supply.state.output_on, 30, 0.005)
        stop = client.post("/rig/stop")
        assert stop.status_code == 200 and stop.json()["stopped"], stop.text
        assert coil_deenergised(board, twin_supply)
        final = wait_for_state_of(client, ident)
        assert final["state"] == "cancelled" and "emergency stop" in final["error"]

        submitted = client.post("/campaigns", files={"file": ("long.toml", LONG_PLAN_TOML.encode(), "application/toml")})
        assert submitted.status_code == 202, submitted.text
        campaign_id = submitted.json()["id"]
        wait_for_state(client, campaign_id, {"running"} | FINAL_STATES)
        busy = client.post("/acquisitions/coil", json=plan_body(balance.path, None))
        assert client.post("/rig/stop").status_code == 200
        assert wait_for_state(client, campaign_id, FINAL_STATES)["state"] == "aborted"
    assert busy.status_code == 409 and busy.json()["error"] == "campaign_running", busy.text


def test_bad_requests_name_the_field_value_and_range_and_leave_nothing_open(server, bench):
    with server.client() as client:
        current = client.post("/acquisitions/coil", json=plan_body(bench.balance_path, bench.supply_path, currents_A=[0.5, 6]))
        repeats = client.post("/acquisitions/coil", json=plan_body(bench.balance_path, bench.supply_path, repeats=0))
        magnet = client.post("/acquisitions/coil", params={"magnet_position_mm": 5000},
                             json=plan_body(bench.balance_path, bench.supply_path))
        radii = client.post("/acquisitions/coil", params={"inner_radius_mm": 30, "outer_radius_mm": 20},
                            json=plan_body(bench.balance_path, bench.supply_path))
        empty = client.post("/acquisitions/coil", json=plan_body(bench.balance_path, bench.supply_path, positions_mm=[]))
        no_supply = client.post("/acquisitions/coil", json=plan_body(bench.balance_path, None))
        no_balance = client.post("/acquisitions/coil", json=plan_body("/dev/no-such-balance", bench.supply_path))
        unknown = client.get("/acquisitions/coil-20200101T000000Z")
        listed = client.get("/acquisitions").json()
    with server.client(token=None) as anonymous:
        unauthorised = anonymous.post("/acquisitions/coil", json=plan_body(bench.balance_path, bench.supply_path))

    def error(reply, status_code=422):
        assert reply.status_code == status_code, reply.text
        return reply.json()["errors"][0]

    assert error(current) | {"message": ""} == {"field": "currents_A", "value": 6, "allowed": "0 < I <= 5 A",
                                                "message": "", "location": "body"}
    assert (error(repeats)["field"], error(repeats)["value"], error(repeats)["allowed"]) == ("repeats", 0, ">= 1 and <= 100")
    assert (error(magnet)["field"], error(magnet)["allowed"]) == ("magnet_position_mm", ">= -1000 and <= 1000")
    assert error(radii)["field"] == "inner_radius_mm" and error(radii)["value"] == 30
    assert error(empty)["field"] == "positions_mm" and error(empty)["allowed"] == "at least 1 item"
    assert no_supply.status_code == 409 and no_supply.json()["error"] == "rig_not_connected"
    assert no_balance.status_code == 503 and "balance_url /dev/no-such-balance" in no_balance.json()["message"]
    assert unknown.status_code == 404 and listed == [] and unauthorised.status_code == 401
    assert not (server.service.acquisitions.folder.exists() and any(server.service.acquisitions.folder.iterdir()))
    assert not any(s.output_on for s in bench.supply.history())
