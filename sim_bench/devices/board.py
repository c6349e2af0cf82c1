"""The simulated PWM board: the real firmware on a simulated RP2040 behind a pty.

``SimulatedBoard`` runs ``firmware.main.run`` in a thread with the fake ``machine``,
``rp2`` and ``micropython`` modules, so the bytes a driver sees are produced by the
production firmware. A supervisor thread plays the hardware watchdog: if the firmware
stops feeding it, the chip resets (pins low) and the firmware boots again.

What the output actually did is read back on the host's ``time.monotonic()`` clock:

- ``output_runs()`` → list of ``OutputRun``: one per excitation run (sync high), with
  ``t_start_s`` (first rising edge), ``t_stop_s`` (sync low; None while running),
  ``period_s`` and ``duty`` of its first period (exact, from whole clock cycles),
  ``settings`` (``(first pulse index, period_s, duty)`` of every setting the run went
  through, a new one wherever a retune changed the measured period or high time),
  ``cycles_done`` (rising edges emitted), ``pulses`` ((t_rise_s, t_fall_s) of every
  pulse; the last fall is None while a pulse is high) and ``reason`` (``done``,
  ``host``, ``watchdog``, ``limit``, ``fault``, ``reset`` or None while running).
- ``drive_trace()`` / ``sync_trace()`` → every level change as ``(t_s, level)``.
- ``drive_level(t_s)`` → the drive level at host time ``t_s``.
- ``messages()`` / ``requests()`` → what the board sent / received, as
  ``(t_s, dict)`` (received lines that are not JSON objects appear as ``{"raw": ...}``);
  with ``log_window_s`` only that far back, for a live twin driven for minutes (a retune
  and its event per frame): ``output_runs()`` keeps every run's stop reason and setting
  however long ago.

A firmware exception ends its loop as on the board (listed in ``crashes``); the
hardware watchdog then resets the chip and the firmware boots again.

``faults`` injects transport trouble in front of the firmware (dropped, garbled or
altered replies), for testing how drivers cope.
"""

from __future__ import annotations

import json
import threading
import time
from collections import deque
from dataclasses import dataclass, field

from sim_bench.devices import fake_hw
from sim_bench.devices.pty_port import PtyPort
from sim_bench.devices.served_device import ServedDevice

WATCHDOG_CHECK_S = 0.01


@dataclass(frozen=True)
class OutputRun:
    """One excitation run as the board's pins produced it (times: host monotonic, s)."""

    t_start_s: float
    t_stop_s: float | None
    period_s: float | None
    duty: float | None
    cycles_done: int
    pulses: tuple[tuple[float, float | None], ...]
    reason: str | None
    settings: tuple[tuple[int, float, float], ...] = ()


@dataclass
class BoardFaults:
    """Trouble injected between the firmware and the pty, per command name.

    ``drop_replies[cmd] = n``: the next n replies to ``cmd`` are not sent.
    ``garble_replies[cmd] = n``: the next n replies to ``cmd`` are bytes that are not JSON.
    ``reply_overrides[cmd]``: fields merged into every reply to ``cmd`` (e.g. a wrong
    ``protocol`` in ``hello``).
    """

    drop_replies: dict[str, int] = field(default_factory=dict)
    garble_replies: dict[str, int] = field(default_factory=dict)
    reply_overrides: dict[str, dict] = field(default_factory=dict)


class _FirmwareInput:
    """The firmware's stdin: reads the pty and logs each received line."""

    def __init__(self, board: "SimulatedBoard"):
        self.board = board
        self._line = bytearray()

    def fileno(self) -> int:
        return self.board.port.fileno()

    def read(self, size: int) -> bytes:
        data = self.board.port.read(size)
        for byte in data:
            if byte == 10:
                self.board._log_request(bytes(self._line))
                self._line.clear()
            elif len(self._line) < 4096:
                self._line.append(byte)
        return data


