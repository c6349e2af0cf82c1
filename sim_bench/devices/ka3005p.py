"""Simulated Korad/Tenma KA3005P supply on a pty, with the real unit's timing and quirks.

Commands have no terminator: the simulator takes everything received until the line
has been quiet for ``merge_window_s`` as one command, so commands sent too close
together merge into one unknown string and are ignored, as on the real supply. Its
serving thread shares the host's processor, though: when it was late (it did not look
at the line for longer than the window, or read bytes after the moment the buffer
should have been taken) it cannot tell whether the host sent too fast, so such a
buffer is split into the commands it consists of, and ignored only when it is no
exact sequence of commands.
``ISET1?`` is answered with one extra byte (``iset_extra_byte``), as some firmware
versions do. The output is a resistive load ``load_ohm`` behind constant-voltage /
constant-current regulation.

Read back what the supply did, on the host's ``time.monotonic()`` clock:

- ``history()`` → list of ``SupplyState(t_s, voltage_set_V, current_limit_A,
  output_on)``, one per change (the first is the power-on state);
- ``output_voltage_at(t_s)`` → the voltage on the output terminals at ``t_s`` [V];
- ``ignored()`` → ``(t_s, bytes)`` of every command it did not understand.

``faults`` makes replies go missing or garbled, or read-backs wrong.
"""

from __future__ import annotations

import bisect

import re
import threading
import time
from dataclasses import dataclass

from sim_bench.devices.pty_port import PtyPort
from sim_bench.devices.served_device import ServedDevice

IDENTITY = b"KORAD KA3005P V5.8 SN:03379314"
SET_VOLTAGE = r"VSET1:(\d{1,2}(?:\.\d{1,2})?)"
SET_CURRENT = r"ISET1:(\d(?:\.\d{1,3})?)"
FIXED_COMMANDS = ("OUT1", "OUT0", "VSET1?", "ISET1?", "VOUT1?", "IOUT1?", "STATUS?", "*IDN?")
ANY_COMMAND = re.compile("|".join([SET_VOLTAGE, SET_CURRENT, *map(re.escape, FIXED_COMMANDS)]).encode())
VOLTAGE_MAX_V = 31.0
CURRENT_MAX_A = 5.1


@dataclass(frozen=True)
class SupplyState:
    """The supply's settings from ``t_s`` (host monotonic, s) on."""

    t_s: float
    voltage_set_V: float
    current_limit_A: float
    output_on: bool


@dataclass
class SupplyFaults:
    """``drop_replies``/``garble_replies``: that many next replies lost or corrupted;
    ``voltage_readback_offset_V``/``current_readback_offset_A``: added to ``VSET1?``/``ISET1?``;
    ``stalls``: that many next times the serving thread receives bytes it stops for
    ``stall_s`` [s], as a thread the host starves of processor time does (a query then
    gets its reply ``stall_s`` late, commands sent meanwhile are read together)."""

    drop_replies: int = 0
    garble_replies: int = 0
    voltage_readback_offset_V: float = 0.0
    current_readback_offset_A: float = 0.0
    stalls: int = 0
    stall_s: float = 0.0


def split_commands(data: bytes) -> list[bytes] | None:
    """``data`` cut into the supply's commands when it is exactly a sequence of them, else None."""
    commands, position = [], 0
    while position < len(data):
        match = ANY_COMMAND.match(data, position)
        if match is None:
            return None
        commands.append(match[0])
        position = match.end()
    return commands


