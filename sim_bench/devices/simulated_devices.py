"""All simulated instruments of the bench in one process.

::

    with SimulatedDevices() as devices:
        devices.paths   # {"pwm_board": "/dev/pts/3", "supply": "/dev/pts/4",
                        #  "function_generator": "socket://127.0.0.1:40123"}
        devices.board.output_runs(); devices.supply.history(); devices.function_generator.runs()
"""

from __future__ import annotations

from contextlib import ExitStack

from sim_bench.coil import CoilDrive
from sim_bench.devices.board import SimulatedBoard
from sim_bench.devices.function_generator import SimulatedFunctionGenerator
from sim_bench.devices.ka3005p import SimulatedKa3005p


class SimulatedDevices:
    """The PWM board, the KA3005P supply and a function generator of ``generator_dialect``.

    The supply drives a load of ``supply_load_ohm`` [Ω], by default the resistance of the
    coil a rig configuration assumes when it calibrates none (``sim_bench.coil.CoilDrive``),
    so that a ``--rig bench`` dry run against these devices sees the voltage it set."""

    def __init__(self, generator_dialect: str = "keysight-33500b", supply_load_ohm: float | None = None):
        supply_load_ohm = CoilDrive().coil_resistance if supply_load_ohm is None else supply_load_ohm
        with ExitStack() as started:
            self.board = started.enter_context(SimulatedBoard())
            self.supply = started.enter_context(SimulatedKa3005p(load_ohm=supply_load_ohm))
            self.function_generator = started.enter_context(SimulatedFunctionGenerator(generator_dialect))
            started.pop_all()

    @property
    def paths(self) -> dict[str, str]:
        """Where a driver connects: pty paths and the generator's socket URL."""
        return {"pwm_board": self.board.path, "supply": self.supply.path,
                "function_generator": self.function_generator.url}

    def close(self) -> None:
        """Stop every device (outputs low / off) and close their ports."""
        for device in (self.function_generator, self.supply, self.board):
            device.close()

    def __enter__(self) -> "SimulatedDevices":
        return self

    def __exit__(self, *exc) -> None:
        self.close()
