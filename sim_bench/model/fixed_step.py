"""One fixed time step of the capsule model with Coulomb or velocity-dependent friction.

Semi-implicit Euler with the stick–slip switch resolved per step: the twin's world
(``sim_bench.world``) and the velocity-law model (``sim_bench.model.velocity_law``)
advance the capsule with it. The exact event-driven solver does not apply once the
sliding friction depends on the speed.
"""

from __future__ import annotations

import numba


@numba.njit(cache=True, nogil=True)
def capsule_step(xc, vc, xm, vm, force, h, phys, friction):
    """(xc, vc, xm, vm) [m, m/s] after a step of ``h`` [s] with excitation ``force`` [N].

    ``phys`` = [Mm, Mc, k, c, k1, k2, G1, G2, break-away friction] (SI); ``friction`` =
    [velocity law on?, a, b, c]: sliding friction a·|Vc|^b + c [N] when on, else the
    break-away value (Coulomb). A capsule at rest slips once the spring and stop force
    exceeds the break-away friction, and stops where its velocity changes sign.
    """
    mm, mc, k, c, k1, k2, g1, g2, fs = phys[0], phys[1], phys[2], phys[3], phys[4], phys[5], phys[6], phys[7], phys[8]
    use_velocity, fa, fb, fc = friction[0] > 0, friction[1], friction[2], friction[3]
    xr = xm - xc
    vr = vm - vc
    fi = k * xr + c * vr
    if xr >= g1:
        fi += k1 * (xr - g1)
    elif xr <= -g2:
        fi += k2 * (xr + g2)
    am = (force - fi) / mm
    if vc == 0.0:
        if abs(fi) <= fs:
            ac = 0.0
        else:
            direction = 1.0 if fi > 0 else -1.0
            kinetic = fc if use_velocity else fs
            ac = (fi - direction * kinetic) / mc
    else:
        speed = abs(vc)
        kinetic = (fa * speed**fb + fc) if use_velocity else fs
        ac = (fi - (kinetic if vc > 0 else -kinetic)) / mc
    vm += am * h
    vc_new = vc + ac * h
    if vc != 0.0 and vc_new * vc <= 0.0:
        vc_new = 0.0
    vc = vc_new
    xm += vm * h
    xc += vc * h
    return xc, vc, xm, vm
