"""Byte transports for instruments: pyserial's ``serial_for_url`` or a VISA resource.

:class:`SerialTransport` works for device paths (``/dev/ttyACM0``), pty paths of the
simulators and URLs (``socket://127.0.0.1:5025``). :func:`open_transport` opens a
VISA resource name (``TCPIP0::192.168.1.20::inst0::INSTR``, ``USB0::...::INSTR``,
``TCPIP0::host::5025::SOCKET``) as a :class:`rig.instruments.visa_transport.VisaTransport`
instead, importing PyVISA only then. Both enforce an optional minimum gap between
commands and turn every port failure into ``PortError`` and every late reply into
``ReplyTimeout``. :meth:`Transport.query` keeps the replies of a protocol without
request ids aligned with their queries: a reply that comes after its timeout is
dropped, never read as the reply to a later query.
"""

from __future__ import annotations

import abc
import logging
import re
import socket
import threading
import time
from typing import Callable, TypeVar

import serial

from rig.instruments.errors import GarbledReply, PortError, ReplyTimeout

log = logging.getLogger(__name__)
Reply = TypeVar("Reply")

try:
    from termios import error as TerminalError
except ImportError:  # no termios on Windows
    TerminalError = OSError
PORT_FAILURES = (serial.SerialException, OSError, TerminalError)
"""What pyserial raises when the port dies: a write to a vanished pty or unplugged USB
adapter fails in ``tcdrain`` with ``termios.error``, which is no ``OSError``."""


VISA_ADDRESS = re.compile(r"^((USB|TCPIP|GPIB|VXI)\d*|ASRL[^:]*)::.*")
"""A VISA resource name, e.g. ``USB0::0x0957::0x2807::MY52300000::INSTR`` or
``ASRL/dev/ttyUSB0::INSTR``."""


def is_visa_address(address: str) -> bool:
    """Whether ``address`` is a VISA resource name rather than a port path or URL."""
    return VISA_ADDRESS.match(address) is not None


class Transport(abc.ABC):
    """An open port: ``write``, ``read_exact``, ``read_line``, ``read_some``,
    ``read_available``, ``discard_input``, ``drain``, ``query``, ``close``.

    Subclasses set ``url``, ``name``, ``timeout_s`` (default reply limit [s]) and
    ``is_open`` and implement the reads and writes; :meth:`query` is shared.
    """

    url: str
    name: str
    timeout_s: float
    is_open: bool

    @abc.abstractmethod
    def write(self, data: bytes) -> None:
        raise NotImplementedError

    @abc.abstractmethod
    def read_exact(self, size: int, timeout_s: float | None = None, what: str = "reply") -> bytes:
        raise NotImplementedError

    @abc.abstractmethod
    def read_line(self, timeout_s: float | None = None, max_bytes: int = 4096,
                  terminator: bytes = b"\n") -> bytes | None:
        raise NotImplementedError

    @abc.abstractmethod
    def read_some(self, timeout_s: float) -> bytes:
        raise NotImplementedError

    @abc.abstractmethod
    def read_available(self, quiet_s: float) -> bytes:
        raise NotImplementedError

    @abc.abstractmethod
    def discard_input(self) -> None:
        raise NotImplementedError

    @abc.abstractmethod
    def drain(self, quiet_s: float, max_s: float) -> bytes:
        raise NotImplementedError

    @abc.abstractmethod
    def close(self) -> None:
        raise NotImplementedError

    def query(self, data: bytes, read: Callable[[], Reply], quiet_s: float | None = None) -> Reply:
        """Send ``data`` and return ``read()``, its reply, kept aligned with the query.

        Input left from earlier exchanges is dropped before ``data`` is sent. When
        ``read`` raises ``ReplyTimeout`` or ``GarbledReply`` the rest of a late or
        broken reply is waited out — until the line has been quiet for ``quiet_s`` [s]
        (default: the reply timeout), at most ten times that — and dropped before the
        error propagates, so that a retry reads its own reply.
        """
        quiet_s = self.timeout_s if quiet_s is None else quiet_s
        self.discard_input()
        self.write(data)
        try:
            return read()
        except (ReplyTimeout, GarbledReply):
            dropped = self.drain(quiet_s, 10 * quiet_s)
            if dropped:
                log.warning("%s: dropped %r that came after a failed reply to %r", self.name, dropped, data)
            raise


