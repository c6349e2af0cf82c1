import math

import numpy as np
import pytest

from calibration import CalibrationError
from calibration.coverage import coverage
from calibration.fits import fit_file
from calibration.friction import fit_friction, grubbs_outliers
from sim_bench.calibration_data import friction_data


@pytest.mark.parametrize("form", ["angle", "base", "slope"])
def test_each_column_form_gives_mu(tmp_path, form):
    data = friction_data(np.random.default_rng(8), form=form, outlier_probability=0.0)
    result = fit_file("friction", data.write_csv(tmp_path / f"{form}.csv"))
    mu = result.headline
    assert abs(mu.value - 0.2293) < mu.coverage_factor * mu.uncertainty
    assert mu.value == pytest.approx(0.2293, rel=0.02)
    assert result.details["trials_used"] == 10


def test_tan_not_arctan():
    result = fit_friction(np.tan(np.radians([12.9, 13.0, 12.8, 13.1])))
    assert result.headline.value == pytest.approx(math.tan(math.radians(12.95)), rel=1e-3)


def test_an_early_slip_is_rejected_and_reported():
    mu = np.array([0.229, 0.231, 0.227, 0.230, 0.16, 0.228, 0.232, 0.229])
    result = fit_friction(mu)
    assert result.details["rejected_trials"] == [5]
    assert result.headline.value == pytest.approx(np.delete(mu, 4).mean())
    assert not grubbs_outliers(np.array([0.229, 0.231, 0.227, 0.230])).any()


def test_interval_is_student_t():
    mu = np.array([0.22, 0.23, 0.24])
    low, high = fit_friction(mu).details["interval95"]
    assert high - 0.23 == pytest.approx(4.302653 * 0.01 / math.sqrt(3), rel=1e-5)
    assert low < 0.23 < high


def test_95_percent_interval_covers_the_truth_90_to_99_percent_of_100_seeds():
    result = coverage("mu", range(100))
    assert 90 <= result.hits <= 99
    assert abs(result.z_mean) < 0.3 and 0.85 < result.z_sd < 1.2


def test_refuses_bad_data(tmp_path):
    with pytest.raises(CalibrationError, match="2 tilt trials, at least 3"):
        fit_friction(np.array([0.2, 0.21]))
    (tmp_path / "a.csv").write_text("angle_deg\n12\n95\n13\n")
    with pytest.raises(CalibrationError, match=r"'angle_deg' row 3: value 95 is not an incline angle"):
        fit_file("friction", tmp_path / "a.csv")
    (tmp_path / "s.csv").write_text("height_mm,slope_mm\n50,400\n410,400\n60,400\n")
    with pytest.raises(CalibrationError, match="row 3: height 410 mm is not below the slope length 400 mm"):
        fit_file("friction", tmp_path / "s.csv")
    (tmp_path / "h.csv").write_text("height_mm\n50\n51\n52\n")
    with pytest.raises(CalibrationError, match="needs base_<unit> or slope_<unit>"):
        fit_file("friction", tmp_path / "h.csv")
    (tmp_path / "n.csv").write_text("force_N\n1\n2\n3\n")
    with pytest.raises(CalibrationError, match="needs column angle_<unit>"):
        fit_file("friction", tmp_path / "n.csv")
    (tmp_path / "b.csv").write_text("height_mm,base_mm\n50,300\n-1,300\n60,300\n")
    with pytest.raises(CalibrationError, match=r"'height_mm' row 3: value -1 is not a positive height"):
        fit_file("friction", tmp_path / "b.csv")
