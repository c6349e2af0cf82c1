"""Continuation under the RL excitation: exact sensitivities of the map against finite differences."""

import numpy as np
import pytest

from sim_bench.coil import CoilDrive
from sim_bench.continuation import continue_orbits
from sim_bench.continuation.analysis import orbit_from_steady_state
from sim_bench.continuation.shooting import ShootingMap
from sim_bench.model import steady_state
from sim_bench.params import Excitation, ModelParams

TAU = CoilDrive().time_constant

# (T, D, P_d): k2 contact, forward sliding without contact, period 2, backward, stuck
POINTS = (
    (0.026839, 0.8, 6.8e-3, 1),
    (0.0324958, 0.8, 6.8e-3, 1),
    (0.02915, 0.8, 6.8e-3, 2),
    (0.050, 0.3, 5.8e-3, 1),
    (0.020, 0.8, 6.8e-3, 1),
)


def _central(f, x, h):
    return (f(x + h) - f(x - h)) / (2 * h)


@pytest.mark.parametrize("period, duty, force, n", POINTS)
def test_rl_map_derivatives_match_finite_differences(period, duty, force, n):
    shooting = ShootingMap(ModelParams(), TAU)
    lam = np.array([period, duty, force])
    orbit = orbit_from_steady_state(shooting, lam)
    assert orbit.multiplicity == n
    # a point off the orbit, so no derivative vanishes by symmetry
    z = orbit.z * (1 + 1e-4) + np.array([1e-7, 1e-5, 0.0])
    ev = shooting.evaluate(z, lam, n)
    assert ev.modes == shooting.evaluate(z, lam * (1 + 1e-7), n).modes
    scales = ev.scales
    for j, h in enumerate((1e-7 * period, 1e-6, 1e-6 * force)):
        def image(x, j=j):
            lam2 = lam.copy()
            lam2[j] = x
            e = shooting.evaluate(z, lam2, n)
            return np.append(e.image, e.displacement)

        fd = _central(image, lam[j], h)
        exact = np.append(ev.parameter_jacobian[:, j], ev.displacement_gradient[3 + j])
        err = np.abs(exact - fd) / (np.append(scales, 1e-3) / lam[j])
        assert np.max(err) < 1e-5, (j, exact, fd)
    for j in range(3):
        h = 1e-8 * scales[j]
        if orbit.z[2] == 0.0 and j == 2:
            continue  # a stuck start: dVc is not a smooth direction (start_jacobian)
        def image_z(x, j=j):
            z2 = z.copy()
            z2[j] = x
            e = shooting.evaluate(z2, lam, n)
            return np.append(e.image, e.displacement)

        fd = _central(image_z, z[j], h)
        exact = np.append(ev.monodromy[:, j], ev.displacement_gradient[j])
        err = np.abs(exact - fd) * scales[j] / np.append(scales, 1e-3)
        assert np.max(err) < 1e-5, (j, exact, fd)


def test_rl_derivatives_differ_from_the_rectangles():
    lam = np.array([0.026839, 0.8, 6.8e-3])
    rect = orbit_from_steady_state(ShootingMap(ModelParams()), lam)
    rl = ShootingMap(ModelParams(), TAU).evaluate(rect.z, lam)
    rect_at = ShootingMap(ModelParams()).evaluate(rect.z, lam)
    assert not np.allclose(rl.parameter_jacobian, rect_at.parameter_jacobian, rtol=1e-2)


def test_rl_continuation_follows_the_steady_states():
    params = ModelParams()
    ex = Excitation(period=0.026, duty=0.8, force=6.8e-3, time_constant=TAU)
    result = continue_orbits(params, ex, "period", (0.026, 0.0275), max_multiplicity=1)
    points = [p for br in result.branches for p in br.points]
    assert len(points) >= 3
    for p in points[:: max(1, len(points) // 4)]:
        ev = p.evaluation
        assert ev.residual_norm < 1e-9
        if p.stable and ev.multiplicity == 1:
            s = steady_state(params, Excitation(period=float(ev.parameters[0]), duty=0.8, force=6.8e-3, time_constant=TAU))
            if s.multiplicity == 1:
                assert ev.velocity == pytest.approx(s.velocity, rel=1e-7, abs=1e-12)
