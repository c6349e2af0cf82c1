"""Simulated SCPI function generator (Keysight 33500B, Rigol DG1000Z or Siglent SDG1000X).

Speaks one dialect, chosen at construction, on a TCP socket (``url`` is
``socket://127.0.0.1:PORT``) and on a pty (``path``). Settings are quantised as the
instruments do (frequency to 1 µHz, duty to 0.01 %, levels to 0.1 mV) and read back as
stored. Unknown commands go to the SCPI error queue.

What channel 1 actually emitted is read back on the host's ``time.monotonic()`` clock:
``runs()`` → list of ``GeneratorRun(t_start_s, t_stop_s, period_s, duty, high_V,
low_V, burst_cycles, cycles_done, changes)``: a triggered burst (``burst_cycles`` = N,
stops after N periods or when the output is switched off) or a continuous run
(``burst_cycles`` None, from output on to output off). ``t_stop_s`` is None while it
runs. Between runs the output is at the low level (or off). A frequency or duty set
while a run is on takes effect when the command is handled, phase-continuously as a
DDS does (the period it lands in is part old, part new): ``changes`` lists
``(t_s, period_s, duty)`` of each, ``period_s``/``duty`` stay the run's first setting
and ``cycles_done`` counts periods begun across the changes.
"""

from __future__ import annotations

import math
import re
import socket
import threading
import time
from dataclasses import dataclass, field

from sim_bench.devices.pty_port import PtyPort
from sim_bench.devices.served_device import ServedDevice

IDENTITIES = {
    "keysight-33500b": "Keysight Technologies,33522B,MY52300000,4.00-1.19-2.00-58-00",
    "rigol-dg1000z": "Rigol Technologies,DG1062Z,DG1ZA000000001,00.01.14",
    "siglent-sdg1000x": "Siglent Technologies,SDG1032X,SDG1XCAD000000,1.01.01.33R1B6",
}


@dataclass(frozen=True)
class GeneratorRun:
    """One stretch of square wave on channel 1 (times: host monotonic, s)."""

    t_start_s: float
    t_stop_s: float | None
    period_s: float
    duty: float
    high_V: float
    low_V: float
    burst_cycles: int | None
    cycles_done: int
    changes: tuple[tuple[float, float, float], ...] = ()


@dataclass
class GeneratorFaults:
    """``drop_replies``/``garble_replies``: that many next query replies lost or corrupted."""

    drop_replies: int = 0
    garble_replies: int = 0


@dataclass
class _Channel:
    function: str = "SIN"
    frequency_Hz: float = 1000.0
    duty_percent: float = 50.0
    high_V: float = 0.05
    low_V: float = -0.05
    load: str = "50"
    burst_on: bool = False
    burst_cycles: int = 1
    trigger_source: str = "IMM"
    output_on: bool = False
    settings: dict = field(default_factory=dict)


def _segments(run: dict) -> list[tuple[float, float]]:
    """(t_s, period_s) from the run's start and from each change."""
    return [(run["t_start_s"], run["period_s"])] + [(t_s, period_s) for t_s, period_s, _ in run["changes"]]


def _phase(run: dict, t_s: float) -> float:
    """Periods emitted by ``t_s`` since the run's start (phase-continuous across changes)."""
    phase = 0.0
    segments = _segments(run)
    for (start, period), (end, _) in zip(segments, segments[1:] + [(math.inf, 0.0)]):
        if t_s <= start:
            break
        phase += (min(t_s, end) - start) / period
    return phase


def _phase_time(run: dict, periods: float) -> float:
    """The time at which the run has emitted ``periods`` periods."""
    phase = 0.0
    segments = _segments(run)
    for (start, period), (end, _) in zip(segments, segments[1:] + [(math.inf, 0.0)]):
        if phase + (end - start) / period >= periods:
            return start + (periods - phase) * period
        phase += (end - start) / period
    return math.inf


