import pytest

from sim_bench.devices import fake_hw

fake_hw.install()


class RecordingClock:
    """Tick functions under the test's control [ms, µs]."""

    def __init__(self):
        self.us = 0

    def ticks_ms(self):
        return self.us // 1000

    def ticks_us(self):
        return self.us

    @staticmethod
    def ticks_diff(a, b):
        return a - b


@pytest.fixture
def chip():
    chip = fake_hw.Chip()
    with chip.activated():
        yield chip


@pytest.fixture
def clock():
    return RecordingClock()
