import math

import numpy as np
import pytest

from calibration import CalibrationError
from calibration.table import read_bench_csv


def write(tmp_path, text, name="data.csv"):
    path = tmp_path / name
    path.write_text(text, encoding="utf-8")
    return path


def test_units_convert_to_si_and_names_match_case_insensitively(tmp_path):
    path = write(tmp_path, "# bench export\nTime_ms,Displacement_UM,Force_mN,Angle_deg,I_mA,Mass_g,X_kN\n"
                           "1000,250,1500,90,300,2,0.5\n")
    table = read_bench_csv(path)
    assert table.get("time", "s")[0] == pytest.approx(1.0)
    assert table.get("displacement", "m")[0] == pytest.approx(250e-6)
    assert table.get("force", "N")[0] == pytest.approx(1.5)
    assert table.get("angle", "rad")[0] == pytest.approx(math.pi / 2)
    assert table.get("i", "A")[0] == pytest.approx(0.3)
    assert table.get("mass", "kg")[0] == pytest.approx(2e-3)
    assert table.get("x", "N")[0] == pytest.approx(500.0)
    assert len(table) == 1 and len(table.sha256) == 64


def test_non_number_names_file_column_row_and_value(tmp_path):
    path = write(tmp_path, "time_s,displacement_mm\n0,1\n0.1,abc\n")
    with pytest.raises(CalibrationError) as info:
        read_bench_csv(path)
    message = str(info.value)
    assert str(path) in message and "displacement_mm" in message and "row 3" in message and "'abc'" in message


def test_columns_without_a_unit_are_kept_as_text_and_named_when_a_fit_wants_them(tmp_path):
    table = read_bench_csv(write(tmp_path, "trial,force,length_furlong,Operator note,angle_deg,\n"
                                           "1,2,3,wobbly bench,12,\n2,x,4,,13,\n"))
    assert [label.header for label in table.labels] == ["trial", "force", "length_furlong", "Operator note", "column 6"]
    assert table.label("trial").values == ("1", "2") and table.ignored_labels() == ["force", "length_furlong",
                                                                                   "Operator note", "column 6"]
    assert table.get("angle", "rad")[1] == pytest.approx(math.radians(13))
    with pytest.raises(CalibrationError, match=r"'length_furlong' has no known unit, so it cannot be the length"):
        table.get("length", "m")
    with pytest.raises(CalibrationError, match=r"'force' has no known unit.*force_<unit>"):
        table.get("force", "N")
    with pytest.raises(CalibrationError, match=r"'time_<unit>' is missing \(columns: angle_deg; without a unit: trial"):
        table.get("time", "s")


def test_missing_column_and_wrong_unit_kind_are_named(tmp_path):
    table = read_bench_csv(write(tmp_path, "time_s,force_N\n0,1\n"))
    with pytest.raises(CalibrationError, match="column 'displacement_<unit>' is missing"):
        table.get("displacement", "m")
    with pytest.raises(CalibrationError, match="'force_N' is in N, but force must be a m quantity"):
        table.get("force", "m")


def test_row_with_wrong_number_of_values(tmp_path):
    with pytest.raises(CalibrationError, match="row 3 has 1 values, the header has 2"):
        read_bench_csv(write(tmp_path, "time_s,force_N\n0,1\n2\n"))


def test_non_monotonic_time_names_the_row_and_values(tmp_path):
    table = read_bench_csv(write(tmp_path, "time_ms,x_mm\n0,1\n5,1\n\n4,1\n"))
    with pytest.raises(CalibrationError, match=r"'time_ms' row 5: value 4 does not exceed the previous row's 5"):
        table.require_increasing("time", "s")


def test_value_check_names_the_offending_row(tmp_path):
    table = read_bench_csv(write(tmp_path, "mass_g\n1\n-2\n"))
    with pytest.raises(CalibrationError, match=r"'mass_g' row 3: value -2 is negative"):
        table.require("mass", "kg", lambda m: m > 0, "is negative")
    assert np.all(table.get("mass", "kg") == np.array([1e-3, -2e-3]))


def test_missing_file_and_empty_file(tmp_path):
    with pytest.raises(CalibrationError, match="cannot read"):
        read_bench_csv(tmp_path / "absent.csv")
    with pytest.raises(CalibrationError, match="no header row"):
        read_bench_csv(write(tmp_path, "# only a comment\n"))
