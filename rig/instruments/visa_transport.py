"""Byte transport for instruments addressed by a VISA resource name, over PyVISA.

``VisaTransport`` opens ``USB0::0x0957::0x2807::MY52300000::INSTR``,
``TCPIP0::192.168.1.20::inst0::INSTR`` (VXI-11), ``TCPIP0::host::hislip0::INSTR``,
``TCPIP0::host::5025::SOCKET``, ``GPIB0::10::INSTR`` or ``ASRL3::INSTR`` with the
pyvisa-py backend and offers what :class:`rig.instruments.transport.SerialTransport`
offers, with the same errors (``PortError``, ``ReplyTimeout``). PyVISA is imported when
the first VISA resource opens; without it the error says ``pip install "capsule-rig[visa]"``.
USB resources also need PyUSB and GPIB ones linux-gpib or gpib-ctypes (the error names
them).

How our transport maps onto VISA:

- timeouts: every limit in seconds becomes ``VI_ATTR_TMO_VALUE`` in milliseconds,
  rounded up; 0 s is ``VI_TMO_IMMEDIATE``. Opening waits at most the reply timeout
  (``open_timeout``) where the backend honours it; pyvisa-py's VXI-11 port lookup waits
  up to 5 s for a host that does not answer. ``VI_ERROR_TMO`` on a read is our
  timeout: ``read_line`` returns None, ``read_exact`` raises ``ReplyTimeout``; on a
  write it is a ``PortError``, as a serial write timeout is.
- termination: drivers write their own terminators, so writes are raw
  (``write_termination`` empty) and each write ends with END where the bus has one
  (``VI_ATTR_SEND_END_EN``). ``read_line(terminator=...)`` ends the VISA read at the
  terminator's last byte (``VI_ATTR_TERMCHAR`` with ``VI_ATTR_TERMCHAR_EN``, or
  ``VI_ATTR_ASRL_END_IN`` on a serial port) and checks the whole terminator, as
  ``read_until`` does; the other reads turn the termination character off.
- streams and messages: a ``::SOCKET`` or ``ASRL`` resource is a byte stream like a
  serial port. On a socket ``VI_ATTR_SUPPRESS_END_EN`` is off, so a read returns what
  has come when the line pauses (for up to half the read's timeout, at most 2 s)
  instead of dropping it at the timeout, and a line split by a pause is kept in
  pieces. INSTR resources on USB, VXI-11, HiSLIP, GPIB and VXI carry messages that end
  with END: a line is complete at END even without the terminator. On a serial port
  VISA returns nothing from a read that times out, so a line cut by the timeout is
  lost with it.
- stale and late input: on a stream ``discard_input`` reads what has arrived without
  waiting and ``drain`` reads until the line is quiet, as on a serial port. A
  message-based instrument sends nothing unasked and reading it unasked makes it
  queue a "query interrupted/unterminated" error, so ``discard_input`` does no I/O and
  ``drain`` sends a device clear (``viClear``: the instrument drops its pending reply
  and input; settings and output stay as they are); where the backend cannot clear
  (pyvisa-py's USBTMC) it reads until quiet instead.
"""

from __future__ import annotations

import contextlib
import importlib
import math
import socket
import threading
import time
from typing import Any, Iterator

from rig.instruments.errors import PortError, ReplyTimeout
from rig.instruments.transport import Transport

INSTALL_HINT = 'pip install "capsule-rig[visa]"'
CHUNK_BYTES = 4096
"""Most bytes asked of one VISA read when any amount will do."""
MAX_TIMEOUT_MS = 4_294_967_294
"""Largest finite VISA timeout [ms]."""

_manager_lock = threading.Lock()
_manager: Any = None


def visa_timeout_ms(timeout_s: float) -> int:
    """``timeout_s`` [s] as a VISA timeout [ms]: rounded up, 0 (``VI_TMO_IMMEDIATE``)
    for none, at most :data:`MAX_TIMEOUT_MS`."""
    if timeout_s <= 0:
        return 0
    return min(max(math.ceil(round(timeout_s * 1e3, 6)), 1), MAX_TIMEOUT_MS)


