"""The excitation a trial delivered: the coil's force estimated from what the rig measured.

The supply's voltage readback while the output was on, less the amplifier's drop, over
the coil's resistance is the current the coil settles at; times the calibrated pull per
ampere at the magnet's start position it is the force amplitude P_d of the RL excitation
(``sim_bench.params.Excitation`` with ``time_constant`` L/R). Its standard uncertainty
combines the readbacks' scatter, the supply's display resolution and the calibration's
uncertainties of the pull (magnet moment, axial offset, position) and of the resistance.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Sequence

import numpy as np

from rig.ports.coil_calibration import CoilCalibration

READBACK_RESOLUTION_V = 0.01
POSITION_STEP_M = 1e-4


@dataclass(frozen=True)
class DeliveredForce:
    """``force`` [N]: the settled-current pull; ``uncertainty`` [N], standard;
    ``time_constant`` [s]: L/R of the coil; ``voltage`` [V]: the mean readback it came from;
    ``readbacks``: how many readbacks it averages."""

    force: float
    uncertainty: float
    time_constant: float
    voltage: float
    readbacks: int

    def to_edge(self) -> dict:
        """The fields ``/trial/result`` carries."""
        return {"delivered_force_mN": self.force * 1e3, "delivered_force_uncertainty_mN": self.uncertainty * 1e3,
                "coil_time_constant_ms": self.time_constant * 1e3}


def pull_relative_uncertainty(coil: CoilCalibration) -> float:
    """Relative standard uncertainty of pull per ampere over resistance, from the
    calibration's stated uncertainties (0 for values stated without one)."""
    drive, sigma = coil.drive, coil.uncertainties
    parts = []
    if sigma.get("coil_moment"):
        parts.append(sigma["coil_moment"] / drive.magnet.moment)
    if sigma.get("coil_resistance"):
        parts.append(sigma["coil_resistance"] / drive.coil_resistance)
    shift = math.hypot(sigma.get("coil_axial_offset", 0.0), sigma.get("coil_magnet_position", 0.0))
    if shift:
        here = float(drive.force_per_amp(coil.position))
        slope = float(drive.force_per_amp(coil.position + POSITION_STEP_M) - drive.force_per_amp(coil.position - POSITION_STEP_M))
        parts.append(abs(slope / (2 * POSITION_STEP_M) * shift / here))
    return math.sqrt(sum(p * p for p in parts))


def delivered_force(voltages: Sequence[float], coil: CoilCalibration) -> DeliveredForce | None:
    """The force the coil delivered for supply readbacks ``voltages`` [V] taken while the
    output was on; None without a readback."""
    volts = np.asarray([v for v in voltages if math.isfinite(v)], dtype=float)
    if volts.size == 0:
        return None
    drive = coil.drive
    mean = float(volts.mean())
    scatter = float(volts.std(ddof=1) / math.sqrt(volts.size)) if volts.size > 1 else 0.0
    sigma_v = math.hypot(scatter, READBACK_RESOLUTION_V / math.sqrt(12))
    coil_volts = max(mean - drive.amplifier_drop, 0.0)
    per_volt = float(drive.force_per_amp(coil.position)) / drive.coil_resistance
    force = per_volt * coil_volts
    relative = pull_relative_uncertainty(coil)
    uncertainty = math.hypot(per_volt * sigma_v, force * relative)
    return DeliveredForce(force, uncertainty, drive.time_constant, mean, int(volts.size))
