"""VisaTransport: the transport of SerialTransport over PyVISA with the pyvisa-py backend,
against instruments on a local TCP socket (``::SOCKET``), a pty (``ASRL``) and a
message-based stand-in (``::INSTR``)."""

import contextlib
import socket
import subprocess
import sys
import threading
from collections import deque

import pytest

from rig.instruments import visa_transport
from rig.instruments.errors import PortError, ReplyTimeout
from rig.instruments.function_generator import Keysight33500B
from rig.instruments.transport import SerialTransport, is_visa_address, open_transport
from rig.instruments.visa_transport import VisaTransport, visa_timeout_ms
from sim_bench.devices.function_generator import SimulatedFunctionGenerator
from tests.instruments.test_transport import LateInstrument, read_line

pyvisa = pytest.importorskip("pyvisa", reason='the VISA transport needs pip install "capsule-rig[visa]"')
pytest.importorskip("pyvisa_py", reason='the VISA transport needs pip install "capsule-rig[visa]"')


class TcpInstrument:
    """Answers each query line on a TCP socket with ``replies[query]`` = (prompt part, rest);
    the rest follows after ``late_s`` [s], or only on ``release()`` if ``late_s`` is None."""

    def __init__(self, replies: dict[bytes, tuple[bytes, bytes]], late_s: float | None = None):
        self.replies = replies
        self.late_s = late_s
        self._released = threading.Event()
        self._closing = threading.Event()
        self._server = socket.create_server(("127.0.0.1", 0))
        self._server.settimeout(0.05)
        self.address = f"TCPIP0::127.0.0.1::{self._server.getsockname()[1]}::SOCKET"
        self._thread = threading.Thread(target=self._serve, daemon=True)
        self._thread.start()

    def release(self) -> None:
        self._released.set()

    def _serve(self) -> None:
        while not self._closing.is_set():
            try:
                client, _ = self._server.accept()
            except (TimeoutError, socket.timeout):
                continue
            except OSError:
                return
            with client:
                client.settimeout(0.05)
                received = b""
                while not self._closing.is_set():
                    try:
                        data = client.recv(4096)
                    except (TimeoutError, socket.timeout):
                        continue
                    if not data:
                        break
                    received += data
                    while b"\n" in received:
                        query, received = received.split(b"\n", 1)
                        prompt, rest = self.replies[query]
                        client.sendall(prompt)
                        if rest:
                            if self.late_s is None:
                                while not (self._released.wait(0.05) or self._closing.is_set()):
                                    pass
                                self._released.clear()
                            else:
                                self._closing.wait(self.late_s)
                            client.sendall(rest)

    def close(self) -> None:
        self._closing.set()
        self._thread.join(2)
        self._server.close()


@pytest.fixture
def closed_port():
    """A local TCP port [number] with nothing listening."""
    with socket.create_server(("127.0.0.1", 0)) as server:
        return server.getsockname()[1]


def test_visa_addresses_are_told_from_ports_and_urls():
    assert all(map(is_visa_address, ["USB0::0x0957::0x2807::MY52300000::INSTR", "TCPIP0::192.168.1.20::inst0::INSTR",
                                     "TCPIP0::host::5025::SOCKET", "TCPIP::host::hislip0::INSTR", "GPIB0::10::INSTR",
                                     "ASRL3::INSTR", "ASRL/dev/ttyUSB0::INSTR", "VXI0::1::INSTR"]))
    assert not any(map(is_visa_address, ["/dev/ttyACM0", "socket://127.0.0.1:5025", "COM3", "loop://",
                                         "usbtmc.txt", "TCPIP"]))


@pytest.mark.parametrize("timeout_s, milliseconds", [(0.0, 0), (-1.0, 0), (1e-5, 1), (0.2, 200), (0.2005, 201),
                                                     (1.0, 1000), (5e6, 4_294_967_294)])
def test_timeouts_in_seconds_become_visa_milliseconds_rounded_up(timeout_s, milliseconds):
    assert visa_timeout_ms(timeout_s) == milliseconds


