"""Bench function generators as PWM sources, over ``socket://host:port`` or serial.

``ScpiFunctionGenerator`` holds the behaviour: a square wave of the requested period
and duty between ``low_V`` and ``high_V`` into a high-impedance load, either a burst of
exactly ``cycles`` periods started by a software trigger or (``cycles=0``) continuous
until stopped. Between bursts and while stopped the output is switched off (the
amplifier input's pull-down holds it low) and the idle level is the low level. Each
dialect class declares the commands of one family; every setting is read back and
verified, and ``configure`` returns the period and duty the instrument reports.

``retune`` is the nearest these instruments come to the PWM board's: during a
continuous run (``cycles=0``) it writes the frequency, then the duty, with the output
left on, as turning the front-panel knob does. The instruments take both while the
output runs, but their manuals do not say where in a period a new value takes effect,
and they are two commands, so the period in which each lands may be neither the old
nor the new one, and one or more periods between them have the new frequency with the
old duty (the board's retune is the glitch-free one). A triggered burst (``cycles`` >
0) is refused with ``Unsupported``: a burst emits N cycles of the waveform configured
before its trigger (Keysight 33500 Series Operating and Service Guide, BURSt
subsystem; the N-cycle bursts of the Rigol DG1000Z and Siglent SDG programming
guides), and none of the manuals says what a frequency change in the middle of a burst
does to its count.
"""

from __future__ import annotations

import re
import threading
import time

from rig.instruments.errors import (CommandRejected, GarbledReply, InstrumentError, ReplyTimeout,
                                    SettingOutOfRange, Unsupported, VersionMismatch)
from rig.instruments.properties import Instrument, control
from rig.instruments.pwm_source import PwmSource, PwmStatus, check_drive, check_setting
from rig.instruments.safety import switch_off_on_error
from rig.instruments.transport import open_transport

LEVEL_RANGE_V = (-10.0, 10.0)


def _on_off(reply: str) -> bool:
    word = reply.strip().split(",")[0].split()[-1].upper()
    if word not in ("1", "0", "ON", "OFF"):
        raise ValueError("expected ON/OFF or 1/0")
    return word in ("1", "ON")


def _on_off_word(on: bool) -> str:
    return "ON" if on else "OFF"


def _integer(reply: str) -> int:
    return int(float(reply))


def _siglent_field(key: str, unit: str = ""):
    def parse(reply: str) -> float:
        match = re.search(rf"(?:^|[ ,]){key},([-+0-9.eE]+){unit}", reply)
        if match is None:
            raise ValueError(f"no {key} field")
        return float(match[1])
    return parse