def _import_pyvisa(name: str, address: str):
    try:
        import pyvisa
        importlib.import_module("pyvisa_py")
    except ImportError as error:
        raise PortError(f"{name}: {address!r} is a VISA resource name, which needs PyVISA and pyvisa-py: "
                        f"{INSTALL_HINT} ({error})") from error
    return pyvisa


def _resource_manager(pyvisa):
    """The process's pyvisa-py resource manager, created on first use."""
    global _manager
    with _manager_lock:
        if _manager is None:
            _manager = pyvisa.ResourceManager("@py")
        return _manager


class VisaTransport(Transport):
    """An open VISA resource (see the module docstring and :class:`Transport`).

    ``address``: the VISA resource name; ``baudrate`` [bit/s] for ``ASRL`` resources;
    ``timeout_s``: default limit on every reply, and on opening [s]; ``min_gap_s``: the
    least time between the end of one exchange and the next write [s].
    ``message_based``: whether the resource carries messages ending with END (USB,
    VXI-11, HiSLIP, GPIB INSTR) rather than a byte stream (``::SOCKET``, ``ASRL``).
    """

    def __init__(self, address: str, baudrate: int = 115200, timeout_s: float = 1.0, min_gap_s: float = 0.0,
                 name: str | None = None):
        self.url = address
        self.name = name or address
        self.timeout_s = timeout_s
        self.min_gap_s = min_gap_s
        self.is_open = False
        self._last_activity = 0.0
        self._write_lock = threading.Lock()
        self._partial = bytearray()
        self._timeout_ms: int | None = None
        self._termchar: bytes | None | bool = False  # the read termination set, False before the first
        pyvisa = _import_pyvisa(self.name, address)
        self._VisaIOError = pyvisa.errors.VisaIOError
        self._constants = pyvisa.constants
        try:
            parsed = pyvisa.rname.parse_resource_name(address)
        except pyvisa.rname.InvalidResourceName as error:
            raise PortError(f"{self.name}: {address!r} is not a valid VISA resource name: {error}") from error
        self._serial = parsed.interface_type_const == self._constants.InterfaceType.asrl
        self._socket = parsed.resource_class == "SOCKET"
        self.message_based = not (self._serial or self._socket)
        try:
            self._resource = _resource_manager(pyvisa).open_resource(address, open_timeout=visa_timeout_ms(timeout_s))
        except Exception as error:
            raise PortError(f"{self.name}: cannot open VISA resource {address!r}: {error}") from error
        self.is_open = True
        try:
            self._set_up(baudrate)
            self.discard_input()
        except PortError as error:
            self.close()
            raise PortError(f"{self.name}: cannot open VISA resource {address!r}: "
                            f"{error.__cause__ or error}") from error

    def _set_up(self, baudrate: int) -> None:
        attribute = self._constants.ResourceAttribute
        resource = self._resource
        with self._failures("setting up"):
            resource.write_termination = ""
            resource.read_termination = None
            if self.message_based:
                self._set_if_supported(attribute.send_end_enabled, self._constants.VI_TRUE)
            if self._serial:
                resource.baud_rate = baudrate
                resource.set_visa_attribute(attribute.asrl_end_out, self._constants.SerialTermination.none)
            if self._socket:
                resource.set_visa_attribute(attribute.suppress_end_enabled, self._constants.VI_FALSE)
        if self._socket:
            self._disable_nagle()
        self._set_timeout(self.timeout_s)

    def _set_if_supported(self, attribute: int, value: Any) -> None:
        """Set a VISA attribute that some backends do not have (and then keep at its default)."""
        try:
            self._resource.set_visa_attribute(attribute, value)
        except self._VisaIOError as error:
            if error.error_code != self._constants.StatusCode.error_nonsupported_attribute:
                raise

    def _disable_nagle(self) -> None:
        """Send each command at once (``VI_ATTR_TCPIP_NODELAY``, NI-VISA's default): with
        Nagle's algorithm a command that follows an unanswered one waits for the peer's
        delayed ACK (~40 ms). pyvisa-py refuses the attribute on sockets, so there the
        option is set on its session's socket."""
        try:
            self._resource.set_visa_attribute(self._constants.ResourceAttribute.tcpip_nodelay,
                                              self._constants.VI_TRUE)
            return
        except Exception:
            pass
        session = getattr(self._resource.visalib, "sessions", {}).get(self._resource.session)
        connection = getattr(session, "interface", None)
        if isinstance(connection, socket.socket):
            with self._failures("setting up"):
                connection.setsockopt(socket.IPPROTO_TCP, socket.TCP_NODELAY, 1)

    # -- VISA calls ---------------------------------------------------------------------

    def _failure(self, action: str, error: BaseException) -> PortError:
        return PortError(f"{self.name}: VISA resource {self.url!r} failed while {action}: {error}")

    @contextlib.contextmanager
    def _failures(self, action: str) -> Iterator[None]:
        """Turns whatever the backend raises into ``PortError`` (pyvisa-py raises OS,
        value and plain exceptions beside ``VisaIOError``)."""
        try:
            yield
        except (PortError, ReplyTimeout):
            raise
        except Exception as error:
            raise self._failure(action, error) from error

    def _is_timeout(self, error: BaseException) -> bool:
        return (isinstance(error, self._VisaIOError)
                and error.error_code == self._constants.StatusCode.error_timeout)

    def _set_timeout(self, timeout_s: float) -> None:
        milliseconds = visa_timeout_ms(timeout_s)
        if milliseconds != self._timeout_ms:
            with self._failures("setting the timeout"):
                self._resource.timeout = milliseconds
            self._timeout_ms = milliseconds

    def _end_reads_at(self, termchar: bytes | None) -> None:
        """End each VISA read at the byte ``termchar`` (None: at count, END or timeout only)."""
        if termchar == self._termchar:
            return
        attribute, constants = self._constants.ResourceAttribute, self._constants
        with self._failures("setting the read termination"):
            if termchar is not None:
                self._resource.set_visa_attribute(attribute.termchar, termchar[0])
            self._resource.set_visa_attribute(attribute.termchar_enabled,
                                              constants.VI_TRUE if termchar is not None else constants.VI_FALSE)
            if self._serial:
                self._resource.set_visa_attribute(
                    attribute.asrl_end_in, constants.SerialTermination.termination_char if termchar is not None
                    else constants.SerialTermination.none)
        self._termchar = termchar

    def _read(self, count: int, timeout_s: float) -> tuple[bytes, bool]:
        """One VISA read of at most ``count`` bytes within ``timeout_s`` [s]: the bytes and
        whether a message ended with END; ``VI_ERROR_TMO`` raises ``ReplyTimeout``. Reading
        ``count`` bytes is no warning here (``VI_SUCCESS_MAX_CNT``): it is how a line
        reaching ``max_bytes`` or an exact read ends."""
        self._set_timeout(timeout_s)
        try:
            with self._resource.ignore_warning(self._constants.StatusCode.success_max_count_read):
                data, status = self._resource.visalib.read(self._resource.session, count)
        except Exception as error:
            if self._is_timeout(error):
                raise ReplyTimeout(f"{self.name}: nothing from {self.url!r} within {timeout_s} s") from error
            raise self._failure("reading", error) from error
        if data:
            self._last_activity = time.monotonic()
        return bytes(data), self.message_based and status == self._constants.StatusCode.success

    # -- Transport ------------------------------------------------------------------------

    def write(self, data: bytes) -> None:
        """Send ``data`` as it is, first waiting out the minimum command gap."""
        with self._write_lock:
            wait = self._last_activity + self.min_gap_s - time.monotonic()
            if wait > 0:
                time.sleep(wait)
            self._set_timeout(self.timeout_s)
            with self._failures("writing"):
                written = self._resource.write_raw(data)
                if written != len(data):
                    raise OSError(f"wrote {written} of {len(data)} bytes")
            self._last_activity = time.monotonic()

    def read_exact(self, size: int, timeout_s: float | None = None, what: str = "reply") -> bytes:
        """Exactly ``size`` bytes within ``timeout_s`` [s] (default: the transport's), or
        ``ReplyTimeout`` naming how many came."""
        limit_s = self.timeout_s if timeout_s is None else timeout_s
        deadline = time.monotonic() + limit_s
        self._end_reads_at(None)
        data = bytearray()
        while len(data) < size:
            try:
                chunk, _ = self._read(size - len(data), max(0.0, deadline - time.monotonic()))
            except ReplyTimeout as timeout:
                raise ReplyTimeout(f"{self.name}: {what}: got {len(data)} of {size} bytes "
                                   f"({bytes(data)!r}) within {limit_s} s") from timeout.__cause__
            data += chunk
        return bytes(data)

    def read_line(self, timeout_s: float | None = None, max_bytes: int = 4096,
                  terminator: bytes = b"\n") -> bytes | None:
        """One line without its terminator, None if none completes within ``timeout_s`` [s].

        A partial line that came before a pause is kept for the next call; a line
        reaching ``max_bytes`` without terminator, or a message ending with END, is
        returned as it is.
        """
        limit_s = self.timeout_s if timeout_s is None else timeout_s
        deadline = time.monotonic() + limit_s
        self._end_reads_at(terminator[-1:])
        ended = False
        while not (ended or self._partial.endswith(terminator) or len(self._partial) >= max_bytes):
            try:
                chunk, ended = self._read(max_bytes - len(self._partial), max(0.0, deadline - time.monotonic()))
            except ReplyTimeout:
                return None
            self._partial += chunk
        line = bytes(self._partial)
        self._partial.clear()
        return line[: -len(terminator)] if line.endswith(terminator) else line

    def read_some(self, timeout_s: float) -> bytes:
        """Whatever has arrived, waiting up to ``timeout_s`` [s] for the first byte (b"" if
        none came); on a socket until the line pauses, on a serial port what is buffered."""
        self._end_reads_at(None)
        count = CHUNK_BYTES
        if self._serial:
            with self._failures("reading"):
                count = max(self._resource.bytes_in_buffer, 1)
        try:
            return self._read(count, timeout_s)[0]
        except ReplyTimeout:
            return b""

    def read_available(self, quiet_s: float) -> bytes:
        """All bytes that arrive until the line has been quiet for ``quiet_s`` [s]."""
        data = bytearray()
        while chunk := self.read_some(quiet_s):
            data += chunk
        return bytes(data)

    def discard_input(self) -> None:
        """Drop whatever has been received and not read (a partial line too); on a
        message-based resource only what this transport holds (see the module docstring)."""
        self._partial.clear()
        if self.message_based:
            return
        deadline = time.monotonic() + self.timeout_s
        while self.read_some(0.0) and time.monotonic() < deadline:
            pass

    def drain(self, quiet_s: float, max_s: float) -> bytes:
        """Wait until the line has been quiet for ``quiet_s`` [s] (at most ``max_s`` [s]),
        then drop all input; returns the bytes dropped. On a message-based resource a
        device clear instead, returning b"" (see the module docstring)."""
        if self.message_based and self._clear():
            self._partial.clear()
            return b""
        dropped = bytearray()
        deadline = time.monotonic() + max_s
        while (remaining := deadline - time.monotonic()) > 0:
            chunk = self.read_some(min(quiet_s, remaining))
            if not chunk and remaining > quiet_s:
                break
            dropped += chunk
        self.discard_input()
        return bytes(dropped)

    def _clear(self) -> bool:
        """Device clear; False if the backend has none for this resource."""
        self._set_timeout(self.timeout_s)
        try:
            self._resource.clear()
        except Exception as error:
            if (isinstance(error, self._VisaIOError)
                    and error.error_code == self._constants.StatusCode.error_nonsupported_operation):
                return False
            raise self._failure("clearing the device", error) from error
        return True

    def close(self) -> None:
        if self.is_open:
            self.is_open = False
            try:
                self._resource.close()
            except Exception:
                pass
