"""Simulated laboratory balance on a pty: MT-SICS, or the Ohaus or Sartorius print format.

The pan carries a tare mass plus whatever force ``pan_force_N(t_s)`` puts on it
(host ``time.monotonic()`` [s] -> N, downwards positive; a coil pulling the magnet up
gives a negative force). The display follows the load through a first-order lag
(``settling_s`` [s]), drifts by ``drift_kg_per_s`` and reads to ``resolution_kg`` with
white noise ``noise_kg``; the reading is stable once the lag is within
``stability_band_kg`` of the load. MT-SICS ``S`` and ``Z`` wait for stability up to
``give_up_s`` and then answer ``S I``/``Z I``, as a real balance does.

Commands end with CR LF: MT-SICS ``@``, ``S``, ``SI``, ``Z``; Ohaus ``IP`` and ``Z``;
Sartorius ``ESC P`` and ``ESC T``. Anything else gets ``ES`` (MT-SICS) or is ignored.
``faults`` (:class:`BalanceFaults`) makes it never settle, answer with error replies or
vanish (its port closes, as an unplugged USB adapter does).
"""

from __future__ import annotations

import math
import time
from dataclasses import dataclass, field
from typing import Callable

import numpy as np

from sim_bench.devices.pty_port import PtyPort
from sim_bench.devices.served_device import ServedDevice

GRAVITY = 9.81
SERIAL_NUMBER = "B123456789"
PROTOCOLS = ("mt-sics", "ohaus", "sartorius")
TICK_S = 0.002


@dataclass
class BalanceFaults:
    """``never_settle``: the display keeps moving (a draught); ``replies``: the next replies
    are these lines instead (``"ES"``, ``"S +"`` ...); ``vanish_after_replies``: that many
    more replies are sent, then the port closes instead of the next (None: never)."""

    never_settle: bool = False
    replies: list[str] = field(default_factory=list)
    vanish_after_replies: int | None = None


class SimulatedBalance(ServedDevice):
    """The balance on ``path``; use as a context manager or call ``close()``."""

    def __init__(self, pan_force_N: Callable[[float], float] = lambda t_s: 0.0, protocol: str = "mt-sics",
                 tare_kg: float = 25.31e-3, noise_kg: float = 0.05e-6, drift_kg_per_s: float = 2e-9,
                 resolution_kg: float = 0.1e-6, settling_s: float = 0.05, stability_band_kg: float = 0.2e-6,
                 give_up_s: float = 5.0, capacity_kg: float = 0.22, seed: int | None = None):
        if protocol not in PROTOCOLS:
            raise ValueError(f"balance protocol {protocol!r} is not one of {', '.join(PROTOCOLS)}")
        self.pan_force_N = pan_force_N
        self.protocol = protocol
        self.tare_kg = tare_kg
        self.noise_kg = noise_kg
        self.drift_kg_per_s = drift_kg_per_s
        self.resolution_kg = resolution_kg
        self.settling_s = settling_s
        self.stability_band_kg = stability_band_kg
        self.give_up_s = give_up_s
        self.capacity_kg = capacity_kg
        self.faults = BalanceFaults()
        self.port = PtyPort()
        self.path = self.port.path
        self._rng = np.random.default_rng(seed)
        self._t0 = time.monotonic()
        self._display_kg = self._load_kg(self._t0)
        self._stable = False
        self._zero_kg = 0.0
        self._pending: tuple[str, float] | None = None
        self._serve(("sim-balance", self._serve_port))

    def _release(self) -> None:
        self.port.close()

    # -- physics ---------------------------------------------------------------------------

    def _load_kg(self, t_s: float) -> float:
        return self.tare_kg + self.drift_kg_per_s * (t_s - self._t0) + self.pan_force_N(t_s) / GRAVITY

    def _advance(self, dt_s: float, now: float) -> None:
        target = self._load_kg(now)
        if self.faults.never_settle:
            target += 20 * self.stability_band_kg * math.sin(2 * math.pi * 0.7 * (now - self._t0))
        self._display_kg += (target - self._display_kg) * (1.0 - math.exp(-dt_s / self.settling_s))
        self._stable = abs(target - self._display_kg) <= self.stability_band_kg and not self.faults.never_settle

    def _shown_kg(self) -> float:
        value = self._display_kg - self._zero_kg + self._rng.normal(0.0, self.noise_kg)
        return round(value / self.resolution_kg) * self.resolution_kg

    # -- protocol --------------------------------------------------------------------------

    def _serve_port(self) -> None:
        buffer = bytearray()
        last = time.monotonic()
        while not self._closing.is_set() and not self.port.closed:
            readable = self.port.wait_readable(TICK_S)
            now = time.monotonic()
            self._advance(now - last, now)
            last = now
            if readable:
                buffer += self.port.read()
                while (end := buffer.find(b"\n")) >= 0:
                    command = bytes(buffer[:end]).rstrip(b"\r").decode("ascii", "replace")
                    del buffer[: end + 1]
                    self._execute(command, now)
            self._answer_pending(now)

    def _answer_pending(self, now: float) -> None:
        if self._pending is None:
            return
        command, deadline = self._pending
        if self._stable or now >= deadline:
            self._pending = None
            if command == "S":
                self._reply(self._weight_line("S", stable=True) if self._stable else "S I")
            else:
                if self._stable:
                    self._zero_kg = self._display_kg
                self._reply("Z A" if self._stable else "Z I")

    def _execute(self, command: str, now: float) -> None:
        if self.protocol == "mt-sics":
            if command == "@":
                self._pending = None
                return self._reply(f'I4 A "{SERIAL_NUMBER}"')
            if command in ("S", "Z"):
                self._pending = (command, now + self.give_up_s)
                return
            if command == "SI":
                return self._reply(self._weight_line("SI", self._stable))
            return self._reply("ES")
        if command in ("IP", "\x1bP"):
            return self._reply(self._print_line())
        if command in ("Z", "\x1bT"):
            self._zero_kg = self._display_kg

    def _weight_line(self, command: str, stable: bool) -> str:
        shown = self._shown_kg()
        if shown > self.capacity_kg:
            return "S +"
        if shown < -self.capacity_kg:
            return "S -"
        return f"S {'S' if stable else 'D'} {shown * 1e3:>11.4f} g"

    def _print_line(self) -> str:
        shown_g = self._shown_kg() * 1e3
        if self.protocol == "ohaus":
            return f"{shown_g:>11.4f} g {' ' if self._stable else '?'} N"
        sign = "-" if shown_g < 0 else "+"
        return f"{sign}{abs(shown_g):>11.4f} {'g' if self._stable else ' ':<3}"

    def _reply(self, line: str) -> None:
        faults = self.faults
        if faults.vanish_after_replies is not None:
            if faults.vanish_after_replies <= 0:
                return self.vanish()
            faults.vanish_after_replies -= 1
        if faults.replies:
            line = faults.replies.pop(0)
        self.port.write(line.encode("ascii") + b"\r\n")

    def vanish(self) -> None:
        """Close the port now, as an unplugged balance: the driver's next read or write fails."""
        self.port.close()