class ScpiFunctionGenerator(Instrument, PwmSource):
    """A SCPI function generator channel 1 as a PWM source (subclass per dialect).

    ``high_V``/``low_V``: levels into a high-impedance load [V]; ``timeout_s``: limit on
    every reply [s].
    """

    name = "function_generator"
    IDENTITY_PATTERN = ""
    SETUP: tuple[str, ...] = ()
    BURST_ON = BURST_OFF = TRIGGER = OUTPUT_OFF = ""
    ERROR_QUERY: str | None = "SYST:ERR?"

    frequency: float
    duty_percent: float
    high_level: float
    low_level: float
    burst_cycles: int
    output_enabled: bool

    def __init__(self, url: str, high_V: float = 5.0, low_V: float = 0.0, timeout_s: float = 1.0,
                 baudrate: int = 115200):
        PwmSource.__init__(self)
        for field, value in (("high_V", high_V), ("low_V", low_V)):
            if not LEVEL_RANGE_V[0] <= value <= LEVEL_RANGE_V[1]:
                raise SettingOutOfRange(field, value, *LEVEL_RANGE_V, unit="V")
        if low_V >= high_V:
            raise SettingOutOfRange("low_V", low_V, LEVEL_RANGE_V[0], high_V, "V")
        self.high_V = high_V
        self.low_V = low_V
        self._lock = threading.RLock()
        self._closed = False
        # (monotonic start [s] of the current setting, its period [s], cycles, periods before it) while on
        self._run: tuple[float, float, int, int] | None = None
        self._done_timer: threading.Timer | None = None
        self._config: tuple[float, float, int] | None = None  # (period [s], duty, cycles) as read back
        self._last_cycles = 0  # periods emitted by the last finished run
        self.transport = open_transport(url, baudrate, timeout_s, name=self.name)
        try:
            self.identity = self.ask("*IDN?")
            if not re.search(self.IDENTITY_PATTERN, self.identity):
                raise VersionMismatch(f"{self.name}: instrument at {url!r} identifies as {self.identity!r}, "
                                      f"not a {type(self).__name__}")
            self._safely(self._set_up)
        except BaseException:
            self.transport.close()
            raise

    def _set_up(self) -> None:
        """Output off, then the dialect's fixed settings (square wave, high-Z load, triggered burst)."""
        self.output_enabled = False
        for command in self.SETUP:
            self.write(command)
        self._check_errors("setup")

    # -- bytes ---------------------------------------------------------------------------

    def write(self, command: str) -> None:
        with self._lock:
            self.transport.write(command.encode("ascii") + b"\n")

    def ask(self, command: str) -> str:
        """Send a query and read its reply line; stale input is dropped first and a late or
        garbled reply is waited out and dropped (``SerialTransport.query``), so that no
        later query reads it."""
        with self._lock:
            return self.transport.query(command.encode("ascii") + b"\n", lambda: self._reply_line(command))

    def _reply_line(self, command: str) -> str:
        line = self.transport.read_line()
        if line is None:
            raise ReplyTimeout(f"{self.name}: no reply to {command!r} within {self.transport.timeout_s} s")
        try:
            text = line.decode("ascii").strip()
        except UnicodeDecodeError as error:
            raise GarbledReply(f"{self.name}: reply {line[:60]!r} to {command!r} is not ASCII") from error
        if not text.isprintable():
            raise GarbledReply(f"{self.name}: reply {line[:60]!r} to {command!r} is garbled")
        return text

    def _check_errors(self, action: str) -> None:
        if self.ERROR_QUERY is None:
            return
        reply = self.ask(self.ERROR_QUERY)
        code = reply.split(",")[0]
        try:
            failed = int(code) != 0
        except ValueError as error:
            raise GarbledReply(f"{self.name}: error queue reply {reply!r}") from error
        if failed:
            raise CommandRejected(f"{self.name}: {action} refused: {reply}", code)

    # -- safety --------------------------------------------------------------------------

    def _safely(self, action, *args):
        return switch_off_on_error(self._off_quietly, action, *args)

    def _off_quietly(self) -> None:
        self._cancel_timer()
        try:
            self.transport.discard_input()
            self.write(self.OUTPUT_OFF)
        except InstrumentError:
            pass
        self._finish("host")

    # -- PwmSource -----------------------------------------------------------------------

    def configure(self, period_s: float, duty: float, cycles: int) -> tuple[float, float]:
        check_drive(period_s, duty, cycles)
        if self._run is not None:
            raise CommandRejected(f"{self.name}: configure refused while running; stop first", "busy")
        return self._safely(self._configure, period_s, duty, cycles)

    def _configure(self, period_s: float, duty: float, cycles: int) -> tuple[float, float]:
        with self._lock:
            self.output_enabled = False
            self.frequency = 1.0 / period_s
            self.duty_percent = duty * 100.0
            self.low_level = self.low_V
            self.high_level = self.high_V
            if cycles:
                self.burst_cycles = cycles
                self.write(self.BURST_ON)
            else:
                self.write(self.BURST_OFF)
            self._check_errors("configure")
            actual = (1.0 / self.frequency, self.duty_percent / 100.0)
        self._config = (*actual, cycles)
        return actual

    def start(self) -> None:
        if self._config is None:
            raise CommandRejected(f"{self.name}: configure before start", "not_configured")
        self._safely(self._start)

    def _start(self) -> None:
        period_s, _, cycles = self._config
        with self._lock:
            self.output_enabled = True
            if cycles:
                self.write(self.TRIGGER)
            self._run = (time.monotonic(), period_s, cycles, 0)
        self._emit("started")
        if cycles:
            self._done_timer = threading.Timer(cycles * period_s, self._burst_done)
            self._done_timer.daemon = True
            self._done_timer.start()

    def _burst_done(self) -> None:
        try:
            with self._lock:
                if self._run is None or self._closed:
                    return
                self.output_enabled = False
        except InstrumentError:
            self._off_quietly()
            return
        self._finish("done")

    def _cycles_done(self) -> int | None:
        if self._run is None:
            return None
        t_start, period_s, cycles, before = self._run
        begun = before + int((time.monotonic() - t_start) / period_s) + 1
        return min(begun, cycles) if cycles else begun

    def retune(self, period_s: float, duty: float) -> tuple[float, float]:
        """Set period [s] and duty of a continuous run with the output left on; returns the
        actual (period_s, duty) read back. Not aligned with a period boundary (see the
        module docstring); the periods count on. ``Unsupported`` during a burst,
        ``CommandRejected`` (``not_running``) when the output is off."""
        check_setting(period_s, duty)
        run = self._run
        if run is None:
            raise CommandRejected(f"{self.name}: retune changes a running drive and the output is off; "
                                  f"use configure", "not_running")
        if run[2]:
            raise Unsupported(f"{self.name}: cannot retune a burst of {run[2]} cycles: the instrument emits a "
                              f"burst at the frequency and duty set before its trigger and does not define a "
                              f"change during it; stop and configure, or run continuously (cycles=0) to retune")
        return self._safely(self._retune, period_s, duty)

    def _retune(self, period_s: float, duty: float) -> tuple[float, float]:
        with self._lock:
            begun = self._cycles_done()
            self.frequency = 1.0 / period_s
            self.duty_percent = duty * 100.0
            self._check_errors("retune")
            actual = (1.0 / self.frequency, self.duty_percent / 100.0)
            self._run = (time.monotonic(), actual[0], 0, begun - 1)
        self._config = (*actual, 0)
        self._emit("retuned", period_s=actual[0], duty=actual[1])
        return actual

    def _finish(self, reason: str) -> None:
        with self._lock:
            if self._run is None:
                return
            cycles = self._run[2] if reason == "done" else self._cycles_done()
            self._run = None
            self._last_cycles = cycles
        self._emit("stopped", cycles, reason)

    def _cancel_timer(self) -> None:
        if self._done_timer is not None:
            self._done_timer.cancel()
            self._done_timer = None

    def stop(self) -> None:
        self._cancel_timer()
        self._safely(setattr, self, "output_enabled", False)
        self._finish("host")

    def status(self) -> PwmStatus:
        period_s, duty, _ = self._config or (None, None, None)
        running = self._run is not None
        return PwmStatus(state="running" if running else "idle",
                         cycles=self._cycles_done() if running else self._last_cycles,
                         period_s=period_s, duty=duty)

    def close(self) -> None:
        """Switch the output off, then release the port."""
        if self._closed:
            return
        try:
            self.stop()
        except InstrumentError:
            pass
        finally:
            self._closed = True
            self.transport.close()


