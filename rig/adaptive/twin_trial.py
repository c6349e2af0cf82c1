"""One trial on the twin's world, integrated directly (no serial ports, no camera).

The world (``sim_bench.world``) is driven by an ideal rectangular amplifier output whose
voltage gives the requested force through the coil (``sim_bench.coil``) at the start
mark; the capsule starts at rest. The result is a ``/trial/result`` row (edge units)
whose v_avg is the world's truth over the trial's window (settle to end) and whose
``impacting_measured`` is the world's own contact truth: the magnet touched an end stop
(X_r < -G2 or X_r > G1) within that window.
"""

from __future__ import annotations

import numpy as np

from rig.engine.plan import TrialSpec
from sim_bench.coil import CoilDrive
from sim_bench.world import SquareWaveDrive, World, WorldConfig

START_S = 1.0
"""World time of the first pulse [s]."""


def twin_result(trial: TrialSpec, config: WorldConfig, coil: CoilDrive = CoilDrive()) -> dict:
    """Run ``trial`` on a fresh world of ``config`` and return its ``/trial/result`` row."""
    pull = abs(float(coil.force_per_amp(config.coil_distance)))
    volts = trial.force * coil.coil_resistance / pull
    world = World(config, coil, SquareWaveDrive(trial.period, trial.duty, volts, t_start=START_S), 0.0)
    world.reset(START_S)
    world.advance_to(START_S + trial.duration)
    window = (trial.settle, trial.duration)
    x0, x1 = world.capsule_position(np.array(window) + START_S)
    rows = world.trajectory()
    relative = rows[rows[:, 0] >= START_S + trial.settle, 2]
    gaps = world.physical.gap1, world.physical.gap2
    touches = bool(relative.size and (relative.max() > gaps[0] or relative.min() < -gaps[1]))
    return {
        **trial.to_edge(), "actual_period_ms": trial.period_ms, "actual_duty": trial.duty, "status": "ok",
        "velocity_mm_s": (x1 - x0) / (window[1] - window[0]) * 1e3, "velocity_uncertainty_mm_s": 0.0,
        "delivered_force_mN": trial.force_mN, "delivered_force_uncertainty_mN": 0.0,
        "coil_time_constant_ms": coil.time_constant * 1e3, "window_start_s": window[0], "window_end_s": window[1],
        "impacting_measured": touches, "impacting_confidence": 1.0,
    }
