"""Capsule displacement at chosen times of a run, without recording the run.

What a trial's comparison needs, many times over (Monte Carlo over the parameters): X_c
at the two ends of the measurement window of a run from rest. The periods are advanced
inside one compiled loop by the exact event-driven stepper, so a draw costs a fraction of
:func:`sim_bench.model.simulate.simulate`.
"""

from __future__ import annotations

import math

import numpy as np
from numba import njit

from sim_bench.model.modes import pack
from sim_bench.model.state import kernel_state
from sim_bench.model.stepper import EVENT_COLUMNS, OK, SEGMENT_COLUMNS, advance_period, initial_mode
from sim_bench.params import Excitation, ModelParams


@njit(cache=True, nogil=True)
def _positions(p, period, duty, force, u, fe0, times, out):
    """X_c [m] at sorted ``times`` [s] into ``out``; the status of the stepper (OK or not)."""
    mode = np.zeros(2, dtype=np.int64)
    initial_mode(p, u, mode)
    cur = np.array([fe0])
    stats = np.zeros(0)
    jac = np.zeros((0, 0))
    segments = np.zeros((0, SEGMENT_COLUMNS))
    events = np.zeros((0, EVENT_COLUMNS))
    counts = np.zeros(2, dtype=np.int64)
    done = 0
    for i in range(times.shape[0]):
        whole = int(math.floor(times[i] / period + 1e-12))
        while done < whole:
            status = advance_period(p, period, duty, force, u, mode, cur, done * period, period, stats, jac, segments,
                                    events, counts)
            if status != OK:
                return status
            done += 1
        phase = times[i] - whole * period
        if phase <= 0.0:
            out[i] = u[2]
            continue
        v = u.copy()
        m = mode.copy()
        c = cur.copy()
        status = advance_period(p, period, duty, force, v, m, c, whole * period, phase, stats, jac, segments, events,
                                counts)
        if status != OK:
            return status
        out[i] = v[2]
    return OK


def capsule_positions(params: ModelParams, excitation: Excitation, times, x0=None, initial_force: float = 0.0) -> np.ndarray:
    """X_c [m] at ``times`` [s] (sorted, >= 0) of a run from x0 = (Xm, Vm, Xc, Vc) (rest if
    None) with the forcing switched on at t = 0 and excitation force ``initial_force`` [N]
    then (0: a coil switched on from rest); the same values :func:`simulate` gives there."""
    times = np.asarray(times, dtype=float)
    if times.ndim != 1 or not np.all(np.isfinite(times)) or np.any(times < 0) or np.any(np.diff(times) < 0):
        raise ValueError(f"times must be sorted, finite and >= 0 s, got {times!r}")
    p = pack(params, excitation.force, excitation.time_constant)
    out = np.empty(times.size)
    status = _positions(p, excitation.period, excitation.duty, excitation.force, kernel_state(x0), float(initial_force),
                        times, out)
    if status != OK:
        raise RuntimeError("mode switches chatter without time advancing")
    return out


def window_velocity(params: ModelParams, excitation: Excitation, window: tuple[float, float]) -> float:
    """V_avg [m/s] by eq. 14 over ``window`` = (t0, t1) [s] of a run from rest with the coil
    switched on at t = 0: (X_c(t1) - X_c(t0)) / (t1 - t0), as the tracker measures it."""
    t0, t1 = window
    if not t1 > t0:
        raise ValueError(f"window must end after it starts, got {window!r} s")
    x0, x1 = capsule_positions(params, excitation, [t0, t1])
    return float((x1 - x0) / (t1 - t0))
