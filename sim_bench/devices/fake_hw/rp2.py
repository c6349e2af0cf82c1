"""Fake ``rp2`` module: ``asm_pio``, ``PIO`` constants and ``StateMachine`` on the current ``Chip``."""

from __future__ import annotations

from sim_bench.devices.fake_hw.chip import current_chip
from sim_bench.devices.fake_hw.pio import FIFO_DEPTH, StateMachineCore, asm_pio

__all__ = ["PIO", "StateMachine", "asm_pio"]


class PIO:
    OUT_LOW = 0
    OUT_HIGH = 1
    IN_LOW = 0
    IN_HIGH = 1
    SHIFT_LEFT = 0
    SHIFT_RIGHT = 1


class StateMachine:
    """Like ``rp2.StateMachine(id, program, freq=..., sideset_base=Pin)``."""

    def __init__(self, sm_id: int, program=None, freq: int = -1, sideset_base=None, **_options):
        self._chip = current_chip()
        self._id = sm_id
        if program is not None:
            self.init(program, freq, sideset_base)

    def init(self, program, freq: int = -1, sideset_base=None) -> None:
        chip = self._chip
        now = chip.now()
        with chip.lock:
            old = chip.state_machines.get(self._id)
            if old is not None:
                old.activate(False, now)
            base = None if sideset_base is None else sideset_base.id
            core = StateMachineCore(chip, program, chip.clock_hz if freq <= 0 else freq, base)
            chip.state_machines[self._id] = core
            if base is not None:
                for bit, initial in enumerate(program.sideset_init):
                    chip.sync(now)
                    chip.set_function(base + bit, "pio")
                    chip.drive(base + bit, initial, now, "pio")

    @property
    def _core(self) -> StateMachineCore:
        return self._chip.state_machines[self._id]

    def active(self, value: int | None = None) -> bool:
        with self._chip.lock:
            if value is None:
                return self._core.running
            self._core.activate(bool(value), self._chip.now())
            return bool(value)

    def restart(self) -> None:
        with self._chip.lock:
            self._core.restart()

    def exec(self, instruction: str) -> None:
        with self._chip.lock:
            self._core.exec_now(instruction)

    def put(self, word: int, shift: int = 0) -> None:
        """Queue ``word``; on the board a full FIFO blocks the caller, here it raises."""
        with self._chip.lock:
            core = self._core
            core.advance_to(self._chip.now())
            if len(core.tx) >= FIFO_DEPTH:
                raise RuntimeError(f"state machine {self._id}: TX FIFO full, put would block the firmware")
            core.tx.append((word << shift) & 0xFFFFFFFF)

    def get(self, buf=None, shift: int = 0) -> int:
        with self._chip.lock:
            core = self._core
            core.advance_to(self._chip.now())
            return core.rx.popleft() >> shift

    def rx_fifo(self) -> int:
        with self._chip.lock:
            core = self._core
            core.advance_to(self._chip.now())
            return len(core.rx)

    def tx_fifo(self) -> int:
        with self._chip.lock:
            core = self._core
            core.advance_to(self._chip.now())
            return len(core.tx)
