import hashlib
import json

import pytest

from calibration import CalibrationError, CalibrationFile, fit_file
from sim_bench.calibration_data import generate
from sim_bench.coil import CoilDrive
from sim_bench.params import ModelParams


@pytest.fixture
def calibrated(tmp_path):
    calibration = CalibrationFile.nominal()
    sources = {}
    options = {"damping": {"mass": 5e-3}, "coil": {"magnet_position": 0.032}}
    for kind in ("spring", "damping", "friction", "coil"):
        path = generate(kind, seed=21).write_csv(tmp_path / f"{kind}.csv")
        sources[kind] = path
        calibration = calibration.with_result(fit_file(kind, path, **options.get(kind, {})))
    return calibration.save(tmp_path / "calibration.json"), sources


def test_round_trip_keeps_every_value_with_provenance(calibrated):
    path, sources = calibrated
    loaded = CalibrationFile.load(path)
    data = json.loads(path.read_text())
    assert data["format"] == "capsule-rig-calibration" and data["version"] == 1
    k = loaded.values["k"]
    assert k.unit == "N/m" and k.uncertainty > 0 and "force-deflection" in k.method
    assert k.source_sha256 == hashlib.sha256(sources["spring"].read_bytes()).hexdigest()
    assert k.details["r_squared"] > 0.999
    assert set(loaded.values) >= {"k", "k_contact_offset", "c", "mu", "coil_moment", "coil_axial_offset",
                                  "coil_resistance", "coil_inductance", "coil_turns", "coil_magnet_position"}


def test_model_params_take_the_calibrated_values(calibrated):
    path, _ = calibrated
    loaded = CalibrationFile.load(path)
    params = loaded.model_params()
    assert params.k == loaded.values["k"].value and params.c == loaded.values["c"].value
    assert params.mu == loaded.values["mu"].value and params.k1 == ModelParams().k1
    assert ModelParams.load(path) == params  # the model's own loader reads the same file
    assert loaded.model_params(ModelParams(k1=30e3)).k1 == 30e3


def test_coil_from_file_and_nominal_coil(calibrated):
    path, _ = calibrated
    drive = CalibrationFile.load(path).coil()
    assert drive.magnet.moment == pytest.approx(0.24, rel=0.01)
    assert drive.axial_offset == pytest.approx(8e-3, abs=1e-4)
    assert drive.coil_resistance == pytest.approx(11.2, rel=0.01)
    nominal = CalibrationFile.load_or_nominal(None)
    assert nominal.is_nominal and nominal.coil() == CoilDrive()
    assert nominal.model_params() == ModelParams()


def test_merging_replaces_only_what_was_refitted(calibrated, tmp_path):
    path, _ = calibrated
    before = CalibrationFile.load(path)
    refit = fit_file("spring", generate("spring", seed=22).write_csv(tmp_path / "again.csv"))
    after = before.with_result(refit)
    assert after.values["c"] == before.values["c"]
    assert after.values["k"].value != before.values["k"].value


def entry(value, unit):
    return {"value": value, "uncertainty": 0.1, "unit": unit, "method": "test", "date": "2026-01-01T00:00:00Z"}


@pytest.mark.parametrize("document,message", [
    ({"format": "capsule-rig-calibration", "version": 2, "values": {}}, "field 'version' (value 2)"),
    ({"format": "other", "version": 1, "values": {}}, "field 'format'"),
    ({"format": "capsule-rig-calibration", "version": 1, "values": {"k": entry(62.0, "N/mm")}},
     "value 'k' has unit 'N/mm', it must be 'N/m'"),
    ({"format": "capsule-rig-calibration", "version": 1, "values": {"k": entry(-5.0, "N/m")}},
     "value k = -5 N/m is outside the allowed range > 0"),
    ({"format": "capsule-rig-calibration", "version": 1, "values": {"c": {**entry(0.01, "N s/m"), "uncertainty": -1}}},
     "field 'values.c.uncertainty' (value -1)"),
    ({"format": "capsule-rig-calibration", "version": 1, "values": {"k": {"value": 62.0}}}, "values.k.unit"),
])
def test_invalid_files_are_refused_naming_the_field(tmp_path, document, message):
    path = tmp_path / "bad.json"
    path.write_text(json.dumps(document))
    with pytest.raises(CalibrationError) as info:
        CalibrationFile.load(path)
    assert message in str(info.value) and str(path) in str(info.value)


def test_not_json_and_missing_file(tmp_path):
    (tmp_path / "x.json").write_text("{not json")
    with pytest.raises(CalibrationError, match="not JSON"):
        CalibrationFile.load(tmp_path / "x.json")
    with pytest.raises(CalibrationError, match="cannot read"):
        CalibrationFile.load(tmp_path / "absent.json")


def test_save_is_atomic_and_leaves_no_temporary(tmp_path):
    path = CalibrationFile.nominal().save(tmp_path / "c.json")
    assert CalibrationFile.load(path).is_nominal
    assert [p.name for p in tmp_path.iterdir()] == ["c.json"]
