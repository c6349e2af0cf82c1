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


def _negated_voltages(content: bytes) -> bytes:
    lines = content.decode().splitlines()
    out = []
    for line in lines:
        cells = line.split(",")
        if line.startswith("#") or not cells[-1][:1].isdigit():
            out.append(line)
        else:
            out.append(",".join([*cells[:-1], repr(-float(cells[-1]))]))
    return ("\n".join(out) + "\n").encode()


def _uploads(data_dir):
    folder = data_dir / "calibration-data"
    return sorted(p.name for p in folder.iterdir()) if folder.exists() else []


def test_rejected_uploads_are_not_kept_and_errors_name_the_upload_not_server_paths(server, tmp_path):
    content, _ = _csv("coil", tmp_path)
    with server.client() as client:
        for name, body, words in (("neg-balance.csv", _negated_voltages(content), "voltage_V"),
                                  ("../../x.csv", b"displacement_mm,force_N\n1,zz\n", "zz")):
            kind = "coil" if name.startswith("neg") else "spring"
            reply = client.post(f"/calibration/{kind}", files={"file": (name, body, "text/csv")})
            assert reply.status_code == 422, reply.text
            message = reply.json()["errors"][0]["message"]
            assert words in message and name.rsplit("/", 1)[-1] in message
            assert str(server.data_dir) not in reply.text and str(tmp_path) not in reply.text
        assert _uploads(server.data_dir) == []
        accepted = client.post("/calibration/coil", files={"file": ("balance.csv", content, "text/csv")})
        assert accepted.status_code == 200, accepted.text
        [kept] = _uploads(server.data_dir)
        assert "-coil-" in kept and kept.endswith("balance.csv")
        assert (server.data_dir / "calibration-data" / kept).read_bytes() == content


def test_an_unreadable_calibration_file_is_reported_without_its_server_path(server, tmp_path):
    content, _ = _csv("friction", tmp_path)
    (server.data_dir / "calibration.json").write_text("{not json")
    with server.client() as client:
        state = client.get("/calibration")
        assert state.status_code == 409 and "calibration.json" in state.text and str(server.data_dir) not in state.text
        fit = client.post("/calibration/friction", files={"file": ("tilt.csv", content, "text/csv")})
        assert fit.status_code == 422 and "not JSON" in fit.text and str(server.data_dir) not in fit.text
    assert _uploads(server.data_dir) == []


@pytest.mark.parametrize("option,value", [("magnet_position_mm", "nan"), ("amplifier_drop_V", "inf"), ("turns", "0")])
def test_non_finite_and_impossible_fit_options_are_refused_naming_the_field(server, tmp_path, option, value):
    content, _ = _csv("coil", tmp_path)
    with server.client() as client:
        reply = client.post("/calibration/coil", params={option: value}, files={"file": ("balance.csv", content, "text/csv")})
    assert reply.status_code == 422, reply.text
    assert reply.json()["errors"][0]["field"] == option
    assert _uploads(server.data_dir) == []


def test_type_b_options_enter_the_budget_and_an_option_for_another_instrument_is_refused(server, tmp_path):
    content, _ = _csv("friction", tmp_path)
    with server.client() as client:
        wrong = client.post("/calibration/friction", params={"force_resolution_mN": 1},
                            files={"file": ("tilt.csv", content, "text/csv")})
        assert wrong.status_code == 422 and wrong.json()["errors"][0]["field"] == "force_resolution_mN"
        assert "applies to: spring" in wrong.json()["errors"][0]["message"]
        reply = client.post("/calibration/friction", params={"angle_accuracy_deg": 0.2},
                            files={"file": ("tilt.csv", content, "text/csv")})
        assert reply.status_code == 200, reply.text
        result = reply.json()["result"]
        assert result["adequate"] is True and result["spread"] > 0
        assert "protractor accuracy 0.2 deg" in next(iter(result["details"]["uncertainty_budget"]["mu"]["type_b"]))
