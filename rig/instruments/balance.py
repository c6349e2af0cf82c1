"""Drivers of laboratory balances over serial: Mettler Toledo MT-SICS, Ohaus and Sartorius print formats.

Every driver offers the same three operations (:class:`Balance`): ``stable_weight``
(a reading the balance calls stable, or :class:`BalanceNotStable` after ``timeout_s``
naming the last reading), ``weight`` (the reading now, stable or not) and ``zero``;
masses are in kg. The reply formats are parsed in :mod:`rig.instruments.balance_formats`.

**MT-SICS** (Mettler Toledo; also the Ohaus/Sartorius "MT-SICS compatible" modes):
9600 8N1 by default, commands and replies end with CR LF. ``@`` cancels whatever is
pending and answers ``I4 A "<serial number>"``; ``S`` answers once the weight is stable
(``S S <value> <unit>``) or ``S I`` when the balance gives up; ``SI`` answers at once,
``S S`` or ``S D`` (dynamic); ``Z`` zeroes (``Z A``, or ``Z I`` when no stability,
``Z +``/``Z -`` outside the zero range). A balance whose ``S`` is still pending after
``timeout_s`` is cancelled with ``@`` and read with ``SI`` for the error message.

**Print formats** (Ohaus ``IP``, Sartorius ``ESC P``): the balance prints one line per
request; stability is in the line (Ohaus ``?``, Sartorius unit missing), so
``stable_weight`` asks until a stable line comes. Zeroing sends Ohaus ``Z`` or
Sartorius ``ESC T`` (no reply). Every command ends with CR LF.
"""

from __future__ import annotations

import time
from typing import Callable, Protocol

from rig.instruments.balance_formats import (BalanceNotStable, BalanceOverload, BalanceReading, BalanceUnderload,
                                             check_mt_sics_status, parse_mt_sics_weight, parse_ohaus, parse_sartorius)
from rig.instruments.errors import CommandRejected, GarbledReply, ReplyTimeout
from rig.instruments.transport import SerialTransport

__all__ = ["Balance", "BalanceNotStable", "BalanceOverload", "BalanceUnderload", "MtSicsBalance",
           "PrintFormatBalance", "BALANCE_PROTOCOLS", "open_balance"]

DEFAULT_STABLE_TIMEOUT_S = 20.0
POLL_INTERVAL_S = 0.05


class Balance(Protocol):
    """What an acquisition needs of a balance (masses in kg, times in s)."""

    name: str

    def stable_weight(self, timeout_s: float = DEFAULT_STABLE_TIMEOUT_S) -> BalanceReading: ...

    def weight(self) -> BalanceReading: ...

    def zero(self, timeout_s: float = DEFAULT_STABLE_TIMEOUT_S) -> None: ...

    def close(self) -> None: ...


class LineBalance:
    """Base of a balance that answers commands with CR LF lines on a :class:`SerialTransport`."""

    name = "balance"
    TERMINATOR = b"\r\n"

    def __init__(self, url: str, baudrate: int, timeout_s: float):
        self.transport = SerialTransport(url, baudrate, timeout_s, name=self.name)
        self.timeout_s = timeout_s

    def __enter__(self):
        return self

    def __exit__(self, *exc) -> None:
        self.close()

    def _read_line(self, what: str, timeout_s: float | None = None) -> str:
        limit_s = self.timeout_s if timeout_s is None else timeout_s
        line = self.transport.read_line(limit_s, terminator=self.TERMINATOR)
        if line is None:
            raise ReplyTimeout(f"{self.name}: no reply to {what} within {limit_s:g} s")
        text = line.decode("ascii", "replace").rstrip("\r")
        if not text.isprintable():
            raise GarbledReply(f"{self.name}: garbled reply {line!r} to {what}")
        return text

    def ask(self, command: bytes, what: str, timeout_s: float | None = None) -> str:
        """Send ``command`` (terminator added) and return its one-line reply."""
        return self.transport.query(command + self.TERMINATOR, lambda: self._read_line(what, timeout_s),
                                    quiet_s=min(self.timeout_s, 0.2))

    def close(self) -> None:
        self.transport.close()


