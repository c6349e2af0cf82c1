"""The function-generator driver suite again, addressing the simulated generator by a VISA
``TCPIP0::127.0.0.1::PORT::SOCKET`` resource name (PyVISA with pyvisa-py): every test of
``test_function_generator_driver`` that talks to the generator's socket runs here with
this module's ``generator`` fixture."""

import pytest

from rig.instruments.errors import VersionMismatch
from rig.instruments.function_generator import DIALECTS, Keysight33500B
from rig.instruments.visa_transport import VisaTransport
from sim_bench.devices.function_generator import SimulatedFunctionGenerator
from tests.instruments import test_function_generator_driver as suite

pytest.importorskip("pyvisa_py", reason='the VISA transport needs pip install "capsule-rig[visa]"')

test_burst_of_exactly_n_cycles_then_idle_low = suite.test_burst_of_exactly_n_cycles_then_idle_low
test_continuous_run_until_stopped = suite.test_continuous_run_until_stopped
test_exception_in_host_code_switches_the_output_off = suite.test_exception_in_host_code_switches_the_output_off
test_a_read_back_garbled_once_is_asked_again_and_the_setting_kept = (
    suite.test_a_read_back_garbled_once_is_asked_again_and_the_setting_kept)
test_a_reply_garbled_twice_raises_and_switches_the_output_off = (
    suite.test_a_reply_garbled_twice_raises_and_switches_the_output_off)
test_replies_missing_twice_time_out = suite.test_replies_missing_twice_time_out


def visa_socket_address(url: str) -> str:
    """``socket://HOST:PORT`` as the VISA resource name of the same raw socket."""
    host, port = url.removeprefix("socket://").rsplit(":", 1)
    return f"TCPIP0::{host}::{port}::SOCKET"


class OverVisa:
    """A simulated generator whose ``url`` is its socket's VISA resource name."""

    def __init__(self, simulated: SimulatedFunctionGenerator):
        self._simulated = simulated
        self.url = visa_socket_address(simulated.url)

    def __getattr__(self, name):
        return getattr(self._simulated, name)


@pytest.fixture(params=sorted(DIALECTS))
def generator(request):
    with SimulatedFunctionGenerator(request.param) as simulated:
        yield OverVisa(simulated)


def test_the_driver_talks_through_the_visa_transport(generator):
    with DIALECTS[generator.dialect](generator.url) as source:
        assert isinstance(source.transport, VisaTransport) and source.transport.url == generator.url


def test_wrong_instrument_is_refused_over_visa():
    with SimulatedFunctionGenerator("rigol-dg1000z") as simulated:
        with pytest.raises(VersionMismatch, match="Rigol"):
            Keysight33500B(visa_socket_address(simulated.url))