def _standard_scpi_channel1(root: str, max_burst_cycles: int) -> type[ScpiFunctionGenerator]:
    """A base class declaring channel 1's settings in the standard SCPI command tree.

    ``root`` prefixes every command (``""`` or ``":"``); ``max_burst_cycles`` is the
    largest burst the instrument takes [periods].
    """

    class StandardScpiChannel1(ScpiFunctionGenerator):
        frequency = control(f"{root}SOUR1:FREQ?", f"{root}SOUR1:FREQ %.12g", "Square-wave frequency [Hz].",
                            verify=1e-6)
        duty_percent = control(f"{root}SOUR1:FUNC:SQU:DCYC?", f"{root}SOUR1:FUNC:SQU:DCYC %.6g", "Duty [%].",
                               values=(0.01, 99.99), verify=1e-3)
        high_level = control(f"{root}SOUR1:VOLT:HIGH?", f"{root}SOUR1:VOLT:HIGH %.6g",
                             "High level into high-Z [V].", verify=1e-4)
        low_level = control(f"{root}SOUR1:VOLT:LOW?", f"{root}SOUR1:VOLT:LOW %.6g",
                            "Low level into high-Z [V].", verify=1e-4)
        burst_cycles = control(f"{root}SOUR1:BURS:NCYC?", f"{root}SOUR1:BURS:NCYC %d", "Periods per burst.",
                               values=(1, max_burst_cycles), get_process=_integer, verify=0)
        output_enabled = control(f"{root}OUTP1?", f"{root}OUTP1 %s", "Channel 1 output on (bool).",
                                 get_process=_on_off, set_process=_on_off_word, verify=0)

    return StandardScpiChannel1


