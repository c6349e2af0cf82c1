"""GET /campaigns/{id}/comparison over a real uvicorn server: the comparison compare_campaign gives."""

from __future__ import annotations

import pytest

from rig.data.agreement import Agreement, SettingAgreement
from rig.data.campaign_comparison import compare_campaign

from tests.api.conftest import FINAL_STATES, wait_for_state

PLAN = {
    "name": "api-comparison",
    "defaults": {"duty": 0.8, "force_mN": 6.8, "cycles": 25, "settle_s": 0.3, "repeats": 2, "rest_s": 0.1},
    "grid": {"period_ms": [30.0, 40.0]},
}
DRAWS = 30


@pytest.fixture(scope="module")
def compared(twin_server):
    """A finished two-setting campaign and its comparison as the API gives it."""
    with twin_server.client() as client:
        reply = client.post("/campaigns", json=PLAN)
        assert reply.status_code == 202, reply.text
        campaign_id = reply.json()["id"]
        assert wait_for_state(client, campaign_id, FINAL_STATES, 180)["state"] == "completed"
        reply = client.get(f"/campaigns/{campaign_id}/comparison", params={"draws": DRAWS})
        assert reply.status_code == 200, reply.text
    return campaign_id, reply.json()


def test_the_comparison_has_the_documented_shape(compared):
    _, body = compared
    assert set(body) == set(Agreement.__dataclass_fields__) - {"settings"} | {"settings"}
    assert body["dof"] == len(body["settings"]) == 2
    assert isinstance(body["agree"], bool) and "|z|" in body["criterion"] and f"{DRAWS} draws" in body["band"]
    for setting in body["settings"]:
        assert set(setting) == set(SettingAgreement.__dataclass_fields__)
        assert setting["n"] == 2 and setting["measured_uncertainty_from"] == "repeats"
        assert setting["delivered_force_mN"] > 0
        lo, hi = setting["measured_ci95_mm_s"]
        assert lo <= setting["measured_mean_mm_s"] <= hi
        assert setting["model_band95_mm_s"][0] <= setting["model_band68_mm_s"][0] <= setting["model_band68_mm_s"][1] \
            <= setting["model_band95_mm_s"][1]


def _flat(value, prefix=""):
    """Nested JSON as {path: leaf}, lists indexed."""
    if isinstance(value, dict):
        return {k: v for key, item in value.items() for k, v in _flat(item, f"{prefix}{key}.").items()}
    if isinstance(value, list):
        return {k: v for i, item in enumerate(value) for k, v in _flat(item, f"{prefix}{i}.").items()}
    return {prefix: value}


def test_the_comparison_is_compare_campaign_on_the_same_store(compared, twin_server):
    campaign_id, body = compared
    expected = compare_campaign(twin_server.service.store, campaign_id, draws=DRAWS).to_json()
    assert _flat(body) == pytest.approx(_flat(expected))


def test_unknown_campaigns_are_404_and_draws_are_bounded(twin_server, compared):
    campaign_id, _ = compared
    with twin_server.client(token=None) as client:
        missing = client.get("/campaigns/20260101T000000Z-nothing-000000/comparison")
        assert missing.status_code == 404 and missing.json()["error"] == "not_found"
        for draws in (5, 5000, "many"):
            refused = client.get(f"/campaigns/{campaign_id}/comparison", params={"draws": draws})
            assert refused.status_code == 422, refused.text
            assert refused.json()["errors"][0]["field"] == "draws"
