"""Force to supply voltage for the rig: the coil model at the capsule's start position."""

from __future__ import annotations

from dataclasses import dataclass

from sim_bench.coil import CoilDrive


@dataclass(frozen=True)
class CoilCalibration:
    """The calibrated coil as the safety check and the runner use it.

    ``position`` is the magnet's distance from the coil mid-plane at the start mark [m];
    ``force_min``, ``force_max`` the range the calibration covers [N]. The voltage is
    the one whose force averaged over the on-phase (RL rise, periodic steady state)
    equals the wanted P_d, so the impulse per period matches the model's rectangle.
    """

    drive: CoilDrive
    position: float
    force_min: float
    force_max: float

    @property
    def coil_resistance(self) -> float:
        return self.drive.coil_resistance

    def voltage_for_force(self, force: float, period: float, duty: float) -> float:
        """Supply voltage [V] for mean on-phase force ``force`` [N] at period [s], duty [-]."""
        if force == 0:
            return 0.0
        return self.drive.voltage_for_force(force, self.position, on_time_s=duty * period, period_s=period,
                                            supply_range_V=None)

    def force_range(self) -> tuple[float, float]:
        return (self.force_min, self.force_max)

    def to_json(self) -> dict:
        drive = self.drive
        return {
            "position_mm": self.position * 1e3,
            "force_range_mN": [self.force_min * 1e3, self.force_max * 1e3],
            "resistance_ohm": drive.coil_resistance,
            "inductance_H": drive.coil_inductance,
            "magnet_moment_A_m2": drive.magnet.moment,
            "amplifier_drop_V": drive.amplifier_drop,
            "axial_offset_mm": drive.axial_offset * 1e3,
            "coil": {"inner_radius_mm": drive.geometry.inner_radius * 1e3, "outer_radius_mm": drive.geometry.outer_radius * 1e3,
                     "length_mm": drive.geometry.length * 1e3, "turns": drive.geometry.turns},
        }
