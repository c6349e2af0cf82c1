"""Type-B terms, correlations, and draws of correlated calibrated values."""

import json
import math

import numpy as np
import pytest

from calibration import CalibrationError, CalibrationFile
from calibration.budget import Instruments
from calibration.fits import fit_file
from calibration.sampling import draw
from sim_bench.calibration_data import coil_data, friction_data, spring_data


def test_type_b_terms_combine_by_the_gum_and_are_recorded(tmp_path):
    path = friction_data(np.random.default_rng(3), outlier_probability=0.0).write_csv(tmp_path / "tilt.csv")
    plain = fit_file("friction", path).headline
    result = fit_file("friction", path, instruments=Instruments(angle_resolution=math.radians(0.5),
                                                                angle_accuracy=math.radians(0.2)))
    budget = result.details["uncertainty_budget"]["mu"]
    sec2 = 1 + plain.value**2
    [(res_label, res), (acc_label, acc)] = budget["type_b"].items()
    assert "resolution 0.5 deg" in res_label and "accuracy 0.2 deg" in acc_label
    assert res == pytest.approx(sec2 * math.radians(0.5) / math.sqrt(12) / math.sqrt(10), rel=0.01)
    assert acc == pytest.approx(sec2 * math.radians(0.2) / math.sqrt(3), rel=0.01)
    assert budget["type_a"] == pytest.approx(plain.uncertainty)
    assert result.headline.uncertainty == pytest.approx(math.sqrt(plain.uncertainty**2 + res**2 + acc**2))
    assert result.headline.dof > plain.dof  # Welch-Satterthwaite: type B has infinite dof
    entry = CalibrationFile.nominal().with_result(result).values["mu"]
    assert entry.details["uncertainty_budget"]["mu"]["combined"] == pytest.approx(result.headline.uncertainty)


def test_a_load_cell_scale_error_moves_k_not_the_contact_offset():
    data = spring_data(np.random.default_rng(1))
    t, x, f = data.rows.T
    from calibration.spring import fit_spring

    plain = fit_spring(x * 1e-3, f, t)
    scaled = fit_spring(x * 1e-3, f, t, instruments=Instruments(force_accuracy=0.01))
    k, offset = scaled.estimate("k"), scaled.estimate("k_contact_offset")
    assert k.uncertainty == pytest.approx(math.hypot(plain.headline.uncertainty, k.value * 0.01 / math.sqrt(3)))
    assert offset.uncertainty == pytest.approx(plain.estimate("k_contact_offset").uncertainty)


def test_the_coil_fit_stores_the_correlation_of_moment_and_offset(tmp_path):
    path = coil_data(np.random.default_rng(6)).write_csv(tmp_path / "balance.csv")
    result = fit_file("coil", path, magnet_position=0.032)
    r = result.correlations[("coil_moment", "coil_axial_offset")]
    assert -1 < r < 1 and abs(r) > 0.1
    saved = CalibrationFile.nominal().with_result(result).save(tmp_path / "calibration.json")
    loaded = CalibrationFile.load(saved)
    assert loaded.correlation("coil_moment", "coil_axial_offset") == pytest.approx(r)
    assert loaded.correlation("coil_axial_offset", "coil_moment") == pytest.approx(r)
    assert loaded.correlation("coil_moment", "coil_resistance") == 0.0
    assert loaded.uncertainties()["coil_moment"] == pytest.approx(result.headline.uncertainty)
    assert loaded.uncertainties()["coil_turns"] == 0.0
    draws = draw(loaded, ["coil_moment", "coil_axial_offset", "coil_force_per_amp"], 4000, np.random.default_rng(0))
    assert np.corrcoef(draws["coil_moment"], draws["coil_axial_offset"])[0, 1] == pytest.approx(r, abs=0.05)
    assert np.std(draws["coil_moment"]) == pytest.approx(result.headline.uncertainty, rel=0.05)
    refit = loaded.with_result(fit_file("coil", path))  # without a magnet position: no pull per ampere
    assert refit.values["coil_force_per_amp"].correlation is None


def test_draws_are_truncated_to_the_physical_range_and_per_trial_draws_add_the_spread():
    values = CalibrationFile.model_validate({"values": {
        "mu": {"value": 0.01, "uncertainty": 0.02, "spread": 0.05, "unit": "1", "method": "m", "date": "2024-01-01T00:00:00Z"},
    }}).values
    means = draw(values, ["mu"], 2000, np.random.default_rng(1))["mu"]
    trials = draw(values, ["mu"], 2000, np.random.default_rng(1), per_trial=True)["mu"]
    assert means.min() >= 0 and trials.min() >= 0
    assert np.std(trials) > 1.5 * np.std(means)
    with pytest.raises(CalibrationError, match="'k' is not in the calibration"):
        draw(values, ["k"], 10, np.random.default_rng(1))


def test_old_files_load_and_bad_correlations_are_refused(tmp_path):
    old = {"format": "capsule-rig-calibration", "version": 1, "values": {
        "k": {"value": 62.0, "uncertainty": 0.03, "unit": "N/m", "method": "m", "date": "2024-01-01T00:00:00Z"}}}
    (tmp_path / "old.json").write_text(json.dumps(old))
    loaded = CalibrationFile.load(tmp_path / "old.json")
    assert loaded.spreads() == {} and loaded.correlation("k", "c") == 0.0 and loaded.uncertainties() == {"k": 0.03}
    old["values"]["k"]["correlation"] = {"c": 0.5}
    (tmp_path / "bad.json").write_text(json.dumps(old))
    with pytest.raises(CalibrationError, match="correlation with 'c': there is no other value 'c'"):
        CalibrationFile.load(tmp_path / "bad.json")
    old["values"]["c"] = {"value": 0.0156, "unit": "N s/m", "method": "m", "date": "2024-01-01T00:00:00Z",
                          "correlation": {"k": 1.5}}
    (tmp_path / "bad.json").write_text(json.dumps(old))
    with pytest.raises(CalibrationError, match=r"correlation with 'k' = 1.5 is outside the allowed range >= -1 and <= 1"):
        CalibrationFile.load(tmp_path / "bad.json")
