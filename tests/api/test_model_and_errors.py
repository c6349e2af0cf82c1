"""Model endpoints and the JSON error format, over a real uvicorn server."""

from __future__ import annotations

import pytest

from rig.api.service import RigService
from sim_bench.model import steady_state
from sim_bench.params import Excitation, ModelParams
from tests.api.conftest import serve


@pytest.fixture
def server(data_dir):
    live = serve(RigService("sim", data_dir))
    yield live
    live.stop()


def test_predict_matches_the_model_at_the_papers_fig3_point(server):
    with server.client(token=None) as client:
        reply = client.get("/model/predict", params={"period_ms": 26.839, "duty": 0.8, "force_mN": 6.8})
    assert reply.status_code == 200
    body = reply.json()
    truth = steady_state(ModelParams(), Excitation(period=26.839e-3, duty=0.8, force=6.8e-3))
    assert body["velocity_mm_s"] == pytest.approx(truth.velocity * 1e3, rel=1e-9)
    assert body["max_force_mN"] == pytest.approx(truth.max_force * 1e3, rel=1e-9)
    assert body["impacting"] is (truth.touches_k1 or truth.touches_k2)
    assert body["converged"] is True


def test_invalid_query_names_field_value_and_allowed_range(server):
    with server.client(token=None) as client:
        reply = client.get("/model/predict", params={"period_ms": -5, "duty": 1.5, "force_mN": "lots"})
    assert reply.status_code == 422
    body = reply.json()
    assert body["error"] == "invalid_input"
    by_field = {e["field"]: e for e in body["errors"]}
    assert by_field["period_ms"]["value"] == "-5" and by_field["period_ms"]["allowed"] == ">= 1.0 and <= 1000.0"
    assert by_field["duty"]["allowed"] == ">= 0.01 and <= 0.99"
    assert by_field["force_mN"]["allowed"] == "a number, >= 0.0 and <= 100.0"
    assert all(e["location"] == "query" for e in body["errors"])


def test_sweep_gives_the_model_curve_and_checks_the_swept_range(server):
    with server.client(token=None) as client:
        reply = client.get(
            "/model/sweep", params={"parameter": "period_ms", "start": 20, "stop": 40, "points": 5, "duty": 0.8, "force_mN": 6.8}
        )
        assert reply.status_code == 200
        points = reply.json()["points"]
        assert [p["period_ms"] for p in points] == pytest.approx([20, 25, 30, 35, 40])
        single = client.get("/model/predict", params={"period_ms": 30, "duty": 0.8, "force_mN": 6.8}).json()
        assert points[2]["velocity_mm_s"] == pytest.approx(single["velocity_mm_s"])
        bad = client.get("/model/sweep", params={"parameter": "duty", "start": 0.5, "stop": 1.5, "force_mN": 6.8})
    assert bad.status_code == 422
    fields = {e["field"]: e for e in bad.json()["errors"]}
    assert fields["stop"]["value"] == 1.5 and fields["stop"]["allowed"] == ">= 0.01 and <= 0.99"
    assert "period_ms" in fields and fields["period_ms"]["allowed"] == ">= 1 and <= 1000"


def test_unknown_path_is_a_json_404_and_wrong_token_is_refused_even_on_reads(server):
    with server.client(token=None) as client:
        missing = client.get("/no/such/thing")
    assert missing.status_code == 404 and missing.json()["error"] == "not_found"
    with server.client(token="wrong") as client:
        refused = client.get("/health")
    assert refused.status_code == 403 and refused.json()["error"] == "forbidden"


def test_console_page_and_its_assets_are_served(server):
    with server.client(token=None) as client:
        page = client.get("/")
        script = client.get("/static/console.js")
    assert page.status_code == 200 and "text/html" in page.headers["content-type"]
    assert 'id="stop"' in page.text and "/static/console.js" in page.text
    assert script.status_code == 200 and "EventSource" not in script.text


def test_beyond_loopback_the_host_check_stays_on_with_the_names_allowed(data_dir):
    import socket

    from rig.api import create_app
    from rig.api.auth import ApiToken
    from rig.api.guard import server_names
    from tests.api.conftest import TOKEN, LiveServer

    names = server_names("0.0.0.0", ("rig-pc.lab.example",))
    assert {"127.0.0.1", "localhost", socket.gethostname().lower(), "rig-pc.lab.example"} <= set(names)
    live = LiveServer(create_app(RigService("sim", data_dir), ApiToken(TOKEN, None), allowed_hosts=names)).start()
    try:
        with live.client(token=None) as client:
            rebound = client.get("/rig", headers={"Host": f"attacker.example:{live.port}"})
            assert rebound.status_code == 400 and rebound.json()["error"] == "invalid_host"
            assert "--allowed-host" in rebound.json()["message"]
            stop = client.post("/rig/stop", headers={"Host": "attacker.example"})
            assert stop.status_code == 400
            assert client.get("/rig", headers={"Host": f"rig-pc.lab.example:{live.port}"}).status_code == 200
            assert client.get("/health", headers={"Host": f"{socket.gethostname()}:{live.port}"}).status_code == 200
    finally:
        live.stop()
