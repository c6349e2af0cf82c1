"""The capsule model with velocity-dependent sliding friction, at chosen times of a run from rest.

Paper §2.2 names the intestinal friction measured on a cut-open intestine,
F_f = a·|V_c|^b + c (8.778·|V|^0.25 + 2.518 with F_f in mN and V_c in m/s), and uses
Coulomb friction instead. With this law the modes are no longer linear, so the run is
integrated with fixed steps (:func:`sim_bench.model.fixed_step.capsule_step`, as the
twin's world is), the excitation (rectangle or RL current) exact per step; X_c at the
requested times is interpolated linearly between steps.

The scheme is first order: over a 1.6 s run at T = 20–70 ms (D = 0.8, P_d = 7.1 mN, k =
74.4 N/m, μ = 0.21) X_c differs from a 1.25 µs integration by up to 14 µm at 20 µs steps
and 2 µm at 5 µs, except where an early stick–slip switch falls the other way below
2.5 µs (T = 30 ms: 13 µm at every step from 2.5 to 20 µs).
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
from numba import njit

from sim_bench.model.fixed_step import capsule_step
from sim_bench.params import Excitation, ModelParams

STEP_S = 5e-6
"""Default integration step [s], the twin world's: over 200 steps per contact oscillation of the stiffer stop."""

PAPER_GAIN = 8.778e-3
PAPER_EXPONENT = 0.25
PAPER_OFFSET = 2.518e-3
REFERENCE_SPEED = 0.01
"""The paper's law [N, m/s] and the speed [m/s] at which the twin's default scales it to P_f."""


@dataclass(frozen=True)
class VelocityLaw:
    """Sliding friction gain·|V_c|^exponent + offset [N with V_c in m/s]; break-away from rest at P_f."""

    gain: float
    exponent: float
    offset: float

    @classmethod
    def scaled_to(cls, params: ModelParams) -> "VelocityLaw":
        """The paper's law scaled to equal P_f = mu (Mm + Mc) g at 0.01 m/s (the twin's default)."""
        scale = params.friction_force / (PAPER_GAIN * REFERENCE_SPEED**PAPER_EXPONENT + PAPER_OFFSET)
        return cls(PAPER_GAIN * scale, PAPER_EXPONENT, PAPER_OFFSET * scale)


@njit(cache=True, nogil=True)
def _positions(phys, friction, period, duty, force, tau, dt, times, out):
    """X_c [m] at sorted ``times`` [s] into ``out``, from rest with the coil current 0 at t = 0."""
    xc = vc = xm = vm = 0.0
    current = 0.0
    t = 0.0
    index = 0
    n = times.shape[0]
    while index < n and times[index] <= 0.0:
        out[index] = 0.0
        index += 1
    cycle = 0
    while index < n:
        start = cycle * period
        for part in range(2):
            t0 = start if part == 0 else start + duty * period
            t1 = start + duty * period if part == 0 else start + period
            target = force if part == 0 else 0.0
            steps = max(1, int(math.ceil((t1 - t0) / dt - 1e-9)))
            h = (t1 - t0) / steps
            decay = math.exp(-h / tau) if tau > 0.0 else 0.0
            for _ in range(steps):
                if tau > 0.0:
                    applied = target + (current - target) * (1.0 - decay) * tau / h
                    current = target + (current - target) * decay
                else:
                    applied = target
                    current = target
                before = xc
                xc, vc, xm, vm = capsule_step(xc, vc, xm, vm, applied, h, phys, friction)
                t_next = t + h
                while index < n and times[index] <= t_next + 1e-12:
                    out[index] = before + (xc - before) * (times[index] - t) / h
                    index += 1
                t = t_next
                if index >= n:
                    return
        cycle += 1


def velocity_law_positions(params: ModelParams, excitation: Excitation, law: VelocityLaw, times,
                           step: float = STEP_S) -> np.ndarray:
    """X_c [m] at ``times`` [s] (sorted, finite) of a run from rest with the forcing switched
    on at t = 0 (coil current 0 then), sliding friction by ``law``, steps of ``step`` [s]."""
    times = np.asarray(times, dtype=float)
    if times.ndim != 1 or not np.all(np.isfinite(times)) or np.any(np.diff(times) < 0):
        raise ValueError(f"times must be sorted and finite, got {times!r}")
    phys = np.array([params.m_magnet, params.m_capsule, params.k, params.c, params.k1, params.k2, params.gap1, params.gap2,
                     params.friction_force])
    friction = np.array([1.0, law.gain, law.exponent, law.offset])
    out = np.empty(times.size)
    _positions(phys, friction, excitation.period, excitation.duty, excitation.force, excitation.time_constant, float(step),
               times, out)
    return out
