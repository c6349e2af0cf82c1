"""Each fit checks its own model: clean synthetic data pass, data unlike the model do not."""

import numpy as np
import pytest

from calibration import adequacy
from calibration.damping import fit_damping
from calibration.fits import FITS
from calibration.table import bench_table
from sim_bench.calibration_data import generate

SEEDS = range(20)


def fit(kind, seed, fit_options=None, **data_options):
    data = generate(kind, seed=seed, **data_options)
    return FITS[kind](bench_table(data.header, data.rows, f"<{kind} {seed}>", "0" * 64), **(fit_options or {}))


def damping(seed, **options):
    data = generate("damping", seed=seed, **options)
    return fit_damping(data.rows[:, 0], data.rows[:, 1] * 1e-3, 5e-3)


def test_free_vibration_with_dry_friction_is_not_adequate_and_says_why():
    for seed in range(5):
        result = damping(seed, dry_friction=0.2e-3)
        assert result.adequate is False
        assert "exponential decay" in result.details["adequacy_reason"]
        assert "times the noise the data show" in result.details["adequacy_reason"]
        assert result.to_json()["adequate"] is False


def test_clean_free_vibration_is_adequate_nearly_always():
    assert sum(not damping(seed).adequate for seed in SEEDS) <= 1


def test_a_spring_that_is_not_linear_is_not_adequate():
    for seed in range(5):
        result = fit("spring", seed, nonlinearity=0.1)
        assert result.adequate is False and "linear over only" in result.details["adequacy_reason"]


@pytest.mark.parametrize("kind,options", [("spring", {}), ("friction", {}), ("coil", {})])
def test_clean_data_are_adequate_nearly_always(kind, options):
    assert sum(not fit(kind, seed, **options).adequate for seed in SEEDS) <= 1


def test_the_checks_state_their_statistics_and_thresholds():
    x = np.linspace(0.0, 1.0, 50)
    bent = adequacy.curvature(adequacy.quadratic_t(x, x + 0.3 * x**2 + 1e-3 * np.sin(40 * x)))
    assert not bent.passed and bent.threshold == adequacy.CURVATURE_T and "quadratic term" in bent.reason
    drifting = adequacy.trend(np.arange(10), np.arange(10) * 0.01 + 1e-4 * np.cos(np.arange(10)), "mu")
    assert not drifting.passed and "drift" in drifting.reason
    blocks = adequacy.runs(np.repeat([1.0, -1.0], 30), "the model")
    assert not blocks.passed and blocks.statistic < adequacy.RUNS_Z
    details = adequacy.details([bent, drifting])
    assert details["adequate"] is False and details["adequacy_reason"].count(";") == 1
