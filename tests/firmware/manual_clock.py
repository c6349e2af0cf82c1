"""A clock with MicroPython's tick functions that only the test moves (also runs under MicroPython)."""


class ManualClock:
    """``us`` is the current time [µs]; ``ticks_ms``/``ticks_us`` read it, ``ticks_diff`` subtracts."""

    def __init__(self):
        self.us = 0

    def ticks_ms(self):
        return self.us // 1000

    def ticks_us(self):
        return self.us

    def ticks_diff(self, a, b):
        return a - b
