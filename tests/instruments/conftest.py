import pytest

from sim_bench.devices.board import SimulatedBoard


@pytest.fixture
def board():
    with SimulatedBoard() as simulated:
        yield simulated
