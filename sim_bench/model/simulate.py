"""Time series of the capsule model from a start state, with every mode switch listed."""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
from numba import njit

from sim_bench.model.modes import P_TAU, interaction_force, mode_code, pack, propagate_drive
from sim_bench.model.state import kernel_state, public_state
from sim_bench.model.stepper import (
    EVENT_COLUMNS,
    EVENT_NAMES,
    OK,
    SEGMENT_COLUMNS,
    advance_period,
    initial_mode,
)
from sim_bench.params import Excitation, ModelParams

INITIAL_ROWS = 256


@dataclass(frozen=True)
class Event:
    """A mode switch at ``time`` [s]: ``kind`` (see EVENT_NAMES) and Table 1 mode codes."""

    time: float
    kind: str
    mode_before: int
    mode_after: int


@dataclass(frozen=True)
class SimulationResult:
    """Solution on the time grid ``t`` [s]: displacements xc, xm [m], velocities vc, vm [m/s],
    Table 1 mode code ``mode``, interaction force ``fmc`` [N]; ``events`` in time order,
    ``final_state`` (Xm, Vm, Xc, Vc) at t_end; excitation force ``fe`` [N] on the grid and
    ``final_force`` [N] at t_end."""

    t: np.ndarray
    xc: np.ndarray
    xm: np.ndarray
    vc: np.ndarray
    vm: np.ndarray
    mode: np.ndarray
    fmc: np.ndarray
    events: list[Event]
    final_state: np.ndarray
    fe: np.ndarray | None = None
    final_force: float = 0.0


@njit(cache=True, nogil=True)
def sample_segments(p, force, segments, times, out):
    """Evaluate recorded segments at sorted ``times``: out rows (Xr, Vr, Xc, Vc, mode, fmc, Fe)."""
    u = np.empty(4)
    nxt = np.empty(4)
    j = 0
    n_seg = segments.shape[0]
    for i in range(times.shape[0]):
        t = times[i]
        while j + 1 < n_seg and segments[j + 1, 0] <= t:
            j += 1
        for c in range(4):
            u[c] = segments[j, 1 + c]
        contact = int(segments[j, 5])
        slip = int(segments[j, 6])
        forcing = int(segments[j, 7])
        fe = force if forcing == 1 else 0.0
        dt = t - segments[j, 0]
        amp = segments[j, 8] - fe if p[P_TAU] > 0.0 else 0.0
        propagate_drive(p, contact, slip, fe, amp, u, dt, nxt)
        for c in range(4):
            out[i, c] = nxt[c]
        out[i, 4] = mode_code(contact, slip, forcing)
        out[i, 5] = interaction_force(p, contact, nxt[0], nxt[1])
        out[i, 6] = fe + amp * math.exp(-dt / p[P_TAU]) if amp != 0.0 else fe


def _record_run(p, excitation: Excitation, u: np.ndarray, t_end: float, fe0: float = 0.0):
    """All segments and events from t = 0 to t_end with excitation force fe0 [N] at t = 0;
    returns (segments, events, final u, final excitation force [N])."""
    period, duty, force = excitation.period, excitation.duty, excitation.force
    cur = np.array([float(fe0)])
    mode = np.zeros(2, dtype=np.int64)
    initial_mode(p, u, mode)
    seg_parts, ev_parts = [], []
    stats = np.zeros(0)
    jac = np.zeros((0, 0))
    n_periods = max(1, math.ceil(t_end / period - 1e-12))
    rows = INITIAL_ROWS
    for k in range(n_periods):
        t0 = k * period
        stop = t_end - t0
        if stop >= period * (1.0 - 1e-12):
            stop = period
        while True:
            u_try, mode_try, cur_try = u.copy(), mode.copy(), cur.copy()
            segments = np.empty((rows, SEGMENT_COLUMNS))
            events = np.empty((rows, EVENT_COLUMNS))
            counts = np.zeros(2, dtype=np.int64)
            status = advance_period(
                p, period, duty, force, u_try, mode_try, cur_try, t0, stop, stats, jac, segments, events, counts
            )
            if status != OK:
                raise RuntimeError(f"mode switches chatter without time advancing near t = {t0:.6g} s")
            if counts[0] <= rows and counts[1] <= rows:
                break
            rows = 2 * int(max(counts[0], counts[1]))
        u, mode, cur = u_try, mode_try, cur_try
        seg_parts.append(segments[: counts[0]])
        ev_parts.append(events[: counts[1]])
    return np.concatenate(seg_parts), np.concatenate(ev_parts), u, float(cur[0])


def simulate(
    params: ModelParams,
    excitation: Excitation,
    t_end: float,
    x0=None,
    sample_rate: float | None = None,
    initial_force: float = 0.0,
) -> SimulationResult:
    """Solve the model from x0 = (Xm, Vm, Xc, Vc) at t = 0 (rest if None) to t_end [s].

    With ``sample_rate`` [Hz] the series is on the grid k / sample_rate; without, it
    holds the state at the start of every mode segment and at t_end, so it is exact
    at every event.  Forcing switches on at t = 0.  Under the RL excitation
    (``excitation.time_constant`` > 0) ``initial_force`` [N] is the excitation force
    (coil current times pull per ampere) at t = 0: 0 for a coil switched on from rest,
    ``excitation.periodic_forces[0]`` to continue a steady orbit; the rectangle ignores it.
    """
    if not (t_end > 0 and math.isfinite(t_end)):
        raise ValueError(f"t_end must be a positive number of seconds, got {t_end!r}")
    if sample_rate is not None and not (sample_rate > 0 and math.isfinite(sample_rate)):
        raise ValueError(f"sample_rate must be positive [Hz], got {sample_rate!r}")
    if not (initial_force >= 0 and math.isfinite(initial_force)):
        raise ValueError(f"initial_force must be a finite number >= 0 N, got {initial_force!r}")
    p = pack(params, excitation.force, excitation.time_constant)
    segments, events, u_end, fe_end = _record_run(p, excitation, kernel_state(x0), float(t_end), initial_force)
    if sample_rate is None:
        times = np.append(segments[:, 0], t_end)
        samples = np.empty((times.size, 7))
        sample_segments(p, excitation.force, segments, times[-1:], samples[-1:])
        samples[:-1, :4] = segments[:, 1:5]
        samples[:-1, 4] = 6 * segments[:, 5] + 2 * segments[:, 6] + segments[:, 7]
        samples[:-1, 5] = [interaction_force(p, int(c), xr, vr) for c, xr, vr in segments[:, [5, 1, 2]]]
        samples[:-1, 6] = segments[:, 8]
    else:
        times = np.arange(0, math.floor(t_end * sample_rate + 1e-9) + 1) / sample_rate
        samples = np.empty((times.size, 7))
        sample_segments(p, excitation.force, segments, times, samples)
    xr, vr, xc, vc = samples[:, 0], samples[:, 1], samples[:, 2], samples[:, 3]
    event_list = [Event(float(e[0]), EVENT_NAMES[int(e[1])], int(e[2]), int(e[3])) for e in events]
    return SimulationResult(
        t=times,
        xc=xc,
        xm=xc + xr,
        vc=vc,
        vm=vc + vr,
        mode=samples[:, 4].astype(np.int64),
        fmc=samples[:, 5],
        events=event_list,
        final_state=public_state(u_end),
        fe=samples[:, 6],
        final_force=fe_end if excitation.time_constant > 0 else float(samples[-1, 6]),
    )
