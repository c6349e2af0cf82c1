"""The device end of a pseudo-terminal in raw mode, for simulated instruments.

A driver opens ``PtyPort.path`` with pyserial like any serial port. The simulator
keeps the slave end open too, so a client closing or dying never makes the device
side fail; bytes written while nobody listens wait in the terminal's buffer, and
bytes that do not fit are dropped (counted in ``dropped_bytes``), as a USB device would.
"""

from __future__ import annotations

import os
import pty
import select
import tty


class PtyPort:
    """Master end of a raw pty; ``path`` is the slave device a driver opens."""

    def __init__(self) -> None:
        self.master_fd, self._slave_fd = pty.openpty()
        tty.setraw(self._slave_fd)
        os.set_blocking(self.master_fd, False)
        self.path = os.ttyname(self._slave_fd)
        self.dropped_bytes = 0
        self.closed = False

    def fileno(self) -> int:
        return self.master_fd

    def wait_readable(self, timeout_s: float) -> bool:
        """True once bytes from the driver are waiting (False after ``timeout_s``)."""
        if self.closed:
            return False
        readable, _, _ = select.select([self.master_fd], [], [], timeout_s)
        return bool(readable)

    def read(self, size: int = 4096) -> bytes:
        """Bytes received from the driver (b"" if none are waiting)."""
        try:
            return os.read(self.master_fd, size)
        except (BlockingIOError, OSError):
            return b""

    def write(self, data: bytes) -> None:
        """Send ``data`` to the driver; whatever the terminal buffer cannot take is dropped."""
        view = memoryview(data)
        while view:
            try:
                written = os.write(self.master_fd, view)
            except BlockingIOError:
                self.dropped_bytes += len(view)
                return
            except OSError:
                return
            view = view[written:]

    def close(self) -> None:
        if not self.closed:
            self.closed = True
            os.close(self.master_fd)
            os.close(self._slave_fd)