def _number(text: str) -> float:
    value = float(text)
    if not math.isfinite(value):
        raise ValueError(text)
    return value


class SimulatedFunctionGenerator(ServedDevice):
    """A function generator of ``dialect``; use as a context manager or call ``close()``."""

    def __init__(self, dialect: str = "keysight-33500b"):
        if dialect not in IDENTITIES:
            raise ValueError(f"dialect={dialect!r}; allowed: {', '.join(IDENTITIES)}")
        self.dialect = dialect
        self.faults = GeneratorFaults()
        self._channel = _Channel()
        self._errors: list[str] = []
        self._runs: list[dict] = []
        self._lock = threading.RLock()
        self._server = socket.create_server(("127.0.0.1", 0))
        self._server.settimeout(0.1)
        self.url = f"socket://127.0.0.1:{self._server.getsockname()[1]}"
        self.port = PtyPort()
        self.path = self.port.path
        self._serve(("sim-fgen-socket", self._serve_socket), ("sim-fgen-pty", self._serve_pty))

    def _release(self) -> None:
        self._server.close()
        self.port.close()

    # -- recorded output ------------------------------------------------------------------

    def runs(self) -> list[GeneratorRun]:
        """Every run of channel 1 so far, oldest first (see the module docstring)."""
        now = time.monotonic()
        with self._lock:
            result = []
            for run in self._runs:
                t_stop = run["t_stop_s"]
                if run["burst_cycles"] is not None:
                    end = _phase_time(run, run["burst_cycles"])
                    t_stop = end if (t_stop is None or t_stop > end) and end <= now else t_stop
                t_end = now if t_stop is None else t_stop
                done = math.ceil(_phase(run, t_end) - 1e-9)
                if run["burst_cycles"] is not None:
                    done = min(done, run["burst_cycles"])
                result.append(GeneratorRun(**{**run, "t_stop_s": t_stop, "changes": tuple(run["changes"])},
                                           cycles_done=max(done, 0)))
            return result

    def output_on(self) -> bool:
        with self._lock:
            return self._channel.output_on

    # -- transport -------------------------------------------------------------------------

    def _serve_socket(self) -> None:
        while not self._closing.is_set():
            try:
                client, _ = self._server.accept()
            except (TimeoutError, socket.timeout):
                continue
            except OSError:
                return
            with client:
                client.settimeout(0.1)
                client.setsockopt(socket.IPPROTO_TCP, socket.TCP_NODELAY, 1)
                buffer = b""
                while not self._closing.is_set():
                    try:
                        data = client.recv(4096)
                    except (TimeoutError, socket.timeout):
                        continue
                    except OSError:
                        break
                    if not data:
                        break
                    replies, buffer = self._answer(buffer + data)
                    try:
                        client.sendall(b"".join(replies))
                    except OSError:
                        break

    def _serve_pty(self) -> None:
        buffer = b""
        while not self._closing.is_set():
            if not self.port.wait_readable(0.1):
                continue
            replies, buffer = self._answer(buffer + self.port.read())
            for reply in replies:
                self.port.write(reply)

    def _answer(self, received: bytes) -> tuple[list[bytes], bytes]:
        """Execute every complete line in ``received``: the replies, and the incomplete rest."""
        *lines, rest = received.split(b"\n")
        replies = [self._handle(line) for line in lines]
        return [reply for reply in replies if reply is not None], rest

    def _handle(self, line: bytes) -> bytes | None:
        text = line.decode("ascii", "replace").strip()
        with self._lock:
            reply = self._execute(text) if text else None
        if reply is None:
            return None
        if self.faults.drop_replies:
            self.faults.drop_replies -= 1
            return None
        data = reply.encode() + b"\n"
        if self.faults.garble_replies:
            self.faults.garble_replies -= 1
            data = bytes(b | 0x80 for b in data[:-1]) + b"\n"
        return data

    # -- channel state ---------------------------------------------------------------------

    def _set(self, **fields) -> None:
        channel = self._channel
        was_on = channel.output_on
        was_setting = (channel.frequency_Hz, channel.duty_percent)
        for key, value in fields.items():
            setattr(channel, key, value)
        if was_on and not channel.output_on:
            self._end_run(time.monotonic())
        elif channel.output_on and not was_on and not channel.burst_on:
            self._begin_run(None)
        elif (channel.frequency_Hz, channel.duty_percent) != was_setting and self._running(time.monotonic()):
            self._runs[-1]["changes"].append(
                (time.monotonic(), 1.0 / channel.frequency_Hz, channel.duty_percent / 100))

    def _running(self, t_s: float) -> bool:
        if not self._runs or self._runs[-1]["t_stop_s"] is not None:
            return False
        run = self._runs[-1]
        return run["burst_cycles"] is None or _phase(run, t_s) < run["burst_cycles"]

    def _begin_run(self, burst_cycles: int | None) -> None:
        channel = self._channel
        self._end_run(time.monotonic())
        self._runs.append({"t_start_s": time.monotonic(), "t_stop_s": None, "period_s": 1.0 / channel.frequency_Hz,
                           "duty": channel.duty_percent / 100, "high_V": channel.high_V, "low_V": channel.low_V,
                           "burst_cycles": burst_cycles, "changes": []})

    def _end_run(self, t_s: float) -> None:
        if self._runs and self._runs[-1]["t_stop_s"] is None:
            run = self._runs[-1]
            end = _phase_time(run, run["burst_cycles"]) if run["burst_cycles"] else math.inf
            run["t_stop_s"] = min(t_s, end)

    def _trigger(self) -> None:
        channel = self._channel
        if channel.output_on and channel.burst_on:
            self._begin_run(channel.burst_cycles)

    def _error(self, text: str) -> None:
        self._errors.append(f'-113,"Undefined header; {text}"')

    def _execute(self, text: str) -> str | None:
        if text == "*IDN?":
            return IDENTITIES[self.dialect]
        if text in ("*RST", "*CLS"):
            return None
        if text == "*OPC?":
            return "1"
        try:
            if self.dialect == "siglent-sdg1000x":
                return self._siglent(text)
            return self._scpi(text.lstrip(":").upper())
        except (ValueError, KeyError, IndexError):
            self._error(text)
            return None

    def _scpi(self, text: str) -> str | None:
        channel = self._channel
        keysight = self.dialect == "keysight-33500b"
        if text in ("SYST:ERR?", "SYSTEM:ERROR?"):
            return self._errors.pop(0) if self._errors else '+0,"No error"' if keysight else '0,"No error"'
        match = re.fullmatch(r"([A-Z0-9:*]+?)(\?)?(?: (.+))?", text)
        header, query, argument = match[1], match[2], match[3]
        number = (lambda value: f"{value:+.15E}") if keysight else (lambda value: f"{value:.10E}")
        burst_state = "SOUR1:BURS:STAT" if keysight else "SOUR1:BURS"
        on_off = {"ON": True, "1": True, "OFF": False, "0": False}
        if header == "SOUR1:FUNC":
            return channel.function if query else self._set(function=argument[:3])
        if header == "SOUR1:FREQ":
            return number(channel.frequency_Hz) if query else self._set(frequency_Hz=round(_number(argument), 6))
        if header == "SOUR1:FUNC:SQU:DCYC":
            return number(channel.duty_percent) if query else self._set(duty_percent=round(_number(argument), 2))
        if header == "SOUR1:VOLT:HIGH":
            return number(channel.high_V) if query else self._set(high_V=round(_number(argument), 4))
        if header == "SOUR1:VOLT:LOW":
            return number(channel.low_V) if query else self._set(low_V=round(_number(argument), 4))
        if header == "OUTP1:LOAD":
            return ("9.9E+37" if channel.load == "INF" else "50") if query else self._set(load=argument[:3])
        if header == "SOUR1:BURS:NCYC":
            return number(channel.burst_cycles) if query else self._set(burst_cycles=int(_number(argument)))
        if header == burst_state:
            return ("1" if keysight else "ON") if query and channel.burst_on else (
                ("0" if keysight else "OFF") if query else self._set(burst_on=on_off[argument]))
        if header == "OUTP1":
            if query:
                return ("1" if channel.output_on else "0") if keysight else ("ON" if channel.output_on else "OFF")
            return self._set(output_on=on_off[argument])
        if keysight and header == "*TRG" or not keysight and header == "SOUR1:BURS:TRIG" and not argument:
            return self._trigger()
        settings = {"SOUR1:BURS:MODE", "SOUR1:BURS:PHAS", "TRIG1:SOUR"} if keysight else {
            "SOUR1:BURS:MODE", "SOUR1:BURS:TRIG:SOUR", "SOUR1:BURS:IDLE"}
        if header in settings and not query:
            channel.settings[header] = argument
            return None
        raise KeyError(header)

    def _siglent(self, text: str) -> str | None:
        channel = self._channel
        header, _, argument = text.partition(" ")
        pairs = argument.split(",")
        if header == "C1:BSWV?":
            return (f"C1:BSWV WVTP,{channel.function},FRQ,{channel.frequency_Hz:.10g}HZ,"
                    f"PERI,{1 / channel.frequency_Hz:.10g}S,AMP,{channel.high_V - channel.low_V:.6g}V,"
                    f"OFST,{(channel.high_V + channel.low_V) / 2:.6g}V,HLEV,{channel.high_V:.6g}V,"
                    f"LLEV,{channel.low_V:.6g}V,PHSE,0,DUTY,{channel.duty_percent:.6g}")
        if header == "C1:BTWV?":
            return (f"C1:BTWV STATE,{'ON' if channel.burst_on else 'OFF'},TRSR,{channel.trigger_source},"
                    f"TIME,{channel.burst_cycles},DLAY,0S,GATE_NCYC,NCYC,STPS,0")
        if header == "C1:OUTP?":
            return f"C1:OUTP {'ON' if channel.output_on else 'OFF'},LOAD,{channel.load},PLRT,NOR"
        if header == "C1:BSWV":
            fields = dict(zip(pairs[::2], pairs[1::2], strict=True))
            updates = {"WVTP": ("function", str), "FRQ": ("frequency_Hz", lambda v: round(_number(v), 6)),
                       "DUTY": ("duty_percent", lambda v: round(_number(v), 2)),
                       "HLEV": ("high_V", lambda v: round(_number(v), 4)),
                       "LLEV": ("low_V", lambda v: round(_number(v), 4))}
            return self._set(**{updates[k][0]: updates[k][1](v) for k, v in fields.items()})
        if header == "C1:BTWV":
            if argument == "MTRIG":
                return self._trigger()
            fields = dict(zip(pairs[::2], pairs[1::2], strict=True))
            updates = {"STATE": ("burst_on", lambda v: {"ON": True, "OFF": False}[v]),
                       "TRSR": ("trigger_source", str), "TIME": ("burst_cycles", lambda v: int(_number(v))),
                       "GATE_NCYC": ("settings", lambda v: {**channel.settings, "GATE_NCYC": v}),
                       "STPS": ("settings", lambda v: {**channel.settings, "STPS": v})}
            return self._set(**{updates[k][0]: updates[k][1](v) for k, v in fields.items()})
        if header == "C1:OUTP":
            if argument in ("ON", "OFF"):
                return self._set(output_on=argument == "ON")
            fields = dict(zip(pairs[::2], pairs[1::2], strict=True))
            if set(fields) - {"LOAD", "PLRT"}:
                raise KeyError(argument)
            return self._set(load=fields.get("LOAD", channel.load))
        raise KeyError(header)
