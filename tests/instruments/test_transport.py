"""SerialTransport.query keeps replies aligned with their queries on a real pty."""

import threading
import time

import pytest

from rig.instruments.errors import PortError, ReplyTimeout
from rig.instruments.transport import SerialTransport
from sim_bench.devices.pty_port import PtyPort


class LateInstrument:
    """Answers each query line with ``replies[query]``: (prompt part, late part sent after ``late_s``)."""

    def __init__(self, replies: dict[bytes, tuple[bytes, bytes]], late_s: float):
        self.port = PtyPort()
        self.replies = replies
        self.late_s = late_s
        self._closing = threading.Event()
        self._thread = threading.Thread(target=self._serve, daemon=True)
        self._thread.start()

    def _serve(self) -> None:
        received = b""
        while not self._closing.is_set():
            if not self.port.wait_readable(0.01):
                continue
            received += self.port.read()
            while b"\n" in received:
                query, received = received.split(b"\n", 1)
                prompt, late = self.replies[query]
                self.port.write(prompt)
                if late:
                    time.sleep(self.late_s)
                    self.port.write(late)

    def close(self) -> None:
        self._closing.set()
        self._thread.join(2)
        self.port.close()


def read_line(transport):
    def read():
        line = transport.read_line()
        if line is None:
            raise ReplyTimeout("no reply line")
        return line
    return read


@pytest.mark.parametrize("prompt, late", [(b"", b"apple\n"), (b"ap", b"ple\n")], ids=["all late", "partly late"])
def test_a_reply_after_its_timeout_is_dropped_not_read_by_the_next_query(prompt, late):
    instrument = LateInstrument({b"A?": (prompt, late), b"B?": (b"banana\n", b"")}, late_s=1.0)
    transport = SerialTransport(instrument.port.path, timeout_s=0.3)
    try:
        with pytest.raises(ReplyTimeout):              # the rest comes 0.7 s after the timeout, within the quiet 2 s
            transport.query(b"A?\n", read_line(transport), quiet_s=2.0)
        assert transport.query(b"B?\n", read_line(transport)) == b"banana"
        assert transport.query(b"B?\n", read_line(transport)) == b"banana"
    finally:
        transport.close()
        instrument.close()


def test_lines_arriving_together_are_read_one_by_one_and_the_rest_kept_for_other_reads():
    port = PtyPort()
    transport = SerialTransport(port.path, timeout_s=0.5)
    try:
        port.write(b'{"a": 1}\n{"b": 2}\nhalf')
        time.sleep(0.05)
        assert transport.read_line() == b'{"a": 1}'
        assert transport.read_line() == b'{"b": 2}'
        assert transport.read_line(timeout_s=0.05) is None
        port.write(b" a line\nRAW")
        assert transport.read_line() == b"half a line"
        assert transport.read_exact(3) == b"RAW"
        port.write(b"x" * 10 + b"\n")
        assert transport.read_line(max_bytes=4) == b"xxxx"
        assert transport.read_line() == b"xxxxxx"
    finally:
        transport.close()
        port.close()


@pytest.mark.parametrize("read", [lambda t: t.read_line(timeout_s=0.123), lambda t: t.read_exact(1, timeout_s=0.123)])
def test_a_port_that_vanished_is_a_port_error_whatever_the_read_asks_of_it(read):
    port = PtyPort()
    transport = SerialTransport(port.path, timeout_s=0.5)
    try:
        port.close()
        with pytest.raises(PortError, match=port.path):
            read(transport)
    finally:
        transport.close()
