"""The twin's world: exact against the paper's check values with its deviations off, and
really different from the model with them on."""

import numpy as np
import pytest

from sim_bench.coil import CoilDrive
from sim_bench.model import steady_state
from sim_bench.params import Excitation, ModelParams
from sim_bench.world import RecordedDrive, SquareWaveDrive, World, WorldConfig

IDEAL = dict(friction="coulomb", falloff="none", coil_dynamics=False, scatter=0.0, trial_scatter=0.0)
COIL = CoilDrive()


def ideal_volts(force, config):
    return force * COIL.coil_resistance / abs(float(COIL.force_per_amp(config.coil_distance)))


def velocity(world, t0, t1):
    x = world.capsule_position(np.array([t0, t1]))
    return (x[1] - x[0]) / (t1 - t0)


@pytest.mark.parametrize("period", [26.8390e-3, 32.4958e-3])
def test_ideal_world_gives_the_papers_check_points(period):
    config = WorldConfig(**IDEAL)
    world = World(config, COIL, SquareWaveDrive(period, 0.8, ideal_volts(6.8e-3, config)), 0.0)
    assert velocity(world, 20 * period, 60 * period) == pytest.approx(5.00e-3, rel=2e-3)


@pytest.mark.parametrize("period, duty, force", [(40e-3, 0.8, 6.8e-3), (50e-3, 0.3, 5.8e-3), (70e-3, 0.8, 6.8e-3)])
def test_ideal_world_agrees_with_the_model(period, duty, force):
    config = WorldConfig(**IDEAL)
    world = World(config, COIL, SquareWaveDrive(period, duty, ideal_volts(force, config)), 0.0)
    model = steady_state(ModelParams(), Excitation(period=period, duty=duty, force=force))
    n = 40 * model.multiplicity
    assert velocity(world, 40 * period, (40 + n) * period) == pytest.approx(model.velocity, rel=0.01, abs=2e-5)


def test_deviations_change_the_motion_and_are_seeded():
    period = 45e-3
    volts = COIL.voltage_for_force(6.8e-3, 0.04, on_time_s=0.8 * period, period_s=period)
    worlds = [World(WorldConfig(seed=seed), COIL, SquareWaveDrive(period, 0.8, volts), 0.0) for seed in (1, 1, 2)]
    v = [velocity(w, 0.5, 2.0) for w in worlds]
    ideal = World(WorldConfig(**IDEAL), COIL, SquareWaveDrive(period, 0.8, ideal_volts(6.8e-3, WorldConfig())), 0.0)
    assert v[0] == v[1] != v[2]
    assert abs(v[0] - velocity(ideal, 0.5, 2.0)) > 5e-4


def test_force_falls_as_the_capsule_moves_away():
    config = WorldConfig(scatter=0.0, trial_scatter=0.0, coil_dynamics=False)
    world = World(config, COIL, SquareWaveDrive(30e-3, 0.8, ideal_volts(6.8e-3, config)), 0.0)
    world.advance_to(3.0)
    rows = world.trajectory()
    on = rows[rows[:, 3] > 0]
    xm = on[:, 1] + on[:, 2]
    expected = 6.8e-3 * np.exp(-xm / config.falloff_length)
    assert np.allclose(on[:, 3], expected, rtol=1e-3)
    assert on[-1, 1] > 5e-3 and on[-1, 3] < 0.95 * 6.8e-3


def test_recorded_drive_follows_pwm_and_supply():
    drive = RecordedDrive(lambda since: [(0.0, 0), (1.0, 1), (1.5, 0), (2.0, 1)], lambda since: [(0.0, 0.0), (0.5, 3.0), (1.8, 4.0)])
    assert drive.segments(0.2, 3.0) == [(0.2, 0.0), (1.0, 3.0), (1.5, 0.0), (2.0, 4.0)]
    assert drive.segments(1.2, 1.4) == [(1.2, 3.0)]


def test_coil_current_rises_with_the_winding_time_constant():
    config = WorldConfig(scatter=0.0, trial_scatter=0.0, falloff="none", record_dt=1e-5)
    world = World(config, COIL, SquareWaveDrive(0.1, 0.5, 5.0, cycles=1), 0.0)
    world.advance_to(0.05)
    rows = world.trajectory()
    tau = COIL.time_constant
    final = 5.0 / COIL.coil_resistance * abs(float(COIL.force_per_amp(config.coil_distance)))
    at_tau = np.interp(tau, rows[:, 0], rows[:, 3])
    assert at_tau == pytest.approx(final * (1 - np.exp(-1)), rel=0.01)


def test_coil_falloff_follows_the_coil_model_at_the_magnets_distance():
    config = WorldConfig(scatter=0.0, trial_scatter=0.0, coil_dynamics=False, falloff="coil")
    world = World(config, COIL, SquareWaveDrive(30e-3, 0.8, ideal_volts(6.8e-3, config)), 0.0)
    world.advance_to(1.5)
    on = world.trajectory()
    on = on[on[:, 3] > 0]
    xm = on[:, 1] + on[:, 2]
    current = ideal_volts(6.8e-3, config) / COIL.coil_resistance
    assert np.allclose(on[:, 3], current * np.abs(COIL.force_per_amp(config.coil_distance + xm)), rtol=1e-3)


def test_a_reset_after_an_idle_spell_coasts_and_one_after_a_drive_integrates_it(monkeypatch):
    config = WorldConfig(scatter=0.0, trial_scatter=0.0, falloff="none")
    world = World(config, COIL, SquareWaveDrive(0.03, 0.5, 5.0, cycles=3), 0.0)
    steps = []
    integrate = world._run_integrator
    monkeypatch.setattr(world, "_run_integrator", lambda *a: steps.append(a[1:3]) or integrate(*a))
    world.reset(0.2)
    assert steps and steps[-1][1] == pytest.approx(0.2)
    current = world._state[4]
    steps.clear()
    world.reset(300.0)
    assert steps == [] and world.time == 300.0 and world.trajectory().shape[0] == 0
    assert world._state[4] == pytest.approx(current * np.exp(-(300.0 - 0.2) / COIL.time_constant), abs=1e-300)
    assert world.capsule_position(300.01)[0] == pytest.approx(0.0)


def test_a_windowed_record_lets_old_rows_go_and_keeps_the_history():
    drive = SquareWaveDrive(35e-3, 0.8, ideal_volts(6.8e-3, WorldConfig()))
    full = World(WorldConfig(seed=3), COIL, drive, 0.0)
    windowed = World(WorldConfig(seed=3, record_window_s=1.0), COIL, drive, 0.0)
    for t in np.arange(0.1, 6.0, 1 / 60):              # as a camera reads it, frame by frame
        assert windowed.capsule_position(t)[0] == full.capsule_position(t)[0]
    rows, kept = full.trajectory(), windowed.trajectory()
    assert 1.0 <= kept[-1, 0] - kept[0, 0] <= 2.0 and np.array_equal(kept, rows[-kept.shape[0]:])
    history = windowed.history()
    assert np.array_equal(history, rows[::8]) and np.array_equal(history, full.history())
    old = np.array([0.5, 1.25, 2.0])
    assert np.allclose(windowed.capsule_position(old), full.capsule_position(old), atol=2e-6)
