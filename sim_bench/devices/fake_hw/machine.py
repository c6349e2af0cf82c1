"""Fake ``machine`` module: ``Pin``, ``WDT``, ``freq`` and ``mem32`` on the current ``Chip``."""

from __future__ import annotations

from sim_bench.devices.fake_hw.chip import current_chip


class Pin:
    """GPIO like ``machine.Pin``; constructing it in a mode takes the pin back from PIO."""

    IN = 0
    OUT = 1
    OPEN_DRAIN = 2
    ALT = 3
    PULL_UP = 1
    PULL_DOWN = 2

    def __init__(self, pin_id: int, mode: int = -1, pull: int = -1, value: int | None = None):
        self.id = pin_id
        self._chip = current_chip()
        if mode in (Pin.IN, Pin.OUT, Pin.OPEN_DRAIN):
            now = self._chip.now()
            with self._chip.lock:
                self._chip.sync(now)
                self._chip.set_function(pin_id, "sio")
                level = self._chip.pin(pin_id).level if value is None else int(bool(value))
                self._chip.drive(pin_id, level, now, "sio")

    def value(self, level: int | None = None) -> int | None:
        if level is None:
            return self._chip.level(self.id)
        self._chip.drive(self.id, int(bool(level)), self._chip.now(), "sio")
        return None


class WDT:
    """Hardware watchdog: the chip resets unless ``feed`` comes within ``timeout`` ms."""

    def __init__(self, id: int = 0, timeout: int = 5000):
        if not 1 <= timeout <= 8388:
            raise ValueError("timeout must be 1..8388 ms on the RP2040")
        self._chip = current_chip()
        self._chip.arm_watchdog(timeout / 1000)

    def feed(self) -> None:
        self._chip.feed_watchdog()


def freq() -> int:
    """System clock [Hz]."""
    return current_chip().clock_hz


PIO_BASES = (0x50200000, 0x50300000)
SM0_EXECCTRL = 0x0CC
SM_STRIDE = 0x18


class _Mem32:
    """``machine.mem32[address]`` for the registers the simulation models: the state
    machines' EXECCTRL, of which only STATUS_SEL (bit 4) and STATUS_N (bits 3..0) act."""

    def _state_machine(self, address: int):
        for pio, base in enumerate(PIO_BASES):
            offset = address - base - SM0_EXECCTRL
            if 0 <= offset < 4 * SM_STRIDE and offset % SM_STRIDE == 0:
                sm_id = 4 * pio + offset // SM_STRIDE
                core = current_chip().state_machines.get(sm_id)
                if core is None:
                    raise RuntimeError(f"state machine {sm_id} is not initialised in the simulation")
                return core
        raise NotImplementedError(f"register 0x{address:08x} is not simulated (only the PIO EXECCTRL registers)")

    def __getitem__(self, address: int) -> int:
        core = self._state_machine(address)
        return core.status_sel << 4 | core.status_n

    def __setitem__(self, address: int, value: int) -> None:
        core = self._state_machine(address)
        core.status_sel = (value >> 4) & 1
        core.status_n = value & 0xF


mem32 = _Mem32()
