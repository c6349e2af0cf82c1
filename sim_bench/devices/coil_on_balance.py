"""The twin of the coil calibration set-up: the coil held above the magnet on a balance.

The simulated KA3005P feeds the coil directly (its load is the coil's resistance); the
operator moves the coil along its axis (``position_m``, from the datum the positions are
read from) and may swap its leads (``leads_swapped``), which reverses the current. The
pan then carries the magnet minus the coil's pull, ``-drive.force(position, current)``
[N] (:class:`sim_bench.coil.CoilDrive`). The coil's L/R (about a millisecond) is short
against the balance's settling, so the current is taken as settled at once.
"""

from __future__ import annotations

from dataclasses import dataclass

from sim_bench.coil import CoilDrive
from sim_bench.devices.balance import SimulatedBalance
from sim_bench.devices.ka3005p import SimulatedKa3005p

TWIN_AXIAL_OFFSET = 8.0e-3
"""Datum of the coil positions to the coil mid-plane in the twin's set-up [m]."""


@dataclass
class CoilOnBalance:
    """The set-up's state: the coil ``drive``, where the coil is [m], whether its leads are swapped."""

    drive: CoilDrive
    supply: SimulatedKa3005p
    position_m: float = 0.0
    leads_swapped: bool = False

    def current_A(self, t_s: float) -> float:
        """Coil current [A] at host time ``t_s``, negative with the leads swapped."""
        current = self.supply.output_voltage_at(t_s) / self.supply.load_ohm
        return -current if self.leads_swapped else current

    def pan_force_N(self, t_s: float) -> float:
        """Force the coil adds to the pan [N] (downwards positive): minus its pull on the magnet."""
        return -float(self.drive.force(self.position_m, self.current_A(t_s)))


class SimulatedCoilCalibrationBench:
    """Supply and balance on ptys around one :class:`CoilOnBalance`; a context manager.

    ``setup`` is what the operator handles; ``supply_path``/``balance_path`` are what the
    drivers open. ``balance_options`` go to :class:`SimulatedBalance`.
    """

    def __init__(self, drive: CoilDrive = CoilDrive(axial_offset=TWIN_AXIAL_OFFSET), **balance_options):
        self.supply = SimulatedKa3005p(load_ohm=drive.coil_resistance)
        self.setup = CoilOnBalance(drive, self.supply)
        try:
            self.balance = SimulatedBalance(self.setup.pan_force_N, **balance_options)
        except BaseException:
            self.supply.close()
            raise
        self.supply_path = self.supply.path
        self.balance_path = self.balance.path

    def close(self) -> None:
        self.balance.close()
        self.supply.close()

    def __enter__(self) -> "SimulatedCoilCalibrationBench":
        return self

    def __exit__(self, *exc) -> None:
        self.close()
