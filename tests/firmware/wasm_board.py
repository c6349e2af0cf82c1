"""A board for mpremote on a pseudo-terminal: the WebAssembly MicroPython's REPL, and the
real firmware on the simulated RP2040 once the REPL is told to serve the protocol.

The pty's device end takes what mpremote sends. Bytes go on to the WebAssembly REPL
(``micropython_repl.mjs`` under node) as they come, except a raw-REPL command, which is
held until its Ctrl-D: ``from firmware.main import run`` + ``run()``, the command that
starts the protocol, is answered ``OK`` as the raw REPL does and from then on the pty
is joined to a :class:`~sim_bench.devices.board.SimulatedBoard`, whose firmware
answers. The WebAssembly port reads a raw paste from its stdin at once, which a REPL fed
byte by byte cannot serve, so the request for raw-paste mode is declined (``R\\x00``)
as by a MicroPython without it; mpremote then writes in plain raw-REPL mode.
"""

from __future__ import annotations

import os
import subprocess
import threading
from pathlib import Path

from sim_bench.devices.board import SimulatedBoard
from sim_bench.devices.pty_port import PtyPort

HERE = Path(__file__).resolve().parent
START_PROTOCOL = b"from firmware.main import run\nrun()"
RAW_PASTE_REQUEST = b"\x05A\x01"
CONTROL = set(b"\x01\x02\x03\x04\x05")
FRIENDLY_PROMPT = b">>> "


class WasmBoard:
    """``path`` is the serial port mpremote and the PWM board driver open; ``firmware``
    the simulated board once the protocol was started (None before)."""

    def __init__(self, node: str, micropython_mjs: Path):
        self.port = PtyPort()
        self.path = self.port.path
        self.firmware: SimulatedBoard | None = None
        self._to_firmware = None
        self._held = bytearray()
        self._closed = threading.Event()
        self._node = subprocess.Popen([node, str(HERE / "micropython_repl.mjs"), str(micropython_mjs)],
                                      stdin=subprocess.PIPE, stdout=subprocess.PIPE, bufsize=0)
        booted = bytearray()
        while not booted.endswith(FRIENDLY_PROMPT):
            chunk = os.read(self._node.stdout.fileno(), 4096)
            if not chunk:
                raise RuntimeError(f"the WebAssembly MicroPython did not start: {bytes(booted)!r}")
            booted += chunk
        self._threads = [threading.Thread(target=self._to_repl, daemon=True),
                         threading.Thread(target=self._from_repl, daemon=True)]
        for thread in self._threads:
            thread.start()

    def _to_repl(self) -> None:
        while not self._closed.is_set():
            if not self.port.wait_readable(0.05):
                continue
            for byte in self.port.read():
                if self.firmware is not None:
                    self._to_firmware.write(bytes([byte]))
                    continue
                self._held.append(byte)
                if self._held.endswith(RAW_PASTE_REQUEST):
                    del self._held[-len(RAW_PASTE_REQUEST):]
                    self.port.write(b"R\x00")
                elif byte in CONTROL and not self._held.endswith(RAW_PASTE_REQUEST[:1]):
                    self._pass_held()

    def _pass_held(self) -> None:
        held, self._held = bytes(self._held), bytearray()
        if held == START_PROTOCOL + b"\x04":
            self.port.write(b"OK")
            self._serve_firmware()
        else:
            self._node.stdin.write(held)

    def _serve_firmware(self) -> None:
        self.firmware = SimulatedBoard()
        self._to_firmware = open(self.firmware.path, "r+b", buffering=0)
        threading.Thread(target=self._from_firmware, daemon=True).start()

    def _from_firmware(self) -> None:
        fd = self._to_firmware.fileno()
        while not self._closed.is_set():
            try:
                data = os.read(fd, 4096)
            except OSError:
                return
            self.port.write(data)

    def _from_repl(self) -> None:
        while True:
            data = os.read(self._node.stdout.fileno(), 4096)
            if not data:
                return
            self.port.write(data)

    def close(self) -> None:
        self._closed.set()
        self._threads[0].join()
        self._node.stdin.close()
        self._node.kill()
        self._node.wait()
        if self.firmware is not None:
            self.firmware.close()
            self._to_firmware.close()
        self.port.close()

    def __enter__(self) -> "WasmBoard":
        return self

    def __exit__(self, *exc) -> None:
        self.close()
