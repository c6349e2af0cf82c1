"""Fake ``machine`` module: ``Pin``, ``WDT``, ``freq``, ``reset`` on the current ``Chip``."""

from __future__ import annotations

import time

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
            now = time.monotonic()
            with self._chip.lock:
                self._chip.sync(now)
                self._chip.set_function(pin_id, "sio")
                level = self._chip.pin(pin_id).level if value is None else int(bool(value))
                self._chip.drive(pin_id, level, now, "sio")

    def value(self, level: int | None = None) -> int | None:
        if level is None:
            return self._chip.level(self.id)
        self._chip.drive(self.id, int(bool(level)), time.monotonic(), "sio")
        return None

    def on(self) -> None:
        self.value(1)

    def off(self) -> None:
        self.value(0)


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


def reset() -> None:
    current_chip().reset(time.monotonic())
