"""Driver of the Korad/Tenma KA3005P family of programmable DC supplies.

9600 8N1, ASCII commands without terminator, fixed-length replies (5 characters for
set-points and read-backs, one status byte), at least 50 ms between commands or the
supply merges them into one it does not understand. Some firmware versions send one
extra byte after the ``ISET1?`` reply; the driver discards it. Replies carry no
reference to their query, so every query first drops stale input, and a late, short or
garbled reply is waited out and dropped before the error is raised (see
``SerialTransport.query``): a retry reads its own reply, never an earlier one. Every
setting is read back and compared (``ReadbackMismatch``); any error and ``close()``
switch the output off first.
"""

from __future__ import annotations

import re
import threading
from dataclasses import dataclass

from rig.instruments.errors import GarbledReply, InstrumentError
from rig.instruments.properties import Instrument, control, measurement
from rig.instruments.safety import switch_off_on_error, switch_off_unless_lost_reply
from rig.instruments.transport import SerialTransport

BAUDRATE = 9600
COMMAND_GAP_S = 0.05
EXTRA_BYTE_WAIT_S = 0.03
STATUS_CV = 0x01
STATUS_OUTPUT = 0x40


@dataclass(frozen=True)
class SupplyStatus:
    """Decoded ``STATUS?`` byte: output on, constant-voltage (else constant-current) mode."""

    output_on: bool
    constant_voltage: bool
    raw: int

    @classmethod
    def decode(cls, reply: str) -> "SupplyStatus":
        """The status of a one-character ``STATUS?`` reply."""
        raw = ord(reply)
        return cls(output_on=bool(raw & STATUS_OUTPUT), constant_voltage=bool(raw & STATUS_CV), raw=raw)


def _status_output(reply: str) -> bool:
    return SupplyStatus.decode(reply).output_on


class Ka3005pSupply(Instrument):
    """A KA3005P on ``url``; use as a context manager or call ``close()``."""

    name = "ka3005p"
    VOLTAGE_RANGE_V = (0.0, 30.0)
    CURRENT_RANGE_A = (0.0, 5.0)
    REPLY_BYTES = {"VSET1?": 5, "ISET1?": 5, "VOUT1?": 5, "IOUT1?": 5, "STATUS?": 1}
    REPLY_FORMS = {"VSET1?": r"\d\d\.\d\d", "ISET1?": r"\d\.\d\d\d", "VOUT1?": r"\d\d\.\d\d", "IOUT1?": r"\d\.\d\d\d",
                   "STATUS?": r"[\x00-\xff]"}

    voltage_setpoint = control("VSET1?", "VSET1:%05.2f", "Output voltage set-point [V], read back after setting.",
                               values=VOLTAGE_RANGE_V, unit="V", verify=0.0051)
    current_limit = control("ISET1?", "ISET1:%05.3f", "Current limit [A], read back after setting.",
                            values=CURRENT_RANGE_A, unit="A", verify=0.00051)
    output_enabled = control("STATUS?", "OUT%d", "Output switched on (bool), checked in the status byte.",
                             get_process=_status_output, set_process=int, verify=0)
    voltage = measurement("VOUT1?", "Measured output voltage [V].")
    current = measurement("IOUT1?", "Measured output current [A].")

    def __init__(self, url: str, timeout_s: float = 0.5, switch_off_on_connect: bool = True):
        self.transport = SerialTransport(url, BAUDRATE, timeout_s, min_gap_s=COMMAND_GAP_S, name=self.name)
        self.timeout_s = timeout_s
        self._closed = False
        self._io_lock = threading.RLock()
        try:
            if switch_off_on_connect:
                self.identity = self._safely(self._identify_and_switch_off)
            else:
                self.identity = self.identify()
        except BaseException:
            self.transport.close()
            raise

    def __enter__(self) -> "Ka3005pSupply":
        return self

    def __exit__(self, *exc) -> None:
        self.close()

    # -- bytes --------------------------------------------------------------------------

    def write(self, command: str) -> None:
        with self._io_lock:
            self.transport.write(command.encode("ascii"))

    def ask(self, command: str) -> str:
        """Send a query and read its fixed-length reply (``REPLY_BYTES``, of the form
        ``REPLY_FORMS``), aligned with the query (see the module docstring); a query and
        its reply are one step, so another thread (an emergency stop) never takes its bytes."""
        with self._io_lock:
            return self.transport.query(command.encode("ascii"), lambda: self._reply_to(command))

    def _reply_to(self, command: str) -> str:
        reply = self.transport.read_exact(self.REPLY_BYTES[command], what=f"reply to {command!r}")
        if command == "ISET1?":
            extra = self.transport.read_available(EXTRA_BYTE_WAIT_S)
            if len(extra) > 1:
                raise GarbledReply(f"{self.name}: {len(extra)} unexpected bytes after the ISET1? reply: {extra!r}")
        text = reply.decode("latin-1")
        if not re.fullmatch(self.REPLY_FORMS[command], text):
            raise GarbledReply(f"{self.name}: reply {reply!r} to {command!r} is not of the form {self.REPLY_FORMS[command]}")
        return text

    def _identify_and_switch_off(self) -> str:
        identity = self.identify()
        self.output_enabled = False
        return identity

    def identify(self) -> str:
        """The ``*IDN?`` string (variable length, ended by silence)."""
        with self._io_lock:
            return self.transport.query(b"*IDN?", self._identity_reply)

    def _identity_reply(self) -> str:
        reply = self.transport.read_exact(1, what="reply to '*IDN?'") + self.transport.read_available(0.05)
        text = reply.decode("ascii", "replace")
        if not text.isprintable():
            raise GarbledReply(f"{self.name}: garbled identity {reply!r}")
        return text

    # -- operations ---------------------------------------------------------------------

    def _safely(self, action, *args):
        return switch_off_on_error(self._switch_off_quietly, action, *args)

    def _reading(self, query, *args):
        return switch_off_unless_lost_reply(self._switch_off_quietly, query, *args)

    def _switch_off_quietly(self) -> None:
        """Switch the output off, verified if the supply answers; never raises."""
        try:
            with self._io_lock:
                self.transport.discard_input()
                self.output_enabled = False
        except InstrumentError:
            try:
                self.write("OUT0")
            except InstrumentError:
                pass

    def set_voltage(self, voltage_V: float) -> None:
        """Set the output voltage [V] and verify it."""
        self._safely(setattr, self, "voltage_setpoint", voltage_V)

    def set_current_limit(self, current_A: float) -> None:
        """Set the current limit [A] and verify it."""
        self._safely(setattr, self, "current_limit", current_A)

    def output_on(self) -> None:
        self._safely(setattr, self, "output_enabled", True)

    def output_off(self) -> None:
        """Switch the output off and verify it in the status byte."""
        self._safely(setattr, self, "output_enabled", False)

    def status(self) -> SupplyStatus:
        return SupplyStatus.decode(self._reading(self.ask, "STATUS?"))

    def measure(self) -> tuple[float, float]:
        """Measured (voltage [V], current [A])."""
        return self._reading(lambda: (self.voltage, self.current))

    def close(self) -> None:
        """Switch the output off (verified when possible), then release the port."""
        if self._closed:
            return
        self._closed = True
        try:
            self._switch_off_quietly()
        finally:
            self.transport.close()
