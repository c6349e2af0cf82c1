"""The twin's friction disturbances: a step in time and a patch along the path, off by default."""

import numpy as np
import pytest
from pydantic import ValidationError

from rig.config import load_rig_config
from sim_bench.coil import CoilDrive
from sim_bench.model import steady_state
from sim_bench.params import Excitation, ModelParams
from sim_bench.world import SquareWaveDrive, World, WorldConfig

IDEAL = dict(friction="coulomb", falloff="none", coil_dynamics=False, scatter=0.0, trial_scatter=0.0)
COIL = CoilDrive()
PERIOD, DUTY, FORCE = 40e-3, 0.8, 6.8e-3


def world(**config):
    config = WorldConfig(**config)
    volts = FORCE * COIL.coil_resistance / abs(float(COIL.force_per_amp(config.coil_distance)))
    return World(config, COIL, SquareWaveDrive(PERIOD, DUTY, volts), 0.0)


def speed(w, t0, t1):
    x = w.capsule_position(np.array([t0, t1]))
    return (x[1] - x[0]) / (t1 - t0)


def test_the_disturbances_are_off_by_default():
    plain, explicit = world(), world(friction_step_time_s=1.0, friction_step_factor=1.0, friction_patch_start_m=0.0,
                                     friction_patch_end_m=0.01, friction_patch_factor=1.0)
    assert np.array_equal(plain.capsule_position(np.linspace(0, 2, 50)), explicit.capsule_position(np.linspace(0, 2, 50)))


def test_after_a_friction_step_the_world_follows_the_model_with_the_higher_friction():
    stepped = world(**IDEAL, friction_step_time_s=2.0, friction_step_factor=1.15)
    before = steady_state(ModelParams(), Excitation(period=PERIOD, duty=DUTY, force=FORCE))
    after = steady_state(ModelParams(mu=ModelParams().mu * 1.15), Excitation(period=PERIOD, duty=DUTY, force=FORCE))
    assert after.velocity < 0.9 * before.velocity
    assert speed(stepped, 40 * PERIOD, 50 * PERIOD) == pytest.approx(before.velocity, rel=0.01)
    assert speed(stepped, 2.0 + 20 * PERIOD, 2.0 + 60 * PERIOD) == pytest.approx(after.velocity, rel=0.01)


def test_the_step_scales_the_sliding_friction_law_as_well_as_the_break_away():
    law = dict(friction="velocity", falloff="none", coil_dynamics=False, scatter=0.0, trial_scatter=0.0)
    stepped = world(**law, friction_step_factor=1.2)
    params = ModelParams()
    scaled = world(**law, params=ModelParams(mu=params.mu * 1.2), friction_gain_mN=8.778 * 1.2,
                   friction_offset_mN=2.518 * 1.2)
    assert speed(stepped, 0.5, 2.0) == pytest.approx(speed(scaled, 0.5, 2.0), rel=1e-3)
    assert speed(stepped, 0.5, 2.0) < 0.9 * speed(world(**law), 0.5, 2.0)


def test_the_step_counts_from_the_capsule_being_put_on_its_start_mark():
    w = world(**IDEAL, friction_step_time_s=1.5, friction_step_factor=1.3)
    w.reset(3.0)
    assert speed(w, 3.0 + 20 * PERIOD, 4.4) == pytest.approx(speed(world(**IDEAL), 20 * PERIOD, 1.4), rel=0.01)
    assert speed(w, 4.5 + 20 * PERIOD, 6.5) < 0.9 * speed(world(**IDEAL), 20 * PERIOD, 1.4)


def test_a_patch_slows_the_capsule_only_while_it_crosses_it():
    patched = world(**IDEAL, friction_patch_start_m=2e-3, friction_patch_end_m=4e-3, friction_patch_factor=1.3)
    patched.advance_to(6.0)
    rows = patched.trajectory()
    t, x = rows[:, 0], rows[:, 1]

    def crossing(a, b):
        """Least-squares speed [m/s] while the capsule is between a and b [m]."""
        inside = (x >= a) & (x < b)
        return np.polyfit(t[inside], x[inside], 1)[0]

    nominal = steady_state(ModelParams(), Excitation(period=PERIOD, duty=DUTY, force=FORCE)).velocity
    inside = steady_state(ModelParams(mu=ModelParams().mu * 1.3), Excitation(period=PERIOD, duty=DUTY, force=FORCE)).velocity
    assert inside < 0.8 * nominal and x[-1] > 8e-3
    assert crossing(0.3e-3, 1.9e-3) == pytest.approx(nominal, rel=0.03)
    assert crossing(2.3e-3, 3.7e-3) == pytest.approx(inside, rel=0.03)
    assert crossing(4.5e-3, 8e-3) == pytest.approx(nominal, rel=0.03)

@pytest.mark.parametrize("fields, message", [
    (dict(friction_patch_factor=1.3, friction_patch_start_m=4e-3, friction_patch_end_m=2e-3), "must exceed"),
    (dict(friction_step_factor=0.0), "greater than 0"),
    (dict(friction_step_time_s=-1.0), "greater than or equal to 0"),
    (dict(friction_patch_factor=float("nan"), friction_patch_end_m=1e-3), "finite"),
])
def test_impossible_disturbances_are_refused(fields, message):
    with pytest.raises(ValidationError, match=message):
        WorldConfig(**fields)


def test_the_rig_configuration_carries_them_to_the_twin(tmp_path):
    path = tmp_path / "twin.toml"
    path.write_text("[twin]\nworld = { friction_step_time_s = 4.0, friction_step_factor = 1.15, "
                    "friction_patch_start_m = 0.01, friction_patch_end_m = 0.02, friction_patch_factor = 0.8 }\n")
    config = WorldConfig(**load_rig_config(path).twin.world)
    assert config.disturbance().tolist() == [4.0, 1.15, 0.01, 0.02, 0.8]
