"""The server answers while the model's kernels compile: 503 warming_up with Retry-After on
the model's endpoints until they are loaded, everything else at once."""

from __future__ import annotations

import threading

from rig.api.service import RigService
from rig.api.warmup import RETRY_AFTER_S
from tests.api.conftest import serve

POINT = {"period_ms": 26.839, "duty": 0.8, "force_mN": 6.8}


def test_model_endpoints_answer_503_until_the_kernels_are_ready(data_dir, monkeypatch):
    compiled = threading.Event()
    monkeypatch.setattr("sim_bench.kernels.loaded", lambda: False)
    monkeypatch.setattr("sim_bench.kernels.compile_all", lambda workers=None: compiled.wait(60) and {})
    live = serve(RigService("sim", data_dir))
    try:
        with live.client(token=None) as client:
            waiting = client.get("/model/predict", params=POINT)
            assert waiting.status_code == 503 and waiting.headers["Retry-After"] == str(RETRY_AFTER_S)
            assert waiting.json()["error"] == "warming_up"
            sweep = {"parameter": "period_ms", "start": 20, "stop": 30, "points": 3, "duty": 0.8, "force_mN": 6.8}
            assert client.get("/model/sweep", params=sweep).status_code == 503
            assert client.get("/health").status_code == 200
            compiled.set()
            assert live.app.state.kernels.wait(60)
            ready = client.get("/model/predict", params=POINT)
            assert ready.status_code == 200 and ready.json()["converged"] is True
    finally:
        live.stop()


def test_the_503_is_in_the_openapi_schema(data_dir):
    live = serve(RigService("sim", data_dir))
    try:
        with live.client(token=None) as client:
            schema = client.get("/openapi.json").json()
        assert "503" in schema["paths"]["/model/predict"]["get"]["responses"]
    finally:
        live.stop()
