"""Force to supply voltage for the rig: the coil model at the capsule's start position."""

from __future__ import annotations

from dataclasses import dataclass, field

from calibration import CalibrationError, quantities
from calibration.coil import FORCE, check_drive, supply_voltage
from sim_bench.coil import CoilDrive


@dataclass(frozen=True)
class CoilCalibration:
    """The calibrated coil as the safety check and the runner use it.

    ``position`` is the magnet's distance from the coil mid-plane at the start mark [m];
    ``force_min``, ``force_max`` the range the calibration covers [N]; ``uncertainties``
    the standard uncertainties [SI] the calibration file states for the coil's values, by
    name (``coil_moment``, ``coil_resistance``, ``coil_magnet_position``, ...). The voltage is
    the one whose force averaged over the on-phase (RL rise, periodic steady state)
    equals the wanted P_d, so the impulse per period matches the model's rectangle.
    """

    drive: CoilDrive
    position: float
    force_min: float
    force_max: float
    uncertainties: dict[str, float] = field(default_factory=dict)

    def __post_init__(self) -> None:
        check_drive(self.drive)
        quantities.check("coil_magnet_position", self.position, "coil calibration: ")
        if not (FORCE.contains(self.force_min) and FORCE.contains(self.force_max) and self.force_min <= self.force_max):
            raise CalibrationError(
                f"coil calibration: force range [{self.force_min * 1e3:g}, {self.force_max * 1e3:g}] mN must be "
                f"finite, >= 0 mN and ordered"
            )

    @property
    def coil_resistance(self) -> float:
        return self.drive.coil_resistance

    def voltage_for_force(self, force: float, period: float, duty: float) -> float:
        """Supply voltage [V] for mean on-phase force ``force`` [N] at period [s], duty [-].

        A force that is not finite and >= 0, or one the calibration turns into a voltage
        that is not finite and >= 0, raises :class:`ValueError` naming the force.
        """
        if force == 0:
            return 0.0
        return supply_voltage(self.drive, force, self.position, on_time_s=duty * period, period_s=period,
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