class MtSicsBalance(LineBalance):
    """An MT-SICS balance on ``url``; ``identity`` is its serial number (from ``@``)."""

    name = "mt-sics balance"

    def __init__(self, url: str, baudrate: int = 9600, timeout_s: float = 1.0):
        super().__init__(url, baudrate, timeout_s)
        try:
            self.identity = self.reset()
        except BaseException:
            self.close()
            raise

    def reset(self) -> str:
        """Cancel any pending command (``@``); returns the serial number of the ``I4 A`` reply.

        Lines that a cancelled command still sends before the ``I4`` reply are skipped.
        """
        self.transport.discard_input()
        self.transport.write(b"@" + self.TERMINATOR)
        deadline = time.monotonic() + self.timeout_s
        while True:
            line = self._read_line("'@'", max(deadline - time.monotonic(), 0.0))
            if line.startswith("I4"):
                parts = line.split(None, 2)
                if len(parts) < 3 or parts[1] != "A":
                    raise GarbledReply(f"{self.name}: reply {line!r} to '@' is not 'I4 A \"<serial number>\"'")
                return parts[2].strip('"')
            check_mt_sics_status(line, "@", self.name)

    def weight(self) -> BalanceReading:
        """The reading now (``SI``), stable or dynamic."""
        return parse_mt_sics_weight(self.ask(b"SI", "'SI'"), "SI", self.name)

    def stable_weight(self, timeout_s: float = DEFAULT_STABLE_TIMEOUT_S) -> BalanceReading:
        """The next stable reading (``S``); :class:`BalanceNotStable` after ``timeout_s`` [s]
        or when the balance answers ``S I``, naming the reading it still shows."""
        try:
            reply = self.ask(b"S", "'S'", timeout_s)
            return parse_mt_sics_weight(reply, "S", self.name)
        except ReplyTimeout:
            self.reset()
            raise BalanceNotStable(f"{self.name}: no stable weight within {timeout_s:g} s "
                                   f"({self._still_showing()}); is the balance in a draught or touched?") from None
        except CommandRejected as error:
            if error.code != "I":
                raise
            raise BalanceNotStable(f"{self.name}: 'S' answered 'S I', the balance found no stable weight "
                                   f"({self._still_showing()})") from None

    def _still_showing(self) -> str:
        try:
            reading = self.weight()
        except (ReplyTimeout, GarbledReply, CommandRejected) as error:
            return f"and 'SI' failed too: {error}"
        return f"it shows {reading.mass_kg * 1e3:.5g} g, {'stable' if reading.stable else 'dynamic'}: {reading.raw!r}"

    def zero(self, timeout_s: float = DEFAULT_STABLE_TIMEOUT_S) -> None:
        """Zero the balance (``Z``); :class:`BalanceNotStable` when it finds no stable weight."""
        try:
            reply = self.ask(b"Z", "'Z'", timeout_s)
        except ReplyTimeout:
            self.reset()
            raise BalanceNotStable(f"{self.name}: 'Z' did not complete within {timeout_s:g} s") from None
        if reply.strip() == "Z A":
            return
        try:
            check_mt_sics_status(reply, "Z", self.name)
        except CommandRejected as error:
            if error.code == "I":
                raise BalanceNotStable(f"{self.name}: 'Z' answered 'Z I', no stable weight to zero on") from None
            raise
        raise GarbledReply(f"{self.name}: reply {reply!r} to 'Z' is not 'Z A'")


class PrintFormatBalance(LineBalance):
    """A balance that prints one line per ``print_command`` in a print format read by ``parse``."""

    def __init__(self, url: str, name: str, parse: Callable[[str, str], BalanceReading], print_command: bytes,
                 zero_command: bytes, baudrate: int = 9600, timeout_s: float = 1.0):
        self.name = name
        super().__init__(url, baudrate, timeout_s)
        self.parse = parse
        self.print_command = print_command
        self.zero_command = zero_command

    def weight(self) -> BalanceReading:
        """The line the balance prints now."""
        return self.parse(self.ask(self.print_command, repr(self.print_command)), self.name)

    def stable_weight(self, timeout_s: float = DEFAULT_STABLE_TIMEOUT_S) -> BalanceReading:
        """Print until a stable line comes; :class:`BalanceNotStable` after ``timeout_s`` [s]."""
        deadline = time.monotonic() + timeout_s
        while True:
            reading = self.weight()
            if reading.stable:
                return reading
            if time.monotonic() >= deadline:
                raise BalanceNotStable(f"{self.name}: no stable weight within {timeout_s:g} s (it shows "
                                       f"{reading.mass_kg * 1e3:.5g} g, unstable: {reading.raw!r})")
            time.sleep(POLL_INTERVAL_S)

    def zero(self, timeout_s: float = DEFAULT_STABLE_TIMEOUT_S) -> None:
        """Send the zero command, then wait for a stable reading."""
        self.transport.write(self.zero_command + self.TERMINATOR)
        self.stable_weight(timeout_s)


def _ohaus(url: str, **options) -> PrintFormatBalance:
    return PrintFormatBalance(url, "ohaus balance", parse_ohaus, b"IP", b"Z", **options)


def _sartorius(url: str, **options) -> PrintFormatBalance:
    return PrintFormatBalance(url, "sartorius balance", parse_sartorius, b"\x1bP", b"\x1bT", **options)


BALANCE_PROTOCOLS: dict[str, Callable[..., Balance]] = {"mt-sics": MtSicsBalance, "ohaus": _ohaus,
                                                        "sartorius": _sartorius}
"""Protocol name -> opener ``(url, baudrate=..., timeout_s=...)``."""


def open_balance(url: str, protocol: str = "mt-sics", **options) -> Balance:
    """The balance on ``url`` speaking ``protocol`` (one of :data:`BALANCE_PROTOCOLS`)."""
    if protocol not in BALANCE_PROTOCOLS:
        raise ValueError(f"balance protocol {protocol!r} is not one of {', '.join(BALANCE_PROTOCOLS)}")
    return BALANCE_PROTOCOLS[protocol](url, **options)