@pytest.mark.parametrize("prompt, late", [(b"", b"apple\n"), (b"ap", b"ple\n")], ids=["all late", "partly late"])
@pytest.mark.parametrize("kind", ["socket", "asrl"])
def test_a_reply_after_its_timeout_is_dropped_not_read_by_the_next_query(kind, prompt, late):
    replies = {b"A?": (prompt, late), b"B?": (b"banana\n", b"")}
    if kind == "socket":
        instrument = TcpInstrument(replies, late_s=1.0)
        address = instrument.address
    else:
        instrument = LateInstrument(replies, late_s=1.0)
        address = f"ASRL{instrument.port.path}::INSTR"
    transport = VisaTransport(address, timeout_s=0.3)
    try:
        with pytest.raises(ReplyTimeout):              # the rest comes 0.7 s after the timeout, within the quiet 2 s
            transport.query(b"A?\n", read_line(transport), quiet_s=2.0)
        assert transport.query(b"B?\n", read_line(transport)) == b"banana"
        assert transport.query(b"B?\n", read_line(transport)) == b"banana"
    finally:
        transport.close()
        instrument.close()


def test_a_visa_timeout_is_our_reply_timeout():
    instrument = TcpInstrument({b"A?": (b"ap", b"ple\n")})
    transport = open_transport(instrument.address, timeout_s=0.1)
    try:
        transport.write(b"A?\n")
        assert transport.read_exact(2, timeout_s=2.0) == b"ap"
        with pytest.raises(ReplyTimeout, match=r"reply: got 0 of 4 bytes \(b''\) within 0.1 s") as timeout:
            transport.read_exact(4)
        assert isinstance(timeout.value.__cause__, pyvisa.errors.VisaIOError)
        assert timeout.value.__cause__.error_code == pyvisa.constants.StatusCode.error_timeout
        instrument.release()
        assert transport.read_exact(4, timeout_s=2.0) == b"ple\n"
    finally:
        transport.close()
        instrument.close()


def test_a_line_cut_by_its_timeout_is_kept_and_completed_by_the_next_read():
    instrument = TcpInstrument({b"A?": (b"ap", b"ple\r\n")})
    transport = open_transport(instrument.address, timeout_s=0.1)
    try:
        transport.write(b"A?\n")
        assert transport.read_line(terminator=b"\r\n") is None
        instrument.release()
        assert transport.read_line(timeout_s=2.0, terminator=b"\r\n") == b"apple"
    finally:
        transport.close()
        instrument.close()


def test_stale_input_is_discarded_before_a_query():
    instrument = TcpInstrument({b"A?": (b"apple\n", b""), b"B?": (b"banana\n", b"")})
    transport = open_transport(instrument.address, timeout_s=1.0)
    try:
        transport.write(b"A?\n")
        assert transport.read_exact(1) == b"a"
        assert transport.query(b"B?\n", read_line(transport)) == b"banana"
    finally:
        transport.close()
        instrument.close()


def test_an_instr_address_with_nothing_listening_fails_naming_the_address():
    address = "TCPIP0::127.0.0.1::inst0::INSTR"
    with pytest.raises(PortError, match=f"cannot open VISA resource '{address}'"):
        Keysight33500B(address, timeout_s=0.5)


def test_a_socket_address_with_nothing_listening_fails_naming_the_address(closed_port):
    address = f"TCPIP0::127.0.0.1::{closed_port}::SOCKET"
    with pytest.raises(PortError, match=f"cannot open VISA resource '{address}'"):
        Keysight33500B(address, timeout_s=0.5)


def test_an_invalid_resource_name_is_refused_naming_it():
    with pytest.raises(PortError, match="'TCPIP0::' is not a valid VISA resource name"):
        open_transport("TCPIP0::")


