"""``capsule-rig run`` refuses bad input with one line and exit code 2, before anything moves."""

import pytest


@pytest.fixture
def run(cli_in_process):
    return cli_in_process


def test_refused_plan_lists_every_violation_and_starts_nothing(tmp_path, run):
    plan = tmp_path / "hot.toml"
    plan.write_text('name = "hot"\n[defaults]\nduty = 0.8\ncycles = 50\n[grid]\nperiod_ms = [2.0, 30.0]\nforce_mN = [6.8, 900.0]\n')
    result = run("run", plan, "--rig", "sim", "--data", tmp_path / "data")
    assert result.returncode == 2
    assert "plan refused, 4 limit violation(s)" in result.stderr
    assert "period_ms=2" in result.stderr and "force_mN=900" in result.stderr
    assert "nothing was started" in result.stderr
    assert not (tmp_path / "data").exists()


def test_bad_plan_and_bad_config_are_one_line_errors(tmp_path, run):
    plan = tmp_path / "bad.toml"
    plan.write_text('name = "bad"\n[defaults]\nduty = 1.4\nforce_mN = 6.8\ncycles = 5\n[grid]\nperiod_ms = [30.0]\n')
    result = run("run", plan, "--rig", "sim")
    assert result.returncode == 2
    assert len(result.stderr.strip().splitlines()) == 1 and "defaults.duty" in result.stderr and "1.4" in result.stderr
    good = tmp_path / "good.toml"
    good.write_text('name = "good"\n[defaults]\nduty = 0.8\nforce_mN = 6.8\ncycles = 5\n[grid]\nperiod_ms = [30.0]\n')
    config = tmp_path / "rig.toml"
    config.write_text('[limits]\nvoltage_max_V = -3\n')
    result = run("run", good, "--rig", "sim", "--config", config)
    assert result.returncode == 2 and "limits.voltage_max_V" in result.stderr
    assert len(result.stderr.strip().splitlines()) == 1
    result = run("run", good, "--rig", "bench")
    assert result.returncode == 2 and "[pwm]" in result.stderr
    result = run("run", tmp_path / "missing.toml", "--rig", "sim")
    assert result.returncode == 2 and "cannot read" in result.stderr


def test_the_parser_can_be_built_again_and_again_in_one_process():
    import gc

    from rig.cli import build_parser

    for _ in range(25):
        parser = build_parser()
        del parser
        gc.collect()
    assert build_parser().parse_args(["model", "point", "--period-ms", "30", "--duty", "0.8", "--force-mN", "6.8"]).command == "model"


def test_version_names_the_installed_package(run):
    from rig import software_version

    result = run("--version")
    assert result.returncode == 0 and result.stdout.strip() == f"capsule-rig {software_version()}"
