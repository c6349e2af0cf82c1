import json

import matplotlib.image
import pytest

from rig.cli import main


@pytest.fixture
def run(cli_in_process):
    return cli_in_process


def test_generate_fit_merge_plot_show_and_voltage(tmp_path, run):
    generated = run("sim", "calibration-data", "coil", "--out", "coil.csv", "--seed", "4", "--json", cwd=tmp_path)
    assert generated.returncode == 0, generated.stderr
    assert json.loads(generated.stdout)["truth"]["moment"] == 0.24
    assert (tmp_path / "coil.csv").read_text().splitlines()[2] == "position_mm,current_A,mass_g,voltage_V"

    fitted = run("calibrate", "coil", "coil.csv", "--magnet-position-mm", "32", "--out", "calibration.json",
                 "--plot", "coil.png", "--json", cwd=tmp_path)
    assert fitted.returncode == 0, fitted.stderr
    result = json.loads(fitted.stdout)
    assert result["name"] == "coil_moment" and result["unit"] == "A m^2"
    assert abs(result["value"] - 0.24) < 4 * result["uncertainty"]
    image = matplotlib.image.imread(tmp_path / "coil.png")
    assert image.shape[0] > 500 and image.shape[1] > 600

    run("sim", "calibration-data", "damping", "--out", "free.csv", "--seed", "4", cwd=tmp_path)
    damping = run("calibrate", "damping", "free.csv", "--mass-g", "5", "--out", "calibration.json",
                  "--plot", "damping.pdf", cwd=tmp_path)
    assert damping.returncode == 0, damping.stderr
    assert damping.stdout.startswith("c = 0.0156") and "N s/m" in damping.stdout
    assert (tmp_path / "damping.pdf").read_bytes().startswith(b"%PDF")

    shown = run("calibrate", "show", cwd=tmp_path)  # ./calibration.json by default
    assert shown.returncode == 0, shown.stderr
    assert "coil_moment" in shown.stdout and " c " in shown.stdout and "free.csv sha256:" in shown.stdout

    voltage = run("calibrate", "voltage", "calibration.json", "--force-mN", "6.8", "--period-ms", "30",
                  "--duty", "0.8", "--json", cwd=tmp_path)
    assert voltage.returncode == 0, voltage.stderr
    answer = json.loads(voltage.stdout)
    assert 0.6 < answer["voltage_V"] < 25 and answer["position_m"] == pytest.approx(0.032)
    assert not answer["nominal"]


@pytest.mark.parametrize("kind,options", [("spring", ["--constraint", "k1"]), ("friction", ["--form", "base"])])
def test_spring_and_friction_commands(tmp_path, run, kind, options):
    run("sim", "calibration-data", kind, "--out", "data.csv", "--seed", "1", *options, cwd=tmp_path)
    extra = ["--name", "k1"] if kind == "spring" else []
    done = run("calibrate", kind, "data.csv", *extra, "--json", "--plot", "fit.png", cwd=tmp_path)
    assert done.returncode == 0, done.stderr
    result = json.loads(done.stdout)
    expected = 27.9e3 if kind == "spring" else 0.2293
    assert result["value"] == pytest.approx(expected, rel=0.02)
    assert result["uncertainty"] > 0 and result["unit"] in ("N/m", "1")
    assert (tmp_path / "fit.png").stat().st_size > 10_000


def test_bad_input_is_one_line_with_exit_code_2(tmp_path, run):
    (tmp_path / "bad.csv").write_text("time_s,displacement_mm\n0,1\n0.001,x\n")
    bad = run("calibrate", "damping", "bad.csv", "--mass-g", "5", cwd=tmp_path)
    assert bad.returncode == 2
    assert bad.stderr.count("\n") == 1 and "'x' is not a finite number" in bad.stderr and "row 3" in bad.stderr
    (tmp_path / "calibration.json").write_text('{"format": "capsule-rig-calibration", "version": 9, "values": {}}')
    shown = run("calibrate", "show", cwd=tmp_path)
    assert shown.returncode == 2 and "field 'version'" in shown.stderr and shown.stderr.count("\n") == 1
    far = run("calibrate", "voltage", "--force-mN", "500", "--period-ms", "30", "--duty", "0.5", cwd=tmp_path)
    assert far.returncode == 2 and "outside the supply range" in far.stderr