def test_without_the_extra_a_visa_address_says_what_to_install(monkeypatch):
    monkeypatch.setitem(sys.modules, "pyvisa", None)
    with pytest.raises(PortError, match=r'TCPIP0::127\.0\.0\.1::5025::SOCKET.*pip install "capsule-rig\[visa\]"'):
        Keysight33500B("TCPIP0::127.0.0.1::5025::SOCKET")
    with pytest.raises(PortError, match=r'pip install "capsule-rig\[visa\]"'):
        open_transport("USB0::0x0957::0x2807::MY52300000::INSTR")


def test_ports_and_urls_open_without_importing_pyvisa():
    with SimulatedFunctionGenerator("keysight-33500b") as generator:
        script = (f"import sys\nfrom rig.instruments.function_generator import Keysight33500B\n"
                  f"for url in ({generator.url!r}, {generator.path!r}):\n"
                  f"    Keysight33500B(url).close()\n"
                  f"print(sorted(name for name in sys.modules if name.startswith('pyvisa')))\n")
        result = subprocess.run([sys.executable, "-c", script], capture_output=True, text=True, timeout=60)
    assert result.returncode == 0, result.stderr
    assert result.stdout.strip() == "[]"


def test_other_addresses_keep_the_serial_transport():
    with SimulatedFunctionGenerator("keysight-33500b") as generator:
        for url in (generator.url, generator.path):
            transport = open_transport(url)
            try:
                assert type(transport) is SerialTransport
            finally:
                transport.close()


class MessageInstrument:
    """A message-based VISA resource (``::INSTR``) in place of pyvisa-py's: each query's
    reply is a message ending with END; the reply to ``late`` comes only after the read
    that asked for it timed out. Records every call in ``calls``."""

    session = 1

    def __init__(self, replies: dict[bytes, bytes], late: bytes, clear_supported: bool = True):
        self.replies = replies
        self.late = late
        self.clear_supported = clear_supported
        self.output: deque[bytes] = deque()
        self.held: list[bytes] = []
        self.calls: list[str] = []
        self.visalib = self
        self.timeout = 2000
        self.write_termination = self.read_termination = "\n"

    def set_visa_attribute(self, attribute, value):
        return pyvisa.constants.StatusCode.success

    def ignore_warning(self, *codes):
        return contextlib.nullcontext()

    def write_raw(self, data: bytes) -> int:
        self.calls.append(f"write {data!r}")
        query = data.rstrip(b"\n")
        (self.held if query == self.late else self.output).append(self.replies[query])
        return len(data)

    def read(self, session, count):
        self.calls.append("read")
        if not self.output:
            self.output.extend(self.held)
            self.held.clear()
            raise pyvisa.errors.VisaIOError(pyvisa.constants.StatusCode.error_timeout)
        return self.output.popleft(), pyvisa.constants.StatusCode.success

    def clear(self):
        self.calls.append("clear")
        if not self.clear_supported:
            raise pyvisa.errors.VisaIOError(pyvisa.constants.StatusCode.error_nonsupported_operation)
        self.output.clear()

    def close(self):
        self.calls.append("close")


@pytest.mark.parametrize("clear_supported", [True, False], ids=["device clear", "no device clear"])
def test_a_message_based_instrument_is_never_read_unasked(monkeypatch, clear_supported):
    instrument = MessageInstrument({b"A?": b"apple\n", b"B?": b"banana"}, late=b"A?", clear_supported=clear_supported)

    class Manager:
        def open_resource(self, address, open_timeout):
            return instrument

    monkeypatch.setattr(visa_transport, "_resource_manager", lambda pyvisa: Manager())
    transport = open_transport("TCPIP0::192.168.1.20::inst0::INSTR", timeout_s=0.1)
    assert transport.message_based and instrument.calls == []
    with pytest.raises(ReplyTimeout):
        transport.query(b"A?\n", read_line(transport))
    assert transport.query(b"B?\n", read_line(transport)) == b"banana"
    recovery = ["clear"] if clear_supported else ["clear", "read", "read"]
    assert instrument.calls == ["write b'A?\\n'", "read", *recovery, "write b'B?\\n'", "read"]
