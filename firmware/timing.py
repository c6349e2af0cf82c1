"""Quantisation of a rectangular drive onto whole PIO clock cycles.

The pulse program (``firmware/pulse_pio.py``) runs at the system clock without a
divider, so a period is a whole number of clock cycles (8 ns at 125 MHz) and the
period error is at most half a cycle. All arithmetic on the cycle counts is integer so
that single-precision floats on the RP2040 do not cost resolution.
"""

PERIOD_US_MIN = 5000
PERIOD_US_MAX = 200000
DUTY_MIN = 0.05
DUTY_MAX = 0.95
CYCLES_MAX = 0xFFFFFFFF
# The program spends 2 cycles of the high phase and 11 of the low phase outside its
# delay loops (the low phase's include the check for a retune at the period boundary).
HIGH_OVERHEAD = 2
LOW_OVERHEAD = 11


class Plan:
    """A drive quantised to clock cycles.

    ``period_cycles``/``high_cycles`` are exact; ``period_us``/``duty`` derive from
    them; ``cycles`` is the pulse count (0 = until stopped).
    """

    def __init__(self, clock_hz, period_cycles, high_cycles, cycles):
        self.clock_hz = clock_hz
        self.period_cycles = period_cycles
        self.high_cycles = high_cycles
        self.cycles = cycles

    @property
    def low_cycles(self):
        return self.period_cycles - self.high_cycles

    @property
    def period_us(self):
        """Actual period [µs]."""
        return self.period_cycles * 1000000 / self.clock_hz

    @property
    def duty(self):
        """Actual duty (high time / period)."""
        return self.high_cycles / self.period_cycles

    def program_words(self):
        """The three words the pulse program pulls at start: pulses-1, high loop, low loop."""
        count = self.cycles if self.cycles else CYCLES_MAX + 1
        return (count - 1,) + self.phase_words()

    def phase_words(self):
        """The two words of a retune, high loop and low loop, taken at a period boundary."""
        return (self.high_cycles - HIGH_OVERHEAD, self.low_cycles - LOW_OVERHEAD)


def us_to_cycles(period_us, clock_hz):
    """Whole clock cycles nearest to ``period_us`` µs, computed without float loss."""
    whole = int(period_us)
    fraction = period_us - whole
    cycles_per_us, remainder = divmod(clock_hz, 1000000)
    exact_whole = whole * cycles_per_us + (whole * remainder) // 1000000
    return exact_whole + int(round(fraction * clock_hz / 1000000))


def plan_drive(period_us, duty, cycles, clock_hz):
    """The quantised drive for a requested period [µs], duty and pulse count.

    Raises ``ValueError`` naming the field, value and allowed range if any is out of
    range (period 5000–200000 µs, duty 0.05–0.95, cycles 0–4294967295).
    """
    if not PERIOD_US_MIN <= period_us <= PERIOD_US_MAX:
        raise ValueError("period_us=%r outside %d..%d" % (period_us, PERIOD_US_MIN, PERIOD_US_MAX))
    if not DUTY_MIN <= duty <= DUTY_MAX:
        raise ValueError("duty=%r outside %s..%s" % (duty, DUTY_MIN, DUTY_MAX))
    if not 0 <= cycles <= CYCLES_MAX:
        raise ValueError("cycles=%r outside 0..%d" % (cycles, CYCLES_MAX))
    period_cycles = us_to_cycles(period_us, clock_hz)
    high = int(round(period_cycles * duty))
    high = max(HIGH_OVERHEAD, min(period_cycles - LOW_OVERHEAD, high))
    return Plan(clock_hz, period_cycles, high, cycles)
