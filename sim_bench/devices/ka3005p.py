"""Simulated Korad/Tenma KA3005P supply on a pty, with the real unit's timing and quirks.

Commands have no terminator: the simulator takes everything received until the line
has been quiet for ``merge_window_s`` as one command, so commands sent too close
together merge into one unknown string and are ignored, as on the real supply.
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

import re
import threading
import time
from dataclasses import dataclass

from sim_bench.devices.pty_port import PtyPort

IDENTITY = b"KORAD KA3005P V5.8 SN:03379314"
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
    ``voltage_readback_offset_V``/``current_readback_offset_A``: added to ``VSET1?``/``ISET1?``."""

    drop_replies: int = 0
    garble_replies: int = 0
    voltage_readback_offset_V: float = 0.0
    current_readback_offset_A: float = 0.0


class SimulatedKa3005p:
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
        self._closing = threading.Event()
        self._thread = threading.Thread(target=self._serve, name="sim-ka3005p", daemon=True)
        self._thread.start()

    def __enter__(self) -> "SimulatedKa3005p":
        return self

    def __exit__(self, *exc) -> None:
        self.close()

    def close(self) -> None:
        if not self._closing.is_set():
            self._closing.set()
            self._thread.join(timeout=5)
            self.port.close()

    # -- recorded output -------------------------------------------------------------------

    def history(self) -> list[SupplyState]:
        with self._lock:
            return list(self._history)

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

    def _serve(self) -> None:
        buffer, last_rx = bytearray(), 0.0
        while not self._closing.is_set():
            wait = self.merge_window_s - (time.monotonic() - last_rx) if buffer else 0.05
            if self.port.wait_readable(max(wait, 0.0)):
                data = self.port.read()
                if data:
                    buffer += data
                    last_rx = time.monotonic()
                continue
            if buffer and time.monotonic() - last_rx >= self.merge_window_s:
                self._execute(bytes(buffer))
                buffer.clear()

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
        if match := re.fullmatch(r"VSET1:(\d{1,2}(?:\.\d{1,2})?)", text):
            if float(match[1]) <= VOLTAGE_MAX_V:
                return self._change(voltage_set_V=round(float(match[1]), 2))
        elif match := re.fullmatch(r"ISET1:(\d(?:\.\d{1,3})?)", text):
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
