"""Impacting or not, from the capsule's tracked displacement alone (paper Fig. 16).

With the back stop at G2 = 0 (Table 2) the inner magnet can pull the capsule backwards
only by striking that stop: without contact the interaction force k·Xr + c·Vr stays
above -P_f (Xr >= 0 and c·|Vr| is a few per cent of P_f), so the capsule moves forwards
or sticks, and its displacement over a cycle never decreases. An impact on k2 pushes
the capsule back with a force many times P_f, a backward step at a fixed phase of the
drive. The detector looks for that step.

Method. The window's frames are cut into excitation cycles (t = 0 is the first pulse)
and each cycle into ``PHASE_BINS`` equal phase bins; a cell is the mean position of the
frames of one bin in one cycle. For every ordered pair of bins (a, b), b after a and
less than one period later (b in the next cycle when it comes earlier in the phase),
the per-cycle drop x(a) - x(b) is averaged over the cycles; its standard error comes
from the cycle-to-cycle scatter, so tracking noise, slow drifts of the orbit and the
motion inside a bin are all in it. The largest drop in units of its standard error is
tested one-sided (Student t, Bonferroni over the PHASE_BINS·(PHASE_BINS - 1) pairs)
against "the capsule never moves backwards": impacting when p < ``SIGNIFICANCE``.
A non-impacting verdict is given only when the same data would have revealed a
backward step of ``REFERENCE_STEP`` (the smallest that impacts produce on the twin's
Fig. 16 grid) with probability >= 0.5; otherwise the answer is None.

Minimum frame rate: ``FRAMES_PER_PERIOD`` frames per excitation period
(:func:`min_frame_rate_hz`), found on the twin's Fig. 16 grid: with fewer, some cycles
leave phase bins empty or the cells get too noisy, and impacting orbits are missed.
The duty cycle does not change it. A grazing orbit whose magnet touches the stop by
less than a micrometre moves the capsule back by a few micrometres and is reported
non-impacting; no camera of the bench resolves it.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
from scipy import stats

PHASE_BINS = 12
FRAMES_PER_PERIOD = 18.0
MIN_CYCLES = 6
SIGNIFICANCE = 1e-3
REFERENCE_STEP = 10e-6
STANDARD_ERROR_FLOOR = 1e-9
RATE_TOLERANCE = 0.01


@dataclass(frozen=True)
class RegimeEstimate:
    """Whether the magnet struck an end stop during the window, judged from the capsule.

    ``impacting``: True, False, or None when the data cannot tell (``reason`` says why).
    ``confidence`` [0..1]: when True, 1 - p, p the probability that a capsule that
    never moves backwards shows a step this significant by noise alone; when False,
    ``detection_power``; 0 when None.
    ``backward_step`` [m]: the most significant mean drop of the capsule between two
    phases less than a period apart, ``backward_step_uncertainty`` [m] its standard
    error, ``step_phases`` the phases [0..1) of its start and end bins.
    ``p_value``: Bonferroni-corrected p of that step. ``detection_power``: probability
    that a backward step of REFERENCE_STEP would have been found in these data.
    ``frame_rate_hz`` [1/s]: from the median frame interval; ``min_frame_rate_hz``
    [1/s]: what the method needs at this period; ``cycles`` and ``frames`` used.
    """

    impacting: bool | None
    confidence: float
    reason: str
    backward_step: float
    backward_step_uncertainty: float
    step_phases: tuple[float, float]
    p_value: float
    detection_power: float
    frame_rate_hz: float
    min_frame_rate_hz: float
    cycles: int
    frames: int


def min_frame_rate_hz(period: float) -> float:
    """Lowest camera frame rate [1/s] at which the detector works, for drive period [s]."""
    return FRAMES_PER_PERIOD / period


def detect_regime(t, x, uncertainty, lost, period: float, duty: float,
                  window: tuple[float, float]) -> RegimeEstimate:
    """Impacting or not from a tracked capsule displacement (a ``TrackedTrial``'s fields).

    ``t`` [s] since the first excitation pulse, ``x`` [m] along the coil axis,
    ``uncertainty`` [m] per frame (frames with a non-finite value are dropped), ``lost``
    per frame (dropped), ``period`` [s] and ``duty`` [-] the drive actually delivered,
    ``window`` (start, end) [s] the steady part of the trial. A frame rate up to
    RATE_TOLERANCE below :func:`min_frame_rate_hz` (a camera's clock) is accepted.
    """
    if not (period > 0 and 0 < duty < 1):
        raise ValueError(f"period must be > 0 s and duty in (0, 1), got {period!r} s and {duty!r}")
    t = np.asarray(t, dtype=float)
    x = np.asarray(x, dtype=float)
    keep = ((t >= window[0]) & (t <= window[1]) & np.isfinite(t) & np.isfinite(x)
            & np.isfinite(np.asarray(uncertainty, dtype=float)) & ~np.asarray(lost, dtype=bool))
    needed = min_frame_rate_hz(period)
    in_window = (t >= window[0]) & (t <= window[1])
    intervals = np.diff(t[in_window])
    rate = 1.0 / float(np.median(intervals)) if intervals.size and np.median(intervals) > 0 else 0.0
    t, x, weight = t[keep], x[keep], 1.0 / np.maximum(np.asarray(uncertainty, dtype=float)[keep], STANDARD_ERROR_FLOOR) ** 2

    def undecided(reason: str, cycles: int = 0) -> RegimeEstimate:
        return RegimeEstimate(None, 0.0, reason, math.nan, math.nan, (math.nan, math.nan), math.nan, 0.0,
                              rate, needed, cycles, int(t.size))

    if rate < needed * (1.0 - RATE_TOLERANCE):
        return undecided(f"frame rate {rate:.0f} Hz is below the {needed:.0f} Hz this period needs "
                         f"({FRAMES_PER_PERIOD:g} frames per period)")
    cells = cycle_cells(t, x, weight, period)
    cycles = cells.shape[0]
    observed = np.count_nonzero(np.isfinite(cells), axis=0)
    if observed.min() < MIN_CYCLES:
        return undecided(f"phase bin {int(np.argmin(observed))} seen in {int(observed.min())} cycles, fewer than "
                         f"{MIN_CYCLES} (too short a window or frames lost)", cycles)
    drop, error, count = pair_drops(cells)
    score = np.where(count >= MIN_CYCLES, drop / error, -np.inf)
    np.fill_diagonal(score, -np.inf)
    tails = np.where(np.isfinite(score), stats.t.sf(score, np.maximum(count - 1, 1)), 1.0)
    a, b = np.unravel_index(int(np.argmin(tails)), tails.shape)
    pairs = PHASE_BINS * (PHASE_BINS - 1)
    p_value = min(1.0, pairs * float(tails[a, b]))
    critical = float(stats.norm.isf(SIGNIFICANCE / pairs))
    typical_error = float(np.median(error[np.isfinite(score)]))
    power = float(stats.norm.cdf(REFERENCE_STEP / typical_error - critical))
    phases = (a / PHASE_BINS, b / PHASE_BINS)
    step, step_error = float(drop[a, b]), float(error[a, b])
    if p_value < SIGNIFICANCE:
        impacting, confidence = True, 1.0 - p_value
        reason = (f"backward step of {step * 1e6:.1f} ± {step_error * 1e6:.1f} µm from phase {phases[0]:.2f} "
                  f"to {phases[1]:.2f}, p = {p_value:.1e}")
    elif power >= 0.5:
        impacting, confidence = False, power
        reason = (f"no significant backward step (largest {step * 1e6:.1f} ± {step_error * 1e6:.1f} µm, "
                  f"p = {p_value:.2f}); a {REFERENCE_STEP * 1e6:g} µm step would have been found with "
                  f"probability {power:.2f}")
    else:
        impacting, confidence = None, 0.0
        reason = (f"no significant backward step, but a {REFERENCE_STEP * 1e6:g} µm step would have been found "
                  f"only with probability {power:.2f} (typical standard error {typical_error * 1e6:.1f} µm)")
    return RegimeEstimate(impacting, confidence, reason, step, step_error, phases, p_value, power, rate, needed,
                          cycles, int(t.size))


def cycle_cells(t: np.ndarray, x: np.ndarray, weight: np.ndarray, period: float) -> np.ndarray:
    """Weighted mean position [m] per (cycle, phase bin), NaN where no frame fell; rows
    are the cycles from the first frame's to the last frame's; ``weight`` [1/m²] per frame."""
    cycle = np.floor(t / period)
    phase_bin = np.minimum(((t / period - cycle) * PHASE_BINS).astype(int), PHASE_BINS - 1)
    row = (cycle - cycle.min()).astype(int) if t.size else cycle.astype(int)
    shape = (int(row.max()) + 1 if t.size else 0, PHASE_BINS)
    total, frames = np.zeros(shape), np.zeros(shape)
    np.add.at(total, (row, phase_bin), weight * x)
    np.add.at(frames, (row, phase_bin), weight)
    return np.where(frames > 0, total / np.where(frames > 0, frames, 1.0), np.nan)


def pair_drops(cells: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """For every ordered pair of phase bins (a, b): the mean per-cycle drop
    x(a) - x(b) [m] with b the first occurrence of its bin after a, its standard error
    [m] and the number of cycles that gave it."""
    following = np.vstack([cells[1:], np.full((1, PHASE_BINS), np.nan)])
    drop = np.zeros((PHASE_BINS, PHASE_BINS))
    error = np.full((PHASE_BINS, PHASE_BINS), np.inf)
    count = np.zeros((PHASE_BINS, PHASE_BINS), dtype=int)
    for a in range(PHASE_BINS):
        for b in range(PHASE_BINS):
            if a == b:
                continue
            later = cells[:, b] if b > a else following[:, b]
            per_cycle = cells[:, a] - later
            per_cycle = per_cycle[np.isfinite(per_cycle)]
            count[a, b] = per_cycle.size
            if per_cycle.size >= 2:
                drop[a, b] = per_cycle.mean()
                error[a, b] = max(per_cycle.std(ddof=1) / math.sqrt(per_cycle.size), STANDARD_ERROR_FLOOR)
    return drop, error, count
