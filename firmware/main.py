"""Board entry point: USB-serial JSON lines in, replies and events out, watchdogs fed.

Each pass of the loop reads what has arrived, up to a line's end, handles that line,
then supervises the run (retunes handed to the PIO at period boundaries, its end).

On the Pico the root ``main.py`` calls ``boot()``; the simulated board calls ``run``
with the two ends of its pseudo-terminal and a ``keep_running`` callable.
"""

import sys

import machine
import micropython
import select
import time

from firmware import protocol
from firmware.controller import Controller
from firmware.pulse_pio import PulseOutput

HARDWARE_WATCHDOG_MS = 2000
POLL_MS = 2
MAINTENANCE_PIN = 15


class TickClock:
    """MicroPython's tick functions (ms, µs and wrap-safe difference)."""

    def ticks_ms(self):
        return time.ticks_ms()

    def ticks_us(self):
        return time.ticks_us()

    def ticks_diff(self, a, b):
        return time.ticks_diff(a, b)


def run(stdin=None, stdout=None, keep_running=None, clock=None):
    """Serve the protocol until ``keep_running()`` returns False (forever on the board)."""
    micropython.kbd_intr(-1)
    stdin = stdin if stdin is not None else sys.stdin.buffer
    stdout = stdout if stdout is not None else sys.stdout.buffer
    output = PulseOutput()
    controller = Controller(output, clock if clock is not None else TickClock())
    reader = protocol.LineReader()
    poller = select.poll()
    poller.register(stdin, select.POLLIN)
    watchdog = machine.WDT(timeout=HARDWARE_WATCHDOG_MS)
    try:
        while keep_running is None or keep_running():
            watchdog.feed()
            messages = []
            if poller.poll(POLL_MS):
                data = stdin.read(1)
                while data[-1:] != b"\n" and len(data) <= protocol.MAX_LINE and poller.poll(0):
                    data += stdin.read(1)
                for line in reader.feed(data):
                    messages.extend(controller.handle(line))
            messages.extend(controller.poll())
            for message in messages:
                stdout.write(protocol.encode(message))
    finally:
        output.stop()


def boot():
    """Serve the protocol unless the maintenance jumper (GP15 to GND) is fitted.

    With the jumper the board stays at the REPL so ``mpremote`` can reach it (the
    protocol disables Ctrl-C on stdin); the outputs are left as inputs and the
    amplifier input's pull-down holds the drive low.
    """
    if machine.Pin(MAINTENANCE_PIN, machine.Pin.IN, machine.Pin.PULL_UP).value():
        run()
