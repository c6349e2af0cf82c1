"""Files as a bench writes them: a tared balance, bookkeeping columns without a unit."""

import numpy as np

from calibration import CalibrationFile
from calibration.fits import fit_file
from sim_bench.calibration_data import coil_data, friction_data


def test_a_tared_balance_coil_file_fits_within_its_uncertainty_of_the_truth(tmp_path):
    data = coil_data(np.random.default_rng(4), tare=0.0)
    assert (data.rows[:, 2] < 0).any()
    result = fit_file("coil", data.write_csv(tmp_path / "tared.csv"), magnet_position=0.032)
    for name, truth in (("coil_moment", 0.24), ("coil_axial_offset", 8e-3)):
        estimate = result.estimate(name)
        assert abs(estimate.value - truth) < estimate.coverage_factor * estimate.uncertainty, name
    assert result.adequate


def test_a_tilt_table_with_trial_numbers_and_notes_fits_and_names_the_ignored_column(tmp_path):
    data = friction_data(np.random.default_rng(8), outlier_probability=0.0)
    lines = ["trial,angle_deg,Operator note,sample_no"]
    lines += [f"{n + 1},{angle:.4f},{'bumped' if n == 2 else ''},{n}" for n, (angle,) in enumerate(data.rows)]
    path = tmp_path / "tilt.csv"
    path.write_text("\n".join(lines) + "\n")
    result = fit_file("friction", path)
    mu = result.headline
    assert abs(mu.value - data.truth["friction"]) < mu.coverage_factor * mu.uncertainty
    assert result.details["ignored_columns"] == ["Operator note", "sample_no"]
    assert result.notes == ["ignored columns without a unit: Operator note, sample_no"]
    assert mu.spread == result.details["standard_deviation"] and mu.spread > mu.uncertainty


def test_trial_labels_name_the_rejected_trial(tmp_path):
    angles = [12.9, 13.0, 12.8, 13.1, 9.0, 12.95, 13.05, 12.9]
    path = tmp_path / "tilt.csv"
    path.write_text("trial,angle_deg\n" + "".join(f"{101 + n},{a}\n" for n, a in enumerate(angles)))
    assert fit_file("friction", path).details["rejected_trials"] == [105]


def test_saved_spread_and_adequacy_survive_the_calibration_file(tmp_path):
    data = friction_data(np.random.default_rng(2), outlier_probability=0.0)
    result = fit_file("friction", data.write_csv(tmp_path / "tilt.csv"))
    path = CalibrationFile.nominal().with_result(result).save(tmp_path / "calibration.json")
    loaded = CalibrationFile.load(path)
    assert loaded.spreads() == {"mu": result.headline.spread}
    assert loaded.values["mu"].details["adequate"] is True