@pytest.mark.parametrize("argv,option,allowed", [
    (["calibrate", "friction", "f.csv", "--plot", "fit.xyz"], "--plot", ".png, .pdf, .svg"),
    (["sim", "calibration-data", "coil", "--out", "c.csv", "--seed", "-1"], "--seed", ">= 0"),
    (["calibrate", "damping", "d.csv", "--mass-g", "0"], "--mass-g", "> 0"),
    (["calibrate", "voltage", "--force-mN", "5", "--period-ms", "30", "--duty", "1.5"], "--duty", "> 0 and < 1"),
])
def test_argument_errors_name_the_option_and_the_allowed_values(tmp_path, monkeypatch, capsys, argv, option, allowed):
    monkeypatch.chdir(tmp_path)
    with pytest.raises(SystemExit) as exit_info:
        main(argv)
    error = capsys.readouterr().err
    assert exit_info.value.code == 2 and option in error and allowed in error
    assert list(tmp_path.iterdir()) == []


def test_inadequate_fits_say_so_in_text_and_json_and_type_b_options_are_recorded(tmp_path, monkeypatch, capsys):
    monkeypatch.chdir(tmp_path)
    assert main(["sim", "calibration-data", "damping", "--out", "free.csv", "--seed", "2", "--dry-friction-mN", "0.2"]) == 0
    capsys.readouterr()
    assert main(["calibrate", "damping", "free.csv", "--mass-g", "5", "--json"]) == 0
    result = json.loads(capsys.readouterr().out)
    assert result["adequate"] is False and "exponential decay" in result["adequacy_reason"]
    assert main(["calibrate", "damping", "free.csv", "--mass-g", "5"]) == 0
    assert "adequate: false (the exponential decay" in capsys.readouterr().out

    (tmp_path / "tilt.csv").write_text("trial,angle_deg,note\n1,12.9,\n2,13.0,bumped\n3,12.8,\n4,13.1,\n")
    assert main(["calibrate", "friction", "tilt.csv", "--angle-resolution-deg", "0.1", "--out", "cal.json"]) == 0
    out = capsys.readouterr().out
    assert out.count("ignored columns without a unit: note") == 1 and "adequate: true" in out
    assert "budget of mu [1]: type A" in out and "protractor resolution 0.1 deg" in out
    assert "spread of one trial" in out
    saved = json.loads((tmp_path / "cal.json").read_text())["values"]["mu"]
    assert saved["spread"] > 0 and "protractor resolution 0.1 deg (rectangular, r/sqrt(12))" in \
        saved["details"]["uncertainty_budget"]["mu"]["type_b"]


@pytest.mark.parametrize("argv,option,allowed", [
    (["calibrate", "friction", "f.csv", "--angle-resolution-deg", "-1"], "--angle-resolution-deg", ">= 0 and <= 90"),
    (["calibrate", "coil", "c.csv", "--current-accuracy-percent", "nan"], "--current-accuracy-percent", ">= 0"),
    (["sim", "calibration-data", "spring", "--out", "s.csv", "--nonlinearity", "-0.1"], "--nonlinearity", ">= 0"),
])
def test_type_b_and_data_options_name_the_allowed_values(tmp_path, monkeypatch, capsys, argv, option, allowed):
    monkeypatch.chdir(tmp_path)
    with pytest.raises(SystemExit) as exit_info:
        main(argv)
    error = capsys.readouterr().err
    assert exit_info.value.code == 2 and option in error and allowed in error
