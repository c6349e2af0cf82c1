"""Displacement sensors over serial: a generic streaming sensor and the Keyence LK-G laser.

Both yield ``(t_s, x_m)`` samples from :meth:`samples` (time [s] from the first sample,
displacement [m]) until the caller stops iterating.

**Streaming** (:class:`StreamingDisplacementSensor`): the sensor sends one number per
line (``\\n`` or ``\\r\\n``) at a fixed, known rate, in a known unit (``mm``, ``um``,
``m``); the time of sample n is n / rate, so the host's timing does not matter. This is
what most laser triangulation sensors' ASCII output modes and many analogue-to-serial
converters send.

**Keyence LK-G series** (:class:`KeyenceLkG`, RS-232C, 9600-115200 8N1, CR
terminated): the host polls ``M1`` and the controller answers ``M1,<value>`` with the
OUT1 value in mm as a sign and seven characters (``M1,+01.2345``); ``M1,+FFFFFFF`` (or
``-FFFFFFF``) is out of range (no target, beyond the measuring range) and an error
is ``ER,M1,<code>`` (00 command, 01 status, 20 length, 21 parameter count, 22
parameter, 88 timeout, 99 other). Samples are timed by the host clock halfway through each poll,
polled at ``rate_hz`` at most.
"""

from __future__ import annotations

import time
from typing import Iterator, Protocol

from rig.instruments.errors import CommandRejected, GarbledReply, InstrumentError, ReplyTimeout
from rig.instruments.transport import SerialTransport

LENGTH_UNITS_M = {"m": 1.0, "mm": 1e-3, "um": 1e-6}
"""Unit of a streaming sensor's numbers -> metres per unit."""
KEYENCE_ERRORS = {"00": "command error", "01": "status error", "20": "command length error",
                  "21": "parameter count error", "22": "invalid parameter", "88": "timeout error", "99": "other error"}
RATE_RANGE_HZ = (1.0, 100_000.0)
MAX_LOST_POLLS = 3


class OutOfRange(InstrumentError):
    """The sensor sees no target or the target is beyond its measuring range."""


class DisplacementSensor(Protocol):
    """What the free-vibration acquisition needs of a sensor."""

    name: str
    rate_hz: float

    def samples(self) -> Iterator[tuple[float, float]]: ...

    def close(self) -> None: ...


def _check_rate(rate_hz: float) -> float:
    low, high = RATE_RANGE_HZ
    if not low <= rate_hz <= high:
        raise ValueError(f"rate_hz={rate_hz!r} is outside the allowed range {low:g}..{high:g} Hz")
    return rate_hz


class StreamingDisplacementSensor:
    """A sensor on ``url`` streaming one number per line at ``rate_hz`` [Hz] in ``unit``."""

    name = "streaming displacement sensor"

    def __init__(self, url: str, rate_hz: float, unit: str = "mm", baudrate: int = 115200, timeout_s: float = 1.0):
        if unit not in LENGTH_UNITS_M:
            raise ValueError(f"unit={unit!r} is not one of {', '.join(LENGTH_UNITS_M)}")
        self.rate_hz = _check_rate(rate_hz)
        self.metres_per_unit = LENGTH_UNITS_M[unit]
        self.transport = SerialTransport(url, baudrate, timeout_s, name=self.name)

    def samples(self) -> Iterator[tuple[float, float]]:
        """Samples from the next complete line on (what came before, and the first
        partial line, are dropped)."""
        self.transport.discard_input()
        lines = self._lines()
        next(lines)
        for n, text in enumerate(lines):
            try:
                value = float(text)
            except ValueError:
                raise GarbledReply(f"{self.name}: line {text!r} is not a number") from None
            yield n / self.rate_hz, value * self.metres_per_unit

    def _lines(self) -> Iterator[str]:
        pending = b""
        while True:
            chunk = self.transport.read_some(self.transport.timeout_s)
            if not chunk:
                raise ReplyTimeout(f"{self.name}: no reading within {self.transport.timeout_s:g} s (is it streaming "
                                   f"at {self.rate_hz:g} Hz on {self.transport.url}?)")
            *complete, pending = (pending + chunk).split(b"\n")
            for line in complete:
                yield line.decode("ascii", "replace").strip()

    def close(self) -> None:
        self.transport.close()


