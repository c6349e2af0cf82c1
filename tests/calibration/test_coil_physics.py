import math

import numpy as np
import pytest
from scipy.integrate import dblquad, quad

from sim_bench.coil import (
    MU0,
    NOMINAL_MAGNET_POSITION,
    AxialMagnet,
    CoilDrive,
    SolenoidGeometry,
    awg26_resistance_per_metre,
    on_phase_current_factor,
    pull_per_amp,
    rl_current,
)

GEOMETRY = SolenoidGeometry()


@pytest.mark.parametrize("z", [0.0, 0.004, 0.02, 0.05])
def test_field_matches_biot_savart_integral_over_the_winding(z):
    density = GEOMETRY.turns / ((GEOMETRY.outer_radius - GEOMETRY.inner_radius) * GEOMETRY.length)
    loops = dblquad(lambda r, zp: MU0 * r**2 / (2 * (r**2 + (z - zp) ** 2) ** 1.5),
                    -GEOMETRY.length / 2, GEOMETRY.length / 2, GEOMETRY.inner_radius, GEOMETRY.outer_radius)[0]
    assert GEOMETRY.field_per_amp(z) == pytest.approx(density * loops, rel=1e-9)


def test_gradient_is_the_derivative_of_the_field():
    z = np.linspace(-0.06, 0.06, 25)
    h = 1e-7
    numeric = (GEOMETRY.field_per_amp(z + h) - GEOMETRY.field_per_amp(z - h)) / (2 * h)
    assert np.allclose(GEOMETRY.gradient_per_amp(z), numeric, rtol=1e-6, atol=1e-9)


def test_far_field_is_that_of_a_dipole():
    r1, r2 = GEOMETRY.inner_radius, GEOMETRY.outer_radius
    coil_moment_per_amp = GEOMETRY.turns * math.pi * (r1**2 + r1 * r2 + r2**2) / 3  # N pi <r^2>
    z = 1.0
    assert GEOMETRY.field_per_amp(z) == pytest.approx(MU0 * coil_moment_per_amp / (2 * math.pi * z**3), rel=1e-3)


def test_cylinder_force_is_the_length_averaged_dipole_force():
    z = 0.035
    cylinder = pull_per_amp(GEOMETRY, AxialMagnet(0.2, 6e-3), z)
    averaged = -0.2 * quad(lambda s: GEOMETRY.gradient_per_amp(s), z - 3e-3, z + 3e-3)[0] / 6e-3
    dipole = pull_per_amp(GEOMETRY, AxialMagnet(0.2, 0.0), z)
    assert cylinder == pytest.approx(averaged, rel=1e-9)
    assert cylinder == pytest.approx(dipole, rel=0.02)
    assert pull_per_amp(GEOMETRY, AxialMagnet(0.2, 6e-3), -z) == pytest.approx(cylinder)


def test_bench_coil_is_plausible_for_912_turns_of_26_awg():
    drive = CoilDrive()
    assert awg26_resistance_per_metre() == pytest.approx(0.1339, rel=0.01)
    assert 8.0 < GEOMETRY.resistance < 14.0
    winding_area = (GEOMETRY.outer_radius - GEOMETRY.inner_radius) * GEOMETRY.length
    assert 0.7 < GEOMETRY.turns * 0.455e-3**2 / winding_area < 0.9  # fill factor of enamelled wire
    force = drive.force(NOMINAL_MAGNET_POSITION, 0.3)
    assert 4e-3 < force < 10e-3  # a few hundred mA give the paper's P_d of a few mN
    assert 0.5e-3 < drive.time_constant < 3e-3


def test_rl_current_rises_to_v_over_r():
    t = np.array([0.0, 1e-3, 1.0])
    i = rl_current(t, 10.0, 10.0, 0.01)
    assert i[0] == 0.0 and i[1] == pytest.approx(1 - math.exp(-1)) and i[2] == pytest.approx(1.0)


def test_on_phase_factor_is_the_mean_of_the_rise():
    r, inductance, on = 10.0, 0.02, 5e-3
    mean = quad(lambda t: rl_current(t, 1.0, r, inductance), 0, on)[0] / on
    assert on_phase_current_factor(r, inductance, on) * 1.0 / r == pytest.approx(mean, rel=1e-9)


def test_periodic_factor_matches_a_stepped_square_wave():
    r, inductance, period, duty = 10.0, 0.02, 6e-3, 0.5
    i, dt, on_sum, on_n = 0.0, 1e-7, 0.0, 0
    for n in range(int(20 * period / dt)):
        t = (n * dt) % period
        v = 1.0 if t < duty * period else 0.0
        i += dt * (v - r * i) / inductance
        if n * dt > 19 * period and v > 0:
            on_sum += i
            on_n += 1
    expected = on_sum / on_n * r
    assert on_phase_current_factor(r, inductance, duty * period, period) == pytest.approx(expected, rel=2e-3)


def test_voltage_for_force_inverts_the_drive():
    drive = CoilDrive(resistance=11.0)
    on_time, period = 0.024, 0.030
    voltage = drive.voltage_for_force(6.8e-3, 0.04, on_time_s=on_time, period_s=period)
    mean_current = voltage / 11.0 * on_phase_current_factor(11.0, drive.coil_inductance, on_time, period)
    assert drive.force(0.04, mean_current) == pytest.approx(6.8e-3, rel=1e-12)
    settled = drive.voltage_for_force(6.8e-3, 0.04, basis="final")
    assert drive.force(0.04, settled / 11.0) == pytest.approx(6.8e-3) and settled < voltage


def test_voltage_for_force_refuses_what_the_supply_cannot_give():
    drive = CoilDrive()
    with pytest.raises(ValueError, match="outside the supply range 0.6-25.0 V"):
        drive.voltage_for_force(1.0, 0.04, basis="final")
    with pytest.raises(ValueError, match="on_time_s"):
        drive.voltage_for_force(5e-3, 0.04)
    with pytest.raises(ValueError, match="force must be"):
        drive.voltage_for_force(-1e-3, 0.04, basis="final")


def test_geometry_refuses_impossible_dimensions():
    with pytest.raises(ValueError, match="inner_radius"):
        SolenoidGeometry(inner_radius=0.03, outer_radius=0.02)
    with pytest.raises(ValueError, match="turns"):
        SolenoidGeometry(turns=0)
