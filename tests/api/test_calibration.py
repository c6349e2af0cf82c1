"""Calibration over the API: CSV upload → fit → calibration file → model parameters in force."""

from __future__ import annotations

import pytest

from calibration import CalibrationFile
from rig.api.service import RigService
from sim_bench.calibration_data import generate
from tests.api.conftest import serve


@pytest.fixture
def server(data_dir):
    live = serve(RigService("sim", data_dir))
    live.data_dir = data_dir
    yield live
    live.stop()


def _csv(kind: str, tmp_path, **options) -> tuple[bytes, dict]:
    data = generate(kind, seed=3, **options)
    path = data.write_csv(tmp_path / f"{kind}.csv")
    return path.read_bytes(), data.truth


def test_friction_fit_is_saved_and_becomes_the_model_parameter(server, tmp_path):
    content, truth = _csv("friction", tmp_path)
    with server.client() as client:
        before = client.get("/calibration").json()
        assert before["calibration"]["values"] == {} and before["model_params"]["mu"] == pytest.approx(0.2293)
        reply = client.post("/calibration/friction", files={"file": ("tilt.csv", content, "text/csv")})
        assert reply.status_code == 200, reply.text
        fit = reply.json()
        assert fit["result"]["name"] == "mu" and fit["applies"] == "now"
        assert abs(fit["result"]["value"] - truth["friction"]) < 4 * fit["result"]["uncertainty"]
        saved = CalibrationFile.load(fit["saved_to"])
        assert saved.values["mu"].value == pytest.approx(fit["result"]["value"])
        assert (server.data_dir / "calibration-data").is_dir()
        after = client.get("/calibration").json()
        assert after["model_params"]["mu"] == pytest.approx(fit["result"]["value"])
        predicted = client.get("/model/predict", params={"period_ms": 30, "duty": 0.8, "force_mN": 6.8}).json()
        assert predicted["converged"]


def test_damping_needs_the_mass_and_bad_csv_names_the_problem(server, tmp_path):
    content, _ = _csv("damping", tmp_path)
    with server.client() as client:
        missing = client.post("/calibration/damping", files={"file": ("free.csv", content, "text/csv")})
        assert missing.status_code == 422 and missing.json()["errors"][0]["field"] == "mass_g"
        negative = client.post("/calibration/damping", params={"mass_g": -2}, files={"file": ("free.csv", content, "text/csv")})
        assert negative.status_code == 422
        assert negative.json()["errors"][0]["field"] == "mass_g" and negative.json()["errors"][0]["allowed"] == "> 0 and <= 10000"
        garbage = client.post("/calibration/spring", files={"file": ("x.csv", b"displacement_mm,force_N\n1,zz\n", "text/csv")})
        assert garbage.status_code == 422
        error = garbage.json()["errors"][0]
        assert error["field"] == "file" and "zz" in error["message"]
        coil = client.post("/calibration/coil", params={"inner_radius_mm": 30, "outer_radius_mm": 20},
                           files={"file": ("coil.csv", b"position_mm,current_A,mass_g\n0,0,1\n", "text/csv")})
        assert coil.status_code == 422
        error = coil.json()["errors"][0]
        assert error["field"] == "inner_radius_mm" and error["value"] == 30 and "20" in error["allowed"]
        unknown = client.post("/calibration/teapot", files={"file": ("x.csv", content, "text/csv")})
        assert unknown.status_code == 422 and unknown.json()["errors"][0]["field"] == "kind"
    with server.client(token=None) as anonymous:
        assert anonymous.post("/calibration/friction", files={"file": ("x.csv", content, "text/csv")}).status_code == 401