def parse_keyence_value(reply: str, command: str = "M1", where: str = "keyence lk-g") -> float:
    """Displacement [m] in a Keyence LK-G reply to ``M1`` (``M1,+01.2345`` in mm)."""
    if reply.startswith("ER,"):
        code = reply.rsplit(",", 1)[-1]
        raise CommandRejected(f"{where}: {command!r} answered {reply!r}: {KEYENCE_ERRORS.get(code, 'unknown error')}",
                              code=code)
    head, _, value = reply.partition(",")
    if head != command or len(value) < 2 or value[0] not in "+-":
        raise GarbledReply(f"{where}: reply {reply!r} to {command!r} is not '{command},<sign><value>'")
    if value[1:].strip("F") == "":
        raise OutOfRange(f"{where}: {reply!r}: out of range (no target, or beyond the measuring range)")
    try:
        return float(value) * 1e-3
    except ValueError:
        raise GarbledReply(f"{where}: value {value!r} in {reply!r} is not a number") from None


class KeyenceLkG:
    """A Keyence LK-G controller on ``url``, polled for OUT1 at ``rate_hz`` [Hz] at most."""

    name = "keyence lk-g"

    def __init__(self, url: str, rate_hz: float = 200.0, baudrate: int = 115200, timeout_s: float = 0.5):
        self.rate_hz = _check_rate(rate_hz)
        self.transport = SerialTransport(url, baudrate, timeout_s, name=self.name)

    def read(self) -> float:
        """One OUT1 value [m]."""
        return self.transport.query(b"M1\r", self._reply)

    def _reply(self) -> float:
        line = self.transport.read_line(terminator=b"\r")
        if line is None:
            raise ReplyTimeout(f"{self.name}: no reply to 'M1' within {self.transport.timeout_s:g} s")
        return parse_keyence_value(line.decode("ascii", "replace"), "M1", self.name)

    def samples(self) -> Iterator[tuple[float, float]]:
        """Polled samples, each timed by the host clock halfway between the poll and its
        reply (the sensor latches the value in between); a lost or garbled reply is polled
        again (the record then has a gap), up to ``MAX_LOST_POLLS`` in a row."""
        interval = 1.0 / self.rate_hz
        start = time.monotonic()
        next_poll = start
        lost = 0
        while True:
            polled = time.monotonic()
            try:
                value = self.read()
            except (ReplyTimeout, GarbledReply):
                lost += 1
                if lost >= MAX_LOST_POLLS:
                    raise
                continue
            lost = 0
            yield (polled + time.monotonic()) / 2 - start, value
            next_poll += interval
            wait = next_poll - time.monotonic()
            if wait > 0:
                time.sleep(wait)
            else:
                next_poll = time.monotonic()

    def close(self) -> None:
        self.transport.close()


DISPLACEMENT_PROTOCOLS = ("stream", "keyence-lk-g")


def open_displacement_sensor(url: str, protocol: str, rate_hz: float, unit: str = "mm",
                             baudrate: int = 115200) -> DisplacementSensor:
    """The sensor on ``url``: ``stream`` (one number per line at ``rate_hz`` in ``unit``)
    or ``keyence-lk-g`` (polled at ``rate_hz``, always mm)."""
    if protocol == "stream":
        return StreamingDisplacementSensor(url, rate_hz, unit, baudrate)
    if protocol == "keyence-lk-g":
        return KeyenceLkG(url, rate_hz, baudrate)
    raise ValueError(f"displacement sensor protocol {protocol!r} is not one of {', '.join(DISPLACEMENT_PROTOCOLS)}")