class _FirmwareOutput:
    """The firmware's stdout: logs each message, applies faults, writes the pty."""

    def __init__(self, board: "SimulatedBoard"):
        self.board = board

    def write(self, data: bytes) -> int:
        board = self.board
        message = json.loads(data)
        sent = time.monotonic()
        with board._lock:
            board._note_run(sent, message)
            board._log(board._messages, (sent, message))
            faults = board.faults
            if "id" in message:
                command = board._commands.pop(message["id"], None)
                if command in faults.reply_overrides:
                    message = {**message, **faults.reply_overrides[command]}
                    data = (json.dumps(message) + "\n").encode()
                if faults.drop_replies.get(command, 0) > 0:
                    faults.drop_replies[command] -= 1
                    return len(data)
                if faults.garble_replies.get(command, 0) > 0:
                    faults.garble_replies[command] -= 1
                    data = b"\x8f{id: garbled\xfe\n"
        board.port.write(data)
        return len(data)


class SimulatedBoard(ServedDevice):
    """The PWM board on a pty; use as a context manager or call ``close()`` (the firmware
    stops, its output goes low, the pty closes). ``log_window_s`` [s]: keep the exchange
    (``messages()``, ``requests()``) only this far back (None: all since boot)."""

    def __init__(self, log_window_s: float | None = None) -> None:
        fake_hw.install()
        from firmware import pulse_pio

        self.drive_pin = pulse_pio.DRIVE_PIN
        self.sync_pin = pulse_pio.SYNC_PIN
        self.chip = fake_hw.Chip()
        self.port = PtyPort()
        self.path = self.port.path
        self.faults = BoardFaults()
        self._lock = threading.Lock()
        self.log_window_s = log_window_s
        self._messages: deque[tuple[float, dict]] = deque()
        self._requests: deque[tuple[float, dict]] = deque()
        self._commands: dict[int, str] = {}
        self._run_stops: list[tuple[float, dict]] = []
        self._run_settings: list[tuple[float, dict]] = []
        self._setting: tuple[float, dict] | None = None
        self.crashes: list[tuple[float, str]] = []
        self._hung = threading.Event()
        self._serve(("sim-board-firmware", self._firmware_main), ("sim-board-watchdog", self._supervise))

    def _release(self) -> None:
        self.port.close()

    def hang_firmware(self) -> None:
        """Make the firmware loop hang (as a firmware bug would) until the watchdog resets it."""
        self._hung.set()

    @property
    def resets(self) -> list[float]:
        """Host times of hardware-watchdog resets."""
        return list(self.chip.resets)

    def _firmware_main(self) -> None:
        from firmware.main import run

        with self.chip.activated():
            while not self._closing.is_set():
                boot = len(self.chip.resets)

                def keep_running(boot: int = boot) -> bool:
                    while self._hung.is_set() and len(self.chip.resets) == boot and not self._closing.is_set():
                        time.sleep(0.002)
                    return not self._closing.is_set() and len(self.chip.resets) == boot

                try:
                    run(_FirmwareInput(self), _FirmwareOutput(self), keep_running, self.chip.clock)
                except Exception as error:
                    self.crashes.append((time.monotonic(), repr(error)))
                    while len(self.chip.resets) == boot and not self._closing.wait(WATCHDOG_CHECK_S):
                        pass
                self._hung.clear()

    def _supervise(self) -> None:
        while not self._closing.wait(WATCHDOG_CHECK_S):
            self.chip.check_watchdog()

    def _log_request(self, line: bytes) -> None:
        try:
            request = json.loads(line)
        except ValueError:
            request = None
        if not isinstance(request, dict):
            request = {"raw": line.decode("utf-8", "replace")}
        with self._lock:
            self._log(self._requests, (time.monotonic(), request))
            if isinstance(request.get("id"), int) and isinstance(request.get("cmd"), str):
                self._commands[request["id"]] = request["cmd"]

    def _log(self, log: deque[tuple[float, dict]], entry: tuple[float, dict]) -> None:
        """Append ``(t [s], message)`` to ``log``, letting go what is older than
        ``log_window_s``; under ``_lock``."""
        log.append(entry)
        if self.log_window_s is not None:
            while log[0][0] < entry[0] - self.log_window_s:
                log.popleft()

    def _note_run(self, t_s: float, message: dict) -> None:
        """Keep what :meth:`output_runs` needs of every run however long ago: each
        ``stopped`` event, and the setting in force (the last reply giving one) at each
        ``started`` event and now; under ``_lock``."""
        if message.get("ok") and "period_cycles" in message:
            self._setting = (t_s, message)
        elif message.get("evt") == "started" and self._setting is not None:
            self._run_settings.append(self._setting)
        elif message.get("evt") == "stopped":
            self._run_stops.append((t_s, message))

    def messages(self) -> list[tuple[float, dict]]:
        """Every reply and event the firmware sent (within ``log_window_s``), with host send time [s]."""
        with self._lock:
            return list(self._messages)

    def requests(self) -> list[tuple[float, dict]]:
        """Every line the board received (within ``log_window_s``), with host receive time [s]."""
        with self._lock:
            return list(self._requests)

    def events(self, name: str | None = None) -> list[tuple[float, dict]]:
        """The firmware's events (optionally only ``name``), with host send time [s]."""
        return [(t, m) for t, m in self.messages() if "evt" in m and (name is None or m["evt"] == name)]

    def drive_trace(self, since: float | None = None) -> list[tuple[float, int]]:
        """Level changes of the drive pin as ``(t_s, level)``, from boot (or from the level at
        ``since`` [s]) to now."""
        return self.chip.trace(self.drive_pin, since)

    def sync_trace(self, since: float | None = None) -> list[tuple[float, int]]:
        """Level changes of the sync pin as ``(t_s, level)``, from boot (or from the level at
        ``since`` [s]) to now."""
        return self.chip.trace(self.sync_pin, since)

    def drive_level(self, t_s: float) -> int:
        """Drive level at host time ``t_s`` (not later than now)."""
        level = 0
        for t, value in self.drive_trace():
            if t > t_s:
                break
            level = value
        return level

    def output_runs(self) -> list[OutputRun]:
        """Every excitation run so far, oldest first (see the module docstring)."""
        with self.chip.lock:
            drive = self.chip.trace(self.drive_pin)
            sync = self.chip.trace(self.sync_pin)
        with self._lock:
            stopped = list(self._run_stops)
            configs = self._run_settings + ([self._setting] if self._setting is not None else [])
        runs = []
        for t_start, t_stop in _high_intervals(sync):
            pulses = [p for p in _high_intervals(drive) if t_start <= p[0] and (t_stop is None or p[0] < t_stop)]
            reason = self._reason(t_start, t_stop, stopped)
            settings = self._settings(pulses, t_stop if reason == "done" else None, configs, t_start)
            period_s, duty = settings[0][1:] if settings else (None, None)
            runs.append(OutputRun(
                t_start_s=t_start, t_stop_s=t_stop, period_s=period_s, duty=duty,
                cycles_done=len(pulses), pulses=tuple(pulses), reason=reason, settings=tuple(settings)))
        return runs

    def _settings(self, pulses, t_end, configs, t_start):
        """(first pulse, period_s, duty) of each setting measured from whole periods: a
        pulse and the next rising edge (or ``t_end``, the end of a finished train)."""
        clock = self.chip.clock_hz
        ends = [p[0] for p in pulses[1:]] + [t_end]
        measured = []
        for index, ((rise, fall), end) in enumerate(zip(pulses, ends)):
            if fall is None or end is None:
                break
            cycles = (round((end - rise) * clock), round((fall - rise) * clock))
            if not measured or measured[-1][1] != cycles:
                measured.append((index, cycles))
        if not measured:
            earlier = [m for t, m in configs if t <= t_start]
            if not earlier:
                return []
            measured = [(0, (earlier[-1]["period_cycles"], earlier[-1]["high_cycles"]))]
        return [(index, period / clock, high / period) for index, (period, high) in measured]

    def _reason(self, t_start, t_stop, stopped):
        if t_stop is None:
            return None
        if any(t_start <= t <= t_stop + 1e-9 for t in self.chip.resets):
            return "reset"
        after = [m["reason"] for t, m in stopped if t >= t_stop - 1e-6]
        return after[0] if after else None


def _high_intervals(trace: list[tuple[float, int]]) -> list[tuple[float, float | None]]:
    """(t_rise, t_fall) of every high interval in a level trace; t_fall None if still high."""
    intervals, rise = [], None
    for t, level in trace:
        if level and rise is None:
            rise = t
        elif not level and rise is not None:
            intervals.append((rise, t))
            rise = None
    if rise is not None:
        intervals.append((rise, None))
    return intervals
