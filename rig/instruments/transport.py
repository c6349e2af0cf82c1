"""Byte transport for instruments over pyserial's ``serial_for_url``.

Works for device paths (``/dev/ttyACM0``), pty paths of the simulators and URLs
(``socket://127.0.0.1:5025``). Enforces an optional minimum gap between commands and
turns every pyserial or OS failure into ``PortError`` and every late reply into
``ReplyTimeout``.
"""

from __future__ import annotations

import socket
import threading
import time

import serial

from rig.instruments.errors import PortError, ReplyTimeout


class SerialTransport:
    """An open port: ``write``, ``read_exact``, ``read_line``, ``read_available``, ``close``.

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
        if self._port.timeout != timeout_s:
            self._port.timeout = timeout_s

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
            except (serial.SerialException, OSError) as error:
                raise self._fail("writing", error) from error
            self._last_activity = time.monotonic()

    def _read(self, size: int) -> bytes:
        try:
            data = self._port.read(size)
        except (serial.SerialException, OSError, TypeError) as error:
            raise self._fail("reading", error) from error
        if data:
            self._last_activity = time.monotonic()
        return data

    def read_exact(self, size: int, timeout_s: float | None = None, what: str = "reply") -> bytes:
        """Exactly ``size`` bytes, or ``ReplyTimeout`` naming how many came."""
        deadline = time.monotonic() + (self.timeout_s if timeout_s is None else timeout_s)
        data = bytearray()
        while len(data) < size:
            self._set_timeout(max(0.0, deadline - time.monotonic()))
            chunk = self._read(size - len(data))
            if not chunk and time.monotonic() >= deadline:
                raise ReplyTimeout(f"{self.name}: {what}: got {len(data)} of {size} bytes "
                                   f"({bytes(data)!r}) within {self.timeout_s if timeout_s is None else timeout_s} s")
            data += chunk
        return bytes(data)

    def read_line(self, timeout_s: float | None = None, max_bytes: int = 4096,
                  terminator: bytes = b"\n") -> bytes | None:
        """One line without its terminator, None if none completes within ``timeout_s``.

        A partial line is kept for the next call; a line reaching ``max_bytes`` without
        terminator is returned as it is (the caller sees it is not valid).
        """
        self._set_timeout(self.timeout_s if timeout_s is None else timeout_s)
        try:
            chunk = self._port.read_until(terminator, max_bytes - len(self._partial))
        except (serial.SerialException, OSError, TypeError) as error:
            raise self._fail("reading", error) from error
        self._partial += chunk
        if not (self._partial.endswith(terminator) or len(self._partial) >= max_bytes):
            return None
        self._last_activity = time.monotonic()
        line = bytes(self._partial)
        self._partial.clear()
        return line[: -len(terminator)] if line.endswith(terminator) else line

    def read_available(self, quiet_s: float) -> bytes:
        """All bytes that arrive until the line has been quiet for ``quiet_s``."""
        data = bytearray()
        self._set_timeout(quiet_s)
        while True:
            chunk = self._read(256)
            if not chunk:
                return bytes(data)
            data += chunk

    def discard_input(self) -> None:
        """Drop whatever has been received and not read."""
        try:
            self._port.reset_input_buffer()
        except (serial.SerialException, OSError) as error:
            raise self._fail("flushing", error) from error

    def close(self) -> None:
        if self.is_open:
            self.is_open = False
            try:
                self._port.close()
            except (serial.SerialException, OSError):
                pass
