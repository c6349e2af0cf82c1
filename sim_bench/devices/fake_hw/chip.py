"""A simulated RP2040: GPIO levels with their history, PIO state machines, watchdog.

Time is the host's ``time.monotonic()`` clock, so what the chip's pins did can be
lined up with everything else the host records; a test may pass its own ``now``
callable [s] to move the chip's time by hand. Every level change of every pin is
kept as ``(t_s, level)``; the PIO interpreter (``fake_hw.pio``) places its edges on
exact system-clock cycles.
"""

from __future__ import annotations

import bisect
import threading
import time
from array import array
from dataclasses import dataclass, field

SYSTEM_CLOCK_HZ = 125_000_000
TICKS_PERIOD = 1 << 30

_local = threading.local()


def current_chip() -> "Chip":
    """The chip the calling thread's firmware runs on (see ``Chip.activated``)."""
    chip = getattr(_local, "chip", None)
    if chip is None:
        raise RuntimeError("no simulated chip is active in this thread; use Chip.activated()")
    return chip


@dataclass
class PinState:
    """One GPIO: its function (``"sio"`` or ``"pio"``), level and level history: the
    times [s] of its changes and the levels they set, packed (9 bytes a change; a drive
    pin changes twice a period, about 60 times a second, for as long as a run lasts)."""

    function: str = "sio"
    level: int = 0
    times: array = field(default_factory=lambda: array("d"))
    levels: bytearray = field(default_factory=bytearray)

    def changed(self, t_s: float, level: int) -> None:
        self.times.append(t_s)
        self.levels.append(level)


class ChipClock:
    """MicroPython tick functions on the chip's clock (ms/µs since boot, wrapping at 2**30)."""

    def __init__(self, boot_s: float, now=time.monotonic):
        self.boot_s = boot_s
        self.now = now

    def ticks_ms(self) -> int:
        return int((self.now() - self.boot_s) * 1e3) % TICKS_PERIOD

    def ticks_us(self) -> int:
        return int((self.now() - self.boot_s) * 1e6) % TICKS_PERIOD

    @staticmethod
    def ticks_diff(a: int, b: int) -> int:
        diff = (a - b) % TICKS_PERIOD
        return diff - TICKS_PERIOD if diff >= TICKS_PERIOD // 2 else diff


class Chip:
    """The simulated microcontroller; thread-safe (one re-entrant lock).

    ``now``: the chip's time source [s], ``time.monotonic`` unless a test drives it.
    """

    def __init__(self, clock_hz: int = SYSTEM_CLOCK_HZ, now=time.monotonic):
        self.clock_hz = clock_hz
        self.now = now
        self.lock = threading.RLock()
        self.boot_s = now()
        self.clock = ChipClock(self.boot_s, now)
        self.pins: dict[int, PinState] = {}
        self.state_machines: dict[int, object] = {}
        self.watchdog_timeout_s: float | None = None
        self.watchdog_fed_s = 0.0
        self.resets: list[float] = []

    def activated(self) -> "_Activation":
        """Context manager making this the chip of the calling thread."""
        return _Activation(self)

    def pin(self, pin_id: int) -> PinState:
        """The state of GPIO ``pin_id``; a pin first touched starts low, as at reset."""
        with self.lock:
            if pin_id not in self.pins:
                self.pins[pin_id] = PinState()
                self.pins[pin_id].changed(self.boot_s, 0)
            return self.pins[pin_id]

    def set_function(self, pin_id: int, function: str) -> None:
        """Hand GPIO ``pin_id`` to ``"sio"`` (software) or ``"pio"``."""
        with self.lock:
            self.pin(pin_id).function = function

    def drive(self, pin_id: int, level: int, t_s: float, function: str) -> None:
        """Set ``pin_id`` to ``level`` at ``t_s`` if the pin currently has ``function``."""
        with self.lock:
            pin = self.pin(pin_id)
            if pin.function != function or pin.level == level:
                return
            pin.level = level
            pin.changed(t_s, level)

    def sync(self, t_s: float | None = None) -> None:
        """Bring every running state machine up to ``t_s`` (default now)."""
        t_s = self.now() if t_s is None else t_s
        with self.lock:
            for machine in self.state_machines.values():
                machine.advance_to(t_s)

    def trace(self, pin_id: int, since: float | None = None) -> list[tuple[float, int]]:
        """Level changes of ``pin_id`` up to now as ``(t_s, level)``, oldest first; with
        ``since`` [s] only from the last change at or before it (the level then) on."""
        with self.lock:
            self.sync()
            pin = self.pin(pin_id)
            start = 0 if since is None else max(0, bisect.bisect_right(pin.times, since) - 1)
            return list(zip(pin.times[start:], pin.levels[start:]))

    def level(self, pin_id: int) -> int:
        with self.lock:
            self.sync()
            return self.pin(pin_id).level

    def arm_watchdog(self, timeout_s: float) -> None:
        with self.lock:
            self.watchdog_timeout_s = timeout_s
            self.watchdog_fed_s = self.now()

    def feed_watchdog(self) -> None:
        with self.lock:
            self.watchdog_fed_s = self.now()

    def check_watchdog(self, now_s: float | None = None) -> bool:
        """Reset the chip if the watchdog was not fed in time; True if it did."""
        now_s = self.now() if now_s is None else now_s
        with self.lock:
            if self.watchdog_timeout_s is None or now_s - self.watchdog_fed_s <= self.watchdog_timeout_s:
                return False
            self.reset(self.watchdog_fed_s + self.watchdog_timeout_s)
            return True

    def reset(self, t_s: float) -> None:
        """Chip reset at ``t_s``: state machines halted, every pin a low GPIO, watchdog off."""
        with self.lock:
            for machine in self.state_machines.values():
                machine.advance_to(t_s)
                machine.halt()
            for pin_id, pin in self.pins.items():
                pin.function = "sio"
                self.drive(pin_id, 0, t_s, "sio")
            self.watchdog_timeout_s = None
            self.resets.append(t_s)


class _Activation:
    def __init__(self, chip: Chip):
        self.chip = chip

    def __enter__(self) -> Chip:
        self._previous = getattr(_local, "chip", None)
        _local.chip = self.chip
        return self.chip

    def __exit__(self, *exc) -> None:
        _local.chip = self._previous