class SimulatedKa3005p(ServedDevice):
    """The supply on ``path``; use as a context manager or call ``close()``."""

    def __init__(self, load_ohm: float = 8.0, merge_window_s: float = 0.03, reply_delay_s: float = 0.002,
                 iset_extra_byte: bytes | None = b"\x00"):
        self.load_ohm = load_ohm
        self.merge_window_s = merge_window_s
        self.reply_delay_s = reply_delay_s
        self.iset_extra_byte = iset_extra_byte
        self.faults = SupplyFaults()
        self.port = PtyPort()
        self.path = self.port.path
        self._lock = threading.Lock()
        self._history = [SupplyState(time.monotonic(), 0.0, 0.0, False)]
        self._ignored: list[tuple[float, bytes]] = []
        self._serve(("sim-ka3005p", self._serve_port))

    def _release(self) -> None:
        self.port.close()

    # -- recorded output -------------------------------------------------------------------

    def history(self, since: float | None = None) -> list[SupplyState]:
        """Every state the supply has had, oldest first; with ``since`` [s] only from the
        state in force then on."""
        with self._lock:
            start = 0 if since is None else max(0, bisect.bisect_right(self._history, since, key=lambda s: s.t_s) - 1)
            return self._history[start:]

    @property
    def state(self) -> SupplyState:
        with self._lock:
            return self._history[-1]

    def ignored(self) -> list[tuple[float, bytes]]:
        with self._lock:
            return list(self._ignored)

    def output_voltage_at(self, t_s: float) -> float:
        """Terminal voltage at host time ``t_s`` [V] (CV, or CC when the load draws too much)."""
        state = self._history[0]
        for entry in self.history():
            if entry.t_s > t_s:
                break
            state = entry
        return self._terminal_voltage(state)

    def _terminal_voltage(self, state: SupplyState) -> float:
        if not state.output_on:
            return 0.0
        return min(state.voltage_set_V, state.current_limit_A * self.load_ohm)

    # -- protocol ----------------------------------------------------------------------------

    def _serve_port(self) -> None:
        window = self.merge_window_s
        poll_s = window / 3
        buffer, last_rx, late = bytearray(), 0.0, False
        last_look = time.monotonic()
        while not self._closing.is_set():
            wait = min(poll_s, window - (time.monotonic() - last_rx)) if buffer else poll_s
            readable = self.port.wait_readable(max(wait, 0.0))
            now = time.monotonic()
            overdue = now - last_look > window or (bool(buffer) and now - last_rx > window)
            last_look = now
            if readable:
                data = self.port.read()
                if data:
                    buffer += data
                    last_rx = time.monotonic()
                    late = late or overdue
                    self._stall_if_asked()
                continue
            if buffer and now - last_rx >= window:
                self._take(bytes(buffer), late)
                buffer.clear()
                late = False

    def _stall_if_asked(self) -> None:
        if self.faults.stalls:
            self.faults.stalls -= 1
            time.sleep(self.faults.stall_s)

    def _take(self, received: bytes, late: bool) -> None:
        """Execute what was received as one command, or, when it was gathered late, as the
        commands it consists of."""
        commands = split_commands(received) if late else None
        for command in commands or [received]:
            self._execute(command)

    def _change(self, **fields) -> None:
        with self._lock:
            now = self._history[-1]
            values = {"voltage_set_V": now.voltage_set_V, "current_limit_A": now.current_limit_A,
                      "output_on": now.output_on, **fields}
            if values != {"voltage_set_V": now.voltage_set_V, "current_limit_A": now.current_limit_A,
                          "output_on": now.output_on}:
                self._history.append(SupplyState(time.monotonic(), **values))

    def _reply(self, data: bytes) -> None:
        faults = self.faults
        if faults.drop_replies:
            faults.drop_replies -= 1
            return
        if faults.garble_replies:
            faults.garble_replies -= 1
            data = bytes(b ^ 0x5A for b in data)
        time.sleep(self.reply_delay_s)
        self.port.write(data)

    def _execute(self, command: bytes) -> None:
        text = command.decode("ascii", "replace")
        state = self.state
        if match := re.fullmatch(SET_VOLTAGE, text):
            if float(match[1]) <= VOLTAGE_MAX_V:
                return self._change(voltage_set_V=round(float(match[1]), 2))
        elif match := re.fullmatch(SET_CURRENT, text):
            if float(match[1]) <= CURRENT_MAX_A:
                return self._change(current_limit_A=round(float(match[1]), 3))
        elif text in ("OUT1", "OUT0"):
            return self._change(output_on=text == "OUT1")
        elif text == "VSET1?":
            return self._reply(b"%05.2f" % (state.voltage_set_V + self.faults.voltage_readback_offset_V))
        elif text == "ISET1?":
            value = b"%05.3f" % (state.current_limit_A + self.faults.current_readback_offset_A)
            return self._reply(value + (self.iset_extra_byte or b""))
        elif text == "VOUT1?":
            return self._reply(b"%05.2f" % self._terminal_voltage(state))
        elif text == "IOUT1?":
            return self._reply(b"%05.3f" % (self._terminal_voltage(state) / self.load_ohm))
        elif text == "STATUS?":
            constant_voltage = state.voltage_set_V <= state.current_limit_A * self.load_ohm
            return self._reply(bytes([0x10 | (0x40 if state.output_on else 0) | (0x01 if constant_voltage else 0)]))
        elif text == "*IDN?":
            return self._reply(IDENTITY)
        with self._lock:
            self._ignored.append((time.monotonic(), command))
