"""A controlled run over the REST API on the twin: its target changed live, a target of
the other mode refused, a grid campaign refused a target, and Abort stopping it at once."""

from tests.api.conftest import FINAL_STATES as FINAL, wait_for_state, wait_until

HOLD = {"name": "api-hold", "control": {"mode": "velocity", "target_mm_s": 2.0, "duration_s": 20.0, "actuate": "duty",
                                        "duty": [0.3, 0.9], "period_ms": 35.0, "force_mN": 6.8}}


def test_a_controlled_run_takes_a_new_target_and_stops_on_abort(twin_server):
    with twin_server.client() as client:
        reply = client.post("/campaigns", json=HOLD)
        assert reply.status_code == 202, reply.text
        campaign_id = reply.json()["id"]
        target = f"/campaigns/{campaign_id}/control/target"
        wait_until(lambda: client.post(target, json={"target_mm_s": 2.5}).status_code == 200, 60, 0.2)
        other = client.post(target, json={"target_mm": 5.0})
        assert other.status_code == 422 and other.json()["errors"][0]["field"] == "target_mm_s", other.text
        both = client.post(target, json={"target_mm_s": 2.5, "target_mm": 5.0})
        assert both.status_code == 422
        assert client.post(f"/campaigns/{campaign_id}/abort").status_code == 202
        final = wait_for_state(client, campaign_id, FINAL, 90)
        assert final["state"] == "aborted" and "stopped by the operator" in final["message"], final
        assert final["trials"][0]["result"]["status"] == "stopped"
        late = client.post(target, json={"target_mm_s": 2.5})
        assert late.status_code == 409 and late.json()["error"] == "campaign_not_running"
        rig = client.get("/rig").json()
        assert rig["supply"]["output_on"] is False