class Keysight33500B(_standard_scpi_channel1(root="", max_burst_cycles=100_000_000)):
    """Keysight (Agilent) 33500B series, SCPI over LAN (``socket://host:5025``) or USB."""

    name = "keysight_33500b"
    IDENTITY_PATTERN = r"(Agilent|Keysight) Technologies,335\d\d"
    SETUP = ("SOUR1:FUNC SQU", "OUTP1:LOAD INF", "SOUR1:BURS:MODE TRIG", "SOUR1:BURS:PHAS 0", "TRIG1:SOUR BUS")
    BURST_ON, BURST_OFF, TRIGGER = "SOUR1:BURS:STAT ON", "SOUR1:BURS:STAT OFF", "*TRG"
    OUTPUT_OFF = "OUTP1 OFF"


class RigolDG1000Z(_standard_scpi_channel1(root=":", max_burst_cycles=1_000_000)):
    """Rigol DG1000Z series, SCPI over LAN (``socket://host:5555``) or USB."""

    name = "rigol_dg1000z"
    IDENTITY_PATTERN = r"Rigol Technologies,DG10\d\dZ"
    SETUP = (":SOUR1:FUNC SQU", ":OUTP1:LOAD INF", ":SOUR1:BURS:MODE TRIG", ":SOUR1:BURS:TRIG:SOUR MAN",
             ":SOUR1:BURS:IDLE BOTTOM")
    BURST_ON, BURST_OFF, TRIGGER = ":SOUR1:BURS ON", ":SOUR1:BURS OFF", ":SOUR1:BURS:TRIG"
    OUTPUT_OFF = ":OUTP1 OFF"


class SiglentSDG1000X(ScpiFunctionGenerator):
    """Siglent SDG1000X series (SDG1032X, SDG1062X), over LAN (``socket://host:5025``) or USB."""

    name = "siglent_sdg1000x"
    IDENTITY_PATTERN = r"Siglent Technologies,SDG10\d\dX"
    ERROR_QUERY = None
    SETUP = ("C1:BSWV WVTP,SQUARE", "C1:OUTP LOAD,HZ,PLRT,NOR", "C1:BTWV GATE_NCYC,NCYC", "C1:BTWV TRSR,MAN",
             "C1:BTWV STPS,0")
    BURST_ON, BURST_OFF, TRIGGER = "C1:BTWV STATE,ON", "C1:BTWV STATE,OFF", "C1:BTWV MTRIG"
    OUTPUT_OFF = "C1:OUTP OFF"

    frequency = control("C1:BSWV?", "C1:BSWV FRQ,%.12g", "Square-wave frequency [Hz].",
                        get_process=_siglent_field("FRQ", "HZ"), verify=1e-6)
    duty_percent = control("C1:BSWV?", "C1:BSWV DUTY,%.6g", "Duty [%].", values=(0.01, 99.99),
                           get_process=_siglent_field("DUTY"), verify=1e-3)
    high_level = control("C1:BSWV?", "C1:BSWV HLEV,%.6g", "High level into high-Z [V].",
                         get_process=_siglent_field("HLEV", "V"), verify=1e-4)
    low_level = control("C1:BSWV?", "C1:BSWV LLEV,%.6g", "Low level into high-Z [V].",
                        get_process=_siglent_field("LLEV", "V"), verify=1e-4)
    burst_cycles = control("C1:BTWV?", "C1:BTWV TIME,%d", "Periods per burst.", values=(1, 1_000_000),
                           get_process=lambda reply: int(_siglent_field("TIME")(reply)), verify=0)
    output_enabled = control("C1:OUTP?", "C1:OUTP %s", "Channel 1 output on (bool).", get_process=_on_off,
                             set_process=_on_off_word, verify=0)


DIALECTS: dict[str, type[ScpiFunctionGenerator]] = {
    "keysight-33500b": Keysight33500B,
    "rigol-dg1000z": RigolDG1000Z,
    "siglent-sdg1000x": SiglentSDG1000X,
}