def open_transport(address: str, baudrate: int = 115200, timeout_s: float = 1.0, min_gap_s: float = 0.0,
                   name: str | None = None) -> Transport:
    """The transport for ``address``: a VISA resource name opens a ``VisaTransport``
    (needs the ``visa`` extra), anything else a :class:`SerialTransport`.

    ``baudrate`` [bit/s] applies to serial ports (``ASRL...::INSTR`` too),
    ``timeout_s`` is the default reply limit [s] and ``min_gap_s`` the least time
    between one exchange and the next write [s].
    """
    if is_visa_address(address):
        from rig.instruments.visa_transport import VisaTransport
        return VisaTransport(address, baudrate, timeout_s, min_gap_s, name=name)
    return SerialTransport(address, baudrate, timeout_s, min_gap_s, name=name)


class SerialTransport(Transport):
    """An open pyserial port (see :class:`Transport`).

    ``min_gap_s`` is the least time between the end of one exchange (last byte written
    or read) and the next write [s].
    """

    def __init__(self, url: str, baudrate: int = 115200, timeout_s: float = 1.0, min_gap_s: float = 0.0,
                 name: str | None = None):
        self.url = url
        self.name = name or url
        self.timeout_s = timeout_s
        self.min_gap_s = min_gap_s
        self._last_activity = 0.0
        self._write_lock = threading.Lock()
        self._partial = bytearray()
        try:
            self._port = serial.serial_for_url(url, baudrate=baudrate, timeout=timeout_s, write_timeout=timeout_s)
            self._port.reset_input_buffer()
            self._disable_nagle()
        except (serial.SerialException, OSError, ValueError) as error:
            raise PortError(f"{self.name}: cannot open port {url!r}: {error}") from error
        self.is_open = True

    def _disable_nagle(self) -> None:
        """On ``socket://`` send each command at once: Nagle's algorithm would hold a
        command that follows an unanswered one until the peer's delayed ACK (~40 ms)."""
        connection = getattr(self._port, "_socket", None)
        if isinstance(connection, socket.socket):
            connection.setsockopt(socket.IPPROTO_TCP, socket.TCP_NODELAY, 1)

    def _set_timeout(self, timeout_s: float) -> None:
        """The port's read timeout [s]; setting it reconfigures the port, which fails on one that vanished."""
        if self._port.timeout != timeout_s:
            try:
                self._port.timeout = timeout_s
            except PORT_FAILURES as error:
                raise self._fail("setting its timeout", error) from error

    def _fail(self, action: str, error: Exception) -> PortError:
        return PortError(f"{self.name}: port {self.url!r} failed while {action}: {error}")

    def write(self, data: bytes) -> None:
        """Send ``data``, first waiting out the minimum command gap."""
        with self._write_lock:
            wait = self._last_activity + self.min_gap_s - time.monotonic()
            if wait > 0:
                time.sleep(wait)
            try:
                self._port.write(data)
                self._port.flush()
            except PORT_FAILURES as error:
                raise self._fail("writing", error) from error
            self._last_activity = time.monotonic()

    def _read(self, size: int) -> bytes:
        """Up to ``size`` bytes: first those a line read took beyond its line, then the port's."""
        if self._partial:
            data = bytes(self._partial[:size])
            del self._partial[:size]
            return data
        return self._read_port(size)

    def _read_port(self, size: int) -> bytes:
        """Up to ``size`` bytes from the port within its timeout."""
        try:
            data = self._port.read(size)
        except (*PORT_FAILURES, TypeError) as error:
            raise self._fail("reading", error) from error
        if data:
            self._last_activity = time.monotonic()
        return data

    def read_exact(self, size: int, timeout_s: float | None = None, what: str = "reply") -> bytes:
        """Exactly ``size`` bytes within ``timeout_s`` [s] (default: the port's), or
        ``ReplyTimeout`` naming how many came."""
        limit_s = self.timeout_s if timeout_s is None else timeout_s
        deadline = time.monotonic() + limit_s
        data = bytearray()
        while len(data) < size:
            self._set_timeout(max(0.0, deadline - time.monotonic()))
            chunk = self._read(size - len(data))
            if not chunk and time.monotonic() >= deadline:
                raise ReplyTimeout(f"{self.name}: {what}: got {len(data)} of {size} bytes "
                                   f"({bytes(data)!r}) within {limit_s} s")
            data += chunk
        return bytes(data)

    def read_line(self, timeout_s: float | None = None, max_bytes: int = 4096,
                  terminator: bytes = b"\n") -> bytes | None:
        """One line without its terminator, None if none completes within ``timeout_s`` [s].

        A partial line is kept for the next call; a line reaching ``max_bytes`` without
        terminator is returned as it is (the caller sees it is not valid). The port is read
        a chunk at a time (what has arrived), not byte by byte: what follows the line is
        kept for the next read.
        """
        limit_s = self.timeout_s if timeout_s is None else timeout_s
        deadline = time.monotonic() + limit_s
        while True:
            end = self._partial.find(terminator)
            if end >= 0 or len(self._partial) >= max_bytes:
                cut = min(end + len(terminator) if end >= 0 else max_bytes, max_bytes)
                line = bytes(self._partial[:cut])
                del self._partial[:cut]
                return line[: -len(terminator)] if line.endswith(terminator) else line
            self._set_timeout(max(0.0, deadline - time.monotonic()))
            try:
                waiting = self._port.in_waiting
            except PORT_FAILURES as error:
                raise self._fail("reading", error) from error
            chunk = self._read_port(max(1, min(waiting, max_bytes)))
            if not chunk:
                return None
            self._partial += chunk

    def read_some(self, timeout_s: float) -> bytes:
        """Whatever has arrived, waiting up to ``timeout_s`` [s] for the first byte (b"" if
        none came): one system call per chunk, for a device that streams."""
        self._set_timeout(timeout_s)
        try:
            waiting = self._port.in_waiting
        except PORT_FAILURES as error:
            raise self._fail("reading", error) from error
        return self._read(max(waiting, 1))

    def read_available(self, quiet_s: float) -> bytes:
        """All bytes that arrive until the line has been quiet for ``quiet_s`` [s]."""
        data = bytearray()
        self._set_timeout(quiet_s)
        while True:
            chunk = self._read(256)
            if not chunk:
                return bytes(data)
            data += chunk

    def discard_input(self) -> None:
        """Drop whatever has been received and not read (a partial line too)."""
        self._partial.clear()
        try:
            self._port.reset_input_buffer()
        except PORT_FAILURES as error:
            raise self._fail("flushing", error) from error

    def drain(self, quiet_s: float, max_s: float) -> bytes:
        """Wait until the line has been quiet for ``quiet_s`` [s] (at most ``max_s`` [s]),
        then drop all input; returns the bytes dropped."""
        dropped = bytearray()
        deadline = time.monotonic() + max_s
        while (remaining := deadline - time.monotonic()) > 0:
            self._set_timeout(min(quiet_s, remaining))
            chunk = self._read(1)
            if not chunk and remaining > quiet_s:
                break
            dropped += chunk
        self.discard_input()
        return bytes(dropped)

    def close(self) -> None:
        if self.is_open:
            self.is_open = False
            try:
                self._port.close()
            except PORT_FAILURES:
                pass
