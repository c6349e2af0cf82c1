import pytest
from manual_clock import ManualClock

from sim_bench.devices import fake_hw

fake_hw.install()


@pytest.fixture
def chip():
    chip = fake_hw.Chip()
    with chip.activated():
        yield chip


@pytest.fixture
def clock():
    return ManualClock()
